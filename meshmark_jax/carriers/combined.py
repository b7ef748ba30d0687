"""Both carriers of one key, marked and tested together (the default mark of 0.4.0 is built on
this module: ``carriers.default``).

``detect_either`` runs the interval detector (``detection.detect.detect``: the polar-angle
intervals) and the surface carrier's (``detect_surface``) on the same mesh for the same key,
and combines their p-values by the weighted Bonferroni rule

.. math::

    p = \\min\\big(1,\\ \\min(p_I / w,\\ p_S / (1 - w))\\big),

w = ``weight``. Each of p_I and p_S is itself a bound on its false-alarm probability under
the null (a mesh that does not carry this key's mark), so by the union bound

.. math::

    P(p \\le \\alpha) \\le P(p_I \\le w \\alpha) + P(p_S \\le (1 - w) \\alpha) \\le \\alpha,

whatever the dependence between the two statistics: the combined p-value is exact in the same
sense as each of its parts. The price is a stricter level for each carrier (at w = 1/2,
alpha / 2 each: about 0.1 in z at 1e-6).

A mesh marked by both (``embed_pair``: the interval mark at ``Params(reach=PAIR_REACH)``, then
``embed_surface``, each with the key) is then detected when either mark survives: the interval
carrier where vertices are kept (simplification subsets, cropping with the frame search), the
surface carrier where the surface is re-sampled (re-meshing, re-scanning, SDF extraction).
Both detectors test the default detector's candidate frames against added geometry
(``search``; ``surface_search`` for the surface carrier); ``detect_either`` resolves the key,
validates the mesh and finds those candidate surfaces once for both (``shared``), and with
``early=True`` stops after the intervals where they decide alone (benchmarks/
RESULTS-resampling.md, session 10, detection speed).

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
from typing import NamedTuple

import numpy as np

from ..core.analysis import connectivity
from ..core.errors import MeshmarkError
from ..core.keys import Key, stack_intervals
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..detection.candidates import combine_p, robust_analyses, robust_candidates
from ..detection.detect import Detection, detect, searched_detection
from ..detection.search import search_frames, search_mode
from ..embedding.embed import embed
from .surface import (
    SurfaceDetection,
    _settings,
    detect_surface,
    embed_surface,
    surface_detection,
)
from .surface_cells import SurfaceCells
from .surface_search import surface_candidates

__all__ = [
    "PAIR_MAX_MRMS_PCT",
    "PAIR_MIN_SURFACE_Z",
    "PAIR_REACH",
    "PAIR_REACHES",
    "EitherDetection",
    "PairEmbedding",
    "choose_pair",
    "combine_p_values",
    "detect_either",
    "embed_pair",
    "pair_params",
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


class EitherDetection(NamedTuple):
    """Result of ``detect_either``.

    Attributes:
        p_value: the weighted Bonferroni bound (module docstring).
        watermarked: ``p_value <= alpha``.
        carrier: which part gave ``p_value``: ``"intervals"`` or ``"surface"``.
        weight: w, the intervals' share of alpha.
        alpha: the decision level.
        intervals: the interval detector's ``Detection``.
        surface: the surface carrier's ``SurfaceDetection`` (None where ``early`` stopped
            before it).
    """

    p_value: float
    watermarked: bool
    carrier: str
    weight: float
    alpha: float
    intervals: Detection
    surface: SurfaceDetection | None


def combine_p_values(p_intervals, p_surface, weight: float = 0.5) -> tuple:
    """``(p, carrier)``: min(1, min(p_I / w, p_S / (1 - w))) and the part that gave it;
    elementwise for arrays of K keys (``(K,)`` p-values and carrier names), a float and a
    name for scalars."""
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    p, best = combine_p(np.array([p_intervals, p_surface], np.float64), [weight, 1.0 - weight])
    carrier = np.array(("intervals", "surface"))[best]
    if np.ndim(p) == 0:
        return float(p), str(carrier)
    return p, carrier


def detect_either(
    mesh: Mesh,
    key,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    weight: float = 0.5,
    search: str | bool = "robust",
    shared: bool = True,
    early: bool = False,
) -> EitherDetection:
    """Test ``mesh`` for ``key``'s mark on either carrier (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        settings: the surface carrier's (``SurfaceCells()``).
        weight: the intervals' share w of alpha, in (0, 1).
        search: the frame search of both (``detect``'s argument; the surface carrier reads
            ``"crop"`` as ``"robust"``: it has no crop search).
        shared: with a frame search, build what the two detectors both need once (the
            mesh's validation, its distinct faces, the candidate surfaces
            ``robust_candidates``: ``_shared_parts``); False runs ``detect`` and
            ``detect_surface`` as they are (the same result to rounding; a check).
        early: a sequential test: the intervals first, and where they decide alone
            (p_I <= w alpha) the surface carrier is not run, ``surface`` is None and
            ``p_value`` is the bound min(1, p_I / w), never below the full combination's
            p (a valid p-value, coarser; an unmarked mesh never stops early).

    Returns:
        ``EitherDetection``.
    """
    params = params or Params()
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    key = Key.from_secret(key)  # a passphrase is stretched once, not once a carrier
    if shared and search_mode(search) != "off" and params.frame != "affine":
        interval_part, surface_part = _shared_parts(mesh, key, params, settings, search)
    else:

        def interval_part():
            return detect(mesh, key, params, search=search)

        def surface_part():
            return detect_surface(mesh, key, settings, alpha=params.alpha, search=search)

    if early:
        intervals = interval_part()
        if intervals.p_value <= weight * params.alpha:
            p_value = min(1.0, intervals.p_value / weight)
            return EitherDetection(
                p_value, True, "intervals", float(weight), params.alpha, intervals, None
            )
        surface = surface_part()
    else:  # the surface first: its host work overlaps the analyses JAX computes
        surface = surface_part()
        intervals = interval_part()
    p_value, carrier = combine_p_values(intervals.p_value, surface.p_value, weight)
    return EitherDetection(
        p_value, p_value <= params.alpha, carrier, float(weight), params.alpha, intervals, surface
    )


def _shared_parts(mesh: Mesh, key: Key, params: Params, settings, search):
    """Two calls: ``detect(mesh, key, params, search=search)`` and ``detect_surface(mesh,
    key, settings, params.alpha, search=search)``, the mesh validated once and the candidate
    surfaces (``robust_candidates`` on the distinct faces) found once for both.

    The candidates' analyses are dispatched here: JAX computes them asynchronously, so the
    surface carrier's host work (NumPy), called before the interval scores, overlaps them.
    """
    settings = _settings(settings)
    validate_mesh(mesh)
    conn = connectivity(mesh, params)
    faces = np.asarray(conn.faces, np.int64)
    cands = robust_candidates(mesh.vertices, faces)
    analyses = robust_analyses(mesh, params, conn=conn, candidates=cands)

    def interval_part():
        iv = stack_intervals([key], params)
        return searched_detection(search_frames(mesh, iv, params, search, None, analyses), params)

    def surface_part():
        norm = analyses.analyses[0].norm  # ``frame.normalise``'s, as ``unit_mesh``'s
        evidence = surface_candidates(mesh, settings, search, shared=(faces, cands, norm))
        return surface_detection(evidence, key, settings, params.alpha)

    return interval_part, surface_part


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
        carriers: the marks the result carries: ``("intervals", "surface")``, or
            ``("intervals",)`` where the surface mark did not take (``PAIR_MIN_SURFACE_Z``).
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None = None
    carriers: tuple = ("intervals", "surface")


def choose_pair(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    **embed_options,
) -> PairEmbedding:
    """``embed_pair`` with the reach it chose, the MRMS it measured and the surface part's
    self-check (see there)."""
    from ..metrics.report import distortion_report  # not on the detection path

    reaches = PAIR_REACHES if max_mrms_pct is not None else (PAIR_REACH,)
    mrms_pct = surface_z = None
    if min_surface_z is not None:
        # a first look, the surface mark alone on the input (no interval embedding): a mesh
        # that cannot take it goes straight to the interval mark
        alone_z = float(
            detect_surface(embed_surface(mesh, key, settings), key, settings, search="off").z
        )
        if alone_z < min_surface_z:
            return _alone(mesh, key, params, alone_z, embed_options)
    for reach in reaches:
        # the pair is checked as a whole below: its interval part alone may read low
        inner = pair_params(params, reach=min(reach, (params or Params()).reach))
        intervals = embed(mesh, key, inner, **{**embed_options, "check": False})
        pair = embed_surface(intervals, key, settings)
        if min_surface_z is not None:
            # checked on every pair tried, so a mesh that does not take the surface mark
            # falls back at the first reach instead of after the whole ladder
            surface_z = float(detect_surface(pair, key, settings, search="off").z)
            if surface_z < min_surface_z:
                return _alone(mesh, key, params, surface_z, embed_options)
        if max_mrms_pct is None:
            break
        mrms_pct = float(distortion_report(mesh, pair)["mrms_pct"])
        if mrms_pct <= max_mrms_pct:
            break
    return PairEmbedding(pair, reach, mrms_pct, surface_z)


def _alone(mesh, key, params, surface_z, embed_options) -> PairEmbedding:
    """The self-check's fallback: the interval mark at full strength (``embed_pair``; its
    MRMS is not measured)."""
    alone = embed(mesh, key, params, **embed_options)
    return PairEmbedding(alone, (params or Params()).reach, None, surface_z, ("intervals",))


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
    ``detect_either(marked, key)``.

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
