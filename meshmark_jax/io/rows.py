"""The one row rewriter: new positions for a template file's vertex rows.

Every layout-keeping writer does the same thing: find the template's position rows, map each
to the new position of the unique vertex it was merged into (``PositionMap``), and replace only
the coordinates of the rows that moved. Text formats replace the coordinate tokens in place
(``rewrite_text_rows``), so spacing, line endings and the tokens after them stay as they were.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshFormatError, MeshGeometryError

__all__ = ["format_float", "PositionMap", "rewrite_text_rows", "Written"]

_TOKEN = re.compile(r"\S+")


class Written(NamedTuple):
    """What a rewriter produces: the output file's bytes and any files written beside it.

    Attributes:
        data: the bytes of the output file.
        companions: ``((path, bytes), ...)`` of new files it refers to (glTF ``.bin`` buffers).
    """

    data: bytes
    companions: tuple[tuple[Path, bytes], ...] = ()


class PositionMap:
    """Maps a template file's position rows to new positions via the original unique mesh.

    Args:
        original: ``(n, 3)`` unique positions as loaded from the template.
        new: ``(n, 3)`` the positions to write, row for row.
    """

    def __init__(self, original: np.ndarray, new: np.ndarray):
        from scipy.spatial import cKDTree

        if original.shape != new.shape:
            raise MeshGeometryError(
                f"original and new meshes differ in shape: {original.shape} vs {new.shape}"
            )
        self.original = original
        self.new = new
        self.tree = cKDTree(original)
        extent = np.ptp(original, axis=0).max() if original.size else 1.0
        self.tol = 1e-6 * max(float(extent), 1e-300)

    def __call__(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(new_rows (m, 3), moved (m,) bool)`` for ``rows (m, 3)``."""
        rows = np.asarray(rows, np.float64).reshape(-1, 3)
        dist, idx = self.tree.query(rows)
        matched = dist <= self.tol
        if rows.shape[0] and not matched.any():
            raise MeshFormatError("the template file does not match the original mesh")
        # Rows no face uses were dropped on loading; they keep their position.
        moved = matched & np.any(self.new[idx] != self.original[idx], axis=1)
        out = np.where(moved[:, None], self.new[idx], rows)
        return out, moved


def format_float(x: float) -> str:
    """Shortest text that reads back as the same float64."""
    return repr(float(x)) if abs(x) < 1e16 else f"{x:.17g}"


def rewrite_text_rows(
    lines: Sequence[str], where: Sequence[int], columns: Sequence[int], pmap: PositionMap
) -> list[str]:
    """Lines with new coordinates in the rows that moved; every other character kept.

    Args:
        lines: the template's lines (with their line endings).
        where: ``(m,)`` indices of the position rows in ``lines``.
        columns: the three token positions (0-based, whitespace-split) holding x, y, z.
        pmap: the position map.

    Returns:
        A new list of lines; a moved row has its three coordinate tokens replaced in place.
    """
    out = list(lines)
    if not len(where):
        return out
    rows = np.array([[float(lines[i].split()[c]) for c in columns] for i in where])
    new, moved = pmap(rows)
    for k in np.flatnonzero(moved):
        line = out[where[k]]
        spans = [m.span() for m in _TOKEN.finditer(line)]
        # Replace from the right so earlier spans stay valid.
        for c, value in sorted(zip(columns, new[k], strict=True), reverse=True):
            start, end = spans[c]
            line = line[:start] + format_float(value) + line[end:]
        out[where[k]] = line
    return out
