"""A differentiable detection ratio: D_w and its conditional null with smooth counts.

The hard detector (``score.detection_arrays``) counts vertices: the signs of d_r pick the
halves used by the sigma estimators (eqs 6-7) and the tail sets I_r, I_l compare d_r with
b sigma (eqs 9-10, 14). Counts are piecewise constant, so their gradient is zero almost
everywhere. ``soft_ratio`` replaces every indicator by a logistic sigmoid
``s(x) = 1 / (1 + exp(-x))`` on a scale relative to the interval's spread:

.. math::

    [d > 0] \\to s(d / (\\tau \\sigma_{0,j})), \\qquad
    [d > b \\sigma_l] \\to s\\big((d - b \\sigma_l) / (\\tau \\sigma_l)\\big), \\qquad
    [d < -b \\sigma_r] \\to s\\big((-b \\sigma_r - d) / (\\tau \\sigma_r)\\big)

with ``sigma_0,j`` the root mean square of d_r over interval j. Everything else (eq 15, the
null mean and standard deviation and ``z``) is the hard detector's formula
(``score.detection_from_stats``) applied to the smooth counts, so ``soft_ratio`` tends to
``detection_arrays`` as ``tau -> 0`` (measured in tests/test_soft.py and
benchmarks/RESULTS-optimize.md). Interval membership (``statistics.interval_index``) and the
usability of an interval stay hard: they are piecewise constant in theta and in the sign
counts, and are treated as fixed.

Optional per-vertex ``weights`` in [0, 1] scale each vertex's contribution to every count;
a random 0/1 mask drops vertices from the statistics the way a simplification does.

``soft_ratio`` is pure (jit and vmap it); ``soft_ratio_radii`` and ``soft_ratio_vertices``
compose it with ``operator.residual`` and with ``frame.principal_frame`` / ``frame.spherical``
so the score is differentiable with respect to the radii or the vertex positions.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.frame import principal_frame, spherical
from ..core.keys import LabelledIntervals
from ..core.operator import Neighbourhood, residual
from ..core.score import detection_from_stats, tail_fractions
from ..core.statistics import (
    IntervalStats,
    Samples,
    Thresholds,
    Units,
    interval_sum,
    interval_units,
    per_vertex,
    sigma_estimate,
    tail_indicators,
    usable_rule,
)

__all__ = [
    "SoftDetection",
    "soft_ratio",
    "soft_ratio_jit",
    "soft_ratio_radii",
    "soft_ratio_vertices",
    "soft_units",
]

F32 = jnp.float32


class SoftDetection(NamedTuple):
    """Smooth counterpart of ``score.DetectionArrays`` (scalars for one key).

    Attributes:
        ratio: soft D_w (eq 15).
        z: (null_mean - ratio) / null_sd.
        null_mean, null_sd: conditional null of D_w computed from the soft tail fractions.
        n_intervals: usable labelled intervals (hard, ``int32``).
        margin: ``(M,)`` per-interval signed margin w_j (p_l,j - p_r,j) / 2 (0 when unusable);
            ``z = sum(margin) / sqrt(sum(margin^2))``, so z <= sqrt(n_intervals).
    """

    ratio: jax.Array
    z: jax.Array
    null_mean: jax.Array
    null_sd: jax.Array
    n_intervals: jax.Array
    margin: jax.Array


def soft_ratio(
    samples: Samples,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    tau: float,
    weights: jax.Array | None = None,
) -> SoftDetection:
    """Soft D_w, null and z of one key (pure: jit or vmap it).

    Args:
        samples: ``(n,)`` theta (membership only; no gradient flows through it), residuals
            d_r (eq 3; the score is differentiable in them) and validity.
        intervals: one key's ``(M,)`` labelled intervals.
        thresholds: ``b`` (eqs 9-10) and the minimum (hard) count of a usable interval.
        tau: sigmoid width relative to the interval's sigma (``tau -> 0``: the hard counts).
        weights: optional ``(n,)`` vertex weights in [0, 1] (default all 1).

    Returns:
        ``SoftDetection``.
    """
    units = interval_units(samples, intervals)
    return soft_units(samples.d, units, samples.valid, thresholds, tau, weights)


def soft_units(
    d: jax.Array,
    units: Units,
    valid: jax.Array,
    thresholds: Thresholds,
    tau: float,
    weights: jax.Array | None = None,
) -> SoftDetection:
    """Soft D_w, null and z over any carrier's units (pure: jit or vmap it).

    Args:
        d: ``(n,)`` residuals d_r (the score is differentiable in them).
        units: the carrier's ``Units`` for the key (membership: no gradient through it).
        valid: ``(n,) bool`` vertices taking part.
        thresholds, tau, weights: as for ``soft_ratio``.
    """
    m = units.labels.shape[0]
    idx = units.index
    dt = jnp.result_type(d.dtype, F32)  # float32, or float64 under x64
    d = d.astype(dt)
    w = jnp.ones_like(d) if weights is None else weights.astype(dt)
    w = jnp.where(valid, w, 0.0)

    def seg(x):
        return interval_sum(x, idx, m, dt)

    d2 = d * d
    count = seg(w)
    # Hard counts only decide which intervals are usable (piecewise constant, fixed).
    hard_w = jax.lax.stop_gradient(jnp.where(w > 0.5, 1.0, 0.0))
    hard_count = seg(hard_w)
    hard_neg, hard_pos = seg(hard_w * (d < 0)), seg(hard_w * (d > 0))
    # Scale of the sign sigmoids: RMS of d over the interval (eqs 6-7 need the sign first).
    rms = jnp.sqrt(seg(w * d2) / jnp.maximum(count, 1e-6) + 1e-30)
    s_pos = jax.nn.sigmoid(d / (tau * per_vertex(rms, idx, 1.0)))
    s_neg = 1.0 - s_pos
    n_neg, n_pos = seg(w * s_neg), seg(w * s_pos)
    sigma_l = sigma_estimate(seg(w * s_neg * d2), n_neg, 1e-30)  # eq 6
    sigma_r = sigma_estimate(seg(w * s_pos * d2), n_pos, 1e-30)  # eq 7
    right, left = tail_indicators(
        d, per_vertex(sigma_l, idx, 1.0), per_vertex(sigma_r, idx, 1.0), thresholds.b, tau
    )
    labels = jnp.asarray(units.labels)
    usable = usable_rule(labels, hard_count, hard_neg, hard_pos, thresholds.min_vertices)
    stats = IntervalStats(
        count, n_neg, n_pos, sigma_l, sigma_r, seg(w * right), seg(w * left), usable
    )  # eqs 9-10 with soft counts
    out = detection_from_stats(stats, labels, eps=1e-20)
    p_r, p_l = tail_fractions(stats)
    half = 0.5 * (p_r - p_l)
    margin = usable.astype(dt) * jnp.where(labels == 1, -half, half)
    return SoftDetection(*out, margin)


soft_ratio_jit = jax.jit(soft_ratio, static_argnames=("thresholds",))


@partial(jax.jit, static_argnames=("thresholds",))
def soft_ratio_radii(
    r: jax.Array,
    theta: jax.Array,
    valid: jax.Array,
    op: Neighbourhood,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    tau: float,
    weights: jax.Array | None = None,
) -> SoftDetection:
    """``soft_ratio`` of radii ``r (n,)`` in a fixed frame: d_r = r - H r (eq 3) inside.

    Args:
        r: ``(n,)`` radii; theta: ``(n,)`` their polar angles (fixed); valid: ``(n,) bool``.
        op: the neighbourhood operator H.
        intervals, thresholds, tau, weights: as for ``soft_ratio``.
    """
    d = jnp.where(valid, residual(op, r), 0.0)
    return soft_ratio(Samples(theta, d, valid), intervals, thresholds, tau, weights)


@partial(jax.jit, static_argnames=("thresholds", "moments"))
def soft_ratio_vertices(
    vertices: jax.Array,
    faces: jax.Array,
    op: Neighbourhood,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    tau: float,
    moments: str = "surface",
    membership_theta: jax.Array | None = None,
) -> SoftDetection:
    """``soft_ratio`` of normalised positions ``vertices (n, 3)``, frame recomputed inside.

    The gradient flows through the centroid, the principal axis (``eigh``), r and d_r; the
    axis sign and the interval membership are piecewise constant and contribute none.

    Args:
        vertices: ``(n, 3) float32`` normalised positions (``frame.normalise``).
        faces: ``(f, 3) int32``.
        op: the mesh's ``Neighbourhood``.
        intervals, thresholds, tau: as for ``soft_ratio``.
        moments: ``"surface"`` or ``"vertex"`` (static).
        membership_theta: optional ``(n,)`` polar angles that decide interval membership
            (e.g. those of the unperturbed mesh), so that it stays fixed; default: the
            recomputed theta.
    """
    frame = principal_frame(vertices, faces, moments=moments)
    r, theta = spherical(vertices, frame)
    theta = theta if membership_theta is None else membership_theta
    valid = op.valid & (r > 1e-9)
    return soft_ratio_radii(r, jax.lax.stop_gradient(theta), valid, op, intervals, thresholds, tau)
