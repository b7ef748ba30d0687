"""Reading: check the path, sniff the format, parse, validate once, merge duplicate rows."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError, MeshGeometryError
from ..core.mesh import Mesh, merge_duplicate_positions, validate_mesh
from .formats import FORMATS, SUPPORTED_SUFFIXES, Format
from .sniff import count_points

__all__ = ["bundled_mesh_path", "load_mesh", "read_arrays"]


def _check_readable(path: Path) -> Format:
    if not path.exists():
        raise MeshFormatError(f"{path}: no such file")
    if path.is_dir():
        raise MeshFormatError(f"{path}: is a directory, not a mesh file")
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise MeshFormatError(
            f"{path}: unsupported extension {path.suffix!r} (supported: "
            + ", ".join(SUPPORTED_SUFFIXES)
            + ")"
        )
    if path.stat().st_size == 0:
        raise MeshFormatError(f"{path}: file is empty")
    return fmt


def read_arrays(path: Path) -> tuple[np.ndarray, np.ndarray, bytes]:
    """``(vertices (m, 3), faces (f, 3), raw bytes)`` of a mesh file, rows not merged.

    Raises:
        MeshFormatError: missing, empty, unreadable, truncated or unsupported file.
    """
    fmt = _check_readable(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MeshFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        vertices, faces = fmt.read(path, raw)
    except MeshFormatError:
        raise
    except Exception as exc:  # trimesh raises many types for garbled files
        reason = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise MeshFormatError(f"{path}: could not be read as a mesh ({reason})") from None
    if vertices.ndim != 2 or vertices.shape[-1:] != (3,):
        raise MeshFormatError(f"{path}: vertices have shape {vertices.shape}, expected (n, 3)")
    faces = faces.reshape(-1, 3) if faces.size else np.zeros((0, 3), np.int64)
    if faces.shape[0] == 0:
        points = vertices.shape[0] or count_points(path, raw, text=fmt.text)
        if points == 0:
            raise MeshFormatError(f"{path}: no vertices or faces could be read")
        raise MeshGeometryError(
            f"{path}: {points} points and no faces: a point cloud cannot be watermarked"
        )
    return vertices, faces, raw


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh file (OBJ, PLY, OFF, STL, GLB/glTF) into a ``Mesh`` on unique positions.

    Polygons are fan-triangulated; rows sharing a position are merged (first occurrence keeps
    its place). Vertices that no face uses are dropped by trimesh for OBJ and kept (as
    isolated vertices, which the analysis ignores) for the other formats; ``save_mesh`` writes
    them back unchanged.

    Raises:
        MeshFormatError: missing, empty, unreadable, truncated or unsupported file.
        MeshGeometryError: NaN/Inf coordinates, face indices out of range, no faces (point
            cloud), no vertices, no extent, no surface area (``validate_mesh``).
    """
    path = Path(path)
    vertices, faces, _ = read_arrays(path)
    try:
        validate_mesh(Mesh(vertices, faces))
    except MeshGeometryError as exc:
        raise MeshGeometryError(f"{path}: {exc}") from None
    return merge_duplicate_positions(vertices, faces)


def bundled_mesh_path() -> Path:
    """Path of the bundled CC0 'spot' mesh (Keenan Crane), with UVs and normals."""
    return Path(__file__).parent.parent / "data" / "spot.obj"
