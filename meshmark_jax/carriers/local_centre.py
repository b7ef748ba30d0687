"""The local carrier's residual about a centre the surface sets (session 10, lever 1).

The default residual d_r = r - H r (eq 3) takes r about the mesh's global centre, and a crop
moves that centre: session 9's oracle (the cropped mesh given the uncropped d_r) put half of
the loss at 30-50 % crops there (benchmarks/RESULTS-crop-local.md). Here each vertex i has
its own centre, fixed by the surface within rho of it,

.. math::

    c_i = m_{\\rho/2}(x_i) - \\delta\\, \\rho\\, n_i,

the windowed-Gaussian mean of the surface around i and its least-variance axis (the same
sums as the descriptor h_i, ``local_dense.descriptor_sums(..., patches=True)``), a point
``depth`` x rho inside the surface. The residual is the radial one about that centre,

.. math::

    d_i = |x_i - c_i| - \\sum_j H_{ij}\\, |x_j - c_i|,

with H the default scheme's operator (its rows: the 1-ring means). So d_i depends only on
the surface within rho of i and its 1-ring: after a crop it is the same for every vertex
farther than rho from the cut (up to rounding), as the descriptor is. The embedding moves
x_i along (x_i - c_i) / |x_i - c_i| (``centre_move``), which changes d_i by the offset to
first order, as ``rule.radial_move`` does for the global centre. The centres are computed
once on the mesh to be marked; the mark moves a patch's mean by far less than its
residuals, so the detector's centres, taken on the suspect, agree with them.

This is the single home of the formula: ``local.embed_local`` and ``local.local_evidence``
both call ``local_residual`` when ``LocalUnits.depth`` > 0.

With ``depth`` large the residual tends to the normal residual n_i . (x_i - H x)_i (session
9, weaker); ``depth`` near 1 keeps the curvature term of a nearby centre, as the global
residual keeps that of a far one.
"""

from __future__ import annotations

import functools

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh, vertex_areas

__all__ = ["centre_move", "frames_at", "local_residual", "patch_centres", "patches", "patches_at"]


def patches(mesh: Mesh, rho: float):
    """One pass of the descriptor's kernel at ``rho``: h ``(n,)``, the patch means
    m_{rho/2} ``(n, 3)`` and the oriented least-variance axes n ``(n, 3)``."""
    h, mean, normal = patches_at(mesh, [float(rho)])
    return h[0], mean, normal


def patches_at(mesh: Mesh, radii, method: str = "dense"):
    """``patches`` at several radii (session 15: the crop mode's detector reads its factors
    of rho and its centres together, ``local.local_evidence``): h ``(S, n)``, and the
    patch means and axes at ``radii[0]``, ``(n, 3)`` each.

    ``method="dense"``: one pass of the exact kernels (``local_dense.descriptor_sums``),
    so at ``radii[0]`` this is ``patches`` up to the order of float32 additions.
    ``"knots"``: sessions 10-14's detector, bit for bit: ``patches`` at ``radii[0]``, then
    (with several radii) h at all of them from a second pass, through the knots.
    """
    from .local_dense import descriptor_sums
    from .local_units import _oriented_normals

    if method not in ("dense", "knots"):
        raise ValueError(f"method must be 'dense' or 'knots', got {method!r}")
    v = np.asarray(mesh.vertices, np.float64)
    normals = _oriented_normals(v, np.asarray(mesh.faces, np.int64))
    sums = functools.partial(descriptor_sums, v, vertex_areas(mesh), normals)
    radii = [float(r) for r in radii]
    if method == "dense":
        return sums(radii, patches=True, method="dense")
    h, mean, normal = sums(radii[:1], patches=True)
    return (h if len(radii) == 1 else sums(radii, method="knots")), mean, normal


def frames_at(mesh: Mesh, settings, radii, method: str = "dense"):
    """The crop mode detector's units and residual centres (``local.local_evidence`` with
    ``settings.depth`` > 0): theta ``(S, n)`` at each radius of ``radii`` and the centres
    ``(n, 3)`` at ``radii[0]``, from one pass (``patches_at``, with ``method``). With a
    radius per vertex (``LocalUnits.local_rho``: ``(n,)`` arrays in ``radii``), the pass of
    ``local_units.shape_patches`` at each, and c_i = m_i - depth rho_i n_i."""
    from .local_units import coordinate_of, shape_descriptors, shape_patches

    if method not in ("dense", "knots"):
        raise MeshmarkError(f"method must be 'dense' or 'knots', got {method!r}")
    if np.ndim(radii[0]):
        rho = np.asarray(radii[0], np.float64)
        h, mean, normal = shape_patches(mesh, rho)
        h = (
            np.concatenate([h[None], shape_descriptors(mesh, radii[1:])])
            if len(radii) > 1
            else h[None]
        )
        return coordinate_of(h, settings), patch_centres(
            mean, rho[:, None] * normal, settings.depth, 1.0
        )
    h, mean, normal = patches_at(mesh, radii, method)
    return coordinate_of(h, settings), patch_centres(mean, normal, settings.depth, radii[0])


def patch_centres(mean: np.ndarray, normal: np.ndarray, depth: float, rho: float) -> np.ndarray:
    """c_i = m_i - ``depth`` rho n_i, ``(n, 3)`` (module docstring)."""
    return np.asarray(mean, np.float64) - (float(depth) * float(rho)) * np.asarray(normal)


def local_residual(vertices: np.ndarray, op, centres: np.ndarray) -> np.ndarray:
    """d_i = |x_i - c_i| - sum_j H_ij |x_j - c_i|, ``(n,) float64``, in the mesh's units; 0
    where H has no row (``op.valid`` false) or the centre is not finite.

    Args:
        vertices: ``(n, 3)`` positions; op: the ``Neighbourhood`` H (unpadded: n rows);
        centres: ``(n, 3)`` from ``patch_centres``.
    """
    v = np.asarray(vertices, np.float64)
    c = np.asarray(centres, np.float64)
    n = len(v)
    i = np.asarray(op.receivers, np.int64)
    j = np.asarray(op.senders, np.int64)
    w = np.asarray(op.weights, np.float64)
    keep = (i < n) & (j < n) & (w != 0)
    i, j, w = i[keep], j[keep], w[keep]
    w = w / np.bincount(i, w, minlength=n)[i]  # rows sum to 1 in float64 (H is float32)
    own = np.linalg.norm(v - c, axis=1)
    mean = np.bincount(i, w * np.linalg.norm(v[j] - c[i], axis=1), minlength=n)
    d = own - mean
    ok = np.asarray(op.valid, bool)[:n] & np.isfinite(d)
    return np.where(ok, d, 0.0)


def centre_move(vertices: np.ndarray, centres: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Each vertex moved by ``delta`` along its ray from its own centre (float64, new array);
    rows with no offset (or no finite centre) stay bit-identical."""
    v = np.asarray(vertices, np.float64)
    x = v - np.asarray(centres, np.float64)
    r = np.linalg.norm(x, axis=1)
    ok = np.isfinite(r) & (r > 0) & (np.asarray(delta) != 0)
    step = np.where(ok, np.asarray(delta, np.float64) / np.where(ok, r, 1.0), 0.0)
    return v + np.where(ok[:, None], x, 0.0) * step[:, None]
