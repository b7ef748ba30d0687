"""ROC figures of two score samples: empirical and Gaussian-fit EER, AUC, TPR at a FAR.

Scores are "higher = marked": the correct-key scores are the positives, the wrong-key
scores the negatives. At a threshold x, the false-alarm rate is FAR(x) = P(negative >= x)
and the false-rejection rate FRR(x) = P(positive < x). Besides the empirical figures, the
two samples are fitted by Gaussians N(mu0, s0) (negatives) and N(mu1, s1) (positives), whose
tails cross at x* = (mu0 s1 + mu1 s0) / (s0 + s1), so

.. math:: \\mathrm{EER} = \\Phi\\big(-(\\mu_1 - \\mu_0) / (s_0 + s_1)\\big),

reported as log10 (``scipy.stats.norm.logcdf``), since it can underflow double precision;
the true-positive rate at a false-alarm rate f is Phi((mu1 - mu0 - s0 Phi^-1(1 - f)) / s1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.stats import norm, rankdata

__all__ = [
    "FARS",
    "GaussianFit",
    "auc",
    "empirical_eer",
    "empirical_roc",
    "gaussian_fit_metrics",
    "gaussian_roc",
    "summarise_scores",
    "tpr_at_far",
]

#: False-alarm rates at which the true-positive rate is reported.
FARS = (1e-3, 1e-6)
LN10 = math.log(10.0)


def _clean(x) -> np.ndarray:
    x = np.asarray(x, np.float64).ravel()
    return x[np.isfinite(x)]


def empirical_roc(positive, negative) -> tuple[np.ndarray, np.ndarray]:
    """FAR(x) and FRR(x) at every observed score x and at -inf, +inf (ascending x).

    Returns:
        ``(far, frr)``, equal-length arrays (empty when a sample is).
    """
    pos, neg = np.sort(_clean(positive)), np.sort(_clean(negative))
    if pos.size == 0 or neg.size == 0:
        return np.zeros(0), np.zeros(0)
    x = np.concatenate([[-np.inf], np.unique(np.concatenate([pos, neg])), [np.inf]])
    far = (neg.size - np.searchsorted(neg, x, side="left")) / neg.size
    frr = np.searchsorted(pos, x, side="left") / pos.size
    return far, frr


def empirical_eer(positive, negative) -> float:
    """Empirical equal error rate of two score samples (higher score = marked).

    Over thresholds x (each observed score, and +-inf), returns (FAR + FRR) / 2 where
    |FAR - FRR| is smallest. 0 when the samples are separated, 0.5 for identical samples.
    """
    far, frr = empirical_roc(positive, negative)
    if far.size == 0:
        return float("nan")
    i = int(np.argmin(np.abs(far - frr)))
    return float(0.5 * (far[i] + frr[i]))


def auc(positive, negative) -> float:
    """Area under the ROC curve, P(positive > negative) + P(tie) / 2 (Mann-Whitney)."""
    pos, neg = _clean(positive), _clean(negative)
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    ranks = rankdata(np.concatenate([pos, neg]))
    u = ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def tpr_at_far(positive, negative, far: float) -> float | None:
    """Empirical true-positive rate at false-alarm rate ``far`` (None if the sample is small).

    Needs at least 1 / far negative scores; the threshold lets at most floor(far * n)
    negatives through (scores strictly above the (floor(far * n) + 1)-th largest negative).
    """
    pos, neg = _clean(positive), np.sort(_clean(negative))
    if neg.size == 0 or pos.size == 0 or neg.size * far < 1.0 - 1e-9:
        return None
    allowed = int(math.floor(far * neg.size + 1e-9))
    threshold = neg[neg.size - 1 - allowed] if allowed < neg.size else -np.inf
    return float(np.mean(pos > threshold))


class GaussianFit(NamedTuple):
    """Gaussian fits of the two score samples and what they imply."""

    mu_neg: float
    sd_neg: float
    mu_pos: float
    sd_pos: float
    log10_eer: float
    eer: float
    auc: float
    tpr: dict  # far -> true-positive rate
    log10_frr: dict  # far -> log10 of the false-rejection rate at that false-alarm rate


def gaussian_fit_metrics(positive, negative, fars: Sequence[float] = FARS) -> GaussianFit:
    """EER, AUC and TPR at ``fars`` from Gaussian fits N(mu0, s0), N(mu1, s1) (sd: ddof=1).

    EER = Phi(-(mu1 - mu0) / (s0 + s1)), where the fitted tails cross at
    x* = (mu0 s1 + mu1 s0) / (s0 + s1); AUC = Phi((mu1 - mu0) / sqrt(s0^2 + s1^2)).
    """
    pos, neg = _clean(positive), _clean(negative)
    if pos.size < 2 or neg.size < 2:
        nan = float("nan")
        return GaussianFit(nan, nan, nan, nan, nan, nan, nan, {}, {})
    mu0, s0 = float(neg.mean()), float(neg.std(ddof=1))
    mu1, s1 = float(pos.mean()), float(pos.std(ddof=1))
    gap, spread = mu1 - mu0, s0 + s1
    if spread > 0:
        arg = -gap / spread
    else:
        arg = -np.inf if gap > 0 else (0.0 if gap == 0 else np.inf)
    log_eer = float(norm.logcdf(arg)) / LN10
    quad = math.hypot(s0, s1)
    area = float(norm.cdf(gap / quad)) if quad > 0 else float(gap > 0) + 0.5 * float(gap == 0)
    tpr, log_frr = {}, {}
    for f in fars:
        x = mu0 + s0 * float(norm.isf(f))
        u = (x - mu1) / s1 if s1 > 0 else (np.inf if x > mu1 else -np.inf)
        tpr[f] = float(norm.sf(u))
        log_frr[f] = float(norm.logcdf(u)) / LN10
    return GaussianFit(mu0, s0, mu1, s1, log_eer, 10.0**log_eer, area, tpr, log_frr)


def gaussian_roc(mu_neg, sd_neg, mu_pos, sd_pos, floor: float = 1e-40, n: int = 600):
    """ROC of two Gaussian score models: ``(P_fa, P_fr)`` arrays ``(n,)`` (log-spaced).

    P_fa(x) = Phi((mu0 - x) / s0), P_fr(x) = Phi((x - mu1) / s1), for thresholds x from
    where P_fa = 1 - 1e-12 to where P_fr = 1 - 1e-12; values below ``floor`` are dropped.
    """
    if not all(np.isfinite([mu_neg, sd_neg, mu_pos, sd_pos])) or sd_neg <= 0 or sd_pos <= 0:
        return np.zeros(0), np.zeros(0)
    reach = float(norm.isf(floor))
    x = np.linspace(mu_neg - 7.0 * sd_neg, mu_pos + 7.0 * sd_pos, n)
    x = np.concatenate(
        [
            x,
            np.linspace(mu_neg + reach * sd_neg * 0.2, mu_neg + reach * sd_neg, n),
            np.linspace(mu_pos - reach * sd_pos, mu_pos - 0.2 * reach * sd_pos, n),
        ]
    )
    x = np.sort(x)
    p_fa = np.exp(norm.logsf((x - mu_neg) / sd_neg))
    p_fr = np.exp(norm.logcdf((x - mu_pos) / sd_pos))
    keep = (p_fa >= floor) & (p_fr >= floor)
    return p_fa[keep], p_fr[keep]


def _finite_or_none(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def summarise_scores(positive, negative, fars: Sequence[float] = FARS) -> dict:
    """Empirical and Gaussian-fit ROC figures of one pair of score samples (a flat dict)."""
    g = gaussian_fit_metrics(positive, negative, fars)
    out = {
        "eer_empirical": empirical_eer(positive, negative),
        "auc_empirical": auc(positive, negative),
        "log10_eer_gauss": _finite_or_none(g.log10_eer),
        "eer_gauss": g.eer,
        "auc_gauss": g.auc,
    }
    for f in fars:
        tag = f"{f:.0e}".replace("e-0", "e-")
        out[f"tpr_at_{tag}_empirical"] = tpr_at_far(positive, negative, f)
        out[f"tpr_at_{tag}_gauss"] = g.tpr.get(f)
        out[f"log10_frr_at_{tag}_gauss"] = _finite_or_none(g.log10_frr.get(f))
    out.update(mu_neg=g.mu_neg, sd_neg=g.sd_neg, mu_pos=g.mu_pos, sd_pos=g.sd_pos)
    return out
