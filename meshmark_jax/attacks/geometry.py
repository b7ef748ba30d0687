"""Attacks that move vertices in place (vertex correspondence kept): noise, Laplacian
smoothing, quantisation.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ._checks import _check_mesh, _check_range, _mean_distance_to_centroid

__all__ = ["noise", "quantize", "smooth"]


def noise(mesh: Mesh, amplitude_pct: float, kind: str = "uniform", seed: int = 0) -> Mesh:
    """Add independent noise to each coordinate of each vertex.

    With ``A = amplitude_pct / 100 * mean_i |v_i - centroid|``, ``"uniform"`` draws from
    ``[-A, A]`` and ``"gaussian"`` from ``N(0, A^2)``.

    Args:
        mesh: input mesh.
        amplitude_pct: ``A`` in % of the mean vertex distance to the centroid, >= 0.
        kind: ``"uniform"`` (the benchmark's default) or ``"gaussian"``.
        seed: seed of the noise.
    """
    _check_mesh(mesh)
    _check_range("amplitude_pct", float(amplitude_pct), 0.0, math.inf, high_open=True)
    amplitude = amplitude_pct / 100.0 * _mean_distance_to_centroid(mesh.vertices)
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        delta = rng.uniform(-amplitude, amplitude, size=mesh.vertices.shape)
    elif kind == "gaussian":
        delta = rng.normal(0.0, amplitude, size=mesh.vertices.shape)
    else:
        raise MeshmarkError(f"kind must be 'uniform' or 'gaussian', got {kind!r}")
    return Mesh(mesh.vertices + delta, mesh.faces.copy())


def _neighbour_mean_operator(n_vertices: int, faces: np.ndarray):
    """Sparse ``(n, n)`` operator giving the mean of each vertex's 1-ring (0 rows if none)."""
    import scipy.sparse as sp

    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0)
    edges = np.concatenate([edges, edges[:, ::-1]], axis=0)
    adjacency = sp.coo_matrix(
        (np.ones(edges.shape[0]), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices)
    ).tocsr()
    adjacency.data[:] = 1.0  # an edge shared by two faces counts once
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    inv_degree = np.divide(1.0, degree, out=np.zeros_like(degree), where=degree > 0)
    return sp.diags(inv_degree) @ adjacency, degree > 0


def smooth(mesh: Mesh, iterations: int, lam: float = 0.03) -> Mesh:
    """Laplacian smoothing, repeated ``iterations`` times.

    .. math:: v_i \\leftarrow v_i + \\lambda \\Big(\\frac{1}{|N(i)|}\\sum_{j \\in N(i)} v_j
        - v_i\\Big)

    The 1-ring operator is built once with ``scipy.sparse``; vertices no face uses stay put.

    Args:
        mesh: input mesh.
        iterations: number of smoothing steps, >= 0.
        lam: step ``lambda`` (the benchmark uses 0.03).
    """
    _check_mesh(mesh)
    if int(iterations) != iterations or iterations < 0:
        raise MeshmarkError(f"iterations must be an integer >= 0, got {iterations!r}")
    _check_range("lam", float(lam), 0.0, 1.0)
    operator, has_neighbours = _neighbour_mean_operator(mesh.n_vertices, mesh.faces)
    v = mesh.vertices.copy()
    step = lam * has_neighbours[:, None]
    for _ in range(int(iterations)):
        v = v + step * (operator @ v - v)
    return Mesh(v, mesh.faces.copy())


def quantize(mesh: Mesh, bits: int) -> Mesh:
    """Uniform quantisation of each coordinate to ``2^bits`` levels over the bounding box.

    Axis ``k`` is cut into ``2^bits`` equal cells over ``[min_k, max_k]``; each value is
    snapped to the *centre* of its cell (the maximum is put in the last cell), so the error
    is at most half a cell, ``(max_k - min_k) / 2^(bits+1)``. An axis of zero extent is left
    unchanged. Vertex count and order are kept (vertices that fall into the same cell are not
    merged), so vertex metrics still apply.

    Args:
        mesh: input mesh.
        bits: ``R``, bits per coordinate, in [1, 52].
    """
    _check_mesh(mesh)
    if int(bits) != bits or not 1 <= bits <= 52:
        raise MeshmarkError(f"bits must be an integer in [1, 52], got {bits!r}")
    levels = 2 ** int(bits)
    lo = mesh.vertices.min(axis=0)
    extent = mesh.vertices.max(axis=0) - lo
    step = np.where(extent > 0, extent / levels, 1.0)
    cell = np.clip(np.floor((mesh.vertices - lo) / step), 0, levels - 1)
    snapped = lo + (cell + 0.5) * step
    return Mesh(np.where(extent > 0, snapped, mesh.vertices), mesh.faces.copy())
