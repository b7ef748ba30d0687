"""The ``Mesh`` pytree, its validation and pure geometry (areas, merging duplicate rows).

File reading and writing live in ``meshmark_jax.io``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import MeshGeometryError, NotAMeshError

__all__ = [
    "make_mesh",
    "merge_duplicate_positions",
    "Mesh",
    "require_mesh",
    "triangle_areas",
    "validate_mesh",
    "vertex_areas",
]


class Mesh(NamedTuple):
    """A triangle mesh on unique vertex positions (a pytree).

    Attributes:
        vertices: ``(n, 3) float64`` positions, one row per unique position.
        faces: ``(f, 3) int64`` vertex indices of the triangles.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


def make_mesh(vertices, faces, *, check: bool = True) -> Mesh:
    """Build a ``Mesh`` from array-likes, copying them, and validate it.

    Args:
        vertices: ``(n, 3)`` positions.
        faces: ``(f, 3)`` triangle indices into ``vertices``.
        check: raise ``MeshGeometryError`` on NaN/Inf, out-of-range indices or no faces.
    """
    v = np.array(vertices, dtype=np.float64, copy=True)
    f = np.array(faces, dtype=np.int64, copy=True)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshGeometryError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.size == 0:
        f = f.reshape(0, 3)
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshGeometryError(f"faces must have shape (f, 3) (triangles), got {f.shape}")
    if check:
        validate_mesh(Mesh(v, f))
    return Mesh(v, f)


def _kind(value) -> str:
    """``trimesh.Trimesh``, ``list``, ``numpy.ndarray of shape (n, 3)``: what was given."""
    cls = type(value)
    package = cls.__module__.split(".")[0]
    name = cls.__qualname__ if package == "builtins" else f"{package}.{cls.__qualname__}"
    shape = getattr(value, "shape", None)
    return f"{name} of shape {tuple(shape)}" if shape is not None else name


def require_mesh(mesh) -> None:
    """Raise ``NotAMeshError`` unless ``mesh`` is a ``Mesh`` of ``(n, 3)`` and ``(f, 3)`` arrays.

    The first check of ``validate_mesh``, so of ``embed``, ``detect`` and ``detect_many``: a
    ``trimesh.Trimesh``, a list or a bare array is named, with the two ways to a ``Mesh``.
    """
    ways = "mm.make_mesh(vertices, faces) builds one from arrays, mm.load_mesh(path) reads a file"
    if not isinstance(mesh, Mesh):
        if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
            ways = (
                "convert it with mm.make_mesh(m.vertices, m.faces), or read the file with "
                "mm.load_mesh(path)"
            )
        raise NotAMeshError(f"expected a meshmark_jax Mesh (mm.Mesh), got {_kind(mesh)}: {ways}")
    for field, rows in (("vertices", "n"), ("faces", "f")):
        value = getattr(mesh, field)
        shape = getattr(value, "shape", None)
        if shape is None or not hasattr(value, "dtype") or len(shape) != 2 or shape[1] != 3:
            raise NotAMeshError(
                f"Mesh.{field} must be an ({rows}, 3) array, got {_kind(value)}: {ways}"
            )


def validate_mesh(mesh: Mesh) -> None:
    """Raise ``MeshGeometryError`` if a mesh cannot be watermarked or analysed.

    Checks, in order: a ``Mesh`` of ``(n, 3)`` and ``(f, 3)`` arrays (``require_mesh``, else
    ``NotAMeshError``), some vertices, finite coordinates, a finite non-zero extent, some
    faces, face indices in range, and a non-zero total surface area (collinear points and
    all-degenerate faces have none, so no canonical frame exists).
    """
    require_mesh(mesh)
    v, f = mesh.vertices, mesh.faces
    if v.shape[0] == 0:
        raise MeshGeometryError("mesh has no vertices")
    if not np.all(np.isfinite(v)):
        bad = int(np.count_nonzero(~np.isfinite(v).all(axis=1)))
        raise MeshGeometryError(f"mesh has {bad} vertices with NaN or Inf coordinates")
    if f.shape[0] == 0:
        raise MeshGeometryError("mesh has no faces (a point cloud cannot be watermarked)")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise MeshGeometryError(
            f"face indices must lie in [0, {v.shape[0]}), found [{f.min()}, {f.max()}]"
        )
    lo, hi = v.min(axis=0), v.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        extent = float(np.max(hi - lo))
    if not np.isfinite(extent):
        raise MeshGeometryError("mesh extent overflows float64 (coordinates near 1e308)")
    if extent <= 0.0:
        raise MeshGeometryError("all vertices coincide: the mesh has no extent")
    if not _has_surface(v, f, 0.5 * (lo + hi), extent):
        raise MeshGeometryError(
            f"all {f.shape[0]} faces have zero area (collinear or coincident points): "
            "the mesh has no surface"
        )


def _has_surface(v: np.ndarray, f: np.ndarray, mid: np.ndarray, extent: float) -> bool:
    """Whether some face has a non-zero area, on the unit-sized box (1e-30 and 1e30 scales
    neither underflow nor overflow). Faces are tried in growing blocks, so a mesh whose first
    faces have area costs almost nothing however large it is (validation runs on every call).
    """
    start, block = 0, 4096
    while start < f.shape[0]:
        part = f[start : start + block]
        used = np.unique(part)
        local = np.searchsorted(used, part)
        if np.any(2.0 * triangle_areas((v[used] - mid) / extent, local) > 1e-14):
            return True
        start, block = start + block, block * 8
    return False


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle, ``(f,) float64``, for ``vertices (n, 3)`` and ``faces (f, 3)``."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    p0 = v[f[:, 0]]
    a, b = v[f[:, 1]] - p0, v[f[:, 2]] - p0
    # |a x b| written out per component: np.cross and np.linalg.norm cost 3x more here
    cx = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    cy = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    cz = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def vertex_areas(mesh: Mesh) -> np.ndarray:
    """Barycentric vertex areas ``(n,) float64``: a third of each incident triangle's area."""
    f = np.asarray(mesh.faces, np.int64)
    area = triangle_areas(mesh.vertices, f)
    return np.bincount(f.reshape(-1), np.repeat(area / 3.0, 3), minlength=mesh.n_vertices)


def merge_duplicate_positions(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Merge rows with identical positions; the first occurrence keeps its order.

    Args:
        vertices: ``(m, 3)`` rows, possibly repeated (UV seams, STL soups).
        faces: ``(f, 3)`` indices into the rows.

    Returns:
        ``Mesh`` on unique positions with faces re-indexed.
    """
    if vertices.shape[0] == 0:
        return Mesh(vertices.reshape(0, 3).astype(np.float64), faces.reshape(0, 3))
    v = np.asarray(vertices, np.float64)
    # Rows equal as floats (so -0.0 == 0.0) fall in one run of a lexicographic sort; the
    # stable sort puts each run's first occurrence first. (np.unique(axis=0) is 4x slower.)
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    sv = v[order]
    new_run = np.ones(order.size, bool)
    new_run[1:] = np.any(sv[1:] != sv[:-1], axis=1)
    run = np.cumsum(new_run) - 1  # run id of each sorted row
    first = order[new_run]  # first occurrence of each run
    keep = np.sort(first)  # unique rows in first-occurrence order
    rank_of_run = np.empty(first.size, np.int64)
    rank_of_run[np.argsort(first, kind="stable")] = np.arange(first.size)
    inverse = np.empty(order.size, np.int64)
    inverse[order] = rank_of_run[run]
    new_vertices = v[keep]
    new_faces = inverse[faces] if faces.size else faces.reshape(0, 3)
    return Mesh(np.asarray(new_vertices, np.float64), np.asarray(new_faces, np.int64))
