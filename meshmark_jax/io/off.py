"""Object File Format (OFF): read through trimesh, rewrite the vertex rows in place."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import trimesh_arrays

__all__ = ["read", "rewrite", "vertex_rows"]

_COMMENT = re.compile(rb"^[ \t]*#[^\n]*\n?", re.MULTILINE)


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of an OFF file's bytes.

    Comment lines (``#``) may stand anywhere; trimesh reads them only before the counts, so
    they are dropped before parsing (the writer keeps them).
    """
    if _COMMENT.search(raw):
        raw = _COMMENT.sub(b"", raw)
    return trimesh_arrays(path, raw, text=True)


def vertex_rows(lines: list[str]) -> list[int]:
    """Indices of the vertex rows of an OFF file's lines (comments and blanks skipped)."""
    content = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not content:
        raise MeshFormatError("template OFF is empty")
    head = lines[content[0]].split()
    if not head[0].upper().endswith("OFF"):
        raise MeshFormatError("template OFF has no OFF header")
    if len(head) >= 4:
        counts, first = head[1:4], 1
    else:
        counts, first = lines[content[1]].split(), 2
    n = int(counts[0])
    return content[first : first + n]


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template's bytes with the moved vertex rows' x, y, z replaced."""
    lines = raw.decode("utf-8", errors="surrogateescape").splitlines(keepends=True)
    out = rewrite_text_rows(lines, vertex_rows(lines), (0, 1, 2), pmap)
    return Written("".join(out).encode("utf-8", errors="surrogateescape"))
