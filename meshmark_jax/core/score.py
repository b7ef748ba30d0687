"""The detection score (sec. 3.3): D_w (eqs 14-15), its conditional null, z and p-values.

The paper compares D_w with a fixed threshold near G(-b) = 0.274 (b = 0.6). Real residuals
are heavy-tailed, and the D_w of unmarked real meshes over random keys is about 0.14 (fandisk)
to 0.25 (fish), a different value for every mesh, so no fixed threshold works. We calibrate
against the suspect mesh itself, exactly, conditionally on the key's interval positions:

For an unmarked mesh (or one marked with another key) the labels w_j = +-1 are independent
fair coins given the mesh and the interval positions. With p_r,j and p_l,j the right and left
tail fractions of interval j over the M usable intervals,

    D_w = (1/M) sum_j [w_j = 1] p_r,j + [w_j = -1] p_l,j
        = mu + (1/M) sum_j w_j (p_r,j - p_l,j) / 2,          mu = (1/M) sum_j (p_r,j + p_l,j)/2

so under the null D_w - mu is a Rademacher sum with standard deviation
sd = sqrt(sum_j ((p_r,j - p_l,j)/2)^2) / M. The score is z = (mu - D_w) / sd (embedding
lowers D_w, eq 17). Two classical bounds hold for any weighted Rademacher sum and so bound
the false-alarm probability P(z >= x) whatever the mesh: Hoeffding's exp(-x^2 / 2), and
Pinelis's (1994) (2 e^3 / 9) (1 - Phi(x)), tighter in the far tail. ``p_value_from_z`` is the
smaller of the two. No Gaussian assumption is made; the only assumption is that the key's
labels are independent of the mesh, which holds unless the mesh was made with knowledge of
the key. The decision is p_value <= alpha.

The formula is written once, on interval statistics: the hard detector, the many-key
detector and the soft detector (which feeds it smooth counts) all end in
``detection_from_stats``.
"""

from __future__ import annotations

import math
from statistics import NormalDist  # the standard library's, not .statistics
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .keys import LabelledIntervals
from .statistics import (
    IntervalStats,
    Samples,
    Thresholds,
    Units,
    interval_units,
    unit_statistics,
)

__all__ = [
    "PINELIS_C",
    "DetectionArrays",
    "detection_arrays",
    "detection_from_stats",
    "detection_units",
    "normal_isf",
    "normal_sf",
    "p_value_from_z",
    "score_one",
    "tail_fractions",
    "z_threshold",
]

#: Pinelis's constant: P(sum a_i e_i >= x) <= PINELIS_C (1 - Phi(x)) when sum a_i^2 = 1.
PINELIS_C = 2.0 * math.e**3 / 9.0


class DetectionArrays(NamedTuple):
    """Jit-side detection result for one key (scalars) or many (``(K,)`` arrays).

    Attributes:
        ratio: D_w (eq 15).
        z: (null_mean - ratio) / null_sd.
        null_mean, null_sd: mean and standard deviation of D_w under the null.
        n_intervals: usable labelled intervals (N(M) in eq 15), ``int32``.
    """

    ratio: jax.Array
    z: jax.Array
    null_mean: jax.Array
    null_sd: jax.Array
    n_intervals: jax.Array


def tail_fractions(stats: IntervalStats) -> tuple[jax.Array, jax.Array]:
    """Right and left tail fractions N(I_r)/N(I) and N(I_l)/N(I), ``(M,)`` each.

    The floor 1e-6 on N(I) only matters for soft (fractional) counts: a hard count is 0 (and
    so are its tails) or at least 1.
    """
    n = jnp.maximum(stats.count, 1e-6)
    return stats.tail_r / n, stats.tail_l / n


def detection_from_stats(
    stats: IntervalStats, labels: jax.Array, eps: float = 0.0
) -> DetectionArrays:
    """D_w (eqs 14-15) and its conditional null from one key's ``(M,)`` interval statistics.

    Args:
        stats: hard counts (``interval_statistics``, ``batched.sorted_statistics``) or soft
            ones (``soft.soft_ratio``).
        labels: ``(M,)`` the key's labels w_j (+1, -1; 0 for padding).
        eps: added to the null variance under the root (keeps the soft gradient finite).
    """
    p_r, p_l = tail_fractions(stats)
    use = stats.usable.astype(p_r.dtype)
    m = jnp.sum(use)
    mm = jnp.maximum(m, 1.0)
    labels = jnp.asarray(labels)
    signal = jnp.where(labels == 1, p_r, p_l)  # eq 14
    ratio = jnp.sum(use * signal) / mm  # eq 15
    null_mean = jnp.sum(use * 0.5 * (p_r + p_l)) / mm
    half = 0.5 * (p_r - p_l)
    var = jnp.sum(use * half * half)
    if eps:  # null_sd > 0: the division needs no guard
        null_sd = jnp.sqrt(var + eps) / mm
        z = jnp.where(var > 0, (null_mean - ratio) / null_sd, 0.0)
    else:
        null_sd = jnp.sqrt(var) / mm
        ok = null_sd > 0
        z = jnp.where(ok, (null_mean - ratio) / jnp.where(ok, null_sd, 1.0), 0.0)
    return DetectionArrays(ratio, z, null_mean, null_sd, m.astype(jnp.int32))


def detection_arrays(
    samples: Samples, intervals: LabelledIntervals, thresholds: Thresholds
) -> DetectionArrays:
    """D_w (eqs 14-15) and its conditional null for one key (pure; jit and vmap it).

    Args:
        samples: ``(n,)`` theta, d_r and validity (``Analysis.samples``).
        intervals: one key's ``(M,)`` labelled intervals.
        thresholds: static settings ``b`` and ``min_vertices``.
    """
    return detection_units(samples.d, interval_units(samples, intervals), thresholds)


def detection_units(d: jax.Array, units: Units, thresholds: Thresholds) -> DetectionArrays:
    """D_w and its null for one key's units of any carrier (pure; jit and vmap it).

    Args:
        d: ``(n,)`` residuals d_r (0 where not valid).
        units: the carrier's ``Units`` for this key.
        thresholds: static settings ``b`` and ``min_vertices``.
    """
    return detection_from_stats(unit_statistics(d, units, thresholds), units.labels)


#: ``detection_arrays`` compiled once: the one-key detector and the frame search share it.
score_one = jax.jit(detection_arrays, static_argnames=("thresholds",))

_erfc = np.frompyfunc(math.erfc, 1, 1)
_inv_cdf = np.frompyfunc(NormalDist().inv_cdf, 1, 1)


def normal_sf(z) -> np.ndarray:
    """1 - Phi(z), elementwise (float64; ``math.erfc``, so no SciPy on the detection path)."""
    z = np.asarray(z, np.float64)
    return np.asarray(0.5 * _erfc(z / math.sqrt(2.0)), np.float64)


def normal_isf(p) -> np.ndarray:
    """The z with 1 - Phi(z) = p, for p in (0, 1), elementwise (``NormalDist.inv_cdf``)."""
    p = np.asarray(p, np.float64)
    return np.asarray(-_inv_cdf(p), np.float64)


def p_value_from_z(z) -> np.ndarray:
    """Bound on P(Z_null >= z): min(1, exp(-z^2/2), PINELIS_C (1 - Phi(z))), elementwise."""
    z = np.asarray(z, np.float64)
    zp = np.maximum(z, 0.0)
    p = np.minimum(np.exp(-0.5 * zp * zp), PINELIS_C * normal_sf(zp))
    return np.where(z > 0, np.minimum(p, 1.0), 1.0)


def z_from_p(p) -> np.ndarray:
    """The inverse of ``p_value_from_z``: the smallest z whose bound is <= ``p``, elementwise.

    Used to report a combined p-value (a multiple test over frames or objects) as the z of
    one test, and, at ``p = alpha``, as the decision's z level. ``p = 1`` maps to 0.
    """
    p = np.clip(np.asarray(p, np.float64), 1e-300, 1.0)
    hoeffding = np.sqrt(2.0 * np.log(1.0 / p))
    pinelis = np.where(p < PINELIS_C / 2, normal_isf(np.minimum(p / PINELIS_C, 0.5)), 0.0)
    return np.where(p < 1.0, np.minimum(hoeffding, np.where(pinelis > 0, pinelis, np.inf)), 0.0)


def z_threshold(alpha: float) -> float:
    """The smallest z whose ``p_value_from_z`` is <= ``alpha`` (the decision's z level)."""
    return float(z_from_p(alpha))


def decide(p_value, n_intervals, alpha: float):
    """The decision of every detector: ``p_value <= alpha`` with at least one usable unit
    (elementwise; a Python bool for scalars)."""
    out = (np.asarray(p_value) <= alpha) & (np.asarray(n_intervals) > 0)
    return bool(out) if out.ndim == 0 else out
