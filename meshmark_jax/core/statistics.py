"""Per-interval statistics shared by the embedder, the detectors and the soft detector.

For each labelled interval Theta_j of one key: the vertex count N(I(Theta_j)), the left and
right variance estimators sigma_l^2, sigma_r^2 of d_r (eqs 6-7, no mean subtraction, as
written), and the two tail counts N(I_r) = #{d_r > b sigma_l} and N(I_l) = #{d_r < -b sigma_r}
(eqs 9-10). Everything is one pass of ``segment_sum`` over the vertices, jit-compiled for one
key; callers ``vmap`` over keys.

The pieces every statistic is built from live here once: ``sigma_estimate`` (eqs 6-7),
``tail_indicators`` (the sets I_r and I_l of eqs 9-10, hard or smooth) and ``usable_rule``.
``unit_statistics`` combines them with hard counts; the many-key detector
(``batched.sorted_statistics``) and the soft detector (``soft.soft_ratio``) feed them their
own counts, so the three can never disagree about what an interval's tail is.

The statistics read *units*, not intervals: a carrier (``carrier``) says which unit each vertex
belongs to and which label each unit carries (``Units``). The paper's polar-angle intervals are
one carrier (``interval_units``); ``interval_statistics`` is ``unit_statistics`` of theirs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .keys import LabelledIntervals

__all__ = [
    "IntervalStats",
    "Samples",
    "Thresholds",
    "UnitStats",
    "Units",
    "interval_index",
    "interval_statistics",
    "interval_units",
    "unit_statistics",
    "interval_sum",
    "per_vertex",
    "sigma_estimate",
    "tail_indicators",
    "usable_rule",
]


class Samples(NamedTuple):
    """What the statistics read of a mesh: one value per vertex (a pytree, ``(n,)`` fields).

    Attributes:
        theta: ``float32`` polar angles in the canonical frame.
        d: ``float32`` residuals d_r = r - H r (eq 3), 0 where not valid.
        valid: ``bool`` vertices taking part.
    """

    theta: jax.Array
    d: jax.Array
    valid: jax.Array


class Thresholds(NamedTuple):
    """The static settings of the statistics (hashable: a ``jit`` static argument).

    Attributes:
        b: tail threshold in sigmas (eqs 9-10).
        min_vertices: minimum vertex count of a usable interval.
    """

    b: float
    min_vertices: int

    @classmethod
    def of(cls, params) -> Thresholds:
        """The thresholds of a ``Params``."""
        return cls(params.b, params.min_vertices)


class IntervalStats(NamedTuple):
    """Statistics of the ``M`` labelled intervals of one key (each field ``(M,)``).

    Attributes:
        count: N(I(Theta_j)), vertices with theta in [start, end).
        n_neg: #{d_r < 0}; n_pos: #{d_r > 0}.
        sigma_l: sqrt of eq 6; sigma_r: sqrt of eq 7.
        tail_r: N(I_r) = #{d_r > b sigma_l}; tail_l: N(I_l) = #{d_r < -b sigma_r}.
        usable: label != 0, count >= min_vertices, and at least two values on each side.
    """

    count: jax.Array
    n_neg: jax.Array
    n_pos: jax.Array
    sigma_l: jax.Array
    sigma_r: jax.Array
    tail_r: jax.Array
    tail_l: jax.Array
    usable: jax.Array


#: The statistics of a carrier's units (the name of 0.2.0, when every unit was an interval).
UnitStats = IntervalStats


class Units(NamedTuple):
    """One key's units on one mesh: what a carrier hands the statistics (a pytree).

    Attributes:
        index: ``(n,) int32`` the unit of each vertex, ``M`` for a vertex in none (or not
            valid).
        labels: ``(M,)`` the key's label of each unit: +1, -1, or 0 for a unit not used
            (padding).
    """

    index: jax.Array
    labels: jax.Array


def interval_index(theta: jax.Array, valid: jax.Array, intervals: LabelledIntervals) -> jax.Array:
    """Index j of the labelled interval holding each vertex, ``(n,) int32``; M if none.

    Args:
        theta: ``(n,)`` polar angles.
        valid: ``(n,) bool`` vertices taking part.
        intervals: one key's ``LabelledIntervals`` (``(M,)`` fields, sorted, disjoint).
    """
    starts = jnp.asarray(intervals.starts)
    ends = jnp.asarray(intervals.ends)
    m = starts.shape[0]
    j = jnp.searchsorted(starts, theta, side="right") - 1
    jc = jnp.clip(j, 0, m - 1)
    inside = (j >= 0) & (theta < ends[jc]) & valid
    return jnp.where(inside, jc, m).astype(jnp.int32)


def interval_sum(x: jax.Array, idx: jax.Array, m: int, dtype=jnp.float32) -> jax.Array:
    """Sum of ``x (n,)`` over each of the ``m`` intervals (``idx`` from ``interval_index``)."""
    return jax.ops.segment_sum(x.astype(dtype), idx, num_segments=m + 1)[:m]


def per_vertex(values: jax.Array, idx: jax.Array, fill=0.0) -> jax.Array:
    """Each vertex's value of its interval, ``(n,)``: ``values[idx]``, ``fill`` outside."""
    return jnp.concatenate([values, jnp.full((1,), fill, values.dtype)])[idx]


def sigma_estimate(sum_sq: jax.Array, n: jax.Array, eps: float = 0.0) -> jax.Array:
    """sigma_l or sigma_r of eqs 6-7: sqrt(sum d_r^2 / max(n - 1, 1)) over one side.

    Args:
        sum_sq: sum of d_r^2 over the interval's negative (eq 6) or positive (eq 7) values.
        n: how many values that side holds (a count, or a soft count).
        eps: added under the root, so that its gradient stays finite at 0 (soft counts).
    """
    var = sum_sq / jnp.maximum(n - 1.0, 1.0)
    return jnp.sqrt(var + eps) if eps else jnp.sqrt(var)


def tail_indicators(
    d: jax.Array, sigma_l: jax.Array, sigma_r: jax.Array, b: float, tau: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """Membership of the tails I_r = {d_r > b sigma_l} and I_l = {d_r < -b sigma_r} (eqs 9-10).

    Args:
        d: ``(n,)`` residuals; sigma_l, sigma_r: ``(n,)`` each vertex's interval's sigmas.
        b: tail threshold in sigmas.
        tau: ``None`` for the indicators themselves (bool); else each indicator becomes a
            logistic sigmoid of width ``tau`` sigmas (the soft detector).

    Returns:
        ``(right, left)``, ``(n,)`` each.
    """
    if tau is None:
        return d > b * sigma_l, d < -(b * sigma_r)
    right = jax.nn.sigmoid((d - b * sigma_l) / (tau * sigma_l))
    left = jax.nn.sigmoid((-b * sigma_r - d) / (tau * sigma_r))
    return right, left


def usable_rule(
    labels: jax.Array, count: jax.Array, n_neg: jax.Array, n_pos: jax.Array, min_vertices: int
) -> jax.Array:
    """Intervals that take part: labelled, ``min_vertices`` vertices, two values a side."""
    return (labels != 0) & (count >= min_vertices) & (n_neg >= 2) & (n_pos >= 2)


def interval_units(samples: Samples, intervals: LabelledIntervals) -> Units:
    """The paper's carrier: each vertex's unit is the labelled theta-interval holding it."""
    return Units(
        interval_index(samples.theta, samples.valid, intervals), jnp.asarray(intervals.labels)
    )


def interval_statistics(
    samples: Samples, intervals: LabelledIntervals, thresholds: Thresholds
) -> IntervalStats:
    """``unit_statistics`` of the key's labelled theta-intervals (``interval_units``)."""
    return unit_statistics(samples.d, interval_units(samples, intervals), thresholds)


def unit_statistics(d: jax.Array, units: Units, thresholds: Thresholds) -> UnitStats:
    """Counts, sigma estimators (eqs 6-7) and tail counts (eqs 9-10) of every unit.

    Args:
        d: ``(n,)`` residuals d_r of the vertices (0 where not valid).
        units: the carrier's ``Units`` (``(n,)`` index, ``(M,)`` labels).
        thresholds: ``b`` and ``min_vertices``.

    Returns:
        ``UnitStats`` with ``(M,)`` fields.
    """
    m = units.labels.shape[0]
    idx = units.index
    d = d.astype(jnp.float32)

    def seg(x):
        return interval_sum(x, idx, m)

    neg, pos = d < 0, d > 0
    count = seg(jnp.ones_like(d))
    n_neg, n_pos = seg(neg), seg(pos)
    sigma_l = sigma_estimate(seg(jnp.where(neg, d * d, 0.0)), n_neg)  # eq 6
    sigma_r = sigma_estimate(seg(jnp.where(pos, d * d, 0.0)), n_pos)  # eq 7
    right, left = tail_indicators(
        d, per_vertex(sigma_l, idx), per_vertex(sigma_r, idx), thresholds.b
    )
    tail_r, tail_l = seg(right), seg(left)  # N(I_r), N(I_l): eqs 9-10
    usable = usable_rule(jnp.asarray(units.labels), count, n_neg, n_pos, thresholds.min_vertices)
    return IntervalStats(count, n_neg, n_pos, sigma_l, sigma_r, tail_r, tail_l, usable)
