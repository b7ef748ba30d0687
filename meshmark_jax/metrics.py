"""Distortion metrics: exact point-to-surface distance, MRMS, Hausdorff, SNR, displacement.

Everything here runs on the host in NumPy/SciPy. Surface metrics follow Metro (Cignoni et al.
1998; MeshLab's Hausdorff filter is Metro), as the benchmark of Wang et al. (SMI 2010) does:
points are sampled on one surface (area-uniform, with a fixed seed, plus the mesh's vertices),
the exact distance from each sample to the *other* surface is measured, and the one-sided
figures of the two directions are combined:

.. math::

    d_{\\mathrm{RMS}}(A \\to B) = \\Big(\\tfrac{1}{|S_A|} \\sum_{p \\in S_A} d(p, B)^2\\Big)^{1/2},
    \\qquad \\mathrm{MRMS}(A, B) = \\max\\big(d_{\\mathrm{RMS}}(A \\to B),
    d_{\\mathrm{RMS}}(B \\to A)\\big),

and the Hausdorff distance uses ``max`` in place of the RMS. Relative figures are in % of the
bounding-box diagonal of the *first* (reference) mesh.

Distances are exact point-to-triangle distances (Ericson, *Real-Time Collision Detection*,
sec. 5.1.5), with candidate triangles found through a KD-tree on "anchor" points that cover
every triangle to within a radius ``h``; a candidate set is accepted only once a bound proves
that no other triangle can be closer, so the result is exact, not a sampled approximation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .errors import MeshGeometryError
from .mesh import Mesh, triangle_areas, validate_mesh
from .progress import Progress

DEFAULT_SAMPLES = 50_000  # area samples per surface; the vertices are added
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

__all__ = [
    "DEFAULT_MAX_VERTICES",
    "DEFAULT_SAMPLES",
    "SurfaceDistances",
    "bbox_diagonal",
    "distortion_report",
    "hausdorff",
    "max_displacement",
    "mrms",
    "point_to_mesh_distance",
    "point_triangle_distance",
    "rms_one_sided",
    "sample_surface",
    "surface_distances",
    "vertex_snr_db",
]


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


def _check_same_vertex_count(original: Mesh, modified: Mesh) -> None:
    _check_mesh(original, "original")
    _check_mesh(modified, "modified")
    if original.vertices.shape != modified.vertices.shape:
        raise MeshGeometryError(
            "original and modified must have the same vertices (n, 3) in the same order, got "
            f"{original.vertices.shape} and {modified.vertices.shape}; use mrms/hausdorff for "
            "meshes whose connectivity differs"
        )


def bbox_diagonal(mesh: Mesh) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``mesh.vertices``."""
    v = mesh.vertices
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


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


# ----------------------------------------------------------------------------------------------
# Sampling and surface metrics


def sample_surface(
    mesh: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, include_vertices: bool = True
) -> np.ndarray:
    """Area-uniform random points on a mesh, plus its (referenced) vertices.

    Args:
        mesh: the surface.
        n_samples: number of random points (area-uniform over the faces).
        seed: seed of ``np.random.default_rng``; the same seed gives the same points.
        include_vertices: append the vertices that faces use, as Metro's vertex sampling does.

    Returns:
        ``(n_samples [+ n_used_vertices], 3) float`` points on the surface.
    """
    _check_mesh(mesh, "mesh")
    n_samples = int(n_samples)
    if n_samples < 0:
        raise MeshGeometryError(f"n_samples must be >= 0, got {n_samples}")
    corners = mesh.vertices[mesh.faces]
    area = triangle_areas(mesh.vertices, mesh.faces)
    total = area.sum()
    parts = []
    if n_samples and total > 0:
        rng = np.random.default_rng(seed)
        face = rng.choice(area.size, size=n_samples, p=area / total)
        r1, r2 = rng.random(n_samples), rng.random(n_samples)
        s = np.sqrt(r1)  # uniform on the triangle (Osada et al. 2002)
        bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
        parts.append(np.einsum("mk,mkd->md", bary, corners[face]))
    if include_vertices:
        parts.append(mesh.vertices[np.unique(mesh.faces)])
    if not parts:
        raise MeshGeometryError("mesh has zero area and include_vertices=False: nothing to sample")
    return np.concatenate(parts, axis=0)


class SurfaceDistances(NamedTuple):
    """Per-sample distances of the two directions of a Metro comparison.

    Attributes:
        a_to_b: ``(s_a,) float`` distances from samples of ``a`` to the surface of ``b``.
        b_to_a: ``(s_b,) float`` distances from samples of ``b`` to the surface of ``a``.
        diagonal: bounding-box diagonal of ``a`` (the unit of relative figures).
    """

    a_to_b: np.ndarray
    b_to_a: np.ndarray
    diagonal: float


def surface_distances(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0
) -> SurfaceDistances:
    """Sample both surfaces and measure exact distances to the other (Metro's two directions)."""
    _check_mesh(a, "a")
    _check_mesh(b, "b")
    a_to_b = point_to_mesh_distance(sample_surface(a, n_samples, seed), b)
    b_to_a = point_to_mesh_distance(sample_surface(b, n_samples, seed), a)
    return SurfaceDistances(a_to_b, b_to_a, bbox_diagonal(a))


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d)))


def _scaled(value: float, diagonal: float, relative: bool) -> float:
    if not relative:
        return value
    if diagonal <= 0:
        raise MeshGeometryError("reference mesh has a zero bounding-box diagonal")
    return 100.0 * value / diagonal


def rms_one_sided(
    source: Mesh,
    target: Mesh,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    relative: bool = False,
) -> float:
    """One-sided RMS distance from the surface of ``source`` to the surface of ``target``.

    Args:
        source: the sampled mesh.
        target: the mesh distances are measured to.
        n_samples: area-uniform samples on ``source`` (its vertices are added).
        seed: sampling seed.
        relative: if True, in % of the bounding-box diagonal of ``source``; else absolute.
    """
    d = point_to_mesh_distance(sample_surface(source, n_samples, seed), target)
    return _scaled(_rms(d), bbox_diagonal(source), relative)


def mrms(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, relative: bool = True
) -> float:
    """Maximum of the two one-sided RMS surface distances (Metro's MRMS).

    .. math:: \\mathrm{MRMS} = \\max(d_{\\mathrm{RMS}}(a \\to b), d_{\\mathrm{RMS}}(b \\to a))

    Args:
        a: reference mesh (its bounding-box diagonal is the unit when ``relative``).
        b: compared mesh; its connectivity may differ from ``a``'s.
        n_samples: area-uniform samples per surface (vertices are added).
        seed: sampling seed.
        relative: if True (default) in % of the bounding-box diagonal of ``a``; else absolute.
    """
    sd = surface_distances(a, b, n_samples, seed)
    return _scaled(max(_rms(sd.a_to_b), _rms(sd.b_to_a)), sd.diagonal, relative)


def hausdorff(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, relative: bool = True
) -> float:
    """Symmetric Hausdorff distance between two surfaces, on the samples of ``mrms``.

    Args:
        a: reference mesh (its bounding-box diagonal is the unit when ``relative``).
        b: compared mesh.
        n_samples: area-uniform samples per surface (vertices are added).
        seed: sampling seed.
        relative: if True (default) in % of the bounding-box diagonal of ``a``; else absolute.
    """
    sd = surface_distances(a, b, n_samples, seed)
    return _scaled(max(float(sd.a_to_b.max()), float(sd.b_to_a.max())), sd.diagonal, relative)


# ----------------------------------------------------------------------------------------------
# Vertex-correspondence metrics


def vertex_snr_db(original: Mesh, modified: Mesh) -> float:
    """Signal-to-noise ratio of a vertex displacement, in dB.

    .. math::

        \\mathrm{SNR} = 10 \\log_{10} \\frac{\\sum_i \\lVert v_i - \\bar v \\rVert^2}
        {\\sum_i \\lVert v'_i - v_i \\rVert^2}

    with :math:`\\bar v` the vertex centroid of ``original``. Returns ``inf`` when nothing moved.

    Raises:
        MeshGeometryError: the meshes do not have the same vertex count.
    """
    _check_same_vertex_count(original, modified)
    v, w = original.vertices, modified.vertices
    signal = float(np.sum((v - v.mean(axis=0)) ** 2))
    noise = float(np.sum((w - v) ** 2))
    if noise == 0:
        return math.inf
    if signal == 0:
        raise MeshGeometryError("original has all vertices at one point: SNR is undefined")
    return 10.0 * math.log10(signal / noise)


def max_displacement(original: Mesh, modified: Mesh, relative: bool = False) -> float:
    """Largest vertex displacement ``max_i |v'_i - v_i|``.

    Args:
        original: reference mesh.
        modified: same vertices ``(n, 3)`` in the same order, moved.
        relative: if True in % of the bounding-box diagonal of ``original``; else absolute.
    """
    _check_same_vertex_count(original, modified)
    disp = float(np.linalg.norm(modified.vertices - original.vertices, axis=1).max())
    return _scaled(disp, bbox_diagonal(original), relative)


#: ``distortion_report`` measures every vertex up to this many; beyond, a random subset of
#: this size stands for them (an unbiased estimate of the mean square; see the function).
DEFAULT_MAX_VERTICES = 100_000


def distortion_report(
    original: Mesh,
    modified: Mesh,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    *,
    max_vertices: int | None = DEFAULT_MAX_VERTICES,
    progress: Callable | None = None,
) -> dict[str, float]:
    """All distortion figures of ``modified`` against ``original``.

    Surface figures use Metro's samples (``n_samples`` area-uniform points plus the
    vertices). A mesh with more than ``max_vertices`` used vertices has a random subset of
    ``max_vertices`` of them measured instead, each weighted by ``n_used / max_vertices``,
    so the mean square distance (hence MRMS) is an unbiased estimate of the exact figure's,
    and Hausdorff, a maximum over fewer points, can only be lower than on all of them
    (``max_displacement`` bounds it from above when the vertices correspond).
    ``max_vertices=None`` measures every vertex. Vertex-correspondence figures (SNR,
    displacement) are exact, and ``nan`` when the vertex counts differ. ``progress``, if
    given, receives a ``progress.Progress("distortion", i, 2)`` after each direction.

    Returns:
        dict with keys ``mrms_pct``, ``mrms``, ``rms_a_to_b``, ``rms_b_to_a`` (absolute),
        ``hausdorff_pct``, ``hausdorff``, ``snr_db``, ``max_displacement``,
        ``max_displacement_pct``, ``bbox_diagonal``, ``n_samples`` (int), ``exact`` (bool:
        every vertex measured) and ``vertex_samples`` (int, vertices measured per side).
    """
    _check_mesh(original, "original")
    _check_mesh(modified, "modified")
    if max_vertices is not None and int(max_vertices) < 1:
        raise MeshGeometryError(f"max_vertices must be >= 1 or None, got {max_vertices}")
    rms_ab, max_ab, m_a = _one_side(original, modified, n_samples, seed, max_vertices)
    if progress is not None:
        progress(Progress("distortion", 1, 2))
    rms_ba, max_ba, m_b = _one_side(modified, original, n_samples, seed, max_vertices)
    if progress is not None:
        progress(Progress("distortion", 2, 2))
    diagonal = bbox_diagonal(original)
    haus = max(max_ab, max_ba)
    report = {
        "mrms_pct": _scaled(max(rms_ab, rms_ba), diagonal, True),
        "mrms": max(rms_ab, rms_ba),
        "rms_a_to_b": rms_ab,
        "rms_b_to_a": rms_ba,
        "hausdorff_pct": _scaled(haus, diagonal, True),
        "hausdorff": haus,
        "snr_db": math.nan,
        "max_displacement": math.nan,
        "max_displacement_pct": math.nan,
        "bbox_diagonal": diagonal,
        "n_samples": int(n_samples),
        "exact": bool(m_a == int(np.unique(original.faces).size)
                      and m_b == int(np.unique(modified.faces).size)),
        "vertex_samples": int(max(m_a, m_b)),
    }
    if original.vertices.shape == modified.vertices.shape:
        report["snr_db"] = vertex_snr_db(original, modified)
        disp = max_displacement(original, modified)
        report["max_displacement"] = disp
        report["max_displacement_pct"] = _scaled(disp, diagonal, True)
    return report


def _one_side(source: Mesh, target: Mesh, n_samples: int, seed: int, max_vertices):
    """RMS and maximum of the distances from samples of ``source`` to ``target``, and how
    many vertices were measured: all when they are at most ``max_vertices``, else a random
    subset weighted to stand for all of them."""
    points = sample_surface(source, n_samples, seed)  # area samples, then the used vertices
    n_used = int(np.unique(source.faces).size)
    n_area = points.shape[0] - n_used
    weight, keep = 1.0, n_used
    if max_vertices is not None and n_used > int(max_vertices):
        keep = int(max_vertices)
        weight = n_used / keep
        rng = np.random.default_rng([seed, 1])
        pick = np.sort(rng.choice(n_used, keep, replace=False))
        points = np.concatenate([points[:n_area], points[n_area + pick]])
    d = point_to_mesh_distance(points, target)  # one index on target for both parts
    d_area, d_vert = d[:n_area], d[n_area:]
    total = n_area + weight * keep
    mean_sq = (float(np.sum(d_area * d_area)) + weight * float(np.sum(d_vert * d_vert))) / total
    peak = float(d.max())
    return math.sqrt(mean_sq), peak, keep
