"""The one table from file suffix to reader and layout-keeping rewriter.

Adding a format: write a module with ``read(path, raw) -> (vertices, faces)`` and
``rewrite(raw, pmap, template) -> bytes`` and add a row here; the loader, the writer and
``scan``'s folder walk all take their suffix list from this table.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import gltf, obj, off, ply, stl
from .rows import PositionMap


class Format(NamedTuple):
    """One file format.

    Attributes:
        name: what error messages call it.
        read: ``(path, raw bytes) -> (vertices (m, 3), faces (f, 3))`` before merging.
        rewrite: ``(template bytes, PositionMap, template path) -> bytes`` keeping the layout.
        text: the format is text, parsed from decoded bytes.
    """

    name: str
    read: Callable[[Path, bytes], tuple[np.ndarray, np.ndarray]]
    rewrite: Callable[[bytes, PositionMap, Path], bytes]
    text: bool


FORMATS: dict[str, Format] = {
    ".obj": Format("OBJ", obj.read, obj.rewrite, True),
    ".ply": Format("PLY", ply.read, ply.rewrite, False),
    ".off": Format("OFF", off.read, off.rewrite, True),
    ".stl": Format("STL", stl.read, stl.rewrite, False),
    ".glb": Format("GLB", gltf.read, gltf.rewrite, False),
    ".gltf": Format("glTF", gltf.read, gltf.rewrite, False),
}

#: Suffixes the loader reads and the writer writes (lower case).
SUPPORTED_SUFFIXES: tuple[str, ...] = tuple(FORMATS)


def format_of(path: Path) -> Format | None:
    """The format a path's suffix names (case-insensitive), or None."""
    return FORMATS.get(Path(path).suffix.lower())
