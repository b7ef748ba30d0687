"""The whitened surface evidence of one candidate surface, in two stages (session 13; issue
21, benchmarks/RESULTS-stretch.md, "Session 13").

``surface_affine.affine_candidates`` reads each candidate surface whitened by its own volume
moments and closed by the whitening's cone caps (``surface_affine.closed_whitened``), as
``surface_stats.surface_evidence`` reads a mesh. The detector of the whitened pair
(``pair_affine.detect_pair_affine``) decides which surface parts to test by the plain
candidate's whitened gap ``(l1 - l2) / l1``, which needs the whitened frame only; the
regression (the larger part of the time) is needed only where the whitened part is tested.
So the work is split:

1. ``whitened_surface``: the closed whitened mesh in the box-normalised coordinates
   (``surface_stats.unit_mesh``'s), its face table and the eigen decomposition its axes come
   from (``_normalised_frame``'s first half, ``_table_eigen``: the solid's fourth moments
   since session 13's lead change, ``solid_axes``); ``gap`` is then known;
2. ``WhitenedSurface.evidence``: the axes signed by their third moments (its second half,
   ``_signed_frame``), the samples (``unit_geometry``), the face table let go before the
   regression (``geometry_evidence``), as ``surface_search`` does since session 12.

The two stages compute what ``surface_evidence(closed_whitened(part)[0], settings)`` computes,
the same operations in the same order (bit for bit; ``tests/test_surface_affine.py``).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import MeshGeometryError
from ..core.frame import Normalisation
from ..core.mesh import Mesh
from ..detection.affine import closed_whitening, whiten
from .solid_axes import fourth_moment_axes
from .surface_cells import SurfaceCells, cell_grid
from .surface_quadrature import face_table
from .surface_stats import (
    SurfaceEvidence,
    SurfaceFrame,
    _signed_frame,
    _table_eigen,
    geometry_evidence,
    unit_geometry,
)

__all__ = ["WHITENED_AXES", "WhitenedSurface", "no_evidence", "whitened_surface"]

#: The whitened carrier's axes where ``SurfaceCells.axes`` is None: the closed solid's fourth
#: moments (``solid_axes``, session 13); sessions 11-12 used ``"surface"``, the whitened
#: surface's covariance, whose u2 and u3 turn by 2.5 degrees under 8-bit quantisation on the
#: horse (benchmarks/RESULTS-stretch.md, session 13).
WHITENED_AXES = "volume"


def _unit(vertices: np.ndarray) -> tuple[np.ndarray, Normalisation]:
    """``surface_stats.unit_mesh``'s positions and ``Normalisation`` (``frame.normalise``'s
    offset and scale, without its float32 copy, which the evidence does not read)."""
    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    offset, scale = 0.5 * (lo + hi), float(np.max(hi - lo))
    if not np.isfinite(scale) or scale <= 0.0 or scale < 1e-300:
        raise MeshGeometryError("all vertices coincide: the mesh has no extent")
    return (v - offset) / scale, Normalisation(offset, scale)


class WhitenedSurface:
    """One candidate's closed whitened surface up to its frame (module docstring, stage 1).

    Attributes:
        gap: ``(l1 - l2) / l1`` of the tensor the whitened frame's axes come from
            (``axes``: ``SurfaceCells.axes``; None: ``WHITENED_AXES``, the solid's fourth
            moments; ``whitened_gaps``' first; the eigenvalues scaled as
            ``SurfaceEvidence.frame`` holds them).
    """

    def __init__(self, white: Mesh, axes: str | None = None):
        self.unit, self.norm = _unit(white.vertices)
        self.faces = np.asarray(white.faces, np.int64)
        self.table, self._eigen, self._volume = None, None, None
        if (axes or WHITENED_AXES) == "volume":  # the gap needs no face table
            self._volume = fourth_moment_axes(self.unit, self.faces)
            l1, l2, _ = self._volume[0] * self.norm.scale**2  # as ``_to_mesh_units`` scales
        else:  # the frame's signs wait for ``evidence``
            self.table = face_table(self.unit, self.faces)
            self._eigen = _table_eigen(self.table)
            l1, l2, _ = self._eigen[2] * self.norm.scale**2  # ``_to_mesh_units``' eigenvalues
        self.gap = float((l1 - l2) / l1)

    def evidence(self, settings: SurfaceCells) -> SurfaceEvidence:
        """The ``SurfaceEvidence`` (stage 2); the face table is let go, so call it once."""
        table = face_table(self.unit, self.faces) if self.table is None else self.table
        self.table = None
        if self._eigen is None:  # ``_table_eigen(table, unit, faces, "volume")``'s values
            self._eigen = (*_table_eigen(table)[:2], *self._volume)
        frame = _signed_frame(self.unit, self.faces, *self._eigen)
        geometry = unit_geometry(self.unit, self.faces, settings, table, frame)
        del table  # the face table's memory is not held through the regression
        return geometry_evidence(geometry, frame, self.norm, settings)


def whitened_surface(
    part: Mesh, close_holes: bool = True, axes: str | None = None
) -> WhitenedSurface | None:
    """Stage 1 of ``part`` (module docstring); None where it cannot be whitened (a sheet, a
    flat part: ``affine.affine_frame``'s refusal, decided by the mesh alone). ``axes``: as
    ``WhitenedSurface``'s."""
    try:
        white = closed_whitening(part)[0] if close_holes else whiten(part)[0]
    except MeshGeometryError:
        return None
    return WhitenedSurface(white, axes)


def no_evidence(settings: SurfaceCells) -> SurfaceEvidence:
    """The evidence of a surface that cannot be whitened: none (z 0, p 1), eigenvalues 1
    (gap 0)."""
    m = cell_grid(settings).n_cells
    frames = 4 if settings.mirrors else 2
    frame = SurfaceFrame(np.zeros(3), np.eye(3), np.zeros(2), np.ones(3))
    return SurfaceEvidence(np.zeros((frames, m)), np.zeros((frames, m), bool), frame)
