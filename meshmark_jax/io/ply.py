"""PLY, ascii and binary: header checks before parsing, vertex rows rewritten in place.

Triangle meshes (every face a ``list`` of three indices, as scanners and most exporters
write them) are read here with NumPy alone (``read_triangles``): one structured
``np.frombuffer`` per element for binary files, one text parse per element for ascii ones.
Anything else (polygon faces, list properties outside the faces, odd layouts) goes through
trimesh as before, so the fast path never decides a case that trimesh would read otherwise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import quiet, trimesh_arrays

__all__ = [
    "TYPES",
    "check_sizes",
    "fan_triangles",
    "parse_header",
    "read",
    "read_binary_polygons",
    "read_triangles",
    "rewrite",
]

#: Names of the face element's index list that trimesh reads as the faces.
INDEX_NAMES = ("vertex_indices", "vertex_index")

#: PLY scalar type names -> NumPy type codes (byte order added per file).
TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def parse_header(data: bytes):
    """``(format, elements, body_offset)``; each element is ``(name, count, properties)``
    and each property ``(name, numpy type code or None for a list)``."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshFormatError("template PLY has no valid header")
    nl = data.find(b"\n", end)
    body_start = nl + 1
    header = data[:body_start].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []
    for line in header:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                elements[-1][2].append((tok[4], None))
            else:
                elements[-1][2].append((tok[2], TYPES[tok[1]]))
    return fmt, elements, body_start


def check_sizes(path: Path, raw: bytes) -> None:
    """Reject a PLY whose header declares more data than the file holds.

    Catches truncated files with a clear message, and keeps a forged header
    (``element vertex 4000000000``) from making the parser allocate gigabytes.
    """
    if not raw.startswith(b"ply"):
        raise MeshFormatError(f"{path}: not a PLY file (no 'ply' magic)")
    try:
        fmt, elements, body = parse_header(raw)
    except (ValueError, KeyError, IndexError):
        raise MeshFormatError(f"{path}: PLY header is malformed") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFormatError(f"{path}: unknown PLY format {fmt!r}")
    if any(count < 0 for _, count, _ in elements):
        raise MeshFormatError(f"{path}: PLY header declares a negative element count")
    available = len(raw) - body
    if fmt == "ascii":
        needed = sum(count for _, count, _ in elements) * 2  # >= one value and a newline
        what = "lines"
    else:
        # A list property costs at least its count field; np.dtype sizes fixed ones.
        needed = 0
        for _, count, props in elements:
            row = sum(1 if t is None else np.dtype(t).itemsize for _, t in props)
            needed += count * row
        what = "bytes"
    if needed > available:
        raise MeshFormatError(
            f"{path}: PLY is truncated (header declares at least {needed} {what} of data, "
            f"file has {available})"
        )


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of a PLY file, after ``check_sizes``.

    Triangle meshes take ``read_triangles``; the rest is trimesh's. trimesh reads binary PLY
    only when every face has the same number of corners; a binary
    file mixing triangles, quads and n-gons (as MeshLab writes them) is read by
    ``read_binary_polygons`` instead.
    """
    check_sizes(path, raw)
    fast = read_triangles(raw)
    if fast is not None:
        return fast
    try:
        return trimesh_arrays(path, raw, text=False)
    except ValueError as exc:
        if "unexpected length" not in str(exc) or raw[:200].find(b"format ascii") >= 0:
            raise
    with quiet():
        return read_binary_polygons(raw)


def _triangle_layout(elements) -> tuple[int, int] | None:
    """``(vertex element index, face element index)`` when the fast path can read the file.

    It can when there is a non-empty ``vertex`` element with scalar ``x, y, z``, a non-empty
    ``face`` element whose one list property holds the indices, and no other list property
    up to the later of the two. None otherwise.
    """
    names = [e[0] for e in elements]
    if "vertex" not in names or "face" not in names:
        return None
    vi, fi = names.index("vertex"), names.index("face")
    vprops = dict(elements[vi][2])
    if elements[vi][1] == 0 or any(vprops.get(c) is None for c in "xyz"):
        return None
    fprops = elements[fi][2]
    lists = [p for p, t in fprops if t is None]
    if elements[fi][1] == 0 or len(lists) != 1:
        return None
    if len(fprops) > 1 and lists[0] not in INDEX_NAMES:
        return None
    if any(
        t is None for k, e in enumerate(elements[: max(vi, fi) + 1]) if k != fi for _, t in e[2]
    ):
        return None
    return vi, fi


def read_triangles(raw: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices (m, 3) float64, faces (f, 3) int64)`` of a triangle-mesh PLY, or None.

    NumPy alone, no trimesh: the arrays trimesh gives for such a file (coordinates in their
    declared type, then float64; indices in theirs, then int64). None when the fast path
    does not read the file (``_triangle_layout``; a face with other than three corners;
    ascii rows that are not one row of numbers a line): the caller then asks trimesh.
    """
    try:
        fmt, elements, body = parse_header(raw)
        layout = _triangle_layout(elements)
        types = _list_types(raw, "face") if layout is not None else None
    except (ValueError, KeyError, IndexError, MeshFormatError):
        return None
    if layout is None:
        return None
    if fmt == "ascii":
        rows = _ascii_rows(raw[body:], elements, layout)
        if rows is None:
            return None
        (vertices, vprops), (faces, fprops) = rows
        cols = [p for p, _ in vprops]
        at = next(j for j, (_, t) in enumerate(fprops) if t is None)
        if not np.all(faces[:, at] == 3):
            return None
        return (
            np.stack(
                [vertices[:, cols.index(c)].astype(dict(vprops)[c]) for c in "xyz"], axis=1
            ).astype(np.float64),
            faces[:, at + 1 : at + 4].astype(types[1]).astype(np.int64),
        )
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        return None
    order = "<" if fmt == "binary_little_endian" else ">"
    vi, fi = layout
    offset, out = body, {}
    for k, (_, count, props) in enumerate(elements[: max(vi, fi) + 1]):
        triangle = [("n", order + types[0]), ("i", order + types[1], (3,))]
        dtype = np.dtype([(p, order + t if t is not None else triangle) for p, t in props])
        if offset + count * dtype.itemsize > len(raw):
            return None
        block = np.frombuffer(raw, dtype, count, offset)
        offset += count * dtype.itemsize
        if k == vi:
            out["v"] = np.stack([block[c].astype(np.float64) for c in "xyz"], axis=1)
        elif k == fi:
            (name,) = (p for p, t in props if t is None)
            # Rows have the triangle layout up to the first that is not a triangle, whose
            # count is then read at its true offset: so "every count is 3" is exact.
            if not np.all(block[name]["n"] == 3):
                return None
            out["f"] = block[name]["i"].astype(np.int64)
    return out["v"], out["f"]


def _ascii_rows(body: bytes, elements, layout) -> tuple | None:
    """The vertex and face rows of an ascii body as ``((values, props), (values, props))``.

    One element row a line, as trimesh reads them; a vertex row has one number per
    property, a face row its scalars and a list of (count, three indices). None when a line
    does not hold that many numbers.
    """
    lines = body.splitlines()
    row, got = 0, {}
    for k, (_, count, props) in enumerate(elements[: max(layout) + 1]):
        chunk = lines[row : row + count]
        row += count
        if k not in layout:
            continue
        width = len(props) + (3 if k == layout[1] else 0)
        tokens = [line.split() for line in chunk]
        if len(tokens) != count or any(len(t) != width for t in tokens):
            return None
        try:
            values = np.array([x for t in tokens for x in t], dtype=np.float64)
        except ValueError:
            return None
        got[k] = (values.reshape(count, width), props)
    return got[layout[0]], got[layout[1]]


def _list_types(raw: bytes, element: str) -> tuple[str, str]:
    """``(count type, index type)`` of the list property of ``element`` in the header."""
    current = None
    for line in raw[: raw.find(b"end_header")].decode("ascii", "replace").splitlines():
        tok = line.split()
        if tok[:1] == ["element"]:
            current = tok[1]
        elif current == element and tok[:2] == ["property", "list"]:
            return TYPES[tok[2]], TYPES[tok[3]]
    raise MeshFormatError(f"PLY element {element} has no list property")


def _polygon_rows(raw: bytes, offset: int, count: int, props, types, order) -> tuple:
    """Scan ``count`` face rows from ``offset``: ``(list of index arrays, end offset)``."""
    k = next(i for i, (_, t) in enumerate(props) if t is None)
    if any(t is None for _, t in props[k + 1 :]):
        raise MeshFormatError("binary PLY face element with more than one list property")
    before = sum(np.dtype(t).itemsize for _, t in props[:k])
    after = sum(np.dtype(t).itemsize for _, t in props[k + 1 :])
    count_type, index_type = np.dtype(order + types[0]), np.dtype(order + types[1])
    polygons = []
    for _ in range(count):
        offset += before
        (n,) = np.frombuffer(raw, count_type, 1, offset)
        offset += count_type.itemsize
        polygons.append(np.frombuffer(raw, index_type, int(n), offset))
        offset += int(n) * index_type.itemsize + after
    return polygons, offset


def fan_triangles(polygons: list[np.ndarray]) -> np.ndarray:
    """``(t, 3)`` triangles fanned from each polygon's first corner."""
    tris = [
        np.stack([np.full(len(p) - 2, p[0]), p[1:-1], p[2:]], axis=1)
        for p in polygons
        if len(p) >= 3
    ]
    return np.concatenate(tris).astype(np.int64) if tris else np.zeros((0, 3), np.int64)


def read_binary_polygons(raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of a binary PLY with faces of mixed sizes."""
    fmt, elements, offset = parse_header(raw)
    order = "<" if fmt == "binary_little_endian" else ">"
    vertices, faces = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    for name, count, props in elements:
        if all(t is not None for _, t in props):
            dtype = np.dtype([(p, order + t) for p, t in props])
            if name == "vertex":
                block = np.frombuffer(raw, dtype, count, offset)
                vertices = np.stack([block[c].astype(np.float64) for c in "xyz"], axis=1)
            offset += count * dtype.itemsize
        elif name == "face":
            polygons, offset = _polygon_rows(
                raw, offset, count, props, _list_types(raw, name), order
            )
            faces = fan_triangles(polygons)
        else:
            raise MeshFormatError(f"binary PLY element {name!r} with a list property")
    return vertices, faces


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template's bytes with the moved vertex rows' x, y, z replaced in their own type."""
    fmt, elements, body = parse_header(raw)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise MeshFormatError("template PLY has no vertex element")
    vi = names.index("vertex")
    _, n, props = elements[vi]
    pnames = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(pnames):
        raise MeshFormatError("template PLY vertex element lacks x, y, z")
    if fmt == "ascii":
        lines = raw[body:].decode("ascii").splitlines(keepends=True)
        skip = sum(e[1] for e in elements[:vi])
        cols = [pnames.index(c) for c in "xyz"]
        out = rewrite_text_rows(lines, range(skip, skip + n), cols, pmap)
        return Written(raw[:body] + "".join(out).encode("ascii"))
    if any(t is None for e in elements[: vi + 1] for _, t in e[2]):
        raise MeshFormatError("binary PLY with list properties before or in the vertex element")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body + sum(
        e[1] * np.dtype([(p, order + t) for p, t in e[2]]).itemsize for e in elements[:vi]
    )
    dtype = np.dtype([(p, order + t) for p, t in props])
    size = n * dtype.itemsize
    if len(raw) < offset + size:
        raise MeshFormatError("template PLY is truncated")
    block = np.frombuffer(raw, dtype=dtype, count=n, offset=offset).copy()
    rows = np.stack([block[c].astype(np.float64) for c in "xyz"], axis=1)
    new, moved = pmap(rows)
    for j, c in enumerate("xyz"):
        block[c][moved] = new[moved, j].astype(block[c].dtype)
    return Written(raw[:offset] + block.tobytes() + raw[offset + size :])
