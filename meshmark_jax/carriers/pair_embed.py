"""The pair of carriers' embedding: the interval mark weakened, then the surface mark, for one
key (the default embedding of 0.4.0 is built on it: ``carriers.default``; its detector is
``combined.detect_either``, which imports nothing of this module).

``embed_pair`` marks with the interval mark at ``Params(reach=PAIR_REACH)``
(``embedding.embed.embed``), then with ``surface.embed_surface``, each with the key; the
self-check keeps the interval mark alone at full strength where the surface mark does not
take (``PAIR_MIN_SURFACE_Z``).

**The pair's strength.** ``PAIR_REACH = 3``: the interval mark moves only tail vertices within
3 thresholds (``Params.reach``), about half the default's MRMS, so that with the surface mark
at its default amplitude (2.2e-4 of the diagonal) the pair stays within MRMS 0.02 % of the
diagonal on meshes of 35k+ vertices (benchmarks/RESULTS-resampling.md, session 9: bunny
0.0179 %, horse 0.0149 %, 5 keys each). On coarser meshes the interval mark's residuals are
larger (the bunny simplified to 15-20k vertices: 0.026-0.031 % at reach 3), so ``embed_pair``
lowers the reach (``PAIR_REACHES``) until the pair fits ``PAIR_MAX_MRMS_PCT``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

from ..core.mesh import Mesh
from ..core.params import Params
from ..embedding.embed import embed
from .surface import detect_surface, embed_surface
from .surface_cells import SurfaceCells
from .surface_refine import DEFAULT_MAX_EDGE_DEG, mean_edge_deg, refine_for_surface

__all__ = [
    "PAIR_MAX_MRMS_PCT",
    "PAIR_MIN_SURFACE_Z",
    "PAIR_REACH",
    "PAIR_REACHES",
    "INTERVAL_BASE",
    "PLAIN_SURFACE",
    "BaseMark",
    "PairEmbedding",
    "SurfaceMark",
    "choose_pair",
    "embed_pair",
    "pair_ladder",
    "pair_params",
    "refinable",
]

#: ``Params.reach`` of the pair's interval mark (module docstring).
PAIR_REACH = 3.0
#: The reaches ``embed_pair`` tries, in order, until the pair fits ``PAIR_MAX_MRMS_PCT``.
PAIR_REACHES = (PAIR_REACH, 2.0, 1.5)
#: The pair's MRMS budget, % of the bounding-box diagonal (issue 20's 0.02 %).
PAIR_MAX_MRMS_PCT = 0.02
#: The surface part's self-check: below this z on the unattacked pair (plain mesh), the
#: surface mark did not take (small or holed meshes: the bundled spot reads about 4, the
#: rocker arm 0.6-1.7; meshes that take it read 13-16, and re-sampling costs up to 45 % of
#: z), so ``embed_pair`` returns the default interval mark at full strength instead.
PAIR_MIN_SURFACE_Z = 10.0


def pair_params(params: Params | None = None, reach: float = PAIR_REACH) -> Params:
    """The pair's interval settings: ``params`` (``Params()``) with ``reach``."""
    return dataclasses.replace(params or Params(), reach=reach)


class PairEmbedding(NamedTuple):
    """Result of ``choose_pair``.

    Attributes:
        mesh: the marked mesh.
        reach: the interval mark's ``Params.reach`` (``inf``: the interval mark alone).
        mrms_pct: the result's MRMS (``distortion_report``'s, % of the diagonal; None if not
            measured).
        surface_z: the surface part's z on the pair, plain mesh (None if not checked).
        carriers: the marks the result carries: ``("intervals", "surface")`` (``choose_pair``),
            ``("intervals", "surface-affine")`` (``pair_affine_embed.choose_pair_affine``), or
            ``("intervals",)`` where the surface mark did not take (``PAIR_MIN_SURFACE_Z``).
        refined: the input was refined before marking (``choose_pair(refine=True)``): the
            result has more vertices and other faces than the input, on the same surface.
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None = None
    carriers: tuple = ("intervals", "surface")
    refined: bool = False


def choose_pair(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    refine: bool = False,
    **embed_options,
) -> PairEmbedding:
    """``embed_pair`` with the reach it chose, the MRMS it measured and the surface part's
    self-check (see there): ``pair_ladder`` with the plain surface mark (``PLAIN_SURFACE``),
    0.4.0's pair (``carriers.default.embed(..., carriers="pair-0.4")``).

    With ``refine``, a mesh on which the surface mark does not take at first look, and whose
    mean edge is fine enough (``refinable``), is refined first (``surface_refine``: its
    faces large as seen from the centre split, the same surface with more vertices) and
    marked so where the refined first look passes; the result then says ``refined`` and no
    longer has the input's vertices and faces. A forced pair (``min_surface_z=None``) is
    refined wherever ``refinable`` admits the mesh. The MRMS is measured against the refined
    input, the same surface."""
    return pair_ladder(
        mesh,
        key,
        PLAIN_SURFACE,
        settings,
        params=params,
        max_mrms_pct=max_mrms_pct,
        min_surface_z=min_surface_z,
        refine=refine,
        **embed_options,
    )


class SurfaceMark(NamedTuple):
    """The surface part of a pair, as ``pair_ladder`` writes and reads it.

    Attributes:
        name: its name in ``PairEmbedding.carriers`` (``"surface"``, ``"surface-affine"``).
        mark: ``mark(mesh, key, settings) -> Mesh``, the surface mark written on ``mesh``.
        read: ``read(mesh, key, settings) -> float``, its detector's z on ``mesh`` (plain
            mesh, no frame search): the self-check's statistic.
    """

    name: str
    mark: Callable
    read: Callable


def _read_plain(mesh: Mesh, key, settings) -> float:
    return float(detect_surface(mesh, key, settings, search="off").z)


#: The plain surface mark (``surface.embed_surface``), 0.4.0's pair's.
PLAIN_SURFACE = SurfaceMark("surface", embed_surface, _read_plain)


class BaseMark(NamedTuple):
    """The mark a pair writes beside its surface mark, as ``pair_ladder`` climbs it.

    Attributes:
        name: its name in ``PairEmbedding.carriers`` (``"intervals"``, ``"local"``).
        reaches: the reaches the ladder tries, in order, until the pair fits the budget
            (the first alone where the budget is not measured).
        mark: ``mark(mesh, key, params, reach, embed_options) -> Mesh``, the mark at one reach.
        alone: ``alone(mesh, key, params, surface_z, embed_options) -> PairEmbedding``, the
            self-check's fallback where the surface mark does not take.
        after: written after the surface mark, on the surface-marked mesh (written once for
            every reach), instead of before it.
    """

    name: str
    reaches: tuple
    mark: Callable
    alone: Callable
    after: bool = False


def _mark_intervals(mesh: Mesh, key, params, reach: float, embed_options) -> Mesh:
    # the pair is checked as a whole: its interval part alone may read low
    inner = pair_params(params, reach=min(reach, (params or Params()).reach))
    return embed(mesh, key, inner, **{**embed_options, "check": False})


def pair_ladder(
    mesh: Mesh,
    key,
    surface: SurfaceMark,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    refine: bool = False,
    base: BaseMark | None = None,
    **embed_options,
) -> PairEmbedding:
    """The pair's embedding for any surface mark (``choose_pair``'s, which see; the one home
    of the reach ladder, the MRMS budget, the first look, the refinement and the self-check,
    shared with ``pair_affine_embed.choose_pair_affine``): the interval mark at each reach
    of ``PAIR_REACHES`` in turn, then ``surface.mark``, until the pair fits
    ``max_mrms_pct``; where ``surface.read`` is below ``min_surface_z`` (first look, or on a
    pair), the interval mark alone at full strength. With ``refine``, a refinable mesh is
    refined where the first look fails, or where it passes and a pair then fails. ``base`` is
    the mark written beside the surface mark (before it, or after it: ``BaseMark.after``),
    with its reaches and its fallback: ``INTERVAL_BASE``, the interval mark, if omitted;
    ``crop_embed``'s local mark."""
    base = base or INTERVAL_BASE
    refined, source = False, mesh
    if refine and min_surface_z is None and refinable(mesh):
        finer = refine_for_surface(mesh)
        mesh, refined = finer, finer.n_vertices > source.n_vertices

    looks = []  # (mesh, its surface mark) of the last first look: a later mark reuses it

    def first_look(m: Mesh) -> float:  # the surface mark alone (no interval embedding)
        looks[:] = [(m, surface.mark(m, key, settings))]
        return surface.read(looks[0][1], key, settings)

    if min_surface_z is not None:
        # a first look: a mesh that cannot take the surface mark goes straight to the
        # interval mark
        alone_z = first_look(mesh)
        if alone_z < min_surface_z and refine and refinable(mesh):
            finer = refine_for_surface(mesh)
            more = finer.n_vertices > mesh.n_vertices  # else the same mesh: no second look
            finer_z = first_look(finer) if more else alone_z
            if finer_z >= min_surface_z:
                mesh, alone_z, refined = finer, finer_z, True
        if alone_z < min_surface_z:
            return base.alone(source, key, params, alone_z, embed_options)
    options = (settings, params, max_mrms_pct, min_surface_z, base, embed_options)
    looked = looks[0][1] if looks and looks[0][0] is mesh else None
    climbed = _climb(mesh, key, surface, *options, surfaced=looked)
    if climbed[0] is None and refine and not refined and refinable(mesh):
        # the first look passed and the pair did not (a mesh on the self-check's edge: dilo's
        # whitened mark reads 8-10 alone): the refined mesh, as where the first look fails
        finer = refine_for_surface(mesh)
        if finer.n_vertices > mesh.n_vertices:
            again = _climb(finer, key, surface, *options)
            if again[0] is not None:
                mesh, climbed, refined = finer, again, True
    pair, reach, mrms_pct, surface_z = climbed
    if pair is None:
        return base.alone(source, key, params, surface_z, embed_options)
    carriers = (base.name, surface.name)
    return PairEmbedding(pair, reach, mrms_pct, surface_z, carriers, refined=refined)


def _climb(
    mesh, key, surface, settings, params, max_mrms_pct, min_surface_z, base, options, surfaced=None
):
    """``pair_ladder``'s reach ladder on ``mesh``: ``(pair, reach, mrms_pct, surface_z)``, with
    ``pair`` None where the self-check failed on a pair (``surface_z`` its z). ``surfaced``:
    ``mesh`` with the surface mark, where the first look already wrote it (a mark written
    after it, ``BaseMark.after``, then goes on that mesh: the same result, one surface
    embedding fewer)."""
    from ..metrics.report import distortion_report  # not on the detection path

    reaches = base.reaches if max_mrms_pct is not None else base.reaches[:1]
    mrms_pct = surface_z = None
    if base.after and surfaced is None:
        surfaced = surface.mark(mesh, key, settings)
    for reach in reaches:
        if base.after:
            pair = base.mark(surfaced, key, params, reach, options)
        else:
            pair = surface.mark(base.mark(mesh, key, params, reach, options), key, settings)
        if min_surface_z is not None:
            # checked on every pair tried, so a mesh that does not take the surface mark
            # falls back at the first reach instead of after the whole ladder
            surface_z = surface.read(pair, key, settings)
            if surface_z < min_surface_z:
                return None, reach, None, surface_z
        if max_mrms_pct is None:
            break
        mrms_pct = float(distortion_report(mesh, pair)["mrms_pct"])
        if mrms_pct <= max_mrms_pct:
            break
    return pair, reach, mrms_pct, surface_z


def refinable(mesh: Mesh) -> bool:
    """Whether ``choose_pair(refine=True)`` may refine ``mesh``: its mean edge, seen from the
    centre (``surface_refine.mean_edge_deg``), is at most half the refinement's bound, so that
    a re-meshing at the input's own density can still carry the bump. A mesh coarse
    everywhere is not rescued by refinement (the bundled spot, 3.8 degrees, refined reads
    z 14 but 2.4 after a re-mesh at its own density), an adaptive one is (dilo, 0.9 degrees:
    benchmarks/RESULTS-resampling.md, session 12)."""
    return mean_edge_deg(mesh) <= DEFAULT_MAX_EDGE_DEG / 2


def _alone(mesh, key, params, surface_z, embed_options) -> PairEmbedding:
    """The self-check's fallback: the interval mark at full strength (``embed_pair``; its
    MRMS is not measured)."""
    alone = embed(mesh, key, params, **embed_options)
    return PairEmbedding(alone, (params or Params()).reach, None, surface_z, ("intervals",))


#: The interval mark (``embedding.embed.embed`` at ``pair_params``' reach), the pair's own.
INTERVAL_BASE = BaseMark("intervals", PAIR_REACHES, _mark_intervals, _alone)


def embed_pair(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    **embed_options,
) -> Mesh:
    """Mark ``mesh`` with both carriers for ``key`` (module docstring); detect with
    ``combined.detect_either(marked, key)``.

    The interval mark first (``embedding.embed.embed`` with ``pair_params(reach=r)``), then
    the surface mark on the result (``embed_surface``, ``SurfaceCells()``). ``r`` is the first of
    ``PAIR_REACHES`` whose pair stays within ``max_mrms_pct`` (``distortion_report``'s MRMS
    against ``mesh``, % of the diagonal); the last one's pair is returned if none does (a
    coarse mesh, where the interval mark's residuals are large). ``reach`` acts on the
    embedding only, so ``detect_either`` reads the interval part with ``Params()``.
    Then the self-check: where the surface part reads z below ``min_surface_z`` on the pair
    (``PAIR_MIN_SURFACE_Z``; the surface mark did not take, as on small or holed meshes),
    the interval mark at full strength (``embedding.embed.embed(mesh, key)``) is returned
    instead, so such a mesh loses nothing against the default. ``choose_pair`` returns the
    reach, the MRMS, the surface z and the marks carried too.

    Args:
        mesh: a valid mesh.
        key: the key (``Key``, passphrase, 32 raw bytes or integer).
        settings: the surface carrier's (``SurfaceCells()``).
        params: the interval mark's settings (``Params()``), its ``reach`` lowered to the
            ladder's (``pair_params``).
        max_mrms_pct: the pair's budget, or None for ``PAIR_REACH`` alone.
        min_surface_z: the self-check's level, or None to keep the pair always.
        **embed_options: passed to ``embedding.embed.embed`` (``method``, ``check``,
            ``progress``).

    Returns:
        ``Mesh``: the marked mesh, same faces.

    Raises:
        MarkNotTakenError: the surface mark did not take and the interval mark's own
            self-check failed too (``check=False`` returns the mesh anyway).
    """
    return choose_pair(
        mesh,
        key,
        settings,
        params=params,
        max_mrms_pct=max_mrms_pct,
        min_surface_z=min_surface_z,
        **embed_options,
    ).mesh
