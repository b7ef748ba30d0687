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

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import MeshmarkError
from .frame import face_areas
from .mesh import Mesh, triangle_areas, vertex_areas

__all__ = [
    "BALL_RING_FLOOR",
    "OPERATOR_BUILDERS",
    "ball_candidates",
    "ball_kernel",
    "ball_length",
    "ball_neighbourhood",
    "ball_pairs",
    "BallCandidates",
    "build_neighbourhood",
    "candidate_neighbours",
    "mesh_edges",
    "neighbour_mean",
    "Neighbourhood",
    "residual",
    "ring_mask",
]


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


def ball_length(mesh: Mesh, radius: float) -> float:
    """The ball radius ``radius * sqrt(total surface area)``, in the mesh's units."""
    return float(radius * np.sqrt(max(vertex_areas(mesh).sum(), 1e-300)))


def ball_pairs(mesh: Mesh, length: float) -> np.ndarray:
    """The 1-ring edges and every pair closer than ``length``: ``(e, 2) int64``, i < j.

    Rows are sorted by ``i * n + j``. A KD-tree search: the expensive half of the ball
    operator (its weights are cheap).
    """
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices, np.float64)
    n = len(v)
    pairs = cKDTree(v).query_pairs(length, output_type="ndarray").astype(np.int64)
    ring = mesh_edges(mesh.faces, n)
    key = np.unique(np.concatenate([pairs[:, 0] * n + pairs[:, 1], ring[:, 0] * n + ring[:, 1]]))
    return np.stack([key // n, key % n], axis=1)


class BallCandidates(NamedTuple):
    """Pairs found once that hold the ``"ball"`` neighbours of a mesh and of small moves of it.

    Built on the host by ``ball_candidates``; ``build_neighbourhood(..., candidates=...)``
    then weighs them instead of searching (``candidate_neighbours``). The operator is the
    same as a fresh build's, and its number of edges stays ``2 * (e + spare)`` while the
    mesh moves, so what is compiled for one shape serves every embedding pass.

    Attributes:
        pairs: ``(e, 2) int64``, i < j, sorted: the 1-ring edges and every pair closer than
            ``length``.
        ring: ``(e,) bool`` the pairs that are mesh edges (always neighbours).
        vertices: ``(n, 3) float64`` the positions the search ran on.
        length: the search distance (``reach`` times the ball radius of ``vertices``).
        spare: room for pairs a far-moved vertex gains outside the candidates.
    """

    pairs: np.ndarray
    ring: np.ndarray
    vertices: np.ndarray
    length: float
    spare: int


def ball_candidates(mesh: Mesh, radius: float, reach: float = 1.25) -> BallCandidates:
    """Search the pairs within ``reach`` times the ball radius once (host, KD-tree)."""
    if not (reach >= 1.0):
        raise MeshmarkError(f"reach must be >= 1, got {reach}")
    n = mesh.n_vertices
    length = reach * ball_length(mesh, radius)
    pairs = ball_pairs(mesh, length)
    is_ring = ring_mask(pairs, mesh.faces, n)
    spare = max(256, len(pairs) // 100)
    return BallCandidates(pairs, is_ring, np.array(mesh.vertices, np.float64), length, spare)


def candidate_neighbours(
    candidates: BallCandidates, mesh: Mesh, length: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The ball neighbours of ``mesh`` as candidate pairs plus a few new ones, or None.

    A pair closer than ``length`` now was closer than ``length + m_i + m_j`` when the
    candidates were searched (``m``: how far each vertex moved since). Pairs of vertices
    that moved less than half the slack ``candidates.length - length`` are therefore all
    among the candidates; for the few vertices that moved more, the current neighbours are
    searched, and those missing fill the ``spare`` slots.

    Returns:
        ``pairs (e + spare, 2)`` and ``keep (e + spare,) bool``: the candidates, then the
        new pairs, then (0, 0) fillers; ``keep`` marks the neighbours (mesh edges, pairs
        closer than ``length``). None when the candidates cannot serve ``mesh`` (another
        vertex count, no slack, or more new pairs than spare slots): search afresh.
    """
    v = np.asarray(mesh.vertices, np.float64)
    if v.shape != candidates.vertices.shape:
        return None
    slack = candidates.length - length
    if slack < 0:
        return None
    pairs, n = candidates.pairs, len(v)
    moved = np.linalg.norm(v - candidates.vertices, axis=1)
    far = np.flatnonzero(moved > 0.5 * slack * (1.0 - 1e-9))
    extra = np.zeros((0, 2), np.int64)
    if far.size:
        from scipy.spatial import cKDTree

        hits = cKDTree(v).query_ball_point(v[far], length)  # each list holds the vertex
        i = np.repeat(far, [len(h) for h in hits])
        j = np.concatenate(hits).astype(np.int64)
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        need = np.unique((lo * n + hi)[lo != hi])
        keys = pairs[:, 0] * n + pairs[:, 1]
        at = np.minimum(np.searchsorted(keys, need), max(len(keys) - 1, 0))
        missing = need[keys[at] != need] if len(keys) else need
        extra = np.stack([missing // n, missing % n], axis=1)
    if len(extra) > candidates.spare:
        return None
    dist2 = np.sum((v[pairs[:, 0]] - v[pairs[:, 1]]) ** 2, axis=1)
    filler = candidates.spare - len(extra)
    out = np.concatenate([pairs, extra, np.zeros((filler, 2), np.int64)])
    keep = np.concatenate(
        [
            candidates.ring | (dist2 <= length * length),
            np.ones(len(extra), bool),
            np.zeros(filler, bool),
        ]
    )
    return out, keep


#: Weight of a mesh edge of the ball operator on top of its kernel value, so that a vertex
#: whose ring lies beyond the radius (a coarse mesh) still has neighbours. Mesh edges never
#: change with the geometry, so the weights stay continuous in the positions.
BALL_RING_FLOOR = 1e-3
#: The Gaussian's value at the rim, exp(-rho^2 / (2 (rho / 2)^2)); subtracted so the kernel
#: reaches 0 at the radius instead of jumping from 0.135 to 0 there.
_BALL_RIM = math.exp(-2.0)


def ball_kernel(dist2, rho, ring, xp=np):
    """Ball weight of pairs at squared distances ``dist2``: a Gaussian of standard deviation
    ``rho / 2`` minus its value at ``rho``, zero beyond (continuous at the rim), plus
    ``BALL_RING_FLOOR`` for mesh edges (``ring``). ``xp``: ``numpy`` or ``jax.numpy``."""
    g = xp.exp(-dist2 / (2.0 * (0.5 * rho) ** 2)) - _BALL_RIM
    return xp.maximum(g, 0.0) + BALL_RING_FLOOR * ring


def ring_mask(pairs: np.ndarray, faces: np.ndarray, n: int) -> np.ndarray:
    """``(e,) bool``: which rows of ``pairs (e, 2)`` (i < j) are edges of the triangles."""
    ring = mesh_edges(faces, n)
    keys, ring_keys = pairs[:, 0] * n + pairs[:, 1], ring[:, 0] * n + ring[:, 1]
    if len(ring_keys) == 0:
        return np.zeros(len(keys), bool)
    at = np.minimum(np.searchsorted(ring_keys, keys), len(ring_keys) - 1)
    return ring_keys[at] == keys


def _ball_weights(mesh: Mesh, radius: float, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``ball_kernel`` of each pair of ``edges (e, 2)`` and the vertex areas.

    The weight of neighbour j is its vertex area times the kernel of the distance: a
    quadrature of the surface mean around i, so the operator depends on the surface, not on
    how densely it is sampled.
    """
    v = np.asarray(mesh.vertices, np.float64)
    areas = vertex_areas(mesh)
    rho = radius * np.sqrt(max(areas.sum(), 1e-300))
    dist2 = np.sum((v[edges[:, 0]] - v[edges[:, 1]]) ** 2, axis=1)
    ring = ring_mask(edges, mesh.faces, mesh.n_vertices)
    return ball_kernel(dist2, rho, ring), areas


def _umbrella(mesh: Mesh, faces: np.ndarray, radius, candidates):
    """The paper's uniform 1-ring mean: every mesh edge, weight 1."""
    edges = mesh_edges(faces, mesh.n_vertices)
    w = np.ones(edges.shape[0])
    return edges, w, w


def _area(mesh: Mesh, faces: np.ndarray, radius, candidates):
    """Mesh edges weighted by the area of the triangles that share them."""
    n = mesh.n_vertices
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
    return edges, w, w


def _ball(mesh: Mesh, faces: np.ndarray, radius, candidates):
    """Pairs within the ball, weighted by the sender's vertex area times ``ball_kernel``."""
    length = ball_length(mesh, radius)
    found = None if candidates is None else candidate_neighbours(candidates, mesh, length)
    edges, keep = (ball_pairs(mesh, length), None) if found is None else found
    kernel, areas = _ball_weights(mesh, radius, edges)
    floor = 1e-12 * max(float(areas.max(initial=0.0)), 1e-300)
    # weight of sender j in row i: area_j * kernel_ij (not symmetric in i, j)
    w_fwd = kernel * (areas[edges[:, 1]] + floor)
    w_bwd = kernel * (areas[edges[:, 0]] + floor)
    if keep is not None:  # candidates that are not neighbours now: weight 0
        w_fwd, w_bwd = np.where(keep, w_fwd, 0.0), np.where(keep, w_bwd, 0.0)
    return edges, w_fwd, w_bwd


#: The operators by name: ``(mesh, faces, radius, candidates) -> (edges (e, 2), weight of
#: the second vertex in the first's row (e,), weight of the first in the second's (e,))``,
#: before row normalisation. A new operator is a builder here and a name in
#: ``params.OPERATORS``.
OPERATOR_BUILDERS = {"umbrella": _umbrella, "area": _area, "ball": _ball}


def build_neighbourhood(
    mesh: Mesh,
    kind: str = "umbrella",
    radius: float = 0.01,
    candidates: BallCandidates | None = None,
) -> Neighbourhood:
    """Build H on the host from the mesh connectivity (and geometry for "area"/"ball").

    Args:
        mesh: the mesh (unique positions).
        kind: ``"umbrella"``, ``"area"`` or ``"ball"``.
        radius: ``"ball"`` radius as a fraction of sqrt(total surface area).
        candidates: ``"ball"`` only: ``ball_candidates`` of a mesh with the same faces in the
            same coordinates (for example before an embedding moved it). When they can
            serve ``mesh`` (``candidate_neighbours``) the full KD-tree search is skipped and
            the operator keeps every candidate pair, those that are not neighbours with
            weight 0: the same H as a fresh build (up to the order of the sums), with a
            number of edges that does not change as vertices move. Otherwise the pairs are
            searched afresh.

    Returns:
        ``Neighbourhood`` with both directions of every edge.
    """
    builder = OPERATOR_BUILDERS.get(kind)
    if builder is None:
        raise MeshmarkError(f"unknown neighbourhood operator {kind!r} (umbrella, area, ball)")
    n = mesh.n_vertices
    edges, w_fwd, w_bwd = builder(mesh, np.asarray(mesh.faces, np.int64), radius, candidates)
    senders = np.concatenate([edges[:, 1], edges[:, 0]])
    receivers = np.concatenate([edges[:, 0], edges[:, 1]])
    weights = np.concatenate([w_fwd, w_bwd])
    row = np.bincount(receivers, weights=weights, minlength=n)
    valid = row > 0
    weights = weights / np.where(valid, row, 1.0)[receivers]
    # device_put of host arrays already in their dtype: jnp.asarray would compile a copy
    return Neighbourhood(
        *jax.device_put(
            (
                np.asarray(senders, np.int32),
                np.asarray(receivers, np.int32),
                np.asarray(weights, np.float32),
                np.asarray(valid),
            )
        )
    )


def neighbour_mean(op: Neighbourhood, x: jax.Array) -> jax.Array:
    """H x: the weighted mean of ``x (n,)`` over each vertex's neighbours, ``(n,)``."""
    n = op.valid.shape[0]
    return jax.ops.segment_sum(op.weights * x[op.senders], op.receivers, num_segments=n)


def residual(op: Neighbourhood, r: jax.Array) -> jax.Array:
    """d_r = r - H r (eq 3), ``(n,)``; 0 where a vertex has no neighbour."""
    return jnp.where(op.valid, r - neighbour_mean(op, r), 0.0)


def ball_neighbourhood(
    vertices: jax.Array,
    faces: jax.Array,
    senders: jax.Array,
    receivers: jax.Array,
    valid: jax.Array,
    radius: float,
    ring: jax.Array,
) -> Neighbourhood:
    """The ``"ball"`` operator's weights as a pure ``jnp`` function of the positions.

    The same weights as ``build_neighbourhood(mesh, "ball", radius)`` (vertex area of the
    sender times ``ball_kernel`` of the distance, rows normalised) for a fixed list of
    pairs, so that they can follow the vertices under ``jit`` and ``grad``: the ball
    weights change with the geometry by as much as the embedding changes d_r, so an
    optimiser that holds them fixed sees a mark the detector (which rebuilds H on the
    marked mesh) does not.

    Args:
        vertices: ``(n, 3)`` positions; faces: ``(f, 3) int32`` (all faces, as the host
            build's vertex areas use).
        senders, receivers: ``(e,) int32`` both directions of every pair (those of a host
            build).
        valid: ``(n,) bool`` rows that have neighbours (the host build's).
        radius: as for ``build_neighbourhood``.
        ring: ``(e,)`` 1 where the pair is a mesh edge (``ring_mask``), else 0.
    """
    n = vertices.shape[0]
    area = face_areas(vertices[faces], floor=1e-30)  # a zero area would give a NaN gradient
    vertex_area = jax.ops.segment_sum(jnp.repeat(area / 3.0, 3), faces.reshape(-1), num_segments=n)
    rho = radius * jnp.sqrt(jnp.sum(area))
    dist2 = jnp.sum((vertices[receivers] - vertices[senders]) ** 2, axis=1)
    kernel = ball_kernel(dist2, rho, ring, xp=jnp)
    floor = 1e-12 * jnp.max(vertex_area)
    w = kernel * (vertex_area[senders] + floor)
    row = jax.ops.segment_sum(w, receivers, num_segments=n)
    w = w / jnp.where(valid, row, 1.0)[receivers]
    return Neighbourhood(senders, receivers, w, valid)
