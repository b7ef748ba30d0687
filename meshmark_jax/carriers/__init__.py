"""Carriers: ways of turning an analysed mesh and a key into labelled units.

The default scheme's carrier (polar-angle intervals of one global frame) lives in ``keys`` and
``statistics``. This package holds the others; for now one, experimental and asked for by name
only (``mm.embed`` / ``mm.detect`` do not use it):

* ``surface``: (theta, phi) cells of a frame with a smooth radial bump each, read back from
  seeded surface samples, so that re-meshing, re-scanning and SDF extraction keep the mark
  (``embed_surface``, ``detect_surface``, ``detect_surface_many``, ``score_surface``;
  settings ``SurfaceCells``);
* ``combined``: ``detect_either``, the default detector and the surface carrier's for one key,
  their p-values joined by a weighted Bonferroni rule (exact whatever their dependence).
"""

from __future__ import annotations

from .combined import EitherDetection, combine_p_values, detect_either
from .surface import (
    FRAMES_TESTED,
    SurfaceDetection,
    SurfaceDetectionBatch,
    analyse_surface,
    detect_surface,
    detect_surface_many,
    embed_surface,
    score_surface,
    surface_displacement,
)
from .surface_cells import SURFACE_LABEL_DOMAIN, CellGrid, SurfaceCells, cell_grid, surface_labels
from .surface_stats import SurfaceEvidence, SurfaceFrame, surface_frame

__all__ = [
    "FRAMES_TESTED",
    "SURFACE_LABEL_DOMAIN",
    "CellGrid",
    "EitherDetection",
    "SurfaceCells",
    "SurfaceDetection",
    "SurfaceDetectionBatch",
    "SurfaceEvidence",
    "SurfaceFrame",
    "analyse_surface",
    "cell_grid",
    "combine_p_values",
    "detect_either",
    "detect_surface",
    "detect_surface_many",
    "embed_surface",
    "score_surface",
    "surface_displacement",
    "surface_frame",
    "surface_labels",
]
