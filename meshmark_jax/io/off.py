"""Object File Format (OFF): read through trimesh, rewrite the vertex rows in place."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import number_table, trimesh_arrays

__all__ = ["check_counts", "read", "read_triangles", "rewrite", "vertex_rows"]

_COMMENT = re.compile(rb"^[ \t]*#[^\n]*\n?", re.MULTILINE)


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of an OFF file's bytes.

    Comment lines (``#``) may stand anywhere; trimesh reads them only before the counts, so
    they are dropped before parsing (the writer keeps them).
    """
    if _COMMENT.search(raw):
        raw = _COMMENT.sub(b"", raw)
    fast = read_triangles(raw)
    if fast is not None:
        return fast
    check_counts(path, raw)
    try:
        return trimesh_arrays(path, raw, text=True)
    except ValueError as exc:  # NumPy's words for ragged rows: say it in the format's terms
        if "inhomogeneous" not in str(exc):
            raise
        raise MeshFormatError(
            f"{path}: rows of unequal length where the OFF header's counts put vertex rows "
            "(x y z ...) or face rows (n i_1 ... i_n)"
        ) from None


def check_counts(path: Path, raw: bytes) -> None:
    """Raise if the header's counts need more values than an OFF file's bytes hold.

    Every vertex row holds at least x y z and every face row at least ``3 i j k``, so
    ``n`` vertices and ``f`` faces need ``3 n + 4 f`` values after the counts; fewer means
    the file was cut short (a partial download or copy). Other header variants (``nOFF``,
    unparsable counts) are left to the reader.

    Raises:
        MeshFormatError: the file is truncated.
    """
    lines = [ln.split() for ln in raw.split(b"\n")]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0][0].upper().endswith(b"OFF") or lines[0][0].startswith(b"n"):
        return
    if len(lines[0]) >= 4:
        counts, rest = lines[0][1:], lines[1:]
    elif len(lines) >= 2:
        counts, rest = lines[1], lines[2:]
    else:
        return
    try:
        n, f = int(counts[0]), int(counts[1])
    except (ValueError, IndexError):
        return
    body = sum(len(ln) for ln in rest) + max(len(counts) - 3, 0)
    need = 3 * n + 4 * f
    if body < need:
        raise MeshFormatError(
            f"{path}: truncated OFF file: its header promises {n} vertices and {f} faces "
            f"(at least {need} values), the file holds {body}"
        )


def read_triangles(raw: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """NumPy reading of the common OFF (comments removed): an ``OFF`` header, the counts,
    vertex rows of one width (x y z, then colours or other values, ignored) and triangle rows
    ``3 i j k`` of one width, nothing after them. None for anything else (polygons, ``COFF``
    or other header variants, ragged rows, NUL bytes), which trimesh reads; on the files this
    reads, the result is trimesh's (``tests/test_io_formats.py``). It spares the CLI the
    import of trimesh and SciPy's spatial modules (about 1 s).
    """
    if b"\0" in raw:
        return None
    lines = [ln for ln in (x.strip() for x in raw.split(b"\n")) if ln]
    if not lines:
        return None
    head = lines[0].split()
    if head[0] != b"OFF":
        return None
    counts, first = (head[1:4], 1) if len(head) >= 4 else (lines[1].split()[:3], 2)
    try:
        n, f = int(counts[0]), int(counts[1])
        if n <= 0 or f <= 0 or len(lines) != first + n + f:
            return None
        vertices = number_table(lines[first : first + n], np.float64)
        faces = number_table(lines[first + n :], np.int64)
    except (ValueError, IndexError):
        return None
    if vertices is None or faces is None or vertices.shape[1] < 3 or faces.shape[1] < 4:
        return None
    if np.any(faces[:, 0] != 3):
        return None
    return np.ascontiguousarray(vertices[:, :3]), np.ascontiguousarray(faces[:, 1:4])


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
