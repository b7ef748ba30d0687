"""The embedding rule (sec. 3.2, eq 5): G1/G2 offsets and the radial move.

In an interval labelled +1, G1 moves vertices of the right tail (d_r > b sigma_l) into
(0, b sigma_l) by lowering their radius; sigma_l, computed from the negative residuals, is
left (almost) intact. G2 mirrors it for -1 on the left tail. A radial change in the canonical
frame is a scaling about the centroid in the input frame, so a vertex v moves along
(v - K) / |v - K| (``radial_move``).

Both embedders use this module: ``embed`` runs the rule pass after pass, and the optimiser
(``optimize``) starts from it (``init="rule"``) and moves its result with ``radial_move``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..core.carrier import Carrier
from ..core.keys import LabelledIntervals
from ..core.statistics import (
    Samples,
    Thresholds,
    Units,
    interval_statistics,
    interval_units,
    per_vertex,
    tail_indicators,
    unit_statistics,
)

__all__ = [
    "carrier_offsets",
    "carrier_usable",
    "radial_move",
    "rule_offsets",
    "unit_offsets",
    "usable_count",
]


@partial(jax.jit, static_argnames=("thresholds", "target", "reach"))
def rule_offsets(
    samples: Samples,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    target: float,
    reach: float,
) -> jax.Array:
    """Radial offsets of one G1/G2 pass (eq 5) over the key's theta-intervals, ``(n,)``.

    ``unit_offsets`` of the paper's carrier (``statistics.interval_units``); arguments as
    there, with ``samples`` (``Analysis.samples``) and the key's ``(M,)`` labelled intervals.
    """
    units = interval_units(samples, intervals)
    return unit_offsets(samples.d, units, thresholds, target, reach)


def unit_offsets(
    d: jax.Array, units: Units, thresholds: Thresholds, target: float, reach: float
) -> jax.Array:
    """Radial offsets of one G1/G2 pass (eq 5) over any carrier's units, ``(n,) float32``.

    A vertex in a usable +1 unit with b sigma_l < d_r < reach b sigma_l gets the offset that
    puts it at d_r = target * b sigma_l (G1); -1 units mirror this on the left tail with
    sigma_r (G2); every other vertex keeps its radius.

    Args:
        d: ``(n,)`` residuals d_r (0 where not valid).
        units: the carrier's ``Units`` for the key.
        thresholds: ``b`` and ``min_vertices``.
        target: where a moved vertex lands, in units of the threshold b sigma.
        reach: only tail vertices within ``reach`` thresholds move (``inf``: all).
    """
    stats = unit_statistics(d, units, thresholds)
    idx = units.index
    labels = per_vertex(jnp.asarray(units.labels).astype(jnp.float32), idx)
    usable = per_vertex(stats.usable, idx, False)
    sigma_l, sigma_r = per_vertex(stats.sigma_l, idx), per_vertex(stats.sigma_r, idx)
    right, left = tail_indicators(d, sigma_l, sigma_r, thresholds.b)
    thr_r, thr_l = thresholds.b * sigma_l, thresholds.b * sigma_r
    g1 = usable & (labels > 0) & right & (d < reach * thr_r)
    g2 = usable & (labels < 0) & left & (d > -reach * thr_l)
    delta = jnp.where(g1, target * thr_r - d, 0.0)
    return jnp.where(g2, -target * thr_l - d, delta)


@partial(jax.jit, static_argnames=("carrier", "thresholds", "target", "reach"))
def carrier_offsets(
    carrier: Carrier, samples: Samples, plan, thresholds: Thresholds, target: float, reach: float
) -> jax.Array:
    """``unit_offsets`` of one key's plan under ``carrier`` (``core.carrier``), ``(n,)``."""
    return unit_offsets(samples.d, carrier.units(samples, plan), thresholds, target, reach)


@partial(jax.jit, static_argnames=("carrier", "thresholds"))
def carrier_usable(carrier: Carrier, samples: Samples, plan, thresholds: Thresholds):
    """How many of one key's units under ``carrier`` are usable, ``() int``."""
    stats = unit_statistics(samples.d, carrier.units(samples, plan), thresholds)
    return jnp.sum(stats.usable)


@partial(jax.jit, static_argnames=("thresholds",))
def usable_count(
    samples: Samples, intervals: LabelledIntervals, thresholds: Thresholds
) -> jax.Array:
    """How many of the key's intervals are usable (``statistics.usable_rule``), ``() int``."""
    return jnp.sum(interval_statistics(samples, intervals, thresholds).usable)


def radial_move(vertices: np.ndarray, center: np.ndarray, delta_r: np.ndarray) -> np.ndarray:
    """Move each vertex by ``delta_r`` along its ray from ``center`` (float64, new array).

    Args:
        vertices: ``(n, 3)`` positions; center: ``(3,)``; delta_r: ``(n,)`` radial offsets in
            the same units. Rows with no offset stay bit-identical.
    """
    x = vertices - center
    r = np.linalg.norm(x, axis=1)
    step = np.where((r > 0) & (delta_r != 0), delta_r / np.where(r > 0, r, 1.0), 0.0)
    return vertices + x * step[:, None]
