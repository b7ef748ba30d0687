"""A local residual at a scale that simplification keeps (session 11, experimental).

The residual of sessions 7-10 is 1-ring based (d_r = r - H r, or about local centres,
``local_centre``): a 50 % simplification replaces the 1-rings, and even with the true
units the mark then reads z near 0 (benchmarks/RESULTS-crop-local.md, session 10,
section 5). Here the residual is a band of the surface's own smoothings,

.. math::

    d_i = n_i \\cdot (m_a(x_i) - m_A(x_i)),

with m_s the area-weighted, windowed-Gaussian mean of the vertices within s of x_i (the
row-normalised kernel of ``local_units.residual_smoother``, radius s, sigma s / 2), s = a
and A fractions (``inner``, ``outer``) of the descriptor's rho, and n_i the unit vertex
normal averaged by the same inner kernel; ``inner`` = 0 takes m_a(x_i) = x_i, the height
of the vertex above the smoothing. Area weights make the means a surface quadrature, so d
is nearly the same function of the surface before and after a re-sampling whose edges are
well under A. Measured (benchmarks/local_smooth_study.py, RESULTS-crop-local.md session 11):
given the true units, the local mark at (0, 0.25) keeps 3.6 of its z 4.2 through a 50 %
simplification of spot-loop, where the 1-ring residual kept none; with the units the
attacked mesh gives itself, the coordinate's own error costs more (bunny: 4.9-5.0 of 7.1).

**Embedding** (``smooth_move``): each vertex moves along n_i by the rule's offset delta_i
(``rule.unit_offsets``), which changes d_i by delta_i less the moves' pull on its mean
(``n_i . (S (n delta))_i``: 9 % of the offset at the median on spot-loop, up to 25 %).
With ``spread`` > 0 the offsets are spread over the surface instead, by bumps
k_b(|x_j - x_i|) of peak 1 and radius ``spread`` x rho around each moved vertex (where bumps
overlap, their weighted mean), a smooth height field wider than a simplified mesh's edges;
measured, it marks less well than the vertex moves (RESULTS-crop-local.md, session 11).
This is the one home of the formula: ``local.embed_local`` and ``local.local_evidence``
call ``smooth_operators`` and ``smooth_residual`` when ``LocalUnits.smooth`` is set.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.mesh import Mesh
from .local_units import _neighbour_pairs, _oriented_normals, residual_smoother

__all__ = [
    "SmoothOperators",
    "smooth_analysis",
    "smooth_move",
    "smooth_operators",
    "smooth_residual",
]


class SmoothOperators(NamedTuple):
    """What ``smooth_residual`` and ``smooth_move`` need, computed once on a mesh.

    Attributes:
        inner: CSR ``(n, n)`` row-normalised kernel of radius a, or None (a = 0).
        outer: CSR ``(n, n)`` row-normalised kernel of radius A.
        normals: ``(n, 3)`` unit normals (the vertex normals averaged by ``inner``).
        spread: CSR ``(n, n)`` bump kernel of peak 1 (``smooth_move``), or None.
    """

    inner: object
    outer: object
    normals: np.ndarray
    spread: object


def _bump(v: np.ndarray, radius: float):
    """k_b(d) = (1 - d^2 / radius^2)_+^2 (peak 1 at d = 0), CSR ``(n, n)``."""
    import scipy.sparse as sp

    i, j, d2 = _neighbour_pairs(v, radius)
    keep = d2 < radius * radius
    values = (1.0 - d2[keep] / (radius * radius)) ** 2
    return sp.csr_matrix((values, (i[keep], j[keep])), shape=(len(v), len(v)))


def smooth_operators(
    mesh: Mesh, rho: float, inner: float, outer: float, spread: float = 0.0, known=None
) -> SmoothOperators:
    """The kernels of radii ``inner`` x rho, ``outer`` x rho (and ``spread`` x rho for the
    embedding's bumps) and the normals, on ``mesh`` (module docstring). ``known``: a
    ``(radius, smoother)`` already built on ``mesh`` (``_smoother``'s kernel), used for a
    kernel of exactly that radius instead of building it again (``local.local_evidence``)."""
    v = np.asarray(mesh.vertices, np.float64)
    normals = _oriented_normals(v, np.asarray(mesh.faces, np.int64))
    s_in = residual_smoother(mesh, inner * rho) if inner > 0 else None
    if s_in is not None:
        normals = s_in @ normals
        normals /= np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
    radius = outer * rho
    s_out = (
        known[1] if known is not None and known[0] == radius else residual_smoother(mesh, radius)
    )
    bump = _bump(v, spread * rho) if spread > 0 else None
    return SmoothOperators(s_in, s_out, normals, bump)


def smooth_residual(vertices: np.ndarray, ops: SmoothOperators) -> np.ndarray:
    """d_i = n_i . (m_a(x_i) - m_A(x_i)), ``(n,) float64``, in the mesh's units (0 where not
    finite)."""
    v = np.asarray(vertices, np.float64)
    near = v if ops.inner is None else ops.inner @ v
    d = np.sum(ops.normals * (near - ops.outer @ v), axis=1)
    return np.where(np.isfinite(d), d, 0.0)


def smooth_move(vertices: np.ndarray, ops: SmoothOperators, delta: np.ndarray) -> np.ndarray:
    """x_j + n_j f_j (float64, new array), f = K delta / max(1, K [delta != 0]) with K the
    bump kernel: an isolated moved vertex gets its own offset, and a cluster of moved
    vertices their bump-weighted mean (so the bumps do not pile up). Without a bump
    kernel, x_i + n_i delta_i."""
    delta = np.asarray(delta, np.float64)
    field = delta
    if ops.spread is not None:
        cover = ops.spread @ (delta != 0).astype(np.float64)
        field = (ops.spread @ delta) / np.maximum(cover, 1.0)
    return np.asarray(vertices, np.float64) + ops.normals * field[:, None]


def smooth_analysis(an, vertices: np.ndarray, ops: SmoothOperators):
    """``an`` (an ``Analysis``) with d replaced by ``smooth_residual`` (normalised units,
    padded as ``an.d``)."""
    import jax.numpy as jnp

    d = np.zeros(an.d.shape[0], np.float32)
    d[: len(vertices)] = smooth_residual(vertices, ops) / an.norm.scale
    return an._replace(d=jnp.asarray(d))
