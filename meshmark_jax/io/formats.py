"""The one table from file suffix to reader and layout-keeping rewriter.

Adding a format: write a module with ``read(path, raw) -> (vertices, faces)`` and
``rewrite(raw, pmap, template, out) -> Written`` (and, if a template can be refused before the
work, ``check_template(template, raw, out, force)``), then add a row here; the loader, the
writer and ``scan``'s folder walk all take their suffix list from this table.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import gltf, obj, off, ply, stl
from .rows import PositionMap, Written

__all__ = ["FORMATS", "SUPPORTED_SUFFIXES", "Format", "format_of"]

#: Relative precision of coordinates as written: float32 binary data, or text that reads back
#: as the float64 that was written.
FLOAT32, FLOAT64 = 2.0**-20, 1e-12


class Format(NamedTuple):
    """One file format.

    Attributes:
        name: what error messages call it.
        read: ``(path, raw bytes) -> (vertices (m, 3), faces (f, 3))`` before merging.
        rewrite: ``(template bytes, PositionMap, template path, output path) -> Written``,
            keeping the template's layout.
        text: the format is text, parsed from decoded bytes.
        precision: relative tolerance of a written coordinate (a read-back check bound,
            times the largest absolute coordinate).
        check_template: ``(template, raw, output, force)``, raising before any work when the
            template cannot be rewritten; None when every readable template can.
        export_options: options for trimesh's exporter when writing a plain file.
    """

    name: str
    read: Callable[[Path, bytes], tuple[np.ndarray, np.ndarray]]
    rewrite: Callable[[bytes, PositionMap, Path, Path], Written]
    text: bool
    precision: float
    check_template: Callable[[Path, bytes, Path, bool], None] | None = None
    export_options: tuple[tuple[str, object], ...] = ()


FORMATS: dict[str, Format] = {
    ".obj": Format(
        "OBJ",
        obj.read,
        obj.rewrite,
        True,
        FLOAT64,
        export_options=(("digits", 17), ("include_normals", False)),
    ),
    ".ply": Format("PLY", ply.read, ply.rewrite, False, FLOAT32),
    ".off": Format("OFF", off.read, off.rewrite, True, FLOAT64, export_options=(("digits", 17),)),
    ".stl": Format("STL", stl.read, stl.rewrite, False, FLOAT32),
    ".glb": Format("GLB", gltf.read, gltf.rewrite, False, FLOAT32, gltf.check_template),
    ".gltf": Format(
        "glTF",
        gltf.read,
        gltf.rewrite,
        False,
        FLOAT32,
        gltf.check_template,
        (("embed_buffers", True),),
    ),
}

#: Suffixes the loader reads and the writer writes (lower case).
SUPPORTED_SUFFIXES: tuple[str, ...] = tuple(FORMATS)


def format_of(path: Path) -> Format | None:
    """The format a path's suffix names (case-insensitive), or None."""
    return FORMATS.get(Path(path).suffix.lower())
