"""Exact distance from points to a triangle mesh's surface (the distortion metrics' core).

Distances are exact point-to-triangle distances (Ericson, *Real-Time Collision Detection*,
sec. 5.1.5), with candidate triangles found through a KD-tree on "anchor" points that cover
every triangle to within a radius ``h``; a candidate set is accepted only once a bound proves
that no other triangle can be closer, so the result is exact, not a sampled approximation.
Runs on the host in NumPy/SciPy. ``metrics`` builds Metro's MRMS and Hausdorff on it, and
``attack_maps`` its barycentric correspondences.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .errors import MeshGeometryError
from .mesh import Mesh, validate_mesh

__all__ = ["closest_point_on_triangle", "point_to_mesh_distance", "point_triangle_distance"]

_CHUNK = 32_768  # points per block, to keep (m, k, 3) temporaries small
_K_SCHEDULE = (12, 32, 96, 384, 1536, 6144)
_PAIRS_PER_BLOCK = 1 << 21  # (points x candidates) per evaluation block
_SQRT3 = math.sqrt(3.0)


#: Coverage starts no larger than the bounding-box diagonal / this (see _build_anchor_index).
_COVERAGE_DIVISOR = 256


def _anchor_budget(n_faces: int) -> int:
    """Most anchors the index may use: up to 256 per face, 2M in all, and never fewer than
    one per face (the least any coverage needs, reached once no triangle is subdivided)."""
    return max(n_faces, min(max(4 * n_faces + 1024, 256 * n_faces), 2_000_000))


# ----------------------------------------------------------------------------------------------
# Checks


def _check_mesh(mesh: Mesh, name: str) -> None:
    if not isinstance(mesh, Mesh):
        raise MeshGeometryError(f"{name} must be a meshmark_jax.mesh.Mesh, got {type(mesh)!r}")
    try:
        validate_mesh(mesh)
    except MeshGeometryError as exc:
        raise MeshGeometryError(f"{name}: {exc}") from None


def _check_points(points, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise MeshGeometryError(f"{name} must have shape (m, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise MeshGeometryError(f"{name} contain NaN or Inf")
    return p


# ----------------------------------------------------------------------------------------------
# Exact point-triangle distance


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", x, y)


def _segment_closest(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = _dot(ab, ab)
    t = np.where(denom > 0, _dot(p - a, ab) / np.where(denom > 0, denom, 1.0), 0.0)
    return a + np.clip(t, 0.0, 1.0)[..., None] * ab


def _ratio(num, den):
    return num / np.where(den != 0, den, 1.0)


def _region_coords(d1, d2, d3, d4, d5, d6):
    """Ericson's Voronoi-region tests: the closest point of triangle abc to p is
    ``a + s ab + t ac``; returns ``(s, t)``.

    With ap = p - a, bp = p - b, cp = p - c: d1 = ab.ap, d2 = ac.ap, d3 = ab.bp,
    d4 = ac.bp, d5 = ab.cp, d6 = ac.cp (any broadcastable shapes). The face region is set
    first and regions of higher priority overwrite it, in the reverse of Ericson's test
    order, so the first test that holds wins. Not for zero-area triangles.
    """
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    denom = va + vb + vc
    s, t = _ratio(vb, denom), _ratio(vc, denom)
    on_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    u = _ratio(d4 - d3, (d4 - d3) + (d5 - d6))
    s, t = np.where(on_bc, 1 - u, s), np.where(on_bc, u, t)
    on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    s, t = np.where(on_ac, 0.0, s), np.where(on_ac, _ratio(d2, d2 - d6), t)
    at_c = (d6 >= 0) & (d5 <= d6)
    s, t = np.where(at_c, 0.0, s), np.where(at_c, 1.0, t)
    on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    s, t = np.where(on_ab, _ratio(d1, d1 - d3), s), np.where(on_ab, 0.0, t)
    at_b = (d3 >= 0) & (d4 <= d3)
    s, t = np.where(at_b, 1.0, s), np.where(at_b, 0.0, t)
    at_a = (d1 <= 0) & (d2 <= 0)
    return np.where(at_a, 0.0, s), np.where(at_a, 0.0, t)


def closest_point_on_triangle(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Closest point on triangles ``abc`` to points ``p`` (Ericson's Voronoi-region method).

    All arguments broadcast against each other.

    Args:
        p: ``(..., 3) float`` query points.
        a, b, c: ``(..., 3) float`` triangle corners.

    Returns:
        ``(..., 3) float`` closest points. Degenerate (zero-area) triangles are treated as the
        union of their three edges.
    """
    p, a, b, c = np.broadcast_arrays(p, a, b, c)
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    s, t = _region_coords(d1, d2, d3, d4, d5, d6)
    out = a + s[..., None] * ab + t[..., None] * ac

    # Zero-area triangles: the region formulas divide by ~0; use the nearest edge instead.
    area2 = _dot(np.cross(ab, ac), np.cross(ab, ac))
    scale = np.maximum(_dot(ab, ab), _dot(ac, ac))
    degenerate = area2 <= 1e-24 * scale * scale
    if np.any(degenerate):
        idx = np.nonzero(degenerate)
        pd, ad, bd, cd = p[idx], a[idx], b[idx], c[idx]
        candidates = np.stack(
            [
                _segment_closest(pd, ad, bd),
                _segment_closest(pd, bd, cd),
                _segment_closest(pd, cd, ad),
            ]
        )
        dist2 = _dot(candidates - pd[None], candidates - pd[None])
        out[idx] = np.take_along_axis(candidates, dist2.argmin(axis=0)[None, :, None], 0)[0]
    return out


def point_triangle_distance(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Exact Euclidean distance from points to triangles; arguments broadcast.

    Args:
        p: ``(..., 3) float`` points.
        a, b, c: ``(..., 3) float`` triangle corners.

    Returns:
        ``(...,) float`` distances ``|p - closest_point_on_triangle(p, a, b, c)|``.
    """
    p = np.asarray(p, np.float64)
    q = closest_point_on_triangle(
        p, np.asarray(a, np.float64), np.asarray(b, np.float64), np.asarray(c, np.float64)
    )
    return np.sqrt(_dot(p - q, p - q))


# ----------------------------------------------------------------------------------------------
# Point-to-mesh distance through a KD-tree on anchors


class _AnchorIndex(NamedTuple):
    tree: cKDTree
    triangle_of_anchor: np.ndarray  # (n_anchors,) int
    coverage: float  # every point of triangle t is within `coverage` of one of t's anchors
    corners: np.ndarray  # (f, 3, 3) float
    edge_ab: np.ndarray  # (f, 3) float, b - a
    edge_ac: np.ndarray  # (f, 3) float, c - a
    gram: np.ndarray  # (f, 3) float: |ab|^2, ab.ac, |ac|^2
    degenerate: np.ndarray  # (f,) bool, zero-area faces


def _enclosing_balls(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest enclosing balls ``(f, 3), (f,)`` of triangles ``(f, 3, 3)``.

    Acute triangles: the circumcircle. Right, obtuse and degenerate ones: the ball on the
    longest edge.
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    edges = np.stack([c - b, a - c, b - a], axis=1)  # edge i is opposite corner i
    sq = _dot(edges, edges)  # (f, 3)
    i_long = sq.argmax(axis=1)
    rows = np.arange(corners.shape[0])
    longest2 = sq[rows, i_long]
    others2 = sq.sum(axis=1) - longest2
    # Midpoint of the longest edge: the mean of the two corners other than i_long.
    centre = (corners.sum(axis=1) - corners[rows, i_long]) / 2
    radius = np.sqrt(longest2) / 2
    acute = longest2 < others2
    if np.any(acute):
        ab, ac = b[acute] - a[acute], c[acute] - a[acute]
        n = np.cross(ab, ac)
        n2 = _dot(n, n)
        offset = np.cross(n, ab) * _dot(ac, ac)[:, None] + np.cross(ac, n) * _dot(ab, ab)[:, None]
        offset /= 2 * n2[:, None]
        centre[acute] = a[acute] + offset
        radius[acute] = np.linalg.norm(offset, axis=1)
    # Guard rounding: the ball must contain every corner.
    radius = np.maximum(radius, np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1))
    return centre, radius


def _build_anchor_index(
    mesh: Mesh, coverage_quantile: float = 0.9, budget: int | None = None
) -> _AnchorIndex:
    corners = mesh.vertices[mesh.faces]  # (f, 3, 3)
    centres, radius = _enclosing_balls(corners)
    longest = np.stack(
        [np.linalg.norm(corners[:, i] - corners[:, (i + 1) % 3], axis=1) for i in range(3)]
    ).max(axis=0)
    n_faces = corners.shape[0]
    budget = _anchor_budget(n_faces) if budget is None else int(budget)
    # Small triangles are covered by the centre of their smallest enclosing ball; large ones
    # by a barycentric grid of step 1/n, whose sub-triangles have longest edge L/n, so every
    # point lies within L / (n sqrt 3) of a grid node. h starts at the 90 % quantile of the
    # enclosing radii but no larger than diagonal / 256 (a soup of long triangles, as in a
    # file with shuffled face lines, would otherwise get an h near the model's size, and every
    # query would have to visit every face), then grows until the anchors fit the budget.
    # Growth stops once no triangle is subdivided (one anchor per face, the fewest possible),
    # and h is then the largest enclosing radius: the loop ends whatever the budget.
    extent = corners.reshape(-1, 3)
    diagonal = float(np.linalg.norm(extent.max(axis=0) - extent.min(axis=0)))
    r_max = float(radius.max())
    coverage = min(float(np.quantile(radius, coverage_quantile)), diagonal / _COVERAGE_DIVISOR)
    if coverage <= 0:
        coverage = r_max or 1.0
    while True:
        big = radius > coverage
        if not big.any():
            coverage = min(coverage, r_max) if r_max > 0 else coverage
            n_div = np.ones(n_faces, dtype=np.int64)
            break
        n_div = np.ones(n_faces, dtype=np.int64)
        n_div[big] = np.ceil(longest[big] / (_SQRT3 * coverage)).astype(np.int64)
        n_div = np.maximum(n_div, 1)
        grid_count = (n_div + 1) * (n_div + 2) // 2
        total = int(np.where(big, grid_count, 1).sum())
        if total <= budget:
            break
        coverage = min(coverage * 1.5, r_max)  # at r_max no triangle is big: the next stops
    anchors = [centres[~big]]
    owners = [np.nonzero(~big)[0]]
    big_faces = np.nonzero(big)[0]
    for n in np.unique(n_div[big_faces]):
        faces_n = big_faces[n_div[big_faces] == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        bary = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n  # (g, 3)
        pts = np.einsum("gk,fkd->fgd", bary, corners[faces_n])
        anchors.append(pts.reshape(-1, 3))
        owners.append(np.repeat(faces_n, bary.shape[0]))
    anchor_points = np.concatenate(anchors, axis=0)
    owner = np.concatenate(owners).astype(np.int64)
    ab = corners[:, 1] - corners[:, 0]
    ac = corners[:, 2] - corners[:, 0]
    gram = np.stack([_dot(ab, ab), _dot(ab, ac), _dot(ac, ac)], axis=1)
    cross = np.cross(ab, ac)
    scale = np.maximum(gram[:, 0], gram[:, 2])
    degenerate = _dot(cross, cross) <= 1e-24 * scale * scale
    return _AnchorIndex(
        cKDTree(anchor_points), owner, float(coverage), corners, ab, ac, gram, degenerate
    )


def _squared_distances(index: _AnchorIndex, points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Squared distances ``(m, k)`` from ``points (m, 3)`` to triangles ``tri (m, k)``.

    Ericson's region tests written on the scalars d1..d6 only: with ap = p - a,
    d1 = ab.ap and d2 = ac.ap, the others follow from the face's Gram matrix, so each pair
    costs three dot products. The closest point is a + s ab + t ac and
    |ap - s ab - t ac|^2 is expanded; the cancellation this risks is removed by the exact
    recomputation of the winner in ``_query_block``.
    """
    ap = points[:, None, :] - index.corners[tri, 0]
    d1 = _dot(index.edge_ab[tri], ap)
    d2 = _dot(index.edge_ac[tri], ap)
    pp = _dot(ap, ap)
    g = index.gram[tri]
    aa, bc, cc = g[..., 0], g[..., 1], g[..., 2]
    d3, d4 = d1 - aa, d2 - bc
    d5, d6 = d1 - bc, d2 - cc
    s, t = _region_coords(d1, d2, d3, d4, d5, d6)
    dist2 = pp - 2 * s * d1 - 2 * t * d2 + s * s * aa + 2 * s * t * bc + t * t * cc

    degenerate = index.degenerate[tri]
    if np.any(degenerate):  # zero-area faces: nearest of the three edges
        bb = aa + cc - 2 * bc  # |c - b|^2
        segments = [
            (np.clip(_ratio(d1, aa), 0, 1), 0.0),
            (0.0, np.clip(_ratio(d2, cc), 0, 1)),
        ]
        w = np.clip(_ratio(d4 - d3, bb), 0, 1)
        segments.append((1 - w, w))
        seg = np.min(
            [
                pp - 2 * s_ * d1 - 2 * t_ * d2 + s_ * s_ * aa + 2 * s_ * t_ * bc + t_ * t_ * cc
                for s_, t_ in segments
            ],
            axis=0,
        )
        dist2 = np.where(degenerate, seg, dist2)
    return np.maximum(dist2, 0.0)


def _query_block(index: _AnchorIndex, points: np.ndarray) -> np.ndarray:
    n_anchors = index.triangle_of_anchor.shape[0]
    m = points.shape[0]
    best2 = np.full(m, np.inf)
    best_tri = np.zeros(m, dtype=np.int64)
    radius_k = np.zeros(m)  # distance to the k-th nearest anchor of the last round
    todo = np.arange(m)
    done_k = 0
    for k in _K_SCHEDULE:
        k = min(k, n_anchors)
        for sub in np.array_split(todo, max(1, todo.size * (k - done_k) // _PAIRS_PER_BLOCK)):
            if sub.size == 0:
                continue
            dist_anchor, idx = index.tree.query(points[sub], k=k, workers=-1)
            dist_anchor = dist_anchor.reshape(sub.size, k)
            # Anchors nearer than last round's radius were evaluated then; anchors tied with
            # it may come back in another order, so start at the first one that reaches it.
            start = 0
            if done_k:
                reached = dist_anchor >= radius_k[sub][:, None]
                start = int(min(done_k, reached.argmax(axis=1).min()))
            radius_k[sub] = dist_anchor[:, -1]
            tri = index.triangle_of_anchor[idx.reshape(sub.size, k)[:, start:]]
            d2 = _squared_distances(index, points[sub], tri)
            j = d2.argmin(axis=1)
            d2_min = d2[np.arange(sub.size), j]
            better = d2_min < best2[sub]
            best2[sub[better]] = d2_min[better]
            best_tri[sub[better]] = tri[better, j[better]]
        if k == n_anchors:  # every triangle has been seen
            todo = todo[:0]
            break
        # Every anchor of a triangle not yet seen is at >= r_k from the point, so each point
        # of that triangle is at >= r_k - h: the current best is then certified.
        todo = todo[np.sqrt(best2[todo]) > radius_k[todo] - index.coverage]
        done_k = k
        if todo.size == 0:
            break
    # The rest (far from the surface): every triangle that could beat the best has an anchor
    # within best + h of the point.
    for i in todo:
        cand = index.tree.query_ball_point(points[i], np.sqrt(best2[i]) + index.coverage)
        tri = np.unique(index.triangle_of_anchor[np.asarray(cand, dtype=np.int64)])
        if tri.size:
            d2 = _squared_distances(index, points[i : i + 1], tri[None, :])[0]
            j = int(d2.argmin())
            if d2[j] < best2[i]:
                best2[i], best_tri[i] = d2[j], tri[j]
    # Exact distance to the winning triangle (no cancellation from the expanded square).
    c = index.corners[best_tri]
    return point_triangle_distance(points, c[:, 0], c[:, 1], c[:, 2])


def point_to_mesh_distance(points, mesh: Mesh) -> np.ndarray:
    """Exact distance from each point to the closest point of a triangle mesh's surface.

    Args:
        points: ``(m, 3) float`` query points.
        mesh: the surface; its faces define it (unreferenced vertices are ignored).

    Returns:
        ``(m,) float`` unsigned distances, exact to rounding (not sampled).

    Raises:
        MeshGeometryError: bad point array or unusable mesh.
    """
    p = _check_points(points)
    _check_mesh(mesh, "mesh")
    index = _build_anchor_index(mesh)
    out = np.empty(p.shape[0])
    for start in range(0, p.shape[0], _CHUNK):
        out[start : start + _CHUNK] = _query_block(index, p[start : start + _CHUNK])
    return out
