"""Carriers: ways of turning an analysed mesh and a key into labelled units.

The paper's carrier (polar-angle intervals of one global frame) is
``core.carrier.INTERVALS``. This package holds the others and, in ``default``, the default
mark of 0.5.0 (``mm.embed``, ``mm.detect``, ``mm.detect_many``): the interval mark and the
surface mark below where the mesh takes it (in the whitened frame where the mesh's whitened
gap allows: ``pair_affine_embed``, ``pair_affine``; 0.4.0's plain pair by name,
``carriers="pair-0.4"``), both tested, combined exactly:

* ``surface``: (theta, phi) cells of a frame with a smooth radial bump each, read back from
  a quadrature of the surface (``surface_quadrature``), so that re-meshing, re-scanning and
  SDF extraction keep the mark
  (``embed_surface``, ``detect_surface``, ``detect_surface_many``, ``score_surface``;
  settings ``SurfaceCells``);

* ``local`` (``local_units``; experimental, by name): units cut from a local shape value (a
  difference of two Gaussian averages of nearby positions at a radius the surface sets), so
  that a crop thins every unit instead of moving one global frame; ``embed_local``,
  ``detect_local``, ``detect_with_local`` (imported from ``meshmark_jax.carriers.local``;
  benchmarks/RESULTS-crop-local.md); with ``LocalUnits(depth=...)`` the residual is taken
  about centres set by the surface (``local_centre``); with ``LocalUnits(smooth=...)`` it is
  the height above the surface's own smoothing, which simplification keeps (``local_smooth``);

* ``surface_affine`` (experimental, by name): the surface mark written and read on the
  volume-whitened mesh, so that a stretch or a shear is undone before the cells are read
  (``embed_surface_affine``, ``detect_surface_affine``, ``detect_surface_affine_many``;
  benchmarks/RESULTS-stretch.md, session 11); since session 12 the embedder evens out the
  cells' contributions by per-cell gains (``surface_gain``), so that the whitened mark reads
  as high as the plain one unattacked;

* ``pair_affine_embed`` / ``pair_affine`` (the default since 0.5.0): the pair with the
  whitened surface mark where the mesh's whitened eigen gap allows and the plain one where
  not (``choose_pair_affine``, ``embed_pair_affine``), and its detector, whose parts are
  chosen from the suspect's gap alone (``detect_pair_affine``, ``detect_pair_affine_many``;
  RESULTS-stretch.md, session 12); since session 13 the whitened frame's axes come from the
  closed solid's fourth moments (``solid_axes``, ``SurfaceCells.axes``), its evidence is read
  in two stages so that the gap is known before the regression (``affine_evidence``), and a
  suspect with other geometry beside the model is tested for both surface variants;

* ``triple_embed`` / ``triple`` (experimental, by name; session 13): the local mark beside
  the interval and surface marks on one MRMS ladder, or in place of the interval mark, and
  their weighted-Bonferroni detector (``choose_triple``, ``detect_triple``; interleaved local
  units, ``local_interleave``; RESULTS-crop-local.md, session 13);

* ``crop_embed`` / ``crop`` (experimental, by name: ``carriers="crop"``; session 14): the
  local pair made usable, the local mark and the default's surface mark (whitened where it
  can be) on the pair's ladder (``pair_embed.BaseMark``), and its detector, the whitened
  pair's detection and the local part combined exactly (``choose_crop``, ``detect_crop``,
  ``detect_crop_many``); ``carriers="crop-chain"`` (session 16) adds session 11's smooth local
  mark where the budget has room, and its part (``crop.CROP_SMOOTH``, ``crop.smooth_key``), for
  a crop chained with a simplification;

``surface_search``: the surface carrier's frame search (the default detector's candidate
surfaces against added geometry and of a scene's parts; ``detect_surface(search=...)``), near
duplicates merged (``merged_candidates``); ``surface_halves``: both frames' regression sums
from one pass of half cells. ``surface_refine`` (opt-in, ``embed(..., refine=True)``): faces
large as seen from the centre split before the surface mark, so that an adaptive mesh carries
it.

``combined.detect_either`` tests one key with the interval detector and the surface carrier's,
their p-values joined by a weighted Bonferroni rule (exact whatever their dependence);
``pair_embed.embed_pair`` marks with both (the interval mark weakened to fit MRMS 0.02 %;
``pair_embed.pair_ladder`` is the ladder both pairs share). The
carrier interface and the paper's carrier are in ``core.carrier``. The carriers sit above the
detectors and the embedder (``tests/test_layout.py``): each builds its embedding and its
detection on them.
"""

from __future__ import annotations

from .._compat import lazy_submodules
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
    "SurfaceCells",
    "SurfaceDetection",
    "SurfaceDetectionBatch",
    "SurfaceEvidence",
    "SurfaceFrame",
    "analyse_surface",
    "cell_grid",
    "detect_surface",
    "detect_surface_many",
    "embed_surface",
    "score_surface",
    "surface_displacement",
    "surface_frame",
    "surface_labels",
]

__getattr__ = lazy_submodules(__name__)
