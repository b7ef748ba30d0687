"""The detector of ``triple_embed``'s marks (experimental, opt-in; issue 22, session 13).

``detect_triple`` tests the parts a mesh may carry for one key, each by its own detector,
and combines their p-values by the weighted Bonferroni rule

.. math::

    p = \\min\\big(1,\\ \\min_k p_k / w_k\\big), \\qquad \\sum_k w_k = 1,

with k over the interval carrier (``detection.detect.detect``, its frame search), the
surface carrier (``surface.detect_surface``, its candidate surfaces) and the local carrier
(``local.detect_local``, its Bonferroni over the factors of rho). Each p_k bounds its own
false-alarm probability, so by the union bound P(p <= alpha) <= sum_k w_k alpha = alpha,
whatever the parts' dependence (``combined``'s argument with three terms;
``detection.candidates.combine_p`` computes it). ``TRIPLE_WEIGHTS`` are a third each;
``LOCAL_PAIR_WEIGHTS`` a half each for the local pair. With a third each, an unattacked mesh
pays at most a factor 3 in p on its best part (about 0.2 in z at 1e-6).

The interval and surface parts share their candidate surfaces (``combined.detect_either``,
whose own weight is not used here: only its parts' p-values are read). ``detect_triple_many``
is the many-key path for the null studies: ``detection.detect.detect_many`` for the
intervals, ``surface_search.score_candidates`` for the surface (evidence once) and
``local.detect_local_many`` for the local part.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import Key
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.score import z_from_p
from ..detection.candidates import combine_p
from .combined import detect_either
from .local import detect_local, detect_local_many, local_evidence
from .local_units import LocalUnits
from .surface import detect_surface
from .surface_cells import SurfaceCells, surface_labels_many
from .surface_search import score_candidates, surface_candidates

__all__ = [
    "LOCAL_PAIR_PARTS",
    "LOCAL_PAIR_WEIGHTS",
    "TRIPLE_PARTS",
    "TRIPLE_WEIGHTS",
    "TripleDetection",
    "check_parts",
    "detect_triple",
    "detect_triple_many",
    "triple_weights",
]

#: The marks of the triple, in the order ``triple_embed`` writes them.
TRIPLE_PARTS = ("intervals", "local", "surface")
#: The lever "local mark in place of the interval mark".
LOCAL_PAIR_PARTS = ("local", "surface")
#: (intervals, local, surface): a third of alpha each.
TRIPLE_WEIGHTS = (1 / 3, 1 / 3, 1 / 3)
#: (local, surface): a half each.
LOCAL_PAIR_WEIGHTS = (0.5, 0.5)


class TripleDetection(NamedTuple):
    """Result of ``detect_triple`` (scalars) or ``detect_triple_many`` (``(K,)`` arrays).

    Attributes:
        p_value: the weighted Bonferroni bound (module docstring).
        z: ``score.z_from_p(p_value)``.
        watermarked: ``p_value <= alpha``.
        carrier: the part that gave ``p_value``.
        parts: the parts tested, in the order of ``p_parts`` and ``weights``.
        weights: each part's share of alpha.
        p_parts: ``(P,)`` or ``(K, P)`` each part's own p-value.
        z_parts: the same, each part's own z.
        alpha: the decision level.
    """

    p_value: object
    z: object
    watermarked: object
    carrier: object
    parts: tuple
    weights: tuple
    p_parts: np.ndarray
    z_parts: np.ndarray
    alpha: float


def check_parts(parts) -> tuple:
    """``parts`` as a tuple, one of ``TRIPLE_PARTS`` and ``LOCAL_PAIR_PARTS``."""
    parts = tuple(parts)
    if parts not in (TRIPLE_PARTS, LOCAL_PAIR_PARTS):
        raise MeshmarkError(f"parts must be {TRIPLE_PARTS} or {LOCAL_PAIR_PARTS}, got {parts}")
    return parts


def triple_weights(parts, weights=None) -> tuple:
    """The parts' weights: ``weights`` checked (positive, summing to 1), or the defaults."""
    parts = check_parts(parts)
    if weights is None:
        weights = TRIPLE_WEIGHTS if parts == TRIPLE_PARTS else LOCAL_PAIR_WEIGHTS
    weights = tuple(float(w) for w in weights)
    if len(weights) != len(parts) or min(weights) <= 0 or abs(sum(weights) - 1.0) > 1e-12:
        raise MeshmarkError(f"weights must be {len(parts)} positive numbers summing to 1")
    return weights


def _finish(p_parts, z_parts, parts, weights, alpha) -> TripleDetection:
    p_parts = np.asarray(p_parts, np.float64)  # (P,) or (P, K)
    p, best = combine_p(p_parts, np.asarray(weights))
    carrier = np.asarray(parts)[best]
    z = z_from_p(p)
    if p_parts.ndim == 1:
        p, z, carrier = float(p), float(z), str(carrier)
    return TripleDetection(
        p, z, p <= alpha, carrier, parts, weights, p_parts.T, np.asarray(z_parts).T, alpha
    )


def detect_triple(
    mesh: Mesh,
    key,
    params: Params | None = None,
    local: LocalUnits | None = None,
    settings: SurfaceCells | None = None,
    *,
    parts=TRIPLE_PARTS,
    weights=None,
    search: str | bool = "robust",
) -> TripleDetection:
    """Test ``mesh`` for ``key``'s ``parts`` (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's (``Params()``); its ``alpha`` is the level.
        local: the local carrier's settings (``LocalUnits(depth=8)`` if omitted, as
            ``triple_embed.choose_triple``).
        settings: the surface carrier's (``SurfaceCells()``).
        parts: ``TRIPLE_PARTS`` or ``LOCAL_PAIR_PARTS``.
        weights: each part's share of alpha (``triple_weights``).
        search: the interval and surface detectors' search.

    Returns:
        ``TripleDetection`` (scalars).
    """
    params = params or Params()
    weights = triple_weights(parts, weights)
    local = local or LocalUnits(depth=8.0)
    key = Key.from_secret(key)
    found = detect_local(mesh, key, local, params, params.alpha)
    if "intervals" in parts:
        both = detect_either(mesh, key, params, settings, search=search)
        p_s, z_s = both.surface.p_value, both.surface.z
        p_i, z_i = both.intervals.p_value, both.intervals.z
        p_parts, z_parts = [p_i, found.p_value, p_s], [z_i, found.z, z_s]
    else:
        surface = detect_surface(mesh, key, settings, params.alpha, search=search)
        p_parts, z_parts = [found.p_value, surface.p_value], [found.z, surface.z]
    return _finish(p_parts, z_parts, tuple(parts), weights, params.alpha)


def detect_triple_many(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    local: LocalUnits | None = None,
    settings: SurfaceCells | None = None,
    *,
    parts=TRIPLE_PARTS,
    weights=None,
    search: str | bool = "robust",
    chunk: int = 500,
) -> TripleDetection:
    """``detect_triple`` for K keys: each part's evidence once, its keys in chunks of
    ``chunk`` (the surface labels of many keys at once are large). ``(K,)`` fields."""
    from ..detection.detect import detect_many

    params = params or Params()
    weights = triple_weights(parts, weights)
    local = local or LocalUnits(depth=8.0)
    settings = settings or SurfaceCells()
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_triple_many needs at least one key")
    validate_mesh(mesh)
    evidence = local_evidence(mesh, local, params)
    found = surface_candidates(mesh, settings, search)
    rows = {name: ([], []) for name in parts}
    for start in range(0, len(keys), chunk):
        block = keys[start : start + chunk]
        loc = detect_local_many(mesh, block, local, params, params.alpha, evidence)
        hit = score_candidates(found, surface_labels_many(block, settings))
        got = {"local": (loc.p_value, loc.z), "surface": (hit.p_value, hit.z)}
        if "intervals" in parts:
            batch = detect_many(mesh, block, params, search=search)
            got["intervals"] = (batch.p_value, batch.z)
        for name in parts:
            rows[name][0].append(np.asarray(got[name][0], np.float64))
            rows[name][1].append(np.asarray(got[name][1], np.float64))
    p_parts = np.stack([np.concatenate(rows[n][0]) for n in parts])
    z_parts = np.stack([np.concatenate(rows[n][1]) for n in parts])
    return _finish(p_parts, z_parts, tuple(parts), weights, params.alpha)
