"""Exact distance from points to a triangle mesh's surface (the distortion metrics' core).

Distances are exact point-to-triangle distances, the closest triangle found with an AABB tree:
libigl's ``igl.AABB`` (``point_mesh_squared_distance``'s tree; pip package ``libigl``, a
dependency). It replaced a KD-tree on "anchor" points with one global coverage radius ``h``:
a candidate was certified only once the k-th nearest anchor lay beyond ``best + h``, and
beside a large part (which sets ``h``) a part smaller than ``h`` never got there, so each of
its points ended in a per-point ball query holding every anchor of the part, 22 ms a point:
~10 minutes on issue 25's two-sphere scene (1.2 CPU s now). The tree has no such radius; on
bunny, horse and igea the report takes 2-3x less CPU time, its distances agree with the old
ones to 1e-14 of the diagonal (benchmarks/RESULTS-speed.md, benchmarks/bench_proximity.py).
``embreex`` only casts rays, ``pykdtree`` is a KD-tree of points (the anchors' cliff stays),
and trimesh's proximity (an rtree plus Python) took 61 us a point on bunny against the tree's
6.5, and missed the closest triangle there (distances 4e-5 too long, brute force agreeing
with the tree).

A tree query is still O(faces) for points equidistant from many triangles (the centre of a
sphere: 17 ms a point on 82k faces), so ``distances_within`` measures points in growing
chunks up to a deadline and returns the prefix it reached; ``metrics`` turns that into a
sampled figure. Runs on the host; ``closest_point_on_triangle`` (Ericson, *Real-Time Collision
Detection*, sec. 5.1.5) serves ``attack_maps`` and the tests' references.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh, validate_mesh

__all__ = [
    "SurfaceIndex",
    "build_surface_index",
    "closest_point_on_triangle",
    "distances_within",
    "point_to_mesh_distance",
    "point_triangle_distance",
    "surface_distance",
]

_FIRST_CHUNK = 64  # points in the first timed chunk: few, as a slow point may cost 200 ns a face
_MAX_CHUNK = 8192  # chunks double up to this many (small: a wrong rate overshoots less)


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
    return np.ascontiguousarray(p)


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
# Point-to-mesh distance through libigl's AABB tree


class SurfaceIndex(NamedTuple):
    """An AABB tree on a mesh's triangles (host-side; build once, query many times).

    Attributes:
        tree: the ``igl.AABB`` built on ``vertices`` and ``faces``.
        vertices: ``(n, 3) float64`` C-contiguous positions the tree was built on.
        faces: ``(f, 3) int64`` C-contiguous triangles; unreferenced vertices are ignored.
    """

    tree: Any
    vertices: np.ndarray
    faces: np.ndarray


def build_surface_index(mesh: Mesh) -> SurfaceIndex:
    """Validate ``mesh`` and build its AABB tree (O(f log f); 0.34 s for igea's 269k faces)."""
    _check_mesh(mesh, "mesh")
    try:  # here, not at the top: its import costs 0.3 s that embedding does not need
        import igl
    except ImportError as exc:
        raise ImportError("the distortion metrics need libigl: pip install libigl") from exc

    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    tree = igl.AABB()
    tree.init(vertices, faces)
    return SurfaceIndex(tree, vertices, faces)


def surface_distance(index: SurfaceIndex, points) -> np.ndarray:
    """Exact distances ``(m,)`` from ``points (m, 3)`` to the surface of ``index``."""
    p = _check_points(points)
    if p.shape[0] == 0:
        return np.empty(0)
    sq, _, _ = index.tree.squared_distance(index.vertices, index.faces, p)
    return np.sqrt(np.maximum(sq, 0.0))


def distances_within(
    index: SurfaceIndex,
    points,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> np.ndarray:
    """Exact distances of the first points that fit before ``deadline``.

    Points are measured in chunks of 64, 128, ... up to 8,192; before each chunk the time
    it will take is predicted from the rate so far, and a chunk that would end past the
    deadline is cut to what fits, or not started. The first chunk is always measured.

    Args:
        index: from ``build_surface_index``.
        points: ``(m, 3) float`` query points, in the order they should be measured (shuffle
            them first if a prefix must be a random sample).
        deadline: a ``clock()`` reading; ``None`` measures every point.
        clock: the time source (seconds), ``time.perf_counter`` unless a test drives it.

    Returns:
        ``(k,) float`` distances of ``points[:k]``, ``1 <= k <= m`` (``k = m`` without a
        deadline; ``k = 0`` only for no points).
    """
    p = _check_points(points)
    if deadline is None or p.shape[0] <= _FIRST_CHUNK:
        return surface_distance(index, p)
    start = clock()
    parts, done, chunk = [], 0, _FIRST_CHUNK
    while done < p.shape[0]:
        if done:
            now = clock()
            per_point = max(now - start, 0.0) / done
            fits = (deadline - now) / per_point if per_point > 0 else np.inf
            chunk = int(min(chunk, fits))
            if chunk < 1:
                break
        parts.append(surface_distance(index, p[done : done + chunk]))
        done += parts[-1].shape[0]
        chunk = min(2 * chunk, _MAX_CHUNK)
    return np.concatenate(parts)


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
    return surface_distance(build_surface_index(mesh), p)
