"""Three marks of one key in one MRMS budget (experimental, opt-in; issue 22, session 13):
the interval mark, the local mark and the surface mark, or the local and surface marks alone.

The default pair (``pair_embed``) already spends most of issue 20's 0.02 % budget (bunny
about 0.018 %, horse 0.015 %). ``choose_triple`` asks whether a local mark (``local``, the
crop carrier) fits beside it: it writes the interval mark (``embedding.embed.embed`` at
``Params(reach=r_I)``), then the local mark (``local.embed_local`` at ``Params(reach=r_L)``:
the rule moves only tail vertices within r_L thresholds, as ``Params.reach`` does for the
interval mark), then the surface mark (``surface.embed_surface``, its default amplitude),
and walks a ladder of (r_I, r_L) until the result's MRMS (``distortion_report``, % of the
diagonal) fits ``max_mrms_pct``. Its detector is ``triple.detect_triple``.

**The ladder.** ``TRIPLE_LADDER`` weakens the interval mark first (reach 3, 2, 1.5, as the
pair's ladder does), then the local mark: on the meshes where the surface mark takes, the
surface part carries every attack figure of the default pair's table (simplification,
noise, smoothing, quantisation, re-meshing, re-scan, signed distance: README,
benchmarks/RESULTS-resampling.md), so the interval mark is the part the budget can most
cheaply spare, and the local mark is the only one a crop leaves. ``LOCAL_PAIR_LADDER`` is the
lever "the local mark in place of the interval mark": r_L alone, the interval mark not
written. The order was set before any measurement; benchmarks/RESULTS-crop-local.md,
session 13, gives the reach each mesh took.

There is no self-check fallback here (the default pair's, for meshes that do not take the
surface mark): this module measures the budget question, it is not a default.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..embedding.embed import embed
from .local import embed_local, local_frame
from .local_units import LocalUnits
from .surface import embed_surface
from .surface_cells import SurfaceCells
from .triple import TRIPLE_PARTS, check_parts

__all__ = [
    "LOCAL_PAIR_LADDER",
    "TRIPLE_LADDER",
    "TRIPLE_MAX_MRMS_PCT",
    "TripleEmbedding",
    "choose_triple",
]

#: (interval reach, local reach) tried in order until the result fits the budget.
TRIPLE_LADDER = (
    (3.0, math.inf),
    (2.0, math.inf),
    (1.5, math.inf),
    (1.5, 3.0),
    (1.5, 2.0),
    (1.5, 1.5),
)
#: The local reaches of the local pair (no interval mark), tried in order.
LOCAL_PAIR_LADDER = ((math.inf, math.inf), (math.inf, 3.0), (math.inf, 2.0), (math.inf, 1.5))
#: Issue 20's budget, % of the bounding-box diagonal (``pair_embed.PAIR_MAX_MRMS_PCT``).
TRIPLE_MAX_MRMS_PCT = 0.02


class TripleEmbedding(NamedTuple):
    """Result of ``choose_triple``.

    Attributes:
        mesh: the marked mesh (same faces).
        parts: the marks written, in order.
        reach_intervals: the interval mark's ``Params.reach`` (``inf`` where not written).
        reach_local: the local mark's rule reach.
        mrms_pct: the result's MRMS, % of the diagonal.
        rung: the ladder's index that was kept (the last one if none fits).
        fits: ``mrms_pct <= max_mrms_pct``.
    """

    mesh: Mesh
    parts: tuple
    reach_intervals: float
    reach_local: float
    mrms_pct: float
    rung: int
    fits: bool


def choose_triple(
    mesh: Mesh,
    key,
    local: LocalUnits | None = None,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    parts=TRIPLE_PARTS,
    ladder=None,
    max_mrms_pct: float = TRIPLE_MAX_MRMS_PCT,
) -> TripleEmbedding:
    """Mark ``mesh`` with ``parts`` for ``key``, on the first rung of ``ladder`` that fits
    ``max_mrms_pct`` (module docstring).

    Args:
        mesh: a valid mesh.
        key: the key (one key marks all three; each carrier draws its labels in its own
            domain).
        local: the local carrier's settings (``LocalUnits(depth=8)``, session 10's crop mode,
            if omitted).
        settings: the surface carrier's (``SurfaceCells()``).
        params: the interval mark's settings (``Params()``); each rung replaces its reach.
        parts: ``TRIPLE_PARTS`` or ``LOCAL_PAIR_PARTS``.
        ladder: ``(r_I, r_L)`` pairs (``TRIPLE_LADDER`` / ``LOCAL_PAIR_LADDER``).
        max_mrms_pct: the budget.

    Returns:
        ``TripleEmbedding``.
    """
    from ..metrics.report import distortion_report  # not on the detection path

    validate_mesh(mesh)
    parts = check_parts(parts)
    local = local or LocalUnits(depth=8.0)
    params = params or Params()
    if ladder is None:
        ladder = TRIPLE_LADDER if parts == TRIPLE_PARTS else LOCAL_PAIR_LADDER
    theta, centres = local_frame(mesh, local)  # the input's units, once for every rung
    out = None
    for rung, (reach_i, reach_l) in enumerate(ladder):
        marked = mesh
        if "intervals" in parts:
            inner = dataclasses.replace(params, reach=reach_i)
            marked = embed(mesh, key, inner, check=False)
        local_params = dataclasses.replace(params, reach=reach_l)
        marked = embed_local(marked, key, local, local_params, coordinate=theta, centres=centres)
        marked = embed_surface(marked, key, settings)
        mrms = float(distortion_report(mesh, marked)["mrms_pct"])
        reach_i = reach_i if "intervals" in parts else math.inf
        out = TripleEmbedding(marked, parts, reach_i, reach_l, mrms, rung, mrms <= max_mrms_pct)
        if out.fits:
            break
    return out
