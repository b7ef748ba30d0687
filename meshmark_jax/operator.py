"""Neighbourhood operator H and the residual d_r = r - H r (eqs 3-4).

H is a row-normalised sparse matrix over the mesh's edge graph, kept as an edge list
(``senders``, ``receivers``, ``weights``) and applied with ``jax.ops.segment_sum``. Rows sum
to one, so H is linear and H(a r) = a H(r): the residual scales with the mesh (eq 4) and
d_r / sigma is scale invariant.

``umbrella`` is the paper's simplest choice, the uniform mean over the 1-ring. ``area``
weights each neighbour by the area of the triangles that share the edge, so that the mean
follows the surface rather than the vertex count (a re-meshed region keeps similar weights).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import MeshmarkError
from .mesh import Mesh, triangle_areas


class Neighbourhood(NamedTuple):
    """Sparse row-normalised operator H as an edge list (a pytree).

    Attributes:
        senders: ``(e,) int32`` column index j of each non-zero H[i, j].
        receivers: ``(e,) int32`` row index i.
        weights: ``(e,) float32`` H[i, j]; each row sums to 1 over its edges.
        valid: ``(n,) bool`` vertices that have at least one neighbour; the rest have no
            defined H r and are left out of every statistic. ``n`` is static (its shape).
    """

    senders: jax.Array
    receivers: jax.Array
    weights: jax.Array
    valid: jax.Array


def mesh_edges(faces: np.ndarray, n: int) -> np.ndarray:
    """Unique undirected edges ``(e, 2)`` of the triangles, self-loops removed, i < j."""
    f = np.asarray(faces, np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keep = lo != hi
    if not keep.any():
        return np.zeros((0, 2), np.int64)
    key = np.sort(lo[keep] * n + hi[keep])  # sort + mask: numpy 2's hashed unique is ~20x slower
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    return np.stack([key // n, key % n], axis=1)


def vertex_areas(mesh: Mesh) -> np.ndarray:
    """Barycentric vertex areas ``(n,)``: a third of the area of each incident triangle."""
    f = np.asarray(mesh.faces, np.int64)
    area = triangle_areas(mesh.vertices, f)
    return np.bincount(f.reshape(-1), np.repeat(area / 3.0, 3), minlength=mesh.n_vertices)


def ball_pairs(mesh: Mesh, radius: float) -> np.ndarray:
    """Neighbour pairs ``(e, 2) int64``, i < j, of the ``"ball"`` operator (host, KD-tree).

    The 1-ring edges plus every pair of vertices closer than ``radius * sqrt(total area)``,
    sorted by ``i * n + j``. This is the expensive half of the ball operator; the weights
    (``build_neighbourhood(..., pairs=...)``) are cheap, so a caller that moves vertices by
    far less than the radius (the embedding passes) can find the pairs once and reuse them.
    """
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices, np.float64)
    n = len(v)
    rho = radius * np.sqrt(max(vertex_areas(mesh).sum(), 1e-300))
    pairs = cKDTree(v).query_pairs(rho, output_type="ndarray").astype(np.int64)
    ring = mesh_edges(mesh.faces, n)
    key = np.unique(np.concatenate([pairs[:, 0] * n + pairs[:, 1], ring[:, 0] * n + ring[:, 1]]))
    return np.stack([key // n, key % n], axis=1)


def _ball_weights(
    mesh: Mesh, radius: float, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian of each pair's distance and the vertex areas, for ``edges (e, 2)``.

    The weight of neighbour j is its vertex area times a Gaussian of the distance with
    standard deviation half the radius: a quadrature of the surface mean around i, so the
    operator depends on the surface, not on how densely it is sampled.
    """
    v = np.asarray(mesh.vertices, np.float64)
    areas = vertex_areas(mesh)
    rho = radius * np.sqrt(max(areas.sum(), 1e-300))
    dist2 = np.sum((v[edges[:, 0]] - v[edges[:, 1]]) ** 2, axis=1)
    gauss = np.exp(-dist2 / (2.0 * (0.5 * rho) ** 2))
    return gauss, areas


def build_neighbourhood(
    mesh: Mesh,
    kind: str = "umbrella",
    radius: float = 0.01,
    pairs: np.ndarray | None = None,
) -> Neighbourhood:
    """Build H on the host from the mesh connectivity (and geometry for "area"/"ball").

    Args:
        mesh: the mesh (unique positions).
        kind: ``"umbrella"``, ``"area"`` or ``"ball"``.
        radius: ``"ball"`` radius as a fraction of sqrt(total surface area).
        pairs: ``"ball"`` only: ``ball_pairs(m, radius)`` found on a mesh ``m`` with the same
            faces, to skip the KD-tree search; the weights still follow ``mesh``'s geometry.
            With ``m = mesh`` the result is identical to a build without ``pairs``.

    Returns:
        ``Neighbourhood`` with both directions of every edge.
    """
    n = mesh.n_vertices
    faces = np.asarray(mesh.faces, np.int64)
    if kind == "umbrella":
        edges = mesh_edges(faces, n)
        w = np.ones(edges.shape[0])
    elif kind == "area":
        area = triangle_areas(mesh.vertices, faces)
        e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0)
        a = np.tile(area, 3)
        e = np.sort(e, axis=1)
        keep = e[:, 0] != e[:, 1]
        key = e[keep, 0] * n + e[keep, 1]
        uniq, inv = np.unique(key, return_inverse=True)
        w = np.bincount(inv, weights=a[keep], minlength=uniq.size)
        edges = np.stack([uniq // n, uniq % n], axis=1)
        # Zero-area fans would give zero rows: fall back to uniform weights there.
        w = np.where(w > 0, w, 0.0) + 1e-12 * max(float(w.max(initial=0.0)), 1e-300)
    elif kind == "ball":
        if pairs is None:
            edges = ball_pairs(mesh, radius)
        else:
            edges = np.asarray(pairs, np.int64)
            if edges.ndim != 2 or edges.shape[1] != 2 or (edges.size and edges.max() >= n):
                raise MeshmarkError(
                    f"pairs must be (e, 2) vertex indices below {n}, got shape {edges.shape}"
                )
        gauss, areas = _ball_weights(mesh, radius, edges)
        floor = 1e-12 * max(float(areas.max(initial=0.0)), 1e-300)
        # weight of sender j in row i: area_j * gauss_ij (not symmetric in i, j)
        w_fwd = gauss * (areas[edges[:, 1]] + floor)
        w_bwd = gauss * (areas[edges[:, 0]] + floor)
    else:
        raise MeshmarkError(f"unknown neighbourhood operator {kind!r} (umbrella, area, ball)")
    senders = np.concatenate([edges[:, 1], edges[:, 0]])
    receivers = np.concatenate([edges[:, 0], edges[:, 1]])
    weights = np.concatenate([w_fwd, w_bwd]) if kind == "ball" else np.concatenate([w, w])
    row = np.bincount(receivers, weights=weights, minlength=n)
    valid = row > 0
    weights = weights / np.where(valid, row, 1.0)[receivers]
    return Neighbourhood(
        jnp.asarray(senders, jnp.int32),
        jnp.asarray(receivers, jnp.int32),
        jnp.asarray(weights, jnp.float32),
        jnp.asarray(valid),
    )


def neighbour_mean(op: Neighbourhood, x: jax.Array) -> jax.Array:
    """H x: the weighted mean of ``x (n,)`` over each vertex's neighbours, ``(n,)``."""
    n = op.valid.shape[0]
    return jax.ops.segment_sum(op.weights * x[op.senders], op.receivers, num_segments=n)


def residual(op: Neighbourhood, r: jax.Array) -> jax.Array:
    """d_r = r - H r (eq 3), ``(n,)``; 0 where a vertex has no neighbour."""
    return jnp.where(op.valid, r - neighbour_mean(op, r), 0.0)
