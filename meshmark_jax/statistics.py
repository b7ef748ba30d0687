"""Per-interval statistics shared by the embedder, the detector and the soft detector.

For each labelled interval Theta_j of one key: the vertex count N(I(Theta_j)), the left and
right variance estimators sigma_l^2, sigma_r^2 of d_r (eqs 6-7, no mean subtraction, as
written), and the two tail counts N(I_r) = #{d_r > b sigma_l} and N(I_l) = #{d_r < -b sigma_r}
(eqs 9-10). Everything is one pass of ``segment_sum`` over the vertices, jit-compiled for one
key; callers ``vmap`` over keys.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .keys import LabelledIntervals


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


def interval_statistics(
    theta: jax.Array,
    d: jax.Array,
    valid: jax.Array,
    intervals: LabelledIntervals,
    b: float,
    min_vertices: int,
) -> IntervalStats:
    """Counts, sigma estimators (eqs 6-7) and tail counts (eqs 9-10) of every interval.

    Args:
        theta: ``(n,) float32`` polar angles in the canonical frame.
        d: ``(n,) float32`` residuals d_r = r - H r (eq 3).
        valid: ``(n,) bool``.
        intervals: one key's labelled intervals, ``(M,)`` fields.
        b: tail threshold in sigmas.
        min_vertices: minimum count of a usable interval.

    Returns:
        ``IntervalStats`` with ``(M,)`` fields.
    """
    m = intervals.starts.shape[0]
    idx = interval_index(theta, valid, intervals)
    d = d.astype(jnp.float32)

    def seg(x):
        return jax.ops.segment_sum(x.astype(jnp.float32), idx, num_segments=m + 1)[:m]

    neg, pos = d < 0, d > 0
    count = seg(jnp.ones_like(d))
    n_neg, n_pos = seg(neg), seg(pos)
    sigma_l = jnp.sqrt(seg(jnp.where(neg, d * d, 0.0)) / jnp.maximum(n_neg - 1.0, 1.0))  # eq 6
    sigma_r = jnp.sqrt(seg(jnp.where(pos, d * d, 0.0)) / jnp.maximum(n_pos - 1.0, 1.0))  # eq 7
    pad = jnp.zeros((1,), jnp.float32)
    thr_r = b * jnp.concatenate([sigma_l, pad])[idx]
    thr_l = b * jnp.concatenate([sigma_r, pad])[idx]
    tail_r = seg(d > thr_r)  # N(I_r), eq 9
    tail_l = seg(d < -thr_l)  # N(I_l), eq 10
    labels = jnp.asarray(intervals.labels)
    usable = (labels != 0) & (count >= min_vertices) & (n_neg >= 2) & (n_pos >= 2)
    return IntervalStats(count, n_neg, n_pos, sigma_l, sigma_r, tail_r, tail_l, usable)


def tail_fractions(stats: IntervalStats) -> tuple[jax.Array, jax.Array]:
    """Right and left tail fractions N(I_r)/N(I) and N(I_l)/N(I), ``(M,)`` each."""
    n = jnp.maximum(stats.count, 1.0)
    return stats.tail_r / n, stats.tail_l / n
