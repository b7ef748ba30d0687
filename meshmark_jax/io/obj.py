"""Wavefront OBJ: read through trimesh, rewrite the ``v`` rows' coordinates in place."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from .rows import PositionMap, rewrite_text_rows
from .sniff import trimesh_arrays


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of an OBJ file's bytes."""
    return trimesh_arrays(path, raw, text=True)


def rewrite(raw: bytes, pmap: PositionMap, template: Path) -> bytes:
    """The template's bytes with the moved ``v`` rows' x, y, z replaced."""
    lines = raw.decode("utf-8", errors="surrogateescape").splitlines(keepends=True)
    where = [i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))]
    if not where:
        raise MeshFormatError("template OBJ has no 'v' rows")
    out = rewrite_text_rows(lines, where, (1, 2, 3), pmap)
    return "".join(out).encode("utf-8", errors="surrogateescape")
