"""The crop-chain smooth part's samples as affine maps of the per-vertex normal offsets.

A helper of ``smooth_optimize_study`` (session 18). Given a mesh, its operators (the smooth
residual's outer kernel and normals, ``local_smooth.smooth_operators``; the high-pass kernel
and the masks, ``local_samples``) and its units (``local_units.local_coordinates``), the
residual the detector pools (``local.local_evidence``) is linear in the vertex positions, and
the positions of the marked mesh (or of an attacked copy, tied back to the input by
``attack_maps.correspondence``) are affine in the offsets delta along the input's normals
N0. So each mask's residual is

    d(delta) = d_ref + H (R (delta - delta_ref)),

with R the (m, n) map of the offsets to the raw smooth residual and H the (m, m) high-pass
with the mask. ``evidence`` builds them as sparse matrices from the package's operators,
takes d_ref and theta from the package's own functions, and checks the matrix form against
the package's ``smooth_analysis`` / ``_residual`` on a random perturbation (``Evidence.check``:
the largest error over the largest change, each refresh, asserted under 1e-4; measured 2e-6),
so that the package stays the one home of the formulas: a drift of either stops the study.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from meshmark_jax.carriers.local_cut import detection_masks
from meshmark_jax.carriers.local_samples import _residual, _rim, _smooth_ops, _smoother
from meshmark_jax.carriers.local_smooth import smooth_analysis
from meshmark_jax.carriers.local_units import (
    descriptor_radius,
    local_coordinates,
    local_params,
)
from meshmark_jax.core.analysis import analyse, connectivity
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.embedding.attack_maps import correspondence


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


def as_sparse(mat) -> Sparse:
    coo = sp.coo_matrix(mat)
    return Sparse(
        jnp.asarray(coo.row, jnp.int32),
        jnp.asarray(coo.col, jnp.int32),
        jnp.asarray(coo.data, jnp.float32),
        int(coo.shape[0]),
    )


def spmv(a: Sparse, x: jax.Array) -> jax.Array:
    """``a @ x`` for ``(n,)`` x, differentiable in x."""
    return jax.ops.segment_sum(a.vals * x[a.cols], a.rows, num_segments=a.m)


def smoother_matrix(s) -> sp.csr_matrix:
    """A ``local_units.PairSmoother`` as a CSR matrix (checked against ``s @ x`` here)."""
    n = len(s.area)
    k = sp.coo_matrix((s.k, (s.i, s.j)), shape=(n, n))
    mat = (sp.diags(s.scale) @ (sp.identity(n) + k + k.T) @ sp.diags(s.area)).tocsr()
    x = np.random.default_rng(0).standard_normal(n)
    ref = s @ x
    err = np.max(np.abs(mat @ x - ref)) / max(np.max(np.abs(ref)), 1e-300)
    assert err < 1e-9, f"smoother matrix off by {err:.2e}"
    return mat


class Evidence(NamedTuple):
    """One mesh's smooth-part samples as affine maps of the offsets (module docstring).

    Attributes:
        thetas: ``(S, m) float32`` the units at each factor of rho (fixed).
        valid: ``(M, m) bool`` the vertices each mask keeps.
        d_ref: ``(M, m) float32`` each mask's residual at ``delta_ref`` (package's values).
        r_map: ``Sparse`` (m, n): offsets to the raw residual (normalised units).
        h_maps: M ``Sparse`` (m, m): each mask's high-pass.
        delta_ref: ``(n,)`` the offsets at the refresh.
        check: the largest error of the matrix form against the package's functions, over
            the largest change, on a random perturbation.
    """

    thetas: jax.Array
    valid: jax.Array
    d_ref: jax.Array
    r_map: Sparse
    h_maps: tuple
    delta_ref: jax.Array
    check: float


def _high_pass(smoother, keep: np.ndarray, renormalise: bool) -> sp.csr_matrix:
    """The (m, m) map d -> keep (dn - S dn / [S keep]) with dn = keep d (``_residual``)."""
    k = sp.diags(keep.astype(np.float64))
    s = smoother_matrix(smoother)
    if renormalise:
        s = sp.diags(1.0 / np.maximum(s @ keep.astype(np.float64), 1e-12)) @ s
    return (k @ (sp.identity(len(keep)) - s) @ k).tocsr()


def _bary_map(attacked: Mesh, marked: Mesh) -> sp.csr_matrix:
    """The (m, n) map of the marked mesh's vertices to the attacked mesh's (closest points)."""
    tri, bary, _ = correspondence(np.asarray(attacked.vertices), marked)
    corners = np.asarray(marked.faces, np.int64)[tri]
    m, n = attacked.n_vertices, marked.n_vertices
    rows = np.repeat(np.arange(m), 3)
    return sp.csr_matrix((bary.ravel(), (rows, corners.ravel())), shape=(m, n))


def evidence(mesh: Mesh, marked: Mesh, normals0, delta_ref, settings, params=None) -> Evidence:
    """``mesh`` (``marked`` itself, or an attacked copy of it) as ``Evidence``: its operators
    and units built as ``local.local_evidence`` builds them, ``normals0`` the input's
    normals along which the offsets move (``smooth_move``)."""
    lp = local_params(settings, params)
    an = analyse(mesh, lp, connectivity(mesh, lp), pad=True)
    rho = descriptor_radius(mesh, settings)
    smoother = _smoother(mesh, settings, rho)
    masks = detection_masks(mesh, settings, rho, _rim(mesh, settings, rho))
    thetas = local_coordinates(mesh, settings, rho=rho)
    known = (settings.highpass * rho, smoother)
    ops = _smooth_ops(mesh, settings, rho * float(settings.search_factors[0]), known)
    m = mesh.n_vertices
    a = sp.identity(m, format="csr") if mesh is marked else _bary_map(mesh, marked)
    outer = smoother_matrix(ops.outer)
    core = sp.coo_matrix((sp.identity(m) - outer) @ a)
    n_dot = np.sum(ops.normals[core.row] * np.asarray(normals0)[core.col], axis=1)
    r = sp.csr_matrix((core.data * n_dot / an.norm.scale, (core.row, core.col)), shape=a.shape)
    base = np.asarray(mesh.vertices, np.float64)
    valid0 = np.asarray(an.valid)[:m]
    d_refs, valids, h_maps, errs = [], [], [], []
    eps = np.random.default_rng(1).standard_normal(a.shape[1]) * np.std(delta_ref) + 1e-6
    moved = base + a @ (np.asarray(normals0) * eps[:, None])
    for rim in masks:
        keep = valid0 & (True if rim is None else ~rim)
        h = _high_pass(smoother, keep, rim is not None)
        d0 = np.asarray(_residual(smooth_analysis(an, base, ops), m, smoother, rim)[0])[:m]
        d1 = np.asarray(_residual(smooth_analysis(an, moved, ops), m, smoother, rim)[0])[:m]
        mine = h @ (r @ eps)
        errs.append(np.max(np.abs(mine - (d1 - d0))) / max(np.max(np.abs(d1 - d0)), 1e-30))
        d_refs.append(d0)
        valids.append(keep)
        h_maps.append(as_sparse(h))
    assert max(errs) < 1e-4, f"matrix form off the package's residual by {max(errs):.2e}"
    return Evidence(
        jnp.asarray(thetas, jnp.float32),
        jnp.asarray(np.stack(valids)),
        jnp.asarray(np.stack(d_refs), jnp.float32),
        as_sparse(r),
        tuple(h_maps),
        jnp.asarray(delta_ref, jnp.float32),
        float(max(errs)),
    )


def residual(ev: Evidence, delta: jax.Array, k: int) -> jax.Array:
    """``(m,)`` mask ``k``'s residual at the offsets ``delta`` (module docstring)."""
    return ev.d_ref[k] + spmv(ev.h_maps[k], spmv(ev.r_map, delta - ev.delta_ref))
