"""The crop mode's detector (opt-in, by name: ``mm.detect(..., carriers="crop")``; issue 22,
benchmarks/RESULTS-crop-local.md, sessions 13-14). Its embedding is ``crop_embed``.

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

**Detection** (``detect_crop``). The default's detection of the whitened pair
(``pair_affine.detect_pair_affine``: the interval part and the surface parts, its own exact
combination, p_pair) and the local part (``local.detect_local``: the best factor of rho,
Bonferroni over the factors, p_local) are combined by the weighted Bonferroni rule

.. math::

    p = \\min\\big(1,\\ p_{pair} / w,\\ p_{local} / (1 - w)\\big), \\qquad w = 1/2,

(``detection.candidates.combine_p``). Each term bounds its own false-alarm probability
given the suspect, so by the union bound P(p <= alpha) <= alpha whatever the parts'
dependence, as for the pair. An unmarked-for-crops mesh (the default's mark) pays a factor 2
in p against ``mm.detect``; the crop mode's own marks are the local mark and the surface mark
(``crop_embed``), or the interval mark and the local mark where the surface mark does not
take, and the pair's detector reads either of the latter. The result is the pair's
``Detection`` with the combined p, its one-test z, ``carrier`` ``"local"`` where the local
part gave p (else the pair's winning part), ``carriers_tested`` the pair's parts plus one;
``detect_crop`` also returns both parts' own results.

**The local part only where the pair does not decide** (``detect_crop(early=True)``, as
``mm.detect(..., carriers="crop")`` calls it). Where p_pair / w <= alpha the combined test
is decided (p <= p_pair / w <= alpha), whatever p_local, so the local part (a few seconds;
the pair takes a fraction of a second) is not read: the decision is the one the full test
gives, and the p reported, p_pair / w, is at least the full test's p, so still a bound on
the false-alarm probability. A marked copy that kept its frame is decided by the pair alone;
a cropped or unmarked one reads both: a sequential test, as ``combined.detect_either(early=True)``
is for the interval and surface parts. ``early=False`` (``detect_crop``'s default, for studies
of both parts) reads both always; ``detect_crop_many`` always does (its local evidence is
shared by every key).

**Many keys** (``detect_crop_many``): ``pair_affine.detect_pair_affine_many`` and
``local.detect_local_many`` (the local evidence once, ``batched.detect_sorted`` for all keys
at each factor), combined per key.
"""

from __future__ import annotations

import dataclasses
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
    "CROP_WEIGHT",
    "CropDetection",
    "CropPart",
    "detect_crop",
    "detect_crop_many",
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
#: (benchmarks/RESULTS-local-rho.md).
CROP_LOCAL = dataclasses.replace(CROP_LOCAL_05, local_rho=16, search_factors=(1.0,))
#: The local settings of each crop mode, by its ``carriers`` name.
CROP_MODES = {"crop": CROP_LOCAL, "crop-0.5": CROP_LOCAL_05}
#: The whitened pair's share w of alpha; the local part has 1 - w.
CROP_WEIGHT = 0.5


class CropDetection(NamedTuple):
    """Result of ``detect_crop``.

    Attributes:
        detection: the combined ``Detection`` (module docstring), what ``mm.detect`` returns.
        pair: the whitened pair's own ``Detection`` (``pair_affine.detect_pair_affine``).
        local: the local part's own ``local.LocalDetection`` (scalar fields), None where the
            pair decided alone (``detect_crop(early=True)``, module docstring).
    """

    detection: Detection
    pair: Detection
    local: LocalDetection | None


def _combine(pair, local, alpha):
    """``(p, carrier, z, watermarked)`` of the pair's and the local part's results, scalar or
    ``(K,)`` fields alike (module docstring)."""
    p_parts = np.stack([np.asarray(pair.p_value, np.float64), np.asarray(local.p_value)])
    p, best = combine_p(p_parts, np.array([CROP_WEIGHT, 1.0 - CROP_WEIGHT]))
    won = np.asarray(best) == 1
    carrier = np.where(won, "local", np.asarray(pair.carrier))
    own = np.where(won, local.z, pair.z)  # the winning part's own z
    # a pair's p below 1 has a usable unit in its winning part (the pair's own decision)
    units = np.where(won, local.n_intervals, 1)
    z = one_test_z(p, own, own, "intervals")
    return p, carrier, z, decide(p, units, alpha)


def detect_crop(
    mesh: Mesh,
    key,
    params: Params | None = None,
    local: LocalUnits | None = None,
    *,
    search: str | bool = "robust",
    early: bool = False,
) -> CropDetection:
    """Test ``mesh`` for ``key``'s crop-mode marks (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        local: the local carrier's settings (``CROP_LOCAL``: those ``crop_embed`` writes).
        search: the pair's frame search (``detect``'s argument); the local part needs none.
        early: stop after the pair where it decides alone (module docstring), as
            ``mm.detect`` calls it; False reads both parts always.

    Returns:
        ``CropDetection``.
    """
    params = params or Params()
    key = Key.from_secret(key)
    pair = detect_pair_affine(mesh, key, params, search=search)
    if early and pair.p_value / CROP_WEIGHT <= params.alpha:  # decided by the pair
        p = pair.p_value / CROP_WEIGHT
        det = pair._replace(
            z=float(one_test_z(p, pair.z, pair.z, "intervals")),
            p_value=float(p),
            watermarked=True,
            carriers_tested=pair.carriers_tested + 1,
        )
        return CropDetection(det, pair, None)
    found = detect_local(mesh, key, local or CROP_LOCAL, params, params.alpha)
    p, carrier, z, watermarked = _combine(pair, found, params.alpha)
    det = pair._replace(
        z=float(z),
        p_value=float(p),
        watermarked=bool(watermarked),
        carrier=str(carrier),
        carriers_tested=pair.carriers_tested + 1,
    )
    return CropDetection(det, pair, found)


def detect_crop_many(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    local: LocalUnits | None = None,
    *,
    search: str | bool = "robust",
    **options,
) -> DetectionBatch:
    """``detect_crop`` for K keys, ``(K,)`` fields: the pair's many-key detector (``options``:
    its ``chunk``, ``method``, ``pad``) and the local part's, combined per key."""
    params = params or Params()
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_crop_many needs at least one key")
    validate_mesh(mesh)
    pair = detect_pair_affine_many(mesh, keys, params, search=search, **options)
    found = detect_local_many(mesh, keys, local or CROP_LOCAL, params, params.alpha)
    p, carrier, z, watermarked = _combine(pair, found, params.alpha)
    return pair._replace(
        z=z,
        p_value=p,
        watermarked=watermarked,
        carrier=carrier,
        carriers_tested=pair.carriers_tested + 1,
    )


class CropPart:
    """The crop mode's detector for fixed keys as ``detection.scan``'s ``finish`` (as
    ``default.PairAffinePart``): ``part(mesh, None, search)`` is ``detect_crop_many(mesh,
    keys, params, search=search)``; ``whole`` (it computes the interval part itself);
    picklable."""

    whole = True

    def __init__(self, keys, params: Params | None = None, local: LocalUnits | None = None):
        self.keys = [Key.from_secret(k) for k in keys]
        self.params = params or Params()
        self.local = local

    def __call__(self, mesh: Mesh, base=None, search="robust") -> DetectionBatch:
        return detect_crop_many(mesh, self.keys, self.params, self.local, search=search)
