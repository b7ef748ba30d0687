"""The crop mode's embedding (opt-in, by name: ``mm.embed(..., carriers="crop")``; issue 22,
benchmarks/RESULTS-crop-local.md, sessions 13-14). Its detector is ``crop.detect_crop``.

**The layout** (session 13's "local pair", section 5; the surface mark now the default's,
whitened where the mesh fixes a whitened frame). ``choose_crop`` writes the surface mark, the
variant ``pair_affine_embed.surface_mark`` picks on the input (``"surface-affine"`` or
``"surface"``), at ``CROP_SURFACE``'s amplitude 1.8e-4 of the diagonal (the default's 2.2e-4
less a fifth, so that the local mark goes in at full strength within MRMS 0.02 % on the
bunny; the surface mark reads z 13-16 unattacked, far over the 5.2 a decision at 1e-6
needs), and then the local mark (``local.embed_local`` with ``crop.CROP_LOCAL``) on the
surface-marked mesh's own units. The interval mark is not written: in session 13's
measurements every attack of the pair's table was carried by the surface part, and the
budget cannot hold three marks at strength.

**The order** (session 14). Session 13 wrote the local mark first, on the input's units; the
surface mark's bumps then move the local coordinate, so the units the detector reads are not
those the rule marked. Written last, on the units of the mesh it marks, the local mark reads
higher and keeps more through a crop, for less MRMS, and the surface mark (with z to spare)
pays a little: bunny key 7 at full reach, local z 8.74 -> 9.31, a 30 % crop's local z 7.20
-> 8.22, MRMS 0.0184 -> 0.0175 %, surface z 15.66 -> 14.81 (seen first on fish, key 20, and
then checked on the bunny and the horse, the layout's tuning meshes;
benchmarks/RESULTS-crop-local.md, session 14).

**The smooth mark** (session 16, only with ``carriers="crop-chain"``: ``choose_crop(smooth=
crop.CROP_SMOOTH)``, the key ``crop.smooth_key``): the third mark, which that mode's detector
reads after a crop chained with a simplification (``crop``'s module docstring). It goes in after
the surface mark and before the local mark: the local mark, written last, reads on the units of
the mesh it marks, as before. It takes only what the budget leaves the other two: at each rung
of the local mark's ladder it is tried at each reach of ``CROP_SMOOTH_REACHES`` in turn, and
where none fits, that rung goes on without it (``_fitting``), so the local mark, which carries
the crops, keeps the reach it had without it. On the bunny (key 20) at reach 3 it reads z 5.8
unattacked and 3.2-3.5 after the chain, for MRMS 0.0176 -> 0.0196 %, the surface mark's z 14.5
-> 14.0 and the local mark's 11.1 -> 10.8. Where the mesh has no usable unit of it for the key,
the other marks go in without it. ``CropEmbedding.carriers`` names it ``"smooth"`` where it went
in, and ``CropEmbedding.smooth_reach`` gives its reach. Since session 18 its offsets are the
rule's moved by optax against a 50 % simplification, at the rule's MRMS
(``smooth_optimize``; ``choose_crop(smooth_method="rule")`` for 0.8.0's): the same detector
reads it, higher after the chain.

**The ladder and the self-check** are ``pair_embed.pair_ladder``'s, with the local mark as
its mark beside the surface mark (``pair_embed.BaseMark``, ``after=True``): the local reach
(``Params.reach`` of the local rule) steps down ``CROP_REACHES`` (inf, 3, 2, 1.5) until the
pair fits MRMS 0.02 %, and where the surface mark does not take (z below
``pair_embed.PAIR_MIN_SURFACE_Z`` at first look or on a pair: small or holed meshes), the
fallback is the interval mark at full strength (as the default's) followed by the smooth
mark and the local mark, the latter on the same reach ladder, on the marked mesh's own units
(``_fallback``).
``CropEmbedding.carriers`` names the marks written, for the mark record: ``("local-rho",
"smooth", "surface-affine")``, ``("local-rho", "smooth", "surface")`` or ``("intervals",
"local-rho", "smooth")`` (``"smooth"`` left out where it did not go in; 0.6.0 wrote none), with
``"local"`` for a local mark of one rho for the mesh (0.5.0's, ``crop.CROP_LOCAL_05``:
``local_mark_name``, ``records.carriers_of_record``); the marks are
named in that order whichever is written first.

The local units are computed once a mesh marked (the rule's moves are far below rho:
``local.embed_local``). Refinement is not offered: the units belong to the vertices marked.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..embedding.embed import embed
from .crop import CROP_LOCAL, detect_crop, smooth_key
from .local import embed_local, local_frame
from .local_units import LocalUnits
from .pair_affine_embed import surface_mark
from .pair_embed import (
    PAIR_MAX_MRMS_PCT,
    PAIR_MIN_SURFACE_Z,
    BaseMark,
    PairEmbedding,
    pair_ladder,
)
from .smooth_optimize import optimised_smooth_mark
from .surface_cells import SurfaceCells

__all__ = [
    "CROP_REACHES",
    "CROP_SMOOTH_METHOD",
    "CROP_SMOOTH_REACHES",
    "CROP_SURFACE",
    "CropEmbedding",
    "choose_crop",
    "local_mark_name",
]

#: The surface mark's settings in the crop mode (module docstring).
CROP_SURFACE = SurfaceCells(amplitude=1.8e-4)
#: The local mark's reaches, tried in order until the result fits the budget.
CROP_REACHES = (math.inf, 3.0, 2.0, 1.5)
#: The smooth mark's reaches (``Params.reach`` of its rule), tried in order at each rung of
#: the local mark's ladder until the marks fit the budget; where none fits, that rung goes on
#: without the smooth mark, so the smooth mark takes only what the budget leaves (module
#: docstring; chosen on the bunny and the horse, benchmarks/RESULTS-crop-chain.md).
CROP_SMOOTH_REACHES = (4.0, 3.0)
#: How the smooth mark's offsets are chosen (module docstring): ``"optimized"`` (session 18,
#: ``smooth_optimize``) or ``"rule"`` (0.8.0's).
CROP_SMOOTH_METHOD = "optimized"


class CropEmbedding(NamedTuple):
    """Result of ``choose_crop``.

    Attributes:
        mesh: the marked mesh (same faces).
        reach: the local mark's reach (``Params.reach`` of its rule).
        mrms_pct: the result's MRMS, % of the diagonal (None where not measured).
        surface_z: the surface part's z on the result, plain mesh (None where not checked).
        carriers: the marks written (module docstring).
        gap: the input's whitened gap (l1 - l2) / l1 (0 where it cannot be whitened).
        smooth_reach: the smooth mark's reach (``CROP_SMOOTH_REACHES``), None where it did
            not go in.
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None
    carriers: tuple
    gap: float
    smooth_reach: float | None = None


def _local_mark(mesh: Mesh, key, local: LocalUnits, params, reach: float, frame) -> Mesh:
    """The local mark at ``reach`` on ``mesh``, its units ``frame`` (``local.local_frame``)."""
    inner = dataclasses.replace(params or Params(), reach=reach)
    return embed_local(mesh, key, local, inner, coordinate=frame[0], centres=frame[1])


class _SmoothRungs:
    """The smooth mark's rungs on one mesh: ``(reach, the mesh with the rule's smooth mark at
    that reach, its local units)`` for each of ``CROP_SMOOTH_REACHES``, then ``(None, the mesh
    itself, its units)``, each computed when first asked for. Without a smooth part (0.5.0's
    mode), or where the mesh has no usable unit of it for this key (a small mesh), only the
    last. ``optimised(k)``: rung k's mesh and units with the optimiser's offsets instead
    (``method`` ``"optimized"``, ``smooth_optimize``; ``progress``: its ``Progress`` events'
    callable, or None), computed once."""

    def __init__(self, mesh: Mesh, key, local: LocalUnits, smooth, params, method, progress):
        self.mesh, self.key, self.local, self.smooth, self.params = mesh, key, local, smooth, params
        self.reaches = (*(CROP_SMOOTH_REACHES if smooth is not None else ()), None)
        self.method, self.progress, self.done, self.better = method, progress, [], {}

    def _rung(self, reach):
        under = self.mesh
        if reach is not None:
            inner = dataclasses.replace(self.params or Params(), reach=reach)
            try:
                under = embed_local(self.mesh, smooth_key(self.key), self.smooth, inner)
            except MeshGeometryError:  # no usable unit: this rung is the last
                reach = None
        return reach, under, local_frame(under, self.local)

    def optimised(self, k: int):
        """``(mesh, units)`` of rung k (already computed) with the optimised smooth mark."""
        if k not in self.better:
            rule = self.done[k][1]
            skey, settings = smooth_key(self.key), self.smooth
            under = optimised_smooth_mark(self.mesh, rule, skey, settings, progress=self.progress)
            self.better[k] = (under, local_frame(under, self.local))
        return self.better[k]

    def __iter__(self):
        for k, reach in enumerate(self.reaches):
            if k == len(self.done):
                self.done.append(self._rung(reach))
            yield self.done[k]
            if self.done[k][0] is None:
                return


def _fitting(rungs: _SmoothRungs, key, local, params, reach, fits):
    """The local mark at ``reach`` on the first of ``rungs`` whose result ``fits`` (a
    predicate on the marked mesh), else on the last (no smooth mark): ``(marked, the smooth
    mark's reach or None)``. With the optimised smooth mark (``rungs.method``), a rung is
    first tried with the rule's and optimised only where that fits: the optimiser keeps the
    rule's MRMS for the smooth mark, so a rung whose rule mark is over the budget is passed
    over without the optimiser's minutes (the three marks' MRMS moves little with it: the
    bunny, key 20, 0.0196 % both ways); the optimised rung must fit too.

    With the optimised smooth mark the smooth mark also comes first (session 18): where no
    smooth rung fits beside the local mark at ``reach`` and ``reach`` is not the last of
    ``CROP_REACHES``, the result returned is the last smooth rung's, over the budget, so that
    the ladder steps the local mark down to make room, and only the ladder's last rung goes on
    without the smooth mark (fish, whose other two marks take 0.0192-0.0199 %, gets the
    smooth mark beside the local mark at reach 3; benchmarks/RESULTS-crop-chain.md)."""
    first = rungs.method == "optimized" and reach != CROP_REACHES[-1]
    tried = None
    for k, (smooth_reach, under, frame) in enumerate(rungs):  # the last rung is taken
        marked = _local_mark(under, key, local, params, reach, frame)
        if smooth_reach is None:
            return tried if first and tried is not None else (marked, None)
        tried = (marked, smooth_reach)
        if not fits(marked):
            continue
        if rungs.method != "optimized":
            break
        better, units = rungs.optimised(k)
        marked = _local_mark(better, key, local, params, reach, units)
        tried = (marked, smooth_reach)
        if fits(marked):
            break
    return marked, smooth_reach


def _budget(source: Mesh, max_mrms_pct):
    """A predicate: the marked mesh's MRMS against ``source`` is within ``max_mrms_pct``
    (always true without a budget)."""
    from ..metrics.report import distortion_report  # not on the detection path

    if max_mrms_pct is None:
        return lambda marked: True
    return lambda marked: float(distortion_report(source, marked)["mrms_pct"]) <= max_mrms_pct


def _local_base(source, local: LocalUnits, smooth, max_mrms_pct, wrote: list, method) -> BaseMark:
    """The local mark as ``pair_ladder``'s mark beside the surface mark, written after it
    (``BaseMark.after``) and after the smooth mark at the first of its reaches that fits the
    budget (``_fitting``; ``source``: the unmarked mesh), on the mesh with both (the units of
    each smooth rung computed once for every reach of the local mark), and its fallback
    (``_fallback``). ``wrote`` collects the smooth mark's reach of each mesh so marked;
    ``method``: how the smooth mark's offsets are chosen (``CROP_SMOOTH_METHOD``)."""
    rungs = {}  # id of the surface-marked mesh -> (that mesh, its smooth rungs)
    fits = _budget(source, max_mrms_pct)

    def mark(mesh, key, params, reach, options):
        if id(mesh) not in rungs:
            made = _SmoothRungs(mesh, key, local, smooth, params, method, options.get("progress"))
            rungs[id(mesh)] = (mesh, made)
        marked, smooth_reach = _fitting(rungs[id(mesh)][1], key, local, params, reach, fits)
        wrote.append(smooth_reach)
        return marked

    def alone(mesh, key, params, surface_z, options):
        marks = (local, smooth)
        budget = (max_mrms_pct, method)
        return _fallback(mesh, key, marks, params, surface_z, budget, options, wrote)

    return BaseMark(local_mark_name(local), CROP_REACHES, mark, alone, after=True)


def local_mark_name(local: LocalUnits) -> str:
    """The local mark's name in the mark record: ``"local-rho"`` with rho set per vertex
    (``LocalUnits.local_rho``), ``"local"`` with one rho for the mesh (0.5.0's crop mode)."""
    return "local-rho" if local.local_rho > 0 else "local"


def _fallback(source, key, marks, params, surface_z, budget, options, wrote):
    """Where the surface mark does not take: the interval mark at full strength (with its own
    self-check, as the default's fallback), the smooth mark (``marks``: the local and the
    smooth settings; ``budget``: the MRMS budget and the smooth mark's method; ``wrote`` as for
    ``_local_base``), then the local mark on the marked
    mesh's own units, climbing ``CROP_REACHES`` until the result fits the budget and the crop mode's
    detector still finds it (on a small mesh the local mark at full reach can cost the
    interval mark its detection: the bundled spot, key 3 (key 22 before session 15), where
    reach 3 is kept; where no reach keeps it, the interval mark alone, ``("intervals",)``).
    Where the interval mark alone is already over the budget (the default's fallback does not
    fit it on every mesh: dilo 0.0433 %), the local mark goes in at full reach: stepping it
    down cannot bring the result within the budget, and at full reach it adds almost nothing
    (dilo, key 20, with session 13's schedule: 0.04333 % to 0.04335 %, local z 8.4; at reach
    1.5, 0.04346 % and z 5.4).

    The units are the interval-marked mesh's: the interval mark moves vertices by far more
    than the local rule, and the local coordinate with them (dilo, key 20: local z 5.1 on the
    input's units, 8.4 on the marked mesh's; benchmarks/RESULTS-crop-local.md, session 14)."""
    from ..metrics.report import distortion_report  # not on the detection path

    local, smooth = marks
    max_mrms_pct, method = budget
    intervals = embed(source, key, params, **options)
    rungs = _SmoothRungs(intervals, key, local, smooth, params, method, options.get("progress"))
    over = max_mrms_pct is None  # no budget, or one the interval mark alone breaks
    if not over:
        over = float(distortion_report(source, intervals)["mrms_pct"]) > max_mrms_pct
    fits = _budget(source, None if over else max_mrms_pct)
    kept = None
    for reach in CROP_REACHES:
        marked, smooth_reach = _fitting(rungs, key, local, params, reach, fits)
        if not _detected(marked, key, params, marks):
            continue  # the local mark cost the interval mark its detection: a lower reach
        mrms = (
            None if max_mrms_pct is None else float(distortion_report(source, marked)["mrms_pct"])
        )
        named = ("intervals", local_mark_name(local))
        kept = PairEmbedding(marked, reach, mrms, surface_z, named)
        wrote.append(smooth_reach)
        if over or mrms <= max_mrms_pct:
            break
    if kept is None:  # no reach keeps the mark detected: the interval mark alone
        return PairEmbedding(intervals, (params or Params()).reach, None, surface_z, ("intervals",))
    return kept


def _detected(marked: Mesh, key, params, marks) -> bool:
    """The fallback's self-check: the crop mode's detector finds ``marked`` (plain frame)."""
    local, smooth = marks
    found = detect_crop(marked, key, params, local, smooth=smooth, search="off", early=True)
    return bool(found.detection.watermarked)


def choose_crop(
    mesh: Mesh,
    key,
    local: LocalUnits | None = None,
    settings: SurfaceCells | None = None,
    *,
    smooth: LocalUnits | None = None,
    smooth_method: str | None = None,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    **embed_options,
) -> CropEmbedding:
    """Mark ``mesh`` for ``key`` with the crop mode's marks (module docstring).

    Args:
        mesh: a valid mesh.
        key: the key (each carrier draws its labels in its own domain).
        local: the local carrier's settings (``crop.CROP_LOCAL``; the detector must use the
            same).
        settings: the surface carrier's (``CROP_SURFACE``).
        smooth: the smooth mark's settings (``crop.CROP_SMOOTH`` for ``"crop-chain"``; None,
            the default: no smooth mark, as ``"crop"`` and ``"crop-0.5"``,
            ``crop.CROP_SMOOTH_MODES``).
        smooth_method: how the smooth mark's offsets are chosen: ``"optimized"`` (since
            session 18: the rule's, then optax, ``smooth_optimize``) or ``"rule"`` (0.8.0's:
            the G1/G2 rule alone), both at the rule's MRMS; None: ``CROP_SMOOTH_METHOD``'s,
            read at the call.
        params: the interval mark's settings (``Params()``: the fallback's, and b,
            min_vertices and H of the local rule); each rung replaces the local rule's reach.
        max_mrms_pct: the budget (None: the first reach alone, MRMS not measured).
        min_surface_z: the self-check's level (None: the surface mark always).
        **embed_options: ``embedding.embed.embed``'s (``method``, ``config``, ``progress``,
            ``check``) for the fallback's interval mark.

    Returns:
        ``CropEmbedding``.

    Raises:
        MeshGeometryError: the mesh has no usable local unit for this key.
    """
    validate_mesh(mesh)
    surface, gap = surface_mark(mesh)
    chosen = pair_ladder(
        mesh,
        key,
        surface,
        settings or CROP_SURFACE,
        params=params,
        max_mrms_pct=max_mrms_pct,
        min_surface_z=min_surface_z,
        base=_local_base(
            mesh,
            local or CROP_LOCAL,
            smooth,
            max_mrms_pct,
            wrote := [],
            smooth_method or CROP_SMOOTH_METHOD,
        ),
        **embed_options,
    )
    named, smooth_reach = chosen.carriers, wrote[-1] if wrote else None
    if smooth_reach is not None and local_mark_name(local or CROP_LOCAL) in named:
        named = tuple(sorted((*named, "smooth")))  # the smooth mark named where it went in
    else:
        smooth_reach = None
    return CropEmbedding(*chosen[:4], named, gap=gap, smooth_reach=smooth_reach)
