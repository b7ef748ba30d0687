"""Mesh files: reading (sniffing, parsing, validation) and layout-keeping writing.

The analysis works on *unique positions*: OBJ files with UVs split a vertex along texture seams
and STL files are triangle soups, so rows that share a position are merged (first occurrence
keeps its place) before the neighbourhood graph is built. Writing goes the other way: a
watermarked mesh is written by rewriting the coordinates of the input file's own vertex rows
(``save_mesh(..., template=path)``), so every row, face, UV, normal, colour and comment stays
where it was and only positions move. Writes are atomic (temporary file + rename) and never
touch the input.

One module per format (``obj``, ``ply``, ``off``, ``stl``, ``gltf``), each with its reader and
row rewriter; ``formats.FORMATS`` is the one table from suffix to both.
"""

from .formats import FORMATS, SUPPORTED_SUFFIXES, Format, format_of
from .read import bundled_mesh_path, load_mesh
from .write import (
    atomic_write_bytes,
    check_output_path,
    is_conversion,
    save_mesh,
    write_verified,
)

__all__ = [
    "FORMATS",
    "Format",
    "SUPPORTED_SUFFIXES",
    "atomic_write_bytes",
    "bundled_mesh_path",
    "check_output_path",
    "format_of",
    "is_conversion",
    "load_mesh",
    "save_mesh",
    "write_verified",
]
