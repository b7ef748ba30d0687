"""STL, binary and ASCII: a triangle soup whose corners are rewritten in place."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError
from .rows import PositionMap, Written, rewrite_text_rows
from .sniff import trimesh_arrays

__all__ = ["RECORD", "is_binary", "read", "rewrite"]

#: One binary STL triangle record: normal, three corners, attribute byte count.
RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])


def is_binary(path: Path, raw: bytes) -> bool:
    """True for a binary STL (its size is fixed by its triangle count), False for ASCII.

    Raises:
        MeshFormatError: neither (wrong size for binary and no ``solid`` text header).
    """
    if len(raw) >= 84:
        (count,) = struct.unpack("<I", raw[80:84])
        if len(raw) == 84 + RECORD.itemsize * count:
            return True
    if not raw.lstrip().startswith(b"solid") or b"\0" in raw:
        size = 84 + 50 * struct.unpack("<I", raw[80:84])[0] if len(raw) >= 84 else None
        raise MeshFormatError(
            f"{path}: neither binary STL (header implies {size} bytes, file has {len(raw)}) "
            "nor ASCII STL (no 'solid' text header)"
        )
    return False


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (3f, 3), faces (f, 3))`` of an STL file (the soup, merged later)."""
    return trimesh_arrays(path, raw, text=not is_binary(path, raw))


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template's bytes with the moved corners replaced (float32 in binary files)."""
    if is_binary(template, raw):
        count = (len(raw) - 84) // RECORD.itemsize
        tri = np.frombuffer(raw, dtype=RECORD, count=count, offset=84).copy()
        flat = tri["v"].reshape(-1, 3)
        new, moved = pmap(flat.astype(np.float64))
        flat[moved] = new[moved].astype(np.float32)
        tri["v"] = flat.reshape(-1, 3, 3)
        return Written(raw[:84] + tri.tobytes())
    lines = raw.decode("ascii", errors="strict").splitlines(keepends=True)
    where = [i for i, ln in enumerate(lines) if ln.lstrip().startswith("vertex")]
    return Written("".join(rewrite_text_rows(lines, where, (1, 2, 3), pmap)).encode("ascii"))
