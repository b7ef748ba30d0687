"""The crop mode's detector (opt-in, by name: ``mm.detect(..., carriers="crop")``; issue 22,
benchmarks/RESULTS-crop-local.md, sessions 13-16). Its embedding is ``crop_embed``.

**Why a third part.** The default's two marks (``pair_affine``) hang on one global frame of
the whole model: a crop of 10 % moves that frame by up to 40 degrees and erases both
(README, the crop rows). The local carrier (``local``) cuts its units from a shape value of
the surface within a radius rho of each vertex, so a crop leaves every unit away from the
cut as it was. ``CROP_LOCAL`` is session 13's best layout of it with session 14's schedule:
``depth=8``, the residual about a centre the surface around the vertex sets; intervals of
0.75 degree with gaps of 0.375 (the local schedule's default is 1.5 and 0.75), each pooling
``interleave=2`` bins from the whole range of the coordinate, so that no crop empties a unit
and the bins stay 0.375 degree wide, as wide as session 13's (a crop moves the coordinate by
up to 0.45 degree), with about 1.7 times the units (bunny 152-157 usable, against 95); the
coordinate's spread ``h0=0.08`` (theta = pi/2 + atan(h / h0); 0.05 by default). The
schedule was chosen on the bunny and the horse (benchmarks/RESULTS-crop-tune.md). Since
session 15, rho is set per vertex (``local_rho=16``: 16 x the geometric mean of the edges
around the vertex, averaged over 16 rings, ``local_adaptive``), which a crop keeps away from
the cut, so one factor of rho serves. Until then rho was 16 median edges of the whole mesh,
with five factors 0.98-1.02 of it. On an adaptive mesh a crop moves that median by up to
35 % (dilo): held out, crops of 10 / 30 / 50 % over fish, dilo and igea were then detected
20 / 11 / 15 times of 24, and are now detected 24 / 21 / 17 times. The local part is read in
half the time (chosen on spot, the bunny and the horse; benchmarks/RESULTS-local-rho.md).
Since session 17 the detector also reads the local part with a band of rho_i left out along
each boundary loop at least 6 median rho long (a cut: a vertex there has a truncated ball,
so it lands in a random unit), beside the reading without it, at twice the p where the mesh
has such a loop (``local_cut``; a rim the mesh had when marked costs the band alone up to 2.7
z). Chosen on the bunny and the horse; held out (fish and dilo keys 20-39, igea 20-21) crops
of 10 / 30 / 50 % went from 84 / 76 / 47 of 84 to 84 / 83 / 71 (benchmarks/RESULTS-cut-band.md).

**The smooth part, for the chain** (session 16, opt-in by name: ``carriers="crop-chain"``,
``CROP_SMOOTH``). A crop followed by a 50 % simplification and a similarity loses both parts
above: the crop moves the pair's frames, and the simplification lengthens every edge by
1.4-1.5, so the local part's rho per vertex, and with it every unit, moves. Session 11's smooth
local mode keeps what a simplification keeps: its residual is each vertex's height above the
surface's own smoothing, and its rho is set by the area, with four factors that cover a 10 %
crop; it loses crops of 30 % and more, which the local part reads. The ``"crop-chain"`` mode
writes it too (``crop_embed``), weak, with its own key (``smooth_key``), and reads it third.
It is not in ``"crop"``: within the MRMS budget it reads the chain at the 10 % level on about
two thirds of the tuning meshes' trials, where it has room, and costs the local mark 0.3-1.3 z,
so some crops of 30 % (a target at 1e-6) are lost (benchmarks/RESULTS-crop-chain.md).
Since session 18 ``crop_embed`` writes it with offsets chosen by optax against a 50 %
simplification at the rule's MRMS (``smooth_optimize``); this detector reads both (the bunny,
key 20, in the mode's layout: smooth z after a crop of 10 % and the simplification 3.7-3.9 ->
5.5-5.6). ``CROP_SMOOTH_MODES`` gives each mode's smooth part (None for ``"crop"`` and
``"crop-0.5"``).

**Detection** (``detect_crop``). The default's detection of the whitened pair
(``pair_affine.detect_pair_affine``: the interval part and the surface parts, its own exact
combination, p_pair), the local part (``local.detect_local``: the best factor of rho,
Bonferroni over the factors, p_local) and the smooth part (the same detector with
``CROP_SMOOTH`` and ``smooth_key``, p_smooth) are combined by the weighted Bonferroni rule

.. math::

    p = \\min\\big(1,\\ p_{pair} / w_1,\\ p_{local} / w_2,\\ p_{smooth} / w_3\\big),
    \\qquad (w_1, w_2, w_3) = (0.5, 0.3, 0.2) = ``CROP_WEIGHTS``,

(``detection.candidates.combine_p``), and without a smooth part by the same rule with
(1/2, 1/2). The smooth part needs to decide only at the chain's level (10 %); its share was
chosen on the bunny and the horse (benchmarks/RESULTS-crop-chain.md). Each term bounds its own
false-alarm probability given the suspect, so by the union bound P(p <= alpha) <= alpha whatever
the parts' dependence, as for the pair. An unmarked-for-crops mesh (the default's mark) pays a
factor 2 in p against ``mm.detect``; the crop mode's own marks are the local mark and the
surface mark (``crop_embed``; with ``"crop-chain"`` the smooth mark too), or the interval mark
and the local marks where the surface mark does not take, and the pair's detector reads either
of the latter. The result is the pair's ``Detection`` with the combined p, its one-test z,
``carrier`` ``"local"`` or ``"smooth"`` where that part gave p (else the pair's winning part),
``carriers_tested`` the pair's parts plus one per local part; ``detect_crop`` also returns each
part's own result.

**The local parts only where the parts before do not decide** (``detect_crop(early=True)``, as
``mm.detect(..., carriers="crop")`` calls it). Where p_pair / w_1 <= alpha the combined test is
decided (p <= p_pair / w_1 <= alpha), whatever the other parts, so the local part (a few
seconds; the pair takes a fraction of a second) is not read, and likewise the smooth part where
min(p_pair / w_1, p_local / w_2) <= alpha: the decision is the one the full test gives, and the
p reported, p_pair / w, is at least the full test's p, so still a bound on the false-alarm
probability. A marked copy that kept its frame is decided by the pair alone; a cropped one reads
the first two, a chained or unmarked one all three: a sequential test, as
``combined.detect_either(early=True)`` is for the interval and surface parts. ``early=False``
(``detect_crop``'s default, for studies of every part) reads every part always;
``detect_crop_many`` always does (its local evidence is shared by every key).

**Many keys** (``detect_crop_many``): ``pair_affine.detect_pair_affine_many`` and
``local.detect_local_many`` (the local evidence once, ``batched.detect_sorted`` for all keys
at each factor), for the local part and for the smooth part (with each key's ``smooth_key``),
combined per key.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import Key
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.score import decide
from ..detection.candidates import combine_p
from ..detection.detect import Detection, DetectionBatch
from .combined import one_test_z
from .local import LocalDetection, detect_local, detect_local_many
from .local_units import LocalUnits
from .pair_affine import detect_pair_affine, detect_pair_affine_many

__all__ = [
    "CROP_LOCAL",
    "CROP_LOCAL_05",
    "CROP_MODES",
    "CROP_SMOOTH",
    "CROP_SMOOTH_MODES",
    "CROP_WEIGHT",
    "CROP_WEIGHTS",
    "CropDetection",
    "CropPart",
    "detect_crop",
    "crop_mode",
    "detect_crop_many",
    "smooth_key",
]

#: 0.5.0's local settings: one rho for the whole mesh (16 median edges) and five factors of
#: it, ``carriers="crop-0.5"``, which reads (and writes) the marks of 0.5.0's crop mode; a mark
#: of one does not read under the other's units (fish key 20, a 30 % crop: p 2e-14 with its
#: own settings, 1 with the other's; benchmarks/RESULTS-local-rho.md). Spelt out, so that it
#: stays 0.5.0's whatever ``CROP_LOCAL`` becomes.
CROP_LOCAL_05 = LocalUnits(
    depth=8.0,
    interleave=2,
    t_deg=0.75,
    eps_deg=0.375,
    h0=0.08,
    search_factors=(1.0, 0.99, 1.01, 0.98, 1.02),
)
#: The local carrier's settings in the crop mode (module docstring; session 13, section 5,
#: session 14's schedule, benchmarks/RESULTS-crop-tune.md): 0.5.0's, with session 15's rho
#: per vertex (``LocalUnits.local_rho``, 16 rings) and so one factor of it
#: (benchmarks/RESULTS-local-rho.md), and session 17's band at a cut, read at detection
#: only and beside the reading without it (``cut_band=1``, ``cut_loop=6``, ``cut_either``;
#: ``local_cut``, benchmarks/RESULTS-cut-band.md).
CROP_LOCAL = dataclasses.replace(
    CROP_LOCAL_05,
    local_rho=16,
    search_factors=(1.0,),
    cut_band=1.0,
    cut_loop=6.0,
    cut_either=True,
)
#: The local settings of each crop mode, by its ``carriers`` name.
CROP_MODES = {"crop": CROP_LOCAL, "crop-0.5": CROP_LOCAL_05, "crop-chain": CROP_LOCAL}
#: The third part of ``"crop-chain"`` (session 16): session 11's smooth local mode, each
#: vertex's height above the surface's own area-weighted smoothing at a quarter of rho, with rho
#: set by the area (0.09 sqrt(A)) and four factors 1.02^k up to 1.07, which cover a 10 % crop. A
#: simplification keeps that height and that rho, so this part reads the chain (crop 10 % + 50 %
#: simplification + similarity) that the per-vertex rho of ``CROP_LOCAL`` loses: a 50 %
#: simplification lengthens the edges by 1.4-1.5 (benchmarks/RESULTS-crop-local.md, session 11;
#: benchmarks/RESULTS-crop-chain.md). Since session 17 it is also read with a band of rho left
#: out along each boundary loop at least 2 of its (area-set) rho long, beside the reading
#: without it, as the local part is (``cut_either``): on the tuning meshes' chains (bunny,
#: horse, keys 20-22) 10 of 12 found at 10 % against 8; held out (fish, dilo, igea, keys
#: 20-24) 11 of 30 both ways, the smooth z up by a median 0.05 (benchmarks/RESULTS-cut-band.md).
CROP_SMOOTH = LocalUnits.study(
    step=1.02,
    largest=1.07,
    edge_scale=0.0,
    scale=0.09,
    h0=0.05,
    smooth=(0.0, 0.25, 0.0),
    highpass=0.25,
    rim=True,
    passes=2,
    cut_band=1.0,
    cut_loop=2.0,
    cut_either=True,
)
#: The smooth part of each crop mode, by its ``carriers`` name: only ``"crop-chain"`` has one.
CROP_SMOOTH_MODES = {"crop": None, "crop-0.5": None, "crop-chain": CROP_SMOOTH}
#: The whitened pair's share w of alpha where the mode has two parts; the local part has 1 - w.
CROP_WEIGHT = 0.5
#: The shares of alpha of the pair, the local part and the smooth part where the mode has
#: three (module docstring): the smooth part needs to decide only at the chain's level (10 %),
#: so it takes a fifth, from the local part's half: the pair keeps its half (an unmarked-for-
#: crops mesh pays a factor 2 in p, as with two parts), the local part pays 1/0.3 where it paid 2.
CROP_WEIGHTS = (0.5, 0.3, 0.2)
#: The SHA-256 domain of the smooth part's key (``smooth_key``).
SMOOTH_KEY_DOMAIN = b"meshmark-jax/crop-smooth/v1"


def crop_mode(carriers: str) -> tuple:
    """``(local, smooth)``: the settings of the crop mode named ``carriers`` (``"crop"``,
    ``"crop-0.5"`` or ``"crop-chain"``), for its embedder and its detectors."""
    return CROP_MODES[carriers], CROP_SMOOTH_MODES[carriers]


def smooth_key(key) -> Key:
    """The key of the smooth part's mark, its own domain, so that its intervals and labels are
    drawn independently of the local part's (which ``local_units.local_key`` draws from the
    same key): its own SHA-256 of the key's material."""
    material = Key.from_secret(key).material
    return Key(hashlib.sha256(SMOOTH_KEY_DOMAIN + material).digest())


def _weights(smooth) -> tuple:
    """The parts' shares of alpha: ``CROP_WEIGHTS`` with a smooth part, else two halves."""
    return CROP_WEIGHTS if smooth is not None else (CROP_WEIGHT, 1.0 - CROP_WEIGHT)


class CropDetection(NamedTuple):
    """Result of ``detect_crop``.

    Attributes:
        detection: the combined ``Detection`` (module docstring), what ``mm.detect`` returns.
        pair: the whitened pair's own ``Detection`` (``pair_affine.detect_pair_affine``).
        local: the local part's own ``local.LocalDetection`` (scalar fields), None where the
            pair decided alone (``detect_crop(early=True)``, module docstring).
        smooth: the smooth part's own ``local.LocalDetection``, None where the mode has none
            or an earlier part decided.
    """

    detection: Detection
    pair: Detection
    local: LocalDetection | None
    smooth: LocalDetection | None = None


#: The ``carrier`` a winning local or smooth part reports.
PART_NAMES = (None, "local", "smooth")


def _combine(parts, weights, alpha):
    """``(p, carrier, z, watermarked)`` of the parts' results (the pair first, then the local
    part, then the smooth part where read), scalar or ``(K,)`` fields alike, by the weighted
    Bonferroni rule over the parts read (module docstring)."""
    pair = parts[0]
    p_parts = np.stack([np.asarray(part.p_value, np.float64) for part in parts])
    p, best = combine_p(p_parts, np.asarray(weights[: len(parts)]))
    best = np.asarray(best)
    carrier, own = np.asarray(pair.carrier), np.asarray(pair.z)
    units = np.ones(best.shape, np.int64)  # a pair's p below 1 has a usable unit
    for k, part in enumerate(parts[1:], start=1):
        won = best == k
        carrier = np.where(won, PART_NAMES[k], carrier)
        own = np.where(won, part.z, own)  # the winning part's own z
        units = np.where(won, part.n_intervals, units)
    z = one_test_z(p, own, own, "intervals")
    return p, carrier, z, decide(p, units, alpha)


def _decided(parts, weights, alpha) -> bool:
    """Whether the parts read so far decide the combined test alone (module docstring)."""
    return min(float(part.p_value) / w for part, w in zip(parts, weights, strict=False)) <= alpha


def detect_crop(
    mesh: Mesh,
    key,
    params: Params | None = None,
    local: LocalUnits | None = None,
    *,
    smooth: LocalUnits | None = None,
    search: str | bool = "robust",
    early: bool = False,
) -> CropDetection:
    """Test ``mesh`` for ``key``'s crop-mode marks (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        local: the local carrier's settings (``CROP_LOCAL``: those ``crop_embed`` writes).
        smooth: the smooth part's settings (``CROP_SMOOTH`` for ``"crop-chain"``; None, the
            default: no smooth part, as ``"crop"`` and ``"crop-0.5"``, ``CROP_SMOOTH_MODES``).
        search: the pair's frame search (``detect``'s argument); the local parts need none.
        early: stop after the pair, then after the local part, where the parts read decide
            alone (module docstring), as ``mm.detect`` calls it; False reads every part.

    Returns:
        ``CropDetection``.
    """
    params = params or Params()
    key = Key.from_secret(key)
    weights = _weights(smooth)
    pair = detect_pair_affine(mesh, key, params, search=search)
    if early and _decided([pair], weights, params.alpha):  # decided by the pair
        p = pair.p_value / weights[0]
        det = pair._replace(
            z=float(one_test_z(p, pair.z, pair.z, "intervals")),
            p_value=float(p),
            watermarked=True,
            carriers_tested=pair.carriers_tested + len(weights) - 1,
        )
        return CropDetection(det, pair, None)
    parts = [pair, detect_local(mesh, key, local or CROP_LOCAL, params, params.alpha)]
    if smooth is not None and not (early and _decided(parts, weights, params.alpha)):
        parts.append(detect_local(mesh, smooth_key(key), smooth, params, params.alpha))
    p, carrier, z, watermarked = _combine(parts, weights, params.alpha)
    det = pair._replace(
        z=float(z),
        p_value=float(p),
        watermarked=bool(watermarked),
        carrier=str(carrier),
        carriers_tested=pair.carriers_tested + len(weights) - 1,
    )
    return CropDetection(det, pair, parts[1], parts[2] if len(parts) > 2 else None)


def detect_crop_many(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    local: LocalUnits | None = None,
    *,
    smooth: LocalUnits | None = None,
    search: str | bool = "robust",
    **options,
) -> DetectionBatch:
    """``detect_crop`` for K keys, ``(K,)`` fields: the pair's many-key detector (``options``:
    its ``chunk``, ``method``, ``pad``) and the local parts', every part read for every key,
    combined per key."""
    params = params or Params()
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_crop_many needs at least one key")
    validate_mesh(mesh)
    weights = _weights(smooth)
    parts = [
        detect_pair_affine_many(mesh, keys, params, search=search, **options),
        detect_local_many(mesh, keys, local or CROP_LOCAL, params, params.alpha),
    ]
    if smooth is not None:
        chained = [smooth_key(k) for k in keys]
        parts.append(detect_local_many(mesh, chained, smooth, params, params.alpha))
    p, carrier, z, watermarked = _combine(parts, weights, params.alpha)
    return parts[0]._replace(
        z=z,
        p_value=p,
        watermarked=watermarked,
        carrier=carrier,
        carriers_tested=parts[0].carriers_tested + len(weights) - 1,
    )


class CropPart:
    """The crop mode's detector for fixed keys as ``detection.scan``'s ``finish`` (as
    ``default.PairAffinePart``): ``part(mesh, None, search)`` is ``detect_crop_many(mesh,
    keys, params, local, smooth=smooth, search=search)``; ``whole`` (it computes the interval
    part itself); picklable."""

    whole = True

    def __init__(
        self,
        keys,
        params: Params | None = None,
        local: LocalUnits | None = None,
        smooth: LocalUnits | None = None,
    ):
        self.keys = [Key.from_secret(k) for k in keys]
        self.params = params or Params()
        self.local = local
        self.smooth = smooth

    def __call__(self, mesh: Mesh, base=None, search="robust") -> DetectionBatch:
        return detect_crop_many(
            mesh, self.keys, self.params, self.local, smooth=self.smooth, search=search
        )
