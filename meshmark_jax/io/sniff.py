"""Sniffing helpers shared by the format modules: quiet parsing and text decoding."""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError

__all__ = ["count_points", "number_table", "quiet", "text_bytes", "trimesh_arrays"]


@contextlib.contextmanager
def quiet():
    """Silence trimesh's log records and NumPy warnings while parsing untrusted files."""
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def text_bytes(path: Path, raw: bytes) -> bytes:
    """Check that a text mesh file (OBJ, OFF) is text and return it as UTF-8 bytes.

    Non-UTF-8 bytes (Latin-1 comments or material names) are read as Latin-1 rather than
    left to trimesh's optional charset guesser; NUL bytes mean binary data, not a text mesh.
    """
    if b"\0" in raw:
        raise MeshFormatError(
            f"{path}: binary data (NUL byte at offset {raw.index(bytes(1))}) in a text "
            f"{path.suffix.upper().lstrip('.')} file"
        )
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raw = raw.decode("latin-1").encode("utf-8")
    return raw


def trimesh_arrays(path: Path, raw: bytes, *, text: bool) -> tuple[np.ndarray, np.ndarray]:
    """Load ``path`` through trimesh as one mesh; ``(vertices (m, 3), faces (f, 3))``.

    Args:
        path: the file (its suffix names the format; binary formats are read from the path).
        raw: its bytes (text formats are parsed from them, decoded by ``text_bytes``).
        text: hand trimesh the decoded text rather than the file.
    """
    import trimesh

    kind = path.suffix.lower().lstrip(".")
    with quiet():
        if text:
            source = io.BytesIO(text_bytes(path, raw))
            loaded = trimesh.load(source, file_type=kind, force="mesh", process=False)
        else:
            loaded = trimesh.load(str(path), force="mesh", process=False)
        vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), np.float64)
        faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64)
    return vertices, faces


def count_points(path: Path, raw: bytes, *, text: bool) -> int:
    """Vertices of a file trimesh read as a point cloud (0 when it holds nothing)."""
    import trimesh

    try:
        with quiet():
            source = io.BytesIO(text_bytes(path, raw)) if text else str(path)
            kind = path.suffix.lower().lstrip(".")
            cloud = trimesh.load(source, file_type=kind, process=False)
        return int(len(getattr(cloud, "vertices", ())))
    except Exception:  # only used to word the error message
        return 0


def number_table(rows: list[bytes], dtype) -> np.ndarray | None:
    """Rows of whitespace-separated numbers as a ``(len(rows), width)`` array; None when the
    rows differ in width or hold anything that is not a number of ``dtype`` (NumPy's C parser
    raises on both), so that the caller can leave the file to trimesh."""
    try:
        return np.loadtxt(io.BytesIO(b"\n".join(rows)), dtype=dtype, ndmin=2, comments=None)
    except ValueError:
        return None
