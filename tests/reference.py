"""A plain NumPy reference of the scheme's formulas, one interval at a time, in float64.

Shared by the tests and by benchmarks/bench_detect.py, so that there is one transcription of
the paper to check the library against:

* ``sigmas``: sigma_l, sigma_r of eqs 6-7 (no mean subtraction, as written);
* ``usable``: which intervals take part;
* ``score``: D_w of eqs 14-15 from tail counts, its conditional null and z;
* ``statistics`` / ``detection``: hard counts of eqs 9-10 and the score;
* ``soft_statistics`` / ``soft_detection``: the soft detector's sigmoid counts;
* ``rule_offsets``: the G1/G2 rule of eq 5 (which vertices move, and where they land).
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit as _sigmoid

__all__ = [
    "detection",
    "interval_members",
    "rule_offsets",
    "score",
    "sigmas",
    "soft_detection",
    "soft_statistics",
    "statistics",
    "usable",
]


def interval_members(theta, valid, start, end) -> np.ndarray:
    """``(n,) bool``: the valid vertices with theta in [start, end)."""
    return valid & (theta >= start) & (theta < end)


def sigmas(sq_neg, n_neg, sq_pos, n_pos):
    """sigma_l (eq 6) and sigma_r (eq 7) from each side's sum of squares and count."""
    sigma_l = np.sqrt(sq_neg / np.maximum(n_neg - 1, 1))
    sigma_r = np.sqrt(sq_pos / np.maximum(n_pos - 1, 1))
    return sigma_l, sigma_r


def usable(labels, count, n_neg, n_pos, min_vertices) -> np.ndarray:
    """Labelled intervals with ``min_vertices`` vertices and two residuals of each sign."""
    labels = np.asarray(labels)
    return (
        (labels != 0)
        & (np.asarray(count) >= min_vertices)
        & (np.asarray(n_neg) >= 2)
        & (np.asarray(n_pos) >= 2)
    )


def score(count, tail_r, tail_l, use, labels) -> dict:
    """D_w (eq 15) of the usable intervals, the null mean and sd of D_w, and z.

    With p_r = N(I_r) / N(I), p_l = N(I_l) / N(I): D_w = mean over usable intervals of p_r
    (label +1) or p_l (label -1) (eq 14); under the null (labels independent fair signs) the
    mean is mean((p_r + p_l) / 2) and the sd sqrt(sum(((p_r - p_l) / 2)^2)) / M.
    """
    count = np.asarray(count, np.float64)
    n = np.where(count > 0, count, 1.0)
    p_r, p_l = np.asarray(tail_r) / n, np.asarray(tail_l) / n
    use = np.asarray(use, bool)
    m = max(int(use.sum()), 1)
    ratio = np.sum(np.where(np.asarray(labels) == 1, p_r, p_l)[use]) / m
    mean = np.sum((0.5 * (p_r + p_l))[use]) / m
    sd = np.sqrt(np.sum((0.5 * (p_r - p_l))[use] ** 2)) / m
    z = (mean - ratio) / sd if sd > 0 else 0.0
    return dict(
        ratio=ratio, null_mean=mean, null_sd=sd, z=z, n_intervals=int(use.sum()), p_r=p_r, p_l=p_l
    )


def statistics(theta, d, valid, intervals, b, min_vertices) -> dict:
    """Per-interval counts, sigmas (eqs 6-7), tail counts (eqs 9-10) and usability, ``(M,)``."""
    rows = []
    for s, e in zip(intervals.starts, intervals.ends, strict=True):
        x = d[interval_members(theta, valid, s, e)].astype(np.float64)
        neg, pos = x[x < 0], x[x > 0]
        sl, sr = sigmas(np.sum(neg**2), len(neg), np.sum(pos**2), len(pos))
        rows.append((len(x), len(neg), len(pos), sl, sr, np.sum(x > b * sl), np.sum(x < -b * sr)))
    names = ("count", "n_neg", "n_pos", "sigma_l", "sigma_r", "tail_r", "tail_l")
    out = {k: np.array(v) for k, v in zip(names, zip(*rows, strict=True), strict=True)}
    out["usable"] = usable(intervals.labels, out["count"], out["n_neg"], out["n_pos"], min_vertices)
    return out


def detection(theta, d, valid, intervals, b, min_vertices) -> dict:
    """``statistics`` and then ``score``: the hard detector of one key."""
    st = statistics(theta, d, valid, intervals, b, min_vertices)
    return st | score(st["count"], st["tail_r"], st["tail_l"], st["usable"], intervals.labels)


def soft_statistics(theta, d, valid, intervals, b, tau, min_vertices, weights=None) -> dict:
    """The soft detector's counts: every indicator a sigmoid of width ``tau`` sigmas.

    [d > 0] becomes s(d / (tau rms)) with rms the interval's root mean square of d,
    [d > b sigma_l] becomes s((d - b sigma_l) / (tau sigma_l)) and [d < -b sigma_r]
    s((-b sigma_r - d) / (tau sigma_r)); each vertex counts with its weight. Usability stays
    hard (weights above 0.5 count as present).
    """
    w_all = np.ones(d.shape) if weights is None else np.asarray(weights, np.float64)
    rows = []
    for s, e in zip(intervals.starts, intervals.ends, strict=True):
        inside = interval_members(theta, valid, s, e)
        x, w = d[inside].astype(np.float64), w_all[inside]
        hard = x[w > 0.5]
        n_hard = (len(hard), int((hard < 0).sum()), int((hard > 0).sum()))
        if x.size == 0 or w.sum() == 0:
            rows.append((0.0, 0.0, 0.0, *n_hard))
            continue
        rms = np.sqrt(np.sum(w * x * x) / w.sum())
        pos = _sigmoid(x / (tau * rms))
        neg = 1.0 - pos
        sl, sr = sigmas(
            np.sum(w * neg * x * x), np.sum(w * neg), np.sum(w * pos * x * x), np.sum(w * pos)
        )
        tail_r = np.sum(w * _sigmoid((x - b * sl) / (tau * sl)))
        tail_l = np.sum(w * _sigmoid((-b * sr - x) / (tau * sr)))
        rows.append((w.sum(), tail_r, tail_l, *n_hard))
    count, tail_r, tail_l, n, n_neg, n_pos = map(np.array, zip(*rows, strict=True))
    return dict(
        count=count,
        tail_r=tail_r,
        tail_l=tail_l,
        usable=usable(intervals.labels, n, n_neg, n_pos, min_vertices),
    )


def soft_detection(theta, d, valid, intervals, b, tau, min_vertices, weights=None) -> dict:
    """``soft_statistics`` and then ``score``, plus the per-interval margins of the soft z."""
    st = soft_statistics(theta, d, valid, intervals, b, tau, min_vertices, weights)
    out = score(st["count"], st["tail_r"], st["tail_l"], st["usable"], intervals.labels)
    half = 0.5 * (out["p_r"] - out["p_l"])
    out["margin"] = st["usable"] * np.where(np.asarray(intervals.labels) == 1, -half, half)
    return out


def rule_offsets(theta, d, valid, intervals, b, min_vertices, target, reach) -> np.ndarray:
    """The G1/G2 rule (eq 5): radial offsets ``(n,)`` of one pass.

    In a usable interval labelled +1, a vertex with b sigma_l < d_r < reach b sigma_l moves to
    d_r = target b sigma_l (G1); labelled -1, one with -reach b sigma_r < d_r < -b sigma_r
    moves to d_r = -target b sigma_r (G2). Nothing else moves.
    """
    st = statistics(theta, d, valid, intervals, b, min_vertices)
    delta = np.zeros(d.shape, np.float64)
    x = d.astype(np.float64)
    for j, (s, e, lab) in enumerate(
        zip(intervals.starts, intervals.ends, intervals.labels, strict=True)
    ):
        if not st["usable"][j]:
            continue
        inside = interval_members(theta, valid, s, e)
        if lab == 1:
            thr = b * st["sigma_l"][j]
            move = inside & (x > thr) & (x < reach * thr)
            delta[move] = target * thr - x[move]
        elif lab == -1:
            thr = b * st["sigma_r"][j]
            move = inside & (x < -thr) & (x > -reach * thr)
            delta[move] = -target * thr - x[move]
    return delta
