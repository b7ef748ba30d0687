"""PLY, ascii and binary: header checks before parsing, vertex rows rewritten in place."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import quiet, trimesh_arrays

__all__ = [
    "TYPES",
    "check_sizes",
    "fan_triangles",
    "parse_header",
    "read",
    "read_binary_polygons",
    "rewrite",
]

#: PLY scalar type names -> NumPy type codes (byte order added per file).
TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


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

    trimesh reads binary PLY only when every face has the same number of corners; a binary
    file mixing triangles, quads and n-gons (as MeshLab writes them) is read by
    ``read_binary_polygons`` instead.
    """
    check_sizes(path, raw)
    try:
        return trimesh_arrays(path, raw, text=False)
    except ValueError as exc:
        if "unexpected length" not in str(exc) or raw[:200].find(b"format ascii") >= 0:
            raise
    with quiet():
        return read_binary_polygons(raw)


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
