"""Attacks that remove or add geometry: cropping by a plane, added triangles, an added mesh."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.mesh import Mesh
from ._checks import _check_mesh, _check_range
from .similarity import random_rotation_matrix

__all__ = ["add_mesh", "add_triangles", "crop"]


def crop(
    mesh: Mesh,
    fraction: float,
    axis: int | str | None = None,
    seed: int = 0,
    side: str | None = None,
) -> Mesh:
    """Cut away ``fraction`` of the vertices on one side of a plane perpendicular to an axis.

    The plane sits at the ``fraction`` quantile of the vertex coordinates along ``axis``;
    those vertices, and every face that uses one, are removed and the rest re-indexed.
    Vertices left without a face are removed too, so slightly more than ``fraction`` may go.

    Args:
        mesh: input mesh.
        fraction: fraction of vertices removed, in [0, 1).
        axis: 0/1/2 or 'x'/'y'/'z'; None for the longest bounding-box axis.
        seed: picks the side when ``side`` is None.
        side: ``"low"`` (cut the smallest coordinates), ``"high"``, or None (random by seed).
    """
    _check_mesh(mesh)
    _check_range("fraction", float(fraction), 0.0, 1.0, high_open=True)
    v = mesh.vertices
    if axis is None:
        axis_index = int(np.argmax(v.max(axis=0) - v.min(axis=0)))
    elif isinstance(axis, str) and axis.lower() in ("x", "y", "z"):
        axis_index = "xyz".index(axis.lower())
    elif isinstance(axis, int | np.integer) and 0 <= int(axis) <= 2:
        axis_index = int(axis)
    else:
        raise MeshmarkError(f"axis must be 0, 1, 2, 'x', 'y', 'z' or None, got {axis!r}")
    if side is None:
        side = "low" if np.random.default_rng(seed).random() < 0.5 else "high"
    if side not in ("low", "high"):
        raise MeshmarkError(f"side must be 'low', 'high' or None, got {side!r}")
    coordinate = v[:, axis_index] if side == "low" else -v[:, axis_index]
    n_removed = int(round(fraction * mesh.n_vertices))
    removed = np.zeros(mesh.n_vertices, dtype=bool)
    removed[np.argsort(coordinate, kind="stable")[:n_removed]] = True
    faces = mesh.faces[~removed[mesh.faces].any(axis=1)]
    if faces.shape[0] == 0:
        raise MeshGeometryError(f"crop(fraction={fraction}) removed every face")
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(v[used].copy(), new_index[faces].astype(np.int64))


def add_triangles(
    mesh: Mesh,
    count: int,
    edge_fraction: float = 0.3,
    seed: int = 0,
    connected: bool = False,
) -> Mesh:
    """Add ``count`` large random triangles (the cheapest attack on an area-weighted frame).

    Each triangle is equilateral with an edge of ``edge_fraction`` times the bounding-box
    diagonal, randomly oriented, its centre uniform in the bounding box grown by half the
    edge. With ``connected``, each instead joins three random existing vertices (no new
    vertex, and one connected component with the mesh).

    Args:
        mesh: input mesh.
        count: triangles to add (>= 1).
        edge_fraction: edge length over the bounding-box diagonal, in (0, 2].
        seed: random seed.
        connected: reuse existing vertices instead of adding three per triangle.
    """
    _check_mesh(mesh)
    if int(count) != count or count < 1:
        raise MeshmarkError(f"count must be a positive integer, got {count!r}")
    _check_range("edge_fraction", float(edge_fraction), 0.0, 2.0)
    rng = np.random.default_rng(seed)
    v = mesh.vertices
    n = v.shape[0]
    if connected:
        new = rng.choice(n, size=(int(count), 3), replace=True)
        new = new[(new[:, 0] != new[:, 1]) & (new[:, 1] != new[:, 2]) & (new[:, 0] != new[:, 2])]
        return Mesh(v.copy(), np.concatenate([mesh.faces, new]).astype(np.int64))
    lo, hi = v.min(axis=0), v.max(axis=0)
    edge = float(edge_fraction) * float(np.linalg.norm(hi - lo))
    h = math.sqrt(3) / 2
    unit = np.array([[1.0, 0.0, 0.0], [-0.5, h, 0.0], [-0.5, -h, 0.0]])  # unit circumradius
    corners = []
    for _ in range(int(count)):
        rot = random_rotation_matrix(int(rng.integers(2**31)))
        centre = rng.uniform(lo - edge / 2, hi + edge / 2)
        corners.append(centre + (edge / math.sqrt(3)) * unit @ rot.T)
    added = np.concatenate(corners)
    faces = np.arange(added.shape[0], dtype=np.int64).reshape(-1, 3) + n
    return Mesh(np.concatenate([v, added]), np.concatenate([mesh.faces, faces]))


def add_mesh(mesh: Mesh, other: Mesh, offset: Sequence[float] = (1.2, 0.0, 0.0)) -> Mesh:
    """Place a copy of ``other``, scaled to ``mesh``'s size, beside ``mesh`` (one file).

    ``other`` is scaled so that its bounding-box diagonal equals ``mesh``'s and centred at
    ``mesh``'s bounding-box centre plus ``offset`` times that diagonal.

    Args:
        mesh: input mesh.
        other: the mesh to add (e.g. another model simplified to some fraction of the count).
        offset: displacement of the added copy, in diagonals of ``mesh``.
    """
    _check_mesh(mesh)
    _check_mesh(other)
    v, w = mesh.vertices, other.vertices
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    w_centre = 0.5 * (w.min(axis=0) + w.max(axis=0))
    scale = diag / max(float(np.linalg.norm(np.ptp(w, axis=0))), 1e-300)
    placed = (w - w_centre) * scale + centre + diag * np.asarray(offset, np.float64)
    faces = np.concatenate([mesh.faces, other.faces + v.shape[0]]).astype(np.int64)
    return Mesh(np.concatenate([v, placed]), faces)
