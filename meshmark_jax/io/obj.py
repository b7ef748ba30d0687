"""Wavefront OBJ: read through trimesh, rewrite the ``v`` rows' coordinates in place.

Relative (negative) indices count back from the last ``v``, ``vt`` or ``vn`` row *seen so far*
(the format's rule), so ``v v v f -3 -2 -1`` repeated names a new triangle each time.
trimesh 4.x/5.x resolves them against the end of the whole file instead, which reads such a
file as three vertices; ``resolve_relative_indices`` rewrites them to absolute indices before
trimesh parses the text. Everything else (colours after ``x y z``, ``w``, groups, materials,
``vt``/``vn``) is left to trimesh on reading and kept byte for byte on writing.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import text_bytes, trimesh_arrays

__all__ = ["read", "resolve_relative_indices", "rewrite"]

# A face or line element holding a negative index anywhere (checked before the slow path).
_RELATIVE = re.compile(rb"^[ \t]*[fl][ \t][^\n]*-\d", re.MULTILINE)
_KINDS = {"v": 0, "vt": 1, "vn": 2}


def _absolute(token: str, seen: list[int], line_no: int) -> str:
    parts = token.split("/")
    for slot, part in enumerate(parts[:3]):
        if part.startswith("-"):
            index = seen[slot] + int(part) + 1
            if index < 1:
                raise MeshFormatError(
                    f"line {line_no}: relative index {part} reaches before the first row"
                )
            parts[slot] = str(index)
    return "/".join(parts)


def resolve_relative_indices(text: str) -> str:
    """``text`` with every negative ``f``/``l`` index made absolute (1-based).

    Args:
        text: the OBJ file's text.

    Returns:
        The same text, lines with relative indices rewritten, every other line unchanged.

    Raises:
        MeshFormatError: a relative index points before the first row of its kind.
    """
    lines = text.splitlines(keepends=True)
    seen = [0, 0, 0]  # v, vt, vn rows so far
    for i, line in enumerate(lines):
        head, _, rest = line.lstrip().partition(" ")
        kind = _KINDS.get(head)
        if kind is not None:
            seen[kind] += 1
        elif head in ("f", "l") and "-" in rest:
            ending = line[len(line.rstrip("\r\n")) :]
            tokens = [_absolute(t, seen, i + 1) for t in line.split()[1:]]
            lines[i] = head + " " + " ".join(tokens) + ending
    return "".join(lines)


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of an OBJ file's bytes."""
    if _RELATIVE.search(raw):
        raw = resolve_relative_indices(text_bytes(path, raw).decode("utf-8")).encode("utf-8")
    return trimesh_arrays(path, raw, text=True)


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template's bytes with the moved ``v`` rows' x, y, z replaced."""
    lines = raw.decode("utf-8", errors="surrogateescape").splitlines(keepends=True)
    where = [i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))]
    if not where:
        raise MeshFormatError("template OBJ has no 'v' rows")
    out = rewrite_text_rows(lines, where, (1, 2, 3), pmap)
    return Written("".join(out).encode("utf-8", errors="surrogateescape"))
