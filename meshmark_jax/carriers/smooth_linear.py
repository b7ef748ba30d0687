"""The smooth part's samples as affine maps of per-vertex normal offsets (session 18).

What ``smooth_optimize`` differentiates. Given a mesh, its operators (the smooth residual's
outer kernel and normals, ``local_smooth.smooth_operators``; the high-pass kernel and the
masks, ``local_samples``, ``local_cut``) and its units (``local_units.local_coordinates``),
the residual the detector pools (``local.local_evidence``) is linear in the vertex positions;
and the positions of a marked mesh, or of an attacked copy tied back to it by closest points
(``attack_maps.correspondence``), are affine in the offsets delta along the input's normals
N0. So each mask's residual is

.. math::

    d(\\delta) = d_{ref} + H \\, R \\, (\\delta - \\delta_{ref}),

with R the ``(m, n)`` map of the offsets to the raw smooth residual (in the analysis's
normalised units) and H the ``(m, m)`` high-pass with the mask (``_residual``'s d - S d, with
S renormalised over the vertices a mask keeps). ``evidence`` builds R and H as sparse
matrices from the package's own operators and takes d_ref and theta from the package's own
functions, so the detector's functions stay the one home of the formulas; ``Evidence.check``
measures the matrix form against them on a random perturbation (the largest error over the
largest change), and ``evidence`` refuses a form that drifts from them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.analysis import analyse, connectivity
from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ..core.statistics import Samples
from .local_cut import detection_masks
from .local_samples import _residual, _rim, _smooth_ops, _smoother
from .local_smooth import smooth_analysis
from .local_units import LocalUnits, descriptor_radius, local_coordinates, local_params

__all__ = ["Evidence", "Sparse", "evidence", "residual", "samples"]

#: The largest relative error of the matrix form against the package's functions that
#: ``evidence`` accepts: the package's residual is float32 (measured 4e-7 to 1e-6 over 96
#: refreshes on the bunny and the horse; an error in a formula is of order 1).
CHECK_TOLERANCE = 1e-4


@jax.tree_util.register_pytree_node_class
class Sparse:
    """A sparse ``(m, n)`` matrix as COO arrays for ``spmv`` (a pytree; ``m`` static)."""

    def __init__(self, rows, cols, vals, m: int):
        self.rows, self.cols, self.vals, self.m = rows, cols, vals, m

    def tree_flatten(self):
        return (self.rows, self.cols, self.vals), self.m

    @classmethod
    def tree_unflatten(cls, m, children):
        return cls(*children, m)

    @classmethod
    def of(cls, mat) -> Sparse:
        """A scipy sparse matrix as ``Sparse`` (float32 values)."""
        import scipy.sparse as sp

        coo = sp.coo_matrix(mat)
        rows, cols = jnp.asarray(coo.row, jnp.int32), jnp.asarray(coo.col, jnp.int32)
        return cls(rows, cols, jnp.asarray(coo.data, jnp.float32), int(coo.shape[0]))


def spmv(a: Sparse, x: jax.Array) -> jax.Array:
    """``a @ x`` for ``(n,)`` x, differentiable in x."""
    return jax.ops.segment_sum(a.vals * x[a.cols], a.rows, num_segments=a.m)


class Evidence(NamedTuple):
    """One mesh's smooth-part samples as affine maps of the offsets (module docstring).

    Attributes:
        thetas: ``(S, m) float32`` the units at each factor of rho (fixed).
        valid: ``(M, m) bool`` the vertices each mask keeps.
        d_ref: ``(M, m) float32`` each mask's residual at ``delta_ref`` (the package's).
        r_map: ``Sparse`` ``(m, n)``: the offsets to the raw residual (normalised units).
        h_maps: M ``Sparse`` ``(m, m)``: each mask's high-pass.
        delta_ref: ``(n,)`` the offsets the mesh was built at.
        check: the largest error of the matrix form against the package's functions over the
            largest change, on a random perturbation.
    """

    thetas: jax.Array
    valid: jax.Array
    d_ref: jax.Array
    r_map: Sparse
    h_maps: tuple
    delta_ref: jax.Array
    check: float


def _high_pass(smoother, keep: np.ndarray, renormalise: bool):
    """The ``(m, m)`` map d -> keep (dn - S dn [/ S keep]) with dn = keep d (``_residual``)."""
    import scipy.sparse as sp

    k = sp.diags(keep.astype(np.float64))
    s = smoother.matrix()
    if renormalise:
        s = sp.diags(1.0 / np.maximum(s @ keep.astype(np.float64), 1e-12)) @ s
    return (k @ (sp.identity(len(keep)) - s) @ k).tocsr()


def _tie_back(attacked: Mesh, marked: Mesh):
    """The ``(m, n)`` map of ``marked``'s vertices to ``attacked``'s (closest points)."""
    import scipy.sparse as sp

    from ..embedding.attack_maps import correspondence

    tri, bary, _ = correspondence(np.asarray(attacked.vertices), marked)
    corners = np.asarray(marked.faces, np.int64)[tri]
    rows = np.repeat(np.arange(attacked.n_vertices), 3)
    shape = (attacked.n_vertices, marked.n_vertices)
    return sp.csr_matrix((bary.ravel(), (rows, corners.ravel())), shape=shape)


def _raw_map(mesh: Mesh, tie, ops, normals0, scale: float):
    """R: the offsets along ``normals0`` to ``mesh``'s raw smooth residual n . (x - S_A x),
    through the tie-back ``tie`` (``(m, n)``), in the analysis's units (``/ scale``)."""
    import scipy.sparse as sp

    m = mesh.n_vertices
    core = sp.coo_matrix((sp.identity(m) - ops.outer.matrix()) @ tie)
    n_dot = np.sum(ops.normals[core.row] * np.asarray(normals0)[core.col], axis=1)
    return sp.csr_matrix((core.data * n_dot / scale, (core.row, core.col)), shape=tie.shape)


def evidence(
    mesh: Mesh, marked: Mesh, normals0, delta_ref, settings: LocalUnits, params=None
) -> Evidence:
    """``mesh`` (``marked`` itself, or an attacked copy of it) as ``Evidence``: its operators,
    masks and units built as ``local.local_evidence`` builds them (at the first factor of rho
    for the residual), ``normals0`` the input's normals along which the offsets move.

    Raises:
        MeshmarkError: the matrix form is off the package's residual by more than
            ``CHECK_TOLERANCE`` (a formula changed on one side only).
    """
    import scipy.sparse as sp

    lp = local_params(settings, params)
    an = analyse(mesh, lp, connectivity(mesh, lp), pad=True)
    rho = descriptor_radius(mesh, settings)
    smoother = _smoother(mesh, settings, rho)
    masks = detection_masks(mesh, settings, rho, _rim(mesh, settings, rho))
    known = (settings.highpass * rho, smoother)  # the outer kernel where its radius is S's
    ops = _smooth_ops(mesh, settings, rho * float(settings.search_factors[0]), known)
    m = mesh.n_vertices
    tie = sp.identity(m, format="csr") if mesh is marked else _tie_back(mesh, marked)
    r = _raw_map(mesh, tie, ops, normals0, float(an.norm.scale))
    base = np.asarray(mesh.vertices, np.float64)
    eps = np.random.default_rng(1).standard_normal(tie.shape[1]) * np.std(delta_ref) + 1e-6
    moved = base + tie @ (np.asarray(normals0) * eps[:, None])
    valid0 = np.asarray(an.valid)[:m]
    d_refs, valids, h_maps, errs = [], [], [], []
    for rim in masks:
        keep = valid0 & (True if rim is None else ~rim)
        h = _high_pass(smoother, keep, rim is not None)
        d0 = np.asarray(_residual(smooth_analysis(an, base, ops), m, smoother, rim)[0])[:m]
        d1 = np.asarray(_residual(smooth_analysis(an, moved, ops), m, smoother, rim)[0])[:m]
        errs.append(np.max(np.abs(h @ (r @ eps) - (d1 - d0))) / max(np.max(np.abs(d1 - d0)), 1e-30))
        d_refs.append(d0)
        valids.append(keep)
        h_maps.append(Sparse.of(h))
    if max(errs) > CHECK_TOLERANCE:
        raise MeshmarkError(f"the smooth residual's matrix form is off by {max(errs):.2e}")
    thetas = local_coordinates(mesh, settings, rho=rho)
    return Evidence(
        jnp.asarray(thetas, jnp.float32),
        jnp.asarray(np.stack(valids)),
        jnp.asarray(np.stack(d_refs), jnp.float32),
        Sparse.of(r),
        tuple(h_maps),
        jnp.asarray(delta_ref, jnp.float32),
        float(max(errs)),
    )


def residual(ev: Evidence, delta: jax.Array, k: int) -> jax.Array:
    """``(m,)`` mask ``k``'s residual at the offsets ``delta`` (module docstring)."""
    return ev.d_ref[k] + spmv(ev.h_maps[k], spmv(ev.r_map, delta - ev.delta_ref))


def samples(ev: Evidence, delta: jax.Array, f: int, k: int) -> Samples:
    """The samples at factor ``f`` of rho and mask ``k``, at the offsets ``delta``."""
    return Samples(ev.thetas[f], residual(ev, delta, k), ev.valid[k])
