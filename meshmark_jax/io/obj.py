"""Wavefront OBJ: read through trimesh, rewrite the ``v`` rows' coordinates in place.

Relative (negative) indices count back from the last ``v``, ``vt`` or ``vn`` row *seen so far*
(the format's rule), so ``v v v f -3 -2 -1`` repeated names a new triangle each time.
trimesh 4.x/5.x resolves them against the end of the whole file instead, which reads such a
file as three vertices; ``resolve_relative_indices`` rewrites them to absolute indices before
trimesh parses the text. Everything else (colours after ``x y z``, ``w``, groups, materials,
``vt``/``vn``) is left to trimesh on reading and kept byte for byte on writing.

A file's objects (``read_objects``) are its ``o`` objects, or, in a file with fewer than two,
its ``g`` groups: ``meshmark_jax.parts`` marks and tests each in its own frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import number_table, text_bytes, trimesh_arrays

__all__ = ["read", "read_objects", "read_plain", "resolve_relative_indices", "rewrite"]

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
    """``(vertices (m, 3), faces (f, 3))`` of an OBJ file's bytes.

    Tabs separate a row's tokens as spaces do (the format says "white space"); trimesh and the
    NumPy reader split on spaces, so they read the file with its tabs made spaces.
    """
    if b"\t" in raw:
        raw = raw.replace(b"\t", b" ")
    if _RELATIVE.search(raw):
        raw = resolve_relative_indices(text_bytes(path, raw).decode("utf-8")).encode("utf-8")
    fast = read_plain(raw)
    return fast if fast is not None else trimesh_arrays(path, raw, text=True)


#: Rows the NumPy reader passes over (they name objects, groups, smoothing and materials).
_NAMING = frozenset((b"o", b"g", b"s", b"usemtl", b"mtllib"))


def read_plain(raw: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """NumPy reading of the plainest OBJ: ``v x y z`` rows (or ``x y z r g b``, one width for
    all), triangles ``f i j k`` of absolute indices, and only comments, blank rows and
    ``o``/``g``/``s``/``usemtl``/``mtllib`` besides. None for anything else (``vt``, ``vn``,
    ``a/b/c`` corners, polygons, ``w``, lines, relative or out-of-range indices), which
    trimesh reads. Like trimesh, it keeps only the vertices that faces use, in file order
    (``tests/test_io_obj.py`` compares the two). Spares the CLI the import of trimesh and
    SciPy's spatial modules (about 1 s).
    """
    if b"\0" in raw:
        return None
    rows: dict[bytes, list[bytes]] = {b"v": [], b"f": []}
    for line in raw.split(b"\n"):
        head, _, rest = line.strip().partition(b" ")
        if head in rows:
            rows[head].append(rest)
        elif head and not head.startswith(b"#") and head not in _NAMING:
            return None
    if not rows[b"v"] or not rows[b"f"]:
        return None
    table = number_table(rows[b"v"], np.float64)
    faces = number_table(rows[b"f"], np.int64)
    if table is None or faces is None or table.shape[1] not in (3, 6) or faces.shape[1] != 3:
        return None
    if faces.min() < 1 or faces.max() > table.shape[0]:
        return None
    used = np.unique(faces)  # 1-based, ascending: the file order of the used rows
    return np.ascontiguousarray(table[used - 1, :3]), np.searchsorted(used, faces)


#: An ``o`` or ``g`` row (a file with fewer than two has one object and is not parsed again).
_OBJECT_ROW = re.compile(rb"^[ \t]*[og][ \t]", re.MULTILINE)


def read_objects(path: Path, raw: bytes) -> list[tuple[str, np.ndarray]]:
    """The file's objects: ``[(name, positions (m, 3) float64)]`` of the ``v`` rows each
    object's faces use, per ``o`` object when two or more hold faces, else per ``g`` group
    (the whole ``g`` line names it). Faces before the first ``o`` (``g``) make an object
    ``(none)``. Empty when the file has fewer than two objects of either kind.
    """
    if len(_OBJECT_ROW.findall(raw, 0)) < 2:
        return []
    text = text_bytes(path, raw).decode("utf-8").replace("\t", " ")
    if _RELATIVE.search(text.encode("utf-8")):
        text = resolve_relative_indices(text)
    coords: list[list[str]] = []
    used: dict[str, dict[str, list[int]]] = {"o": {}, "g": {}}
    current = {"o": "(none)", "g": "(none)"}
    for line in text.splitlines():
        head, _, rest = line.strip().partition(" ")
        if head == "v":
            coords.append(rest.split()[:3])
        elif head in current:
            current[head] = " ".join(rest.split()) or "(none)"
        elif head == "f":
            corners = [int(token.split("/")[0]) - 1 for token in rest.split()]
            for kind, name in current.items():
                used[kind].setdefault(name, []).extend(corners)
    kind = "o" if len(used["o"]) >= 2 else "g"
    if len(used[kind]) < 2:
        return []
    positions = np.array(coords, np.float64).reshape(-1, 3)
    out = []
    for name, corners in used[kind].items():
        rows = np.unique(np.asarray(corners, np.int64))
        out.append((name, positions[rows[(rows >= 0) & (rows < positions.shape[0])]]))
    return out


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template's bytes with the moved ``v`` rows' x, y, z replaced."""
    lines = raw.decode("utf-8", errors="surrogateescape").splitlines(keepends=True)
    where = [i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))]
    if not where:
        raise MeshFormatError("template OBJ has no 'v' rows")
    out = rewrite_text_rows(lines, where, (1, 2, 3), pmap)
    return Written("".join(out).encode("utf-8", errors="surrogateescape"))
