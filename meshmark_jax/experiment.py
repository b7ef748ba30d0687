"""ROC experiments over many keys and attacks: the paper's Fig. 3 and the benchmark's attacks.

For each of ``n_keys`` keys k (integer key material derived from the seed, so the study is
reproducible), the mesh is embedded with key k, every attack level is applied to the marked
mesh, and the attacked mesh is tested with the correct key k and a wrong key (k + n_keys).
Each (key, level) records D_w and the calibrated z of both keys, the library's decision, and
the drift of the principal axis between the marked and the attacked mesh; every
``mrms_every``-th key also records the embedding distortion (MRMS, slow).

Per level, the two score samples (score = z, or -D_w as the paper uses it) give:

* the empirical EER (where the false-alarm rate FAR(x) = P(wrong >= x) meets the false
  rejection rate FRR(x) = P(right < x)) and AUC (Mann-Whitney);
* Gaussian fits N(mu0, s0) of the wrong-key scores and N(mu1, s1) of the correct-key scores,
  whose tails cross at x* = (mu0 s1 + mu1 s0) / (s0 + s1), so

  .. math:: \\mathrm{EER} = \\Phi\\big(-(\\mu_1 - \\mu_0) / (s_0 + s_1)\\big),

  reported as log10 (``scipy.stats.norm.logcdf``), since it can underflow double precision;
  the true-positive rate at a false-alarm rate f is
  Phi((mu1 - mu0 - s0 Phi^-1(1 - f)) / s1).

Work is split in blocks of keys over a ``ProcessPoolExecutor`` (``spawn`` start method, which
JAX needs). Attacked meshes have a different vertex count for every level (and slightly
different ones for every key), so each is padded to a bucketed size before analysis
(``padded_analysis``): one compilation per bucket and worker instead of one per mesh.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.stats import norm, rankdata

from .analysis import Analysis, analyse
from .detect import IllConditionedAxisWarning, detect_many
from .embed import embed
from .errors import MeshmarkError
from .keys import Key, stack_intervals
from .mesh import Mesh, validate_mesh
from .params import Params

__all__ = [
    "ExperimentResult",
    "PRESETS",
    "auc",
    "benchmark_attacks",
    "empirical_eer",
    "experiment_keys",
    "gaussian_fit_metrics",
    "paper_attacks",
    "padded_analysis",
    "run_experiment",
    "summarise_scores",
    "tpr_at_far",
]

AttackSpec = tuple[str, object, Callable[[Mesh], Mesh] | None]

#: Levels of the paper's Fig. 3 (percent of faces removed); the paper used 15-50 %.
PAPER_LEVELS = (0, 15, 30, 40, 50)
FARS = (1e-3, 1e-6)
LN10 = math.log(10.0)


# ----------------------------------------------------------------------------------------------
# Attack presets


def paper_attacks(
    simplifiers: Sequence[str] = ("quadric",), levels: Sequence[float] = PAPER_LEVELS
) -> list[AttackSpec]:
    """The paper's experiment: simplification at ``levels`` percent, for each simplifier.

    Level 0 (no attack) is listed once, as ``("none", 0, None)``.

    Args:
        simplifiers: ``"quadric"`` (edge collapse) and/or ``"vtk"`` (Schroeder decimation).
        levels: percentages of faces removed.
    """
    from . import attacks

    out: list[AttackSpec] = []
    if any(float(lv) == 0 for lv in levels):
        out.append(("none", 0, None))
    for method in simplifiers:
        if method not in ("quadric", "vtk"):
            raise MeshmarkError(f"simplifier must be 'quadric' or 'vtk', got {method!r}")
        for lv in levels:
            if float(lv) != 0:
                fn = functools.partial(attacks.simplify, ratio=float(lv) / 100, method=method)
                out.append((method, lv, fn))
    return out


def benchmark_attacks(seed: int = 0, simplifier: str = "quadric") -> list[AttackSpec]:
    """No attack plus ``attacks.standard_attack_set(seed, simplifier)`` (BENCHMARK.md)."""
    from . import attacks

    return [("none", 0, None), *attacks.standard_attack_set(seed, simplify_method=simplifier)]


PRESETS = ("paper", "benchmark")


def _resolve_attacks(attacks, seed: int, simplifier) -> list[AttackSpec]:
    if isinstance(attacks, str):
        if attacks == "paper":
            sims = ("quadric", "vtk") if simplifier == "both" else (simplifier,)
            return paper_attacks(sims)
        if attacks == "benchmark":
            return benchmark_attacks(seed, "quadric" if simplifier == "both" else simplifier)
        raise MeshmarkError(f"unknown attack preset {attacks!r} (expected one of {PRESETS})")
    out = []
    for item in attacks:
        if len(item) != 3 or not (item[2] is None or callable(item[2])):
            raise MeshmarkError(
                f"each attack must be (name, level, callable or None), got {item!r}"
            )
        out.append((str(item[0]), item[1], item[2]))
    if not out:
        raise MeshmarkError("the attack list is empty")
    return out


def experiment_keys(seed: int, n_keys: int) -> tuple[list[int], list[int]]:
    """Integer key secrets: correct key k is ``seed * 10**6 + k``, its wrong key ``+ n_keys``."""
    base = int(seed) * 10**6
    return [base + k for k in range(n_keys)], [base + n_keys + k for k in range(n_keys)]


# ----------------------------------------------------------------------------------------------
# Padded analysis: one compilation per size bucket


def padded_analysis(mesh: Mesh, params: Params) -> Analysis:
    """``analysis.analyse(mesh, params, pad=True)``: same results, one compile per bucket."""
    return analyse(mesh, params, pad=True)


def axis_angle_deg(a, b) -> float:
    """Sign-insensitive angle between two axes in degrees, atan2(|a x b|, |a . b|) in float64."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


# ----------------------------------------------------------------------------------------------
# The per-key work (runs in worker processes)

_FIELDS = ("ratio_right", "z_right", "wm_right", "ratio_wrong", "z_wrong", "wm_wrong",
           "n_intervals", "axis_drift_deg", "n_vertices")  # fmt: skip


@dataclass(frozen=True)
class _Job:
    mesh: Mesh
    params: Params
    attacks: list
    right: list
    wrong: list
    mrms_keys: frozenset = field(default_factory=frozenset)
    mrms_samples: int = 50_000
    embed_options: dict = field(default_factory=dict)


def _run_block(job: _Job, indices: Sequence[int]) -> dict:
    """Embed, attack and detect for the keys ``indices`` of ``job``; arrays ``(len, A)``."""
    from . import metrics

    warnings.simplefilter("ignore", IllConditionedAxisWarning)
    a = len(job.attacks)
    out = {name: np.full((len(indices), a), np.nan) for name in _FIELDS}
    out["mrms_pct"] = np.full(len(indices), np.nan)
    out["embed_s"] = np.zeros(len(indices))
    out["cpu_s"] = np.zeros(len(indices))
    out["attack_s"] = np.zeros((len(indices), a))
    out["errors"] = []
    params = job.params
    for row, k in enumerate(indices):
        t0, c0 = time.perf_counter(), time.process_time()
        marked = embed(job.mesh, job.right[k], params, **{"check": False, **job.embed_options})
        out["embed_s"][row] = time.perf_counter() - t0
        if k in job.mrms_keys:
            out["mrms_pct"][row] = metrics.mrms(job.mesh, marked, n_samples=job.mrms_samples)
        intervals = stack_intervals([Key.from_secret(job.right[k]),
                                     Key.from_secret(job.wrong[k])], params)
        marked_an = padded_analysis(marked, params)
        axis0 = np.asarray(marked_an.frame.axis)
        for col, (name, level, fn) in enumerate(job.attacks):
            t1 = time.perf_counter()
            try:
                attacked = marked if fn is None else fn(marked)
                an = marked_an if fn is None else padded_analysis(attacked, params)
            except Exception as exc:  # a failed attack is recorded, not fatal to the study
                out["errors"].append(f"key {k}, {name} {level}: {type(exc).__name__}: {exc}")
                continue
            det = detect_many(an, intervals, params, chunk=2)
            out["ratio_right"][row, col], out["ratio_wrong"][row, col] = det.ratio
            out["z_right"][row, col], out["z_wrong"][row, col] = det.z
            out["wm_right"][row, col], out["wm_wrong"][row, col] = det.watermarked
            out["n_intervals"][row, col] = det.n_intervals[0]
            out["axis_drift_deg"][row, col] = axis_angle_deg(axis0, an.frame.axis)
            out["n_vertices"][row, col] = attacked.n_vertices
            out["attack_s"][row, col] = time.perf_counter() - t1
        out["cpu_s"][row] = time.process_time() - c0
    return out


# ----------------------------------------------------------------------------------------------
# Score metrics


def _clean(x) -> np.ndarray:
    x = np.asarray(x, np.float64).ravel()
    return x[np.isfinite(x)]


def empirical_eer(positive, negative) -> float:
    """Empirical equal error rate of two score samples (higher score = marked).

    Over thresholds x (each observed score, and +-inf), FAR(x) = P(negative >= x) and
    FRR(x) = P(positive < x); returns (FAR + FRR) / 2 where |FAR - FRR| is smallest.
    0 when the samples are separated, 0.5 for identical samples.
    """
    pos, neg = np.sort(_clean(positive)), np.sort(_clean(negative))
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    x = np.concatenate([[-np.inf], np.unique(np.concatenate([pos, neg])), [np.inf]])
    far = (neg.size - np.searchsorted(neg, x, side="left")) / neg.size
    frr = np.searchsorted(pos, x, side="left") / pos.size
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


# ----------------------------------------------------------------------------------------------
# The result


def _level_label(name: str, level) -> str:
    return name if name == "none" else f"{name} {level}"


@dataclass
class ExperimentResult:
    """What ``run_experiment`` measured.

    Attributes:
        config: mesh name and size, params, seed, key count, workers, wall time, ...
        attacks: ``A`` labels ``(name, level)``.
        per_key: arrays ``(K, A)`` (``ratio_right``, ``z_right``, ``wm_right``,
            ``ratio_wrong``, ``z_wrong``, ``wm_wrong``, ``n_intervals``, ``axis_drift_deg``,
            ``n_vertices``, ``attack_s``) and ``(K,)`` (``mrms_pct`` NaN where not measured,
            ``embed_s``).
        summary: one dict per attack level (see ``summarise``).
        errors: attacks that failed, one line each.
    """

    config: dict
    attacks: list
    per_key: dict
    summary: list = field(default_factory=list)
    errors: list = field(default_factory=list)

    def summarise(self) -> list[dict]:
        """Per-level summaries: rates, z, EER/AUC/TPR for score z and for score -D_w."""
        mrms = _clean(self.per_key["mrms_pct"])
        rows = []
        for col, (name, level) in enumerate(self.attacks):
            zr, zw = self.per_key["z_right"][:, col], self.per_key["z_wrong"][:, col]
            dr, dw = self.per_key["ratio_right"][:, col], self.per_key["ratio_wrong"][:, col]
            ok = np.isfinite(zr) & np.isfinite(zw)
            drift = _clean(self.per_key["axis_drift_deg"][:, col])
            verts = _clean(self.per_key["n_vertices"][:, col])
            row = {
                "attack": name, "level": level, "label": _level_label(name, level),
                "n_keys": int(ok.sum()),
                "detection_rate": float(np.mean(self.per_key["wm_right"][ok, col])) if ok.any()
                else None,
                "false_alarm_rate": float(np.mean(self.per_key["wm_wrong"][ok, col]))
                if ok.any() else None,
                "z_right_mean": float(np.mean(zr[ok])) if ok.any() else None,
                "z_right_sd": float(np.std(zr[ok], ddof=1)) if ok.sum() > 1 else None,
                "z_right_min": float(np.min(zr[ok])) if ok.any() else None,
                "z_wrong_mean": float(np.mean(zw[ok])) if ok.any() else None,
                "z_wrong_sd": float(np.std(zw[ok], ddof=1)) if ok.sum() > 1 else None,
                "z_wrong_max": float(np.max(zw[ok])) if ok.any() else None,
                "ratio_right_mean": float(np.mean(dr[ok])) if ok.any() else None,
                "ratio_wrong_mean": float(np.mean(dw[ok])) if ok.any() else None,
                "axis_drift_deg_mean": float(drift.mean()) if drift.size else None,
                "axis_drift_deg_max": float(drift.max()) if drift.size else None,
                "vertices_mean": float(np.mean(verts)) if verts.size else None,
                "embed_mrms_pct_mean": float(mrms.mean()) if mrms.size else None,
                "embed_mrms_pct_max": float(mrms.max()) if mrms.size else None,
            }  # fmt: skip
            row.update(summarise_scores(zr[ok], zw[ok]))
            row.update({f"dw_{k}": v for k, v in summarise_scores(-dr[ok], -dw[ok]).items()})
            rows.append(row)
        self.summary = rows
        return rows

    # ---- output
    def to_json(self) -> dict:
        return {"config": self.config, "attacks": [list(a) for a in self.attacks],
                "summary": self.summary, "errors": self.errors}

    def keys_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["key_index", "attack", "level", "ratio_right", "z_right", "wm_right",
                    "ratio_wrong", "z_wrong", "wm_wrong", "n_intervals", "axis_drift_deg",
                    "n_vertices", "embed_mrms_pct"])
        pk = self.per_key
        for k in range(pk["z_right"].shape[0]):
            mrms = pk["mrms_pct"][k]
            for col, (name, level) in enumerate(self.attacks):
                w.writerow([
                    k, name, level, _fmt(pk["ratio_right"][k, col]), _fmt(pk["z_right"][k, col]),
                    _fmt_int(pk["wm_right"][k, col]), _fmt(pk["ratio_wrong"][k, col]),
                    _fmt(pk["z_wrong"][k, col]), _fmt_int(pk["wm_wrong"][k, col]),
                    _fmt_int(pk["n_intervals"][k, col]), _fmt(pk["axis_drift_deg"][k, col], 4),
                    _fmt_int(pk["n_vertices"][k, col]), _fmt(mrms, 5) if col == 0 else "",
                ])  # fmt: skip
        return buf.getvalue()

    def summary_csv(self) -> str:
        if not self.summary:
            self.summarise()
        buf = io.StringIO()
        cols = list(self.summary[0].keys())
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for row in self.summary:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
        return buf.getvalue()

    def table(self) -> str:
        """The summary as a plain-text table (one line per attack level)."""
        if not self.summary:
            self.summarise()
        head = (f"{'attack':<22} {'det':>6} {'FA':>6} {'z right':>13} {'z wrong':>12} "
                f"{'log10 EER':>9} {'EER emp':>8} {'AUC':>6} {'TPR@1e-6':>8} {'drift':>6}")
        lines = [head, "-" * len(head)]
        for s in self.summary:
            zr = (f"{_num(s['z_right_mean'], 1)}+-{_num(s['z_right_sd'], 1)}"
                  if s["n_keys"] else "-")
            zw = (f"{_num(s['z_wrong_mean'], 2)}+-{_num(s['z_wrong_sd'], 2)}"
                  if s["n_keys"] else "-")
            lines.append(
                f"{s['label']:<22} {_num(s['detection_rate'], 3):>6} "
                f"{_num(s['false_alarm_rate'], 3):>6} {zr:>13} {zw:>12} "
                f"{_num(s['log10_eer_gauss'], 1):>9} {_num(s['eer_empirical'], 4):>8} "
                f"{_num(s['auc_empirical'], 4):>6} {_num(s['tpr_at_1e-6_gauss'], 3):>8} "
                f"{_num(s['axis_drift_deg_mean'], 3):>6}"
            )
        c = self.config
        lines.append(f"{c['n_keys']} keys on {c['mesh']} ({c['n_vertices']} vertices), "
                     f"embedding MRMS {_num(self.summary[0]['embed_mrms_pct_mean'], 5)} % "
                     f"(mean of {c['mrms_measured']} keys), wall {c['wall_s']:.1f} s "
                     f"on {c['workers']} worker(s)")
        return "\n".join(lines)

    @classmethod
    def load(cls, folder: str | os.PathLike) -> ExperimentResult:
        """Read back what ``write`` wrote (``keys.csv`` or ``keys.csv.gz``) from ``folder``."""
        import gzip

        folder = Path(folder)
        data = json.loads((folder / "results.json").read_text())
        attacks = [tuple(a) for a in data["attacks"]]
        plain, packed = folder / "keys.csv", folder / "keys.csv.gz"
        if plain.exists():
            text = plain.read_text()
        else:
            with gzip.open(packed, "rt") as fh:
                text = fh.read()
        rows = list(csv.DictReader(io.StringIO(text)))
        n_keys, n_att = int(data["config"]["n_keys"]), len(attacks)
        per_key = {name: np.full((n_keys, n_att), np.nan) for name in _FIELDS}
        per_key["mrms_pct"] = np.full(n_keys, np.nan)
        per_key["embed_s"] = np.full(n_keys, np.nan)
        per_key["cpu_s"] = np.full(n_keys, np.nan)
        per_key["attack_s"] = np.full((n_keys, n_att), np.nan)
        for i, row in enumerate(rows):
            k, col = int(row["key_index"]), i % n_att
            for name in _FIELDS:
                value = row[name]
                per_key[name][k, col] = float(value) if value != "" else np.nan
            if col == 0 and row["embed_mrms_pct"] != "":
                per_key["mrms_pct"][k] = float(row["embed_mrms_pct"])
        return cls(data["config"], attacks, per_key, data["summary"], data.get("errors", []))

    def write(self, out_dir: str | os.PathLike, *, plot: bool = True) -> dict[str, Path]:
        """Write results.json, keys.csv, summary.csv and roc.png into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if not self.summary:
            self.summarise()
        paths = {"json": out / "results.json", "keys": out / "keys.csv",
                 "summary": out / "summary.csv"}
        paths["json"].write_text(json.dumps(self.to_json(), indent=1) + "\n")
        paths["keys"].write_text(self.keys_csv())
        paths["summary"].write_text(self.summary_csv())
        if plot:
            from .plots import roc_figure

            paths["roc"] = roc_figure(self, out / "roc.png")
        return paths


def _fmt(x, digits: int = 6) -> str:
    x = float(x)
    return "" if not math.isfinite(x) else f"{x:.{digits}g}"


def _fmt_int(x) -> str:
    x = float(x)
    return "" if not math.isfinite(x) else str(int(x))


def _num(x, digits: int) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


# ----------------------------------------------------------------------------------------------
# Driver


class _Progress:
    """A plain-text progress bar on stderr."""

    def __init__(self, total: int, enabled: bool, label: str = "keys"):
        self.total, self.enabled, self.label = total, enabled, label
        self.done, self.t0 = 0, time.perf_counter()
        self.last = -1.0

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter() - self.t0
        if now - self.last < 0.5 and self.done < self.total:
            return
        self.last = now
        frac = self.done / max(self.total, 1)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        eta = now / frac - now if frac > 0 else float("nan")
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} {self.label}  "
                         f"{now:6.0f} s  eta {eta:5.0f} s ")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _blocks(n: int, workers: int, max_block: int = 25) -> list[list[int]]:
    size = max(1, min(max_block, math.ceil(n / max(1, 8 * workers))))
    return [list(range(i, min(n, i + size))) for i in range(0, n, size)]


def run_experiment(
    mesh: Mesh,
    n_keys: int = 1000,
    attacks: str | Sequence[AttackSpec] = "paper",
    params: Params | None = None,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
    *,
    simplifier: str = "quadric",
    mrms_every: int = 50,
    mrms_samples: int = 50_000,
    mesh_name: str = "mesh",
    embed_options: dict | None = None,
) -> ExperimentResult:
    """Embed ``n_keys`` keys, attack, detect with correct and wrong keys, summarise.

    Args:
        mesh: the original mesh.
        n_keys: number of keys K (correct key k = ``seed * 10**6 + k``, wrong ``+ K``).
        attacks: ``"paper"`` (simplification 0/15/30/40/50 %), ``"benchmark"`` (no attack plus
            ``attacks.standard_attack_set``) or a list of ``(name, level, callable)`` with
            ``callable: Mesh -> Mesh`` (``None``: no attack); callables must pickle
            (``functools.partial`` of module functions) when ``workers > 1``.
        params: scheme settings, ``Params()`` if omitted.
        seed: derives the keys and the random attacks' seed; the whole result is a function
            of (mesh, n_keys, attacks, params, seed).
        workers: processes (``spawn``); 1 runs in this process.
        progress: draw a progress bar on stderr.
        simplifier: for the presets: ``"quadric"``, ``"vtk"`` or ``"both"`` (paper only).
        mrms_every: measure the embedding MRMS on keys 0, mrms_every, 2 mrms_every, ...
        mrms_samples: area samples per surface for MRMS.
        embed_options: keyword arguments of ``embed`` (e.g. ``{"method": "optimized",
            "lam": 1.0, "robust": True, "progress": False}``).
        mesh_name: recorded in the result.

    Returns:
        ``ExperimentResult`` with per-key arrays ``(K, A)`` and per-level summaries.
    """
    params = params or Params()
    validate_mesh(mesh)
    if int(n_keys) != n_keys or n_keys < 2:
        raise MeshmarkError(f"n_keys must be an integer >= 2, got {n_keys!r}")
    if int(workers) != workers or workers < 1:
        raise MeshmarkError(f"workers must be a positive integer, got {workers!r}")
    if int(mrms_every) != mrms_every or mrms_every < 0:
        raise MeshmarkError(f"mrms_every must be an integer >= 0 (0: never), got {mrms_every}")
    specs = _resolve_attacks(attacks, seed, simplifier)
    right, wrong = experiment_keys(seed, int(n_keys))
    mrms_keys = frozenset(range(0, n_keys, mrms_every)) if mrms_every else frozenset()
    job = _Job(Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)),
               params, specs, right, wrong, mrms_keys, mrms_samples, dict(embed_options or {}))
    blocks = _blocks(int(n_keys), int(workers))
    bar = _Progress(int(n_keys), progress)
    parts: dict[int, dict] = {}
    t0 = time.perf_counter()
    if workers == 1:
        for i, block in enumerate(blocks):
            parts[i] = _run_block(job, block)
            bar.update(len(block))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=int(workers), mp_context=ctx) as pool:
            pending = {pool.submit(_run_block, job, block): i for i, block in enumerate(blocks)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    parts[i] = fut.result()
                    bar.update(len(blocks[i]))
    wall = time.perf_counter() - t0
    per_key = {name: np.concatenate([parts[i][name] for i in range(len(blocks))])
               for name in (*_FIELDS, "mrms_pct", "embed_s", "attack_s", "cpu_s")}
    errors = [e for i in range(len(blocks)) for e in parts[i]["errors"]]
    config = {
        "mesh": mesh_name, "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces,
        "n_keys": int(n_keys), "seed": int(seed), "workers": int(workers),
        "attacks": attacks if isinstance(attacks, str) else "custom",
        "simplifier": simplifier, "params": _params_dict(params),
        "embed_options": {k: repr(v) for k, v in (embed_options or {}).items()},
        "key_rule": "correct key k: Key.from_secret(seed * 10**6 + k); wrong: + n_keys",
        "mrms_every": int(mrms_every), "mrms_samples": int(mrms_samples),
        "mrms_measured": int(np.isfinite(per_key["mrms_pct"]).sum()),
        "wall_s": wall, "embed_s_mean": float(per_key["embed_s"].mean()),
        "cpu_s_per_key_mean": float(per_key["cpu_s"].mean()),
        "cpu_s_per_key_median": float(np.median(per_key["cpu_s"])),
        "attack_s_mean": [float(x) for x in per_key["attack_s"].mean(axis=0)],
    }  # fmt: skip
    result = ExperimentResult(config, [(n, lv) for n, lv, _ in specs], per_key, [], errors)
    result.summarise()
    return result


def _params_dict(params: Params) -> dict:
    out = {}
    for k, v in vars(params).items():
        out[k] = v if not (isinstance(v, float) and math.isinf(v)) else "inf"
    return out
