"""The pair with the whitened surface mark: the interval mark and, where the mesh's whitened
frame is well determined, the surface mark in that frame (experimental, by name only; issue
21, benchmarks/RESULTS-stretch.md, session 12). Written so that ``carriers.default`` can be
pointed at it: the same reach ladder, MRMS budget and self-check as ``pair_embed``, the same
kind of result as ``default.detect``.

**Embedding** (``embed_pair_affine`` / ``choose_pair_affine``). The interval mark at the
pair's reach (``pair_embed.pair_params``, ``PAIR_REACHES`` until the pair fits
``PAIR_MAX_MRMS_PCT``), then the surface mark: ``surface_affine.embed_surface_affine``
(``"surface-affine"``) where the input's whitened gap ``(l1 - l2) / l1`` is at least
``MIN_WHITENED_GAP`` and the whitening accepts the mesh, else ``surface.embed_surface``
(``"surface"``, the 0.4.0 pair's); ``carriers`` in the result names which, for the mark
record. The self-check (``PAIR_MIN_SURFACE_Z``, the variant written, plain mesh) falls back to
the interval mark alone at full strength, as ``pair_embed.choose_pair`` does.

**Detection** (``detect_pair_affine``). Parts tested, decided from the suspect alone (its
whitened gap g, ``surface_affine.affine_candidates``; never from the key):

- g >= ``GAP_AFFINE_ONLY`` (0.14): intervals and the whitened surface part;
- g < ``GAP_PLAIN_ONLY`` (0.07), or no solid to whiten: intervals and the plain surface part;
- in between (the embedding's threshold 0.1 +- the gap's own noise): all three;
- ``surface="both"``: all three always (a blind test of either variant, e.g. 0.4.0's marks).

The p-values of the k parts are combined by the weighted Bonferroni rule with weights 1/k
(``detection.candidates.combine_p``). Each part's p is a bound on its false-alarm probability
given the suspect, and which parts are tested is a function of the suspect only, so
``P(p <= alpha) <= sum_k P(p_k <= alpha / k) <= alpha``: exact, as ``combined.detect_either``.
The candidate surfaces and the face table are found once for all parts
(``combined.shared_inputs``). The result is the interval part's ``Detection`` with the
combined p, its one-test z, ``carrier`` the part that gave p (``"intervals"``,
``"surface-affine"`` or ``"surface"``), ``carriers_tested`` k and ``surface_z`` the best
surface part's z, as ``default.detect`` reports.

**Many keys** (``detect_pair_affine_many``): the interval carrier's ``detect_many`` and each
surface part's evidence once, one product for all keys (``surface.many_detection``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.keys import Key, stack_intervals
from ..core.mesh import Mesh
from ..core.params import Params
from ..core.score import decide
from ..detection.candidates import combine_p
from ..detection.detect import Detection, DetectionBatch, searched_detection
from ..detection.detect import detect_many as detect_many_intervals
from ..detection.search import search_frames, search_mode
from .combined import shared_inputs
from .surface import (
    decision_level,
    detect_surface,
    embed_surface,
    many_detection,
    surface_detection,
    surface_settings,
)
from .surface_affine import (
    MIN_WHITENED_GAP,
    affine_candidates,
    detect_surface_affine,
    embed_surface_affine,
    whitened_gaps,
)
from .surface_cells import SurfaceCells
from .surface_search import surface_candidates

__all__ = [
    "GAP_AFFINE_ONLY",
    "GAP_PLAIN_ONLY",
    "SURFACE_PARTS",
    "PairAffineEmbedding",
    "choose_pair_affine",
    "detect_pair_affine",
    "detect_pair_affine_many",
    "embed_pair_affine",
    "surface_variant",
]

#: At or above this whitened gap of the suspect the plain surface part is not tested.
GAP_AFFINE_ONLY = 0.14
#: Below this (or where the suspect cannot be whitened) the whitened part is not tested.
GAP_PLAIN_ONLY = 0.07
#: ``detect_pair_affine``'s ``surface``: by the suspect's gap (default), or all three parts.
SURFACE_PARTS = ("auto", "both")


class PairAffineEmbedding(NamedTuple):
    """Result of ``choose_pair_affine`` (``pair_embed.PairEmbedding``'s fields).

    Attributes:
        mesh: the marked mesh.
        reach: the interval mark's ``Params.reach`` (``inf``: the interval mark alone).
        mrms_pct: the result's MRMS (% of the diagonal; None if not measured).
        surface_z: the surface part's z on the pair, plain mesh (None if not checked).
        carriers: ``("intervals", "surface-affine")``, ``("intervals", "surface")`` (the
            whitened frame refused the mesh) or ``("intervals",)`` (the self-check failed).
        gap: the input's whitened gap (l1 - l2) / l1 (0 where it cannot be whitened).
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None
    carriers: tuple
    gap: float


def surface_variant(mesh: Mesh) -> tuple[str, float]:
    """``(variant, gap)``: ``"surface-affine"`` where the whitened gap of ``mesh`` is at least
    ``MIN_WHITENED_GAP``, else ``"surface"`` (also where the mesh cannot be whitened, gap
    0): the embedding's choice, from the mesh alone."""
    try:
        gap = float(whitened_gaps(mesh)[0])
    except MeshGeometryError:
        return "surface", 0.0
    return ("surface-affine" if gap >= MIN_WHITENED_GAP else "surface"), gap


def _surface_mark(variant: str, mesh: Mesh, key, settings) -> Mesh:
    if variant == "surface-affine":
        return embed_surface_affine(mesh, key, settings, min_gap=None)
    return embed_surface(mesh, key, settings)


def _surface_z(variant: str, mesh: Mesh, key, settings) -> float:
    if variant == "surface-affine":
        return float(detect_surface_affine(mesh, key, settings, search="off").z)
    return float(detect_surface(mesh, key, settings, search="off").z)


#: ``choose_pair_affine``'s defaults: ``pair_embed``'s constants (read there lazily: this
#: module's detection half imports no embedder).
_PAIR_DEFAULT = object()


def choose_pair_affine(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct=_PAIR_DEFAULT,
    min_surface_z=_PAIR_DEFAULT,
    **embed_options,
) -> PairAffineEmbedding:
    """The pair with the surface variant ``surface_variant`` picks (module docstring).

    Args and the ladder: as ``pair_embed.choose_pair``: ``max_mrms_pct``
    (``PAIR_MAX_MRMS_PCT`` if omitted; None: ``PAIR_REACH`` alone, MRMS not measured) and
    ``min_surface_z`` (``PAIR_MIN_SURFACE_Z`` if omitted; None: no self-check).
    """
    from ..embedding.embed import embed  # not on the detection path
    from ..metrics.report import distortion_report
    from .pair_embed import PAIR_MAX_MRMS_PCT, PAIR_MIN_SURFACE_Z, PAIR_REACHES, pair_params

    budget = PAIR_MAX_MRMS_PCT if max_mrms_pct is _PAIR_DEFAULT else max_mrms_pct
    floor = PAIR_MIN_SURFACE_Z if min_surface_z is _PAIR_DEFAULT else min_surface_z
    variant, gap = surface_variant(mesh)
    base = params or Params()

    def alone(z):
        marked = embed(mesh, key, params, **embed_options)
        return PairAffineEmbedding(marked, base.reach, None, z, ("intervals",), gap)

    if floor is not None:  # a first look, the surface mark alone: does it take here?
        first = _surface_z(variant, _surface_mark(variant, mesh, key, settings), key, settings)
        if first < floor:
            return alone(first)
    mrms_pct = surface_z = None
    for reach in PAIR_REACHES if budget is not None else PAIR_REACHES[:1]:
        inner = pair_params(params, reach=min(reach, base.reach))
        intervals = embed(mesh, key, inner, **{**embed_options, "check": False})
        pair = _surface_mark(variant, intervals, key, settings)
        if floor is not None:
            surface_z = _surface_z(variant, pair, key, settings)
            if surface_z < floor:
                return alone(surface_z)
        if budget is None:
            break
        mrms_pct = float(distortion_report(mesh, pair)["mrms_pct"])
        if mrms_pct <= budget:
            break
    return PairAffineEmbedding(pair, reach, mrms_pct, surface_z, ("intervals", variant), gap)


def embed_pair_affine(mesh: Mesh, key, settings: SurfaceCells | None = None, **options) -> Mesh:
    """``choose_pair_affine(...).mesh``: the marked mesh (same faces)."""
    return choose_pair_affine(mesh, key, settings, **options).mesh


def _one_test_z(p, own):
    """``default.one_test_z`` with the winning part's own z (imported here: ``default`` may
    import this module)."""
    from .default import one_test_z

    return one_test_z(p, own, own, "intervals")


def _surface_parts(mesh: Mesh, settings, search, shared, surface: str) -> dict:
    """``{part name: SurfaceCandidates}`` of the surface parts to test (module docstring)."""
    affine = affine_candidates(mesh, settings, search, shared=shared)
    l1, l2, _ = affine.evidence[0].frame.eigenvalues
    gap = (l1 - l2) / l1
    parts = {}
    if surface == "both" or gap >= GAP_PLAIN_ONLY:
        parts["surface-affine"] = affine
    if surface == "both" or gap < GAP_AFFINE_ONLY:
        parts["surface"] = surface_candidates(mesh, settings, search, shared=shared)
    return parts


def _inputs(mesh, params, settings, search, surface):
    if surface not in SURFACE_PARTS:
        raise MeshmarkError(f"surface must be one of {SURFACE_PARTS}, got {surface!r}")
    params = params or Params()
    if params.frame == "affine":
        raise MeshmarkError("detect_pair_affine reads the interval mark in its own frame")
    analyses, shared = None, None
    if search_mode(search) != "off":
        analyses, shared = shared_inputs(mesh, params)  # validates the mesh
    else:
        from ..core.mesh import validate_mesh

        validate_mesh(mesh)
    return params, surface_settings(settings), analyses, shared


def detect_pair_affine(
    mesh: Mesh,
    key,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    search: str | bool = "robust",
    surface: str = "auto",
) -> Detection:
    """Test ``mesh`` for ``key``'s pair (module docstring); a ``Detection``.

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        settings: the surface carrier's (``SurfaceCells()``).
        search: the frame search of every part (``detect``'s argument).
        surface: ``"auto"`` (the parts by the suspect's whitened gap) or ``"both"``.
    """
    params, settings, analyses, shared = _inputs(mesh, params, settings, search, surface)
    key = Key.from_secret(key)
    alpha = decision_level(params.alpha)
    found = _surface_parts(mesh, settings, search, shared, surface)
    hits = {name: surface_detection(c, key, settings, alpha) for name, c in found.items()}
    iv = stack_intervals([key], params)
    det = searched_detection(search_frames(mesh, iv, params, search, None, analyses), params)
    names = ["intervals", *hits]
    p_parts = np.array([det.p_value] + [h.p_value for h in hits.values()])
    p, best = combine_p(p_parts, np.full(len(names), 1.0 / len(names)))
    p, carrier = float(p), names[int(best)]
    best_surface = min(hits.values(), key=lambda h: h.p_value)
    own = det.z if carrier == "intervals" else hits[carrier].z  # the winning part's z
    return det._replace(
        z=float(_one_test_z(p, own)),
        p_value=p,
        watermarked=bool(
            decide(p, det.n_intervals if own is det.z else hits[carrier].n_cells, alpha)
        ),
        carrier=carrier,
        carriers_tested=len(names),
        surface_z=float(best_surface.z),
    )


def detect_pair_affine_many(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    search: str | bool = "robust",
    surface: str = "auto",
    chunk: int | None = None,
) -> DetectionBatch:
    """``detect_pair_affine`` for K keys: the interval carrier's ``detect_many`` (on the shared
    candidates' analyses) and one product a surface part (``surface.many_detection``)."""
    params, settings, analyses, shared = _inputs(mesh, params, settings, search, surface)
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_pair_affine_many needs at least one key")
    alpha = decision_level(params.alpha)
    found = _surface_parts(mesh, settings, search, shared, surface)
    hits = {name: many_detection(c, keys, settings, alpha) for name, c in found.items()}
    options = {"chunk": chunk, "search": search}
    if analyses is not None:
        options["analyses"] = analyses
    base = detect_many_intervals(mesh, keys, params, **options)
    names = np.array(["intervals", *hits])
    p_parts = np.stack([np.asarray(base.p_value)] + [h.p_value for h in hits.values()])
    p, best = combine_p(p_parts, np.full(len(names), 1.0 / len(names)))
    z_parts = np.stack([np.asarray(base.z, np.float64)] + [h.z for h in hits.values()])
    rows = np.arange(len(keys))
    surface_best = 1 + np.argmin(p_parts[1:], axis=0)
    n_units = np.stack([np.asarray(base.n_intervals)] + [h.n_cells for h in hits.values()])
    return base._replace(
        z=_one_test_z(p, z_parts[best, rows]),
        p_value=p,
        watermarked=decide(p, n_units[best, rows], alpha),
        carrier=names[best],
        carriers_tested=len(names),
        surface_z=z_parts[surface_best, rows],
    )
