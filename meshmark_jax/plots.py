"""Figures (matplotlib, imported lazily with the Agg backend; the ``plots`` extra).

``roc_figure`` draws ROC curves the way the paper's Fig. 3 does: false-alarm probability
against false-rejection probability on log-log axes, one curve per attack level. The curves
come from the Gaussian fits of the correct-key and wrong-key score distributions (which is how
tiny EERs such as 1e-20 can be shown at all), the markers are the empirical (FAR, FRR) pairs
that a finite sample can resolve.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .errors import MissingExtraError

__all__ = ["gaussian_roc", "roc_figure"]


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise MissingExtraError(
            "plots need matplotlib: pip install 'meshmark-jax[plots]'"
        ) from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def gaussian_roc(mu_neg, sd_neg, mu_pos, sd_pos, floor: float = 1e-40, n: int = 600):
    """ROC of two Gaussian score models: ``(P_fa, P_fr)`` arrays ``(n,)`` (log-spaced).

    P_fa(x) = Phi((mu0 - x) / s0), P_fr(x) = Phi((x - mu1) / s1), for thresholds x from
    where P_fa = 1 - 1e-12 to where P_fr = 1 - 1e-12; values below ``floor`` are dropped.
    """
    from scipy.stats import norm

    if not all(np.isfinite([mu_neg, sd_neg, mu_pos, sd_pos])) or sd_neg <= 0 or sd_pos <= 0:
        return np.zeros(0), np.zeros(0)
    reach = float(norm.isf(floor))
    x = np.linspace(mu_neg - 7.0 * sd_neg, mu_pos + 7.0 * sd_pos, n)
    x = np.concatenate([x, np.linspace(mu_neg + reach * sd_neg * 0.2, mu_neg + reach * sd_neg, n),
                        np.linspace(mu_pos - reach * sd_pos, mu_pos - 0.2 * reach * sd_pos, n)])
    x = np.sort(x)
    p_fa = np.exp(norm.logsf((x - mu_neg) / sd_neg))
    p_fr = np.exp(norm.logcdf((x - mu_pos) / sd_pos))
    keep = (p_fa >= floor) & (p_fr >= floor)
    return p_fa[keep], p_fr[keep]


def _empirical_points(pos, neg):
    pos, neg = np.sort(pos[np.isfinite(pos)]), np.sort(neg[np.isfinite(neg)])
    if pos.size == 0 or neg.size == 0:
        return np.zeros(0), np.zeros(0)
    x = np.unique(np.concatenate([pos, neg]))
    far = (neg.size - np.searchsorted(neg, x, side="left")) / neg.size
    frr = np.searchsorted(pos, x, side="left") / pos.size
    keep = (far > 0) & (frr > 0)
    return far[keep], frr[keep]


def roc_figure(
    result, path: str | os.PathLike, *, score: str = "z", title: str | None = None,
    floor: float | None = None,
) -> Path:
    """Write the ROC curves of an ``ExperimentResult`` to a PNG (like the paper's Fig. 3).

    Args:
        result: ``experiment.ExperimentResult``.
        path: output PNG.
        score: ``"z"`` (calibrated z) or ``"ratio"`` (score -D_w, the paper's statistic).
        title: figure title (default: mesh, keys, preset).
        floor: smallest probability shown (default: from the smallest fitted EER, within
            [1e-40, 1e-4]).
    """
    plt = _pyplot()
    prefix = "" if score == "z" else "dw_"
    if score not in ("z", "ratio"):
        raise ValueError(f"score must be 'z' or 'ratio', got {score!r}")
    if not result.summary:
        result.summarise()
    logs = [s.get(prefix + "log10_eer_gauss") for s in result.summary]
    logs = [v for v in logs if v is not None and math.isfinite(v)]
    if floor is None:
        low = min(logs) if logs else -6.0
        floor = 10.0 ** min(-4.0, max(-40.0, math.floor(low * 1.6) - 1.0))
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=110)
    names = list(dict.fromkeys(s["attack"] for s in result.summary))
    levels = list(dict.fromkeys(str(s["level"]) for s in result.summary))
    cmap = plt.get_cmap("viridis")
    styles = ("-", "--", "-.", ":")
    key = "z" if score == "z" else "ratio"
    sign = 1.0 if score == "z" else -1.0
    for col, s in enumerate(result.summary):
        colour = cmap(0.9 * levels.index(str(s["level"])) / max(1, len(levels) - 1))
        style = styles[names.index(s["attack"]) % len(styles)]
        fa, fr = gaussian_roc(s[prefix + "mu_neg"], s[prefix + "sd_neg"],
                              s[prefix + "mu_pos"], s[prefix + "sd_pos"], floor=floor)
        lg = s.get(prefix + "log10_eer_gauss")
        eer = f"EER 1e{lg:.1f}" if lg is not None and math.isfinite(lg) else "EER -"
        label = f"{s['label']} ({eer})"
        ax.plot(fa, fr, style, color=colour, lw=1.6, label=label)
        pos = sign * np.asarray(result.per_key[f"{key}_right"][:, col], np.float64)
        neg = sign * np.asarray(result.per_key[f"{key}_wrong"][:, col], np.float64)
        efa, efr = _empirical_points(pos, neg)
        if efa.size:
            ax.plot(efa, efr, "o", ms=2.5, color=colour, alpha=0.6)
    ax.plot([floor, 1.0], [floor, 1.0], ":", color="grey", lw=0.8, label="FAR = FRR")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(floor, 1.0)
    ax.set_ylim(floor, 1.0)
    ax.set_xlabel("false alarm probability")
    ax.set_ylabel("false rejection probability")
    c = result.config
    what = "z" if score == "z" else "D_w"
    preset = f", Params {c['params_preset']}" if c.get("params_preset") else ""
    ax.set_title(title or f"{c['mesh']} ({c['n_vertices']} vertices): {c['n_keys']} keys"
                 f"{preset}; {c['attacks']} attacks\nscore {what}; lines: Gaussian fits, "
                 "dots: empirical", fontsize=8.5)
    ax.grid(True, which="major", lw=0.4, alpha=0.5)
    ax.legend(fontsize=7, loc="lower left", ncol=2 if len(result.summary) > 8 else 1)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
