"""A deterministic quadrature of the surface: the surface carrier's default points (host NumPy).

The surface carrier's statistic (``surface_stats``) is a set of per-cell surface integrals,
weighted least squares of the radius on the cell's columns under the solid-angle measure. Up to
session 7 the integrals were estimated from ``samples`` seeded area-uniform random points
(``surface_stats.surface_samples``, ``SurfaceCells(sampling="random")``): the estimate carries
Monte-Carlo noise that only many points (250,000) made small next to the host surface's own
projection on the bump, and those points were most of the detector's time.

This module replaces the random points by fixed quadrature rules on the triangles (the
default, ``SurfaceCells(sampling="quadrature")``). The integrals are over solid angle, so a
face's need for points is set by its angular size ``g_f = A_f / d_f^2`` (``A_f`` its area,
``d_f`` its centroid's distance from the frame's centre), against the scale
``h = sum_f g_f / samples``:

* ``g_f <= TINY h`` (``CORNERS``): the vertex rule, a third of the area at each corner
  (degree 1). Corners are shared, so a fine mesh costs one point a vertex.
* ``g_f <= h`` (``CENTROID``): 3/4 of the area at the centroid and 1/12 at each corner
  (exact for polynomials of degree 2 on the triangle; the centroid also sees the flat face
  between the vertices, which the vertex rule alone does not: on the horse, the vertex rule
  alone gave cells of ~30 vertices an almost exact fit of the bump and too much weight).
* larger faces: cut into ``s^2`` congruent sub-triangles (the regular ``s``-subdivision, the
  least ``s`` with ``g_f / (3 s^2) <= h``), each with the three-point rule of degree 2 (Strang
  and Fix, "An Analysis of the Finite Element Method", 1973, table 4.1: barycentric
  coordinates (2/3, 1/6, 1/6) and its permutations, weight 1/3 each).

The points are a function of the surface's triangles and the frame alone: no seed, and no
dependence on the order of the faces or of their corners (sums over faces, up to rounding).
At the default ``samples = 30_000`` a fine mesh costs about one point a vertex, and the
report meshes of benchmarks/RESULTS-resampling.md (session 8) 75-95 k points (250 k random
points before), with z equal to or above the session-7 detector's on every attacked copy
measured there.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.mesh import Mesh

__all__ = [
    "CENTROID",
    "CORNERS",
    "FaceTable",
    "face_table",
    "quadrature_rows",
    "table_rows",
    "TINY",
    "subdivision_levels",
    "surface_quadrature",
    "triangle_rule",
]

#: Rule codes of ``subdivision_levels`` below 1: the vertex rule (a third of the face's area
#: at each corner, degree 1) and the centroid rule (3/4 at the centroid, 1/12 at each corner:
#: exact for polynomials of degree 2 on the triangle).
CORNERS, CENTROID = -1, 0
#: Faces of angular size at most this fraction of h get the vertex rule (chosen on fish and
#: dilo, benchmarks/RESULTS-resampling.md, session 8).
TINY = 0.25
_STRANG_FIX = np.array([[4.0, 1.0, 1.0], [1.0, 4.0, 1.0], [1.0, 1.0, 4.0]]) / 6.0


def triangle_rule(level: int) -> np.ndarray:
    """Barycentric coordinates ``(3 level^2, 3)`` of the rule of a face of ``level``, equal
    weights.

    Level ``s >= 1`` is the three-point rule on each of the ``s^2`` sub-triangles of the
    reference triangle's regular ``s``-subdivision (``s (s + 1) / 2`` upward,
    ``s (s - 1) / 2`` downward, all of one area): ``3 s^2`` points. Every row sums to 1.
    """
    corners = []
    for i in range(level):
        for j in range(level - i):
            corners.append(np.array([[i, j], [i + 1, j], [i, j + 1]], np.float64))
            if i + j < level - 1:
                corners.append(np.array([[i + 1, j], [i + 1, j + 1], [i, j + 1]], np.float64))
    sub = np.stack(corners) / level  # (level^2, 3 corners, 2) coordinates along edges 1, 2
    inner = np.einsum("pk,tkc->tpc", _STRANG_FIX, sub).reshape(-1, 2)
    return np.column_stack([1.0 - inner.sum(axis=1), inner])


def subdivision_levels(double_area, distance2, samples: int) -> np.ndarray:
    """The rule of every face (module docstring), ``(F,) int64``, from its angular size
    ``g_f = A_f / d_f^2`` and ``h = sum_f g_f / samples``: ``CORNERS`` (-1) where
    ``g_f <= TINY h``, ``CENTROID`` (0) where ``g_f <= h``, else the least ``s >= 1`` with
    ``g_f / (3 s^2) <= h``.

    Args:
        double_area: ``(F,)`` twice the faces' areas.
        distance2: ``(F,)`` squared distances of their centroids from the frame's centre.
        samples: the point budget (``SurfaceCells.samples``).
    """
    size = double_area / np.maximum(distance2, 1e-300)
    h = max(float(np.sum(size)) / samples, 1e-300)
    level = np.maximum(np.ceil(np.sqrt(size / (3.0 * h))), 1).astype(np.int64)
    return np.where(size <= TINY * h, CORNERS, np.where(size <= h, CENTROID, level))


class FaceTable(NamedTuple):
    """Per-face geometry of a mesh, in rows (one gather of the corners for the frame and the
    quadrature; ``face_table``).

    Attributes:
        corners: ``(3, 3, f)`` corner k's coordinates as rows ``corners[k] (3, f)``.
        edges: ``(2, 3, f)`` corner 1 and corner 2 minus corner 0.
        double_area: ``(f,)`` twice the areas, ``|e1 x e2|``.
        unit_normal: ``(3, f)`` the unit normals ``e1 x e2 / |e1 x e2|``.
        centroid: ``(3, f)`` corner 0 plus a third of the two edges.
    """

    corners: np.ndarray
    edges: np.ndarray
    double_area: np.ndarray
    unit_normal: np.ndarray
    centroid: np.ndarray


def face_table(vertices: np.ndarray, faces: np.ndarray) -> FaceTable:
    """The ``FaceTable`` of ``faces (f, 3)`` on ``vertices (n, 3)`` (float64): every product
    on contiguous ``(f,)`` rows, the cross product written out per component."""
    rows = np.ascontiguousarray(np.asarray(vertices, np.float64).T)  # (3, n)
    f = np.ascontiguousarray(np.asarray(faces, np.int64).T)  # (3, f)
    corners = np.empty((3, 3, f.shape[1]))  # (corner, coordinate, face): 1-D gathers
    for k in range(3):
        for d in range(3):  # "clip": no buffered copy (the faces index the vertices)
            np.take(rows[d], f[k], out=corners[k, d], mode="clip")
    edges = np.subtract(corners[1:], corners[0], out=np.empty((2, 3, f.shape[1])))
    e1, e2 = edges
    cross = np.empty((3, f.shape[1]))  # written in place: no stacked copies
    for d, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.subtract(e1[a] * e2[b], e1[b] * e2[a], out=cross[d])
    double_area = np.sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2])
    unit_normal = cross / np.maximum(double_area, 1e-300)
    centroid = corners[0] + (e1 + e2) / 3.0
    return FaceTable(corners, edges, double_area, unit_normal, centroid)


def table_rows(table: FaceTable, index: np.ndarray) -> FaceTable:
    """The ``FaceTable`` of the faces ``index`` of ``table`` (that of ``faces[index]``;
    ``take`` along the last axis: 2.4x faster than the fancy index ``part[..., index]`` on the
    horse, the same values)."""
    return FaceTable(*(np.take(part, index, axis=-1) for part in table))


def _columns(rows: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``rows[:, index]`` for ``rows (k, f)``: one ``take`` along the last axis (2-3x faster
    here than a 2-D fancy index or than stacking the rows' 1-D gathers; the same values)."""
    return np.take(rows, index, axis=1)


def _corner_points(v, corners, corner_area, normal, centre):
    """The corners' part of the rules ``CORNERS`` and ``CENTROID`` on the faces of
    ``corners`` (``(3, f)``: corner k's vertex as row k): each face puts ``corner_area`` at
    each of its corners, one point a used vertex. A vertex's faces may face the centre on
    either side (a thin part seen edge-on), so the point carries the exact sum of their
    projected shares ``sum_f corner_area_f |n_f . r_hat|`` with the direction ``r_hat`` from
    the centre as its normal (``sample_geometry``'s weight is then that sum over r^2).
    ``v``: ``(3, n)`` the positions as rows; ``normal``: ``(3, f)`` rows. Returns rows:
    ``points (3, P)``, ``normals (3, P)``, ``areas (P,)``. Every product runs on contiguous
    rows, one 1-D gather a corner and coordinate."""
    flat = corners.ravel()
    used = np.flatnonzero(np.bincount(flat, minlength=v.shape[1]))
    rows = v - np.asarray(centre, np.float64)[:, None]  # (3, n)
    length = np.sqrt(rows[0] * rows[0] + rows[1] * rows[1] + rows[2] * rows[2])
    rows /= np.maximum(length, 1e-300)
    weights = np.empty(corners.shape)
    for k, corner in enumerate(corners):
        along = normal[0] * rows[0][corner] + normal[1] * rows[1][corner]
        along += normal[2] * rows[2][corner]
        np.multiply(np.abs(along), corner_area, out=weights[k])
    projected = np.bincount(flat, weights=weights.ravel(), minlength=v.shape[1])[used]
    return _columns(v, used), _columns(rows, used), projected


def surface_quadrature(mesh: Mesh, samples: int, centre=None, table: FaceTable | None = None):
    """The quadrature points of ``mesh`` (module docstring).

    Args:
        mesh: the mesh (float64 positions; not validated here); its faces may use only some
            of its vertices.
        samples: the point budget (``SurfaceCells.samples``): it sets the angular scale h.
        centre: ``(3,)`` the frame's centre (the origin if omitted).
        table: ``face_table(mesh.vertices, mesh.faces)`` (computed if omitted).

    Returns:
        ``points (P, 3)``, ``normals (P, 3)`` and ``areas (P,)``, for ``sample_geometry``:
        a point inside a face has that face's unit normal and the area it stands for; a
        vertex has the direction from the centre and its faces' projected corner shares
        (``_corner_points``), so ``areas`` sums to the surface's area only where no face
        is in ``CORNERS`` or ``CENTROID``. ``quadrature_rows`` gives the same as rows.
    """
    points, normals, areas = quadrature_rows(mesh, samples, centre, table)
    return np.ascontiguousarray(points.T), np.ascontiguousarray(normals.T), areas


def quadrature_rows(mesh: Mesh, samples: int, centre=None, table: FaceTable | None = None):
    """``surface_quadrature`` with the points and normals as rows, ``(3, P)`` each (what
    ``surface_stats`` computes on: every coordinate contiguous)."""
    v = np.ascontiguousarray(np.asarray(mesh.vertices, np.float64).T)  # (3, n)
    f = np.ascontiguousarray(np.asarray(mesh.faces, np.int64).T)  # (3, f)
    table = face_table(v.T, f.T) if table is None else table
    origin = np.zeros(3) if centre is None else np.asarray(centre, np.float64)
    middle = table.centroid - origin[:, None]
    distance2 = middle[0] * middle[0] + middle[1] * middle[1] + middle[2] * middle[2]
    levels = subdivision_levels(table.double_area, distance2, samples)
    area = 0.5 * table.double_area
    small = np.flatnonzero(levels <= CENTROID)
    share = np.where(levels[small] == CORNERS, 1.0 / 3.0, 1.0 / 12.0) * area[small]
    normal = table.unit_normal
    out = [_corner_points(v, _columns(f, small), share, _columns(normal, small), origin)]
    mid = np.flatnonzero(levels == CENTROID)
    out.append((_columns(table.centroid, mid), _columns(normal, mid), 0.75 * area[mid]))
    for level in np.unique(levels[levels > 0]):
        faces = np.flatnonzero(levels == level)
        rule = triangle_rule(int(level))[:, 1:]  # (k, 2): along edge 1 and edge 2
        e1, e2 = _columns(table.edges[0], faces), _columns(table.edges[1], faces)  # (3, g)
        at = _columns(table.corners[0], faces)[:, :, None] + (
            rule[:, 0] * e1[:, :, None] + rule[:, 1] * e2[:, :, None]
        )  # (3, g, k)
        out.append(
            (
                at.reshape(3, -1),
                np.repeat(_columns(normal, faces), len(rule), axis=1),
                np.repeat(area[faces] / len(rule), len(rule)),
            )
        )
    points, normals, areas = zip(*out, strict=True)
    return np.concatenate(points, axis=1), np.concatenate(normals, axis=1), np.concatenate(areas)
