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

from ..core.errors import MeshmarkError
from ..core.extras import PLOT_HINT
from ..core.extras import pyplot as _pyplot
from .roc import empirical_roc, gaussian_roc

__all__ = ["PLOT_HINT", "roc_figure"]


def _default_floor(summary: list, prefix: str) -> float:
    logs = [s.get(prefix + "log10_eer_gauss") for s in summary]
    logs = [v for v in logs if v is not None and math.isfinite(v)]
    low = min(logs) if logs else -6.0
    return 10.0 ** min(-4.0, max(-40.0, math.floor(low * 1.6) - 1.0))


def _draw_levels(ax, plt, result, score: str, floor: float) -> None:
    """One Gaussian-fit curve and the empirical points per attack level."""
    prefix, key, sign = ("", "z", 1.0) if score == "z" else ("dw_", "ratio", -1.0)
    names = list(dict.fromkeys(s["attack"] for s in result.summary))
    levels = list(dict.fromkeys(str(s["level"]) for s in result.summary))
    cmap = plt.get_cmap("viridis")
    styles = ("-", "--", "-.", ":")
    for col, s in enumerate(result.summary):
        colour = cmap(0.9 * levels.index(str(s["level"])) / max(1, len(levels) - 1))
        style = styles[names.index(s["attack"]) % len(styles)]
        fa, fr = gaussian_roc(
            s[prefix + "mu_neg"],
            s[prefix + "sd_neg"],
            s[prefix + "mu_pos"],
            s[prefix + "sd_pos"],
            floor=floor,
        )
        lg = s.get(prefix + "log10_eer_gauss")
        eer = f"EER 1e{lg:.1f}" if lg is not None and math.isfinite(lg) else "EER -"
        ax.plot(fa, fr, style, color=colour, lw=1.6, label=f"{s['label']} ({eer})")
        pos = sign * np.asarray(result.per_key[f"{key}_right"][:, col], np.float64)
        neg = sign * np.asarray(result.per_key[f"{key}_wrong"][:, col], np.float64)
        efa, efr = empirical_roc(pos, neg)
        seen = (efa > 0) & (efr > 0)  # what a finite sample can show on log axes
        if seen.any():
            ax.plot(efa[seen], efr[seen], "o", ms=2.5, color=colour, alpha=0.6)


def _decorate(ax, result, score: str, floor: float, title: str | None) -> None:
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
    ax.set_title(
        title
        or f"{c['mesh']} ({c['n_vertices']} vertices): {c['n_keys']} keys"
        f"{preset}; {c['attacks']} attacks\nscore {what}; lines: Gaussian fits, "
        "dots: empirical",
        fontsize=8.5,
    )
    ax.grid(True, which="major", lw=0.4, alpha=0.5)
    ax.legend(fontsize=7, loc="lower left", ncol=2 if len(result.summary) > 8 else 1)


def roc_figure(
    result,
    path: str | os.PathLike,
    *,
    score: str = "z",
    title: str | None = None,
    floor: float | None = None,
) -> Path:
    """Write the ROC curves of an ``ExperimentResult`` to a PNG (like the paper's Fig. 3).

    Args:
        result: ``evaluation.ExperimentResult``.
        path: output PNG.
        score: ``"z"`` (calibrated z) or ``"ratio"`` (score -D_w, the paper's statistic).
        title: figure title (default: mesh, keys, preset).
        floor: smallest probability shown (default: from the smallest fitted EER, within
            [1e-40, 1e-4]).

    Raises:
        MissingExtraError: matplotlib is not installed.
    """
    if score not in ("z", "ratio"):
        raise MeshmarkError(f"score must be 'z' or 'ratio', got {score!r}")
    plt = _pyplot()
    if not result.summary:
        result.summarise()
    if floor is None:
        floor = _default_floor(result.summary, "" if score == "z" else "dw_")
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=110)
    _draw_levels(ax, plt, result, score, floor)
    _decorate(ax, result, score, floor, title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
