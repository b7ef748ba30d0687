"""What an experiment measured (``ExperimentResult``): summaries, tables and result files.

``write`` puts ``results.json`` (configuration, attacks, per-level summaries, errors),
``keys.csv`` (one row per key and attack level: every per-key measurement) and
``summary.csv`` into a folder, and ``roc.png`` when matplotlib is installed; ``load`` reads
the folder back, every per-key array included, whatever the order of the rows.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import MeshFormatError
from ..core.score import p_value_from_z
from .roc import FARS, _clean, summarise_scores

__all__ = ["KEY_FIELDS", "PER_KEY", "ExperimentResult"]

#: Per-key arrays ``(K, A)`` (one value per key and attack level).
KEY_FIELDS = (
    "ratio_right",
    "z_right",
    "wm_right",
    "ratio_wrong",
    "z_wrong",
    "wm_wrong",
    "n_intervals",
    "axis_drift_deg",
    "n_vertices",
)
#: Every per-key array: ``KEY_FIELDS`` and ``attack_s`` ``(K, A)``, the rest ``(K,)``.
PER_KEY = (*KEY_FIELDS, "mrms_pct", "embed_s", "attack_s", "cpu_s")
#: keys.csv columns after key_index, attack, level: per (key, level) values with their
#: significant digits (0: an integer), then per-key values (on the key's first row only).
_COLUMNS = {
    "ratio_right": 6,
    "z_right": 6,
    "wm_right": 0,
    "ratio_wrong": 6,
    "z_wrong": 6,
    "wm_wrong": 0,
    "n_intervals": 0,
    "axis_drift_deg": 4,
    "n_vertices": 0,
}
_PER_KEY_COLUMNS = {"embed_mrms_pct": "mrms_pct", "embed_s": "embed_s", "cpu_s": "cpu_s"}


def _level_label(name: str, level) -> str:
    return name if name == "none" else f"{name} {level}"


def _mean(x, ok):
    return float(np.mean(x[ok])) if ok.any() else None


def _sd(x, ok):
    return float(np.std(x[ok], ddof=1)) if ok.sum() > 1 else None


def _level_summary(pk: dict, col: int, name: str, level, mrms: np.ndarray) -> dict:
    """One attack level's rates, z statistics, drift and ROC figures (z and -D_w)."""
    zr, zw = pk["z_right"][:, col], pk["z_wrong"][:, col]
    dr, dw = pk["ratio_right"][:, col], pk["ratio_wrong"][:, col]
    ok = np.isfinite(zr) & np.isfinite(zw)
    drift = _clean(pk["axis_drift_deg"][:, col])
    verts = _clean(pk["n_vertices"][:, col])
    row = {
        "attack": name,
        "level": level,
        "label": _level_label(name, level),
        "n_keys": int(ok.sum()),
        "detection_rate": _mean(pk["wm_right"][:, col], ok),
        "false_alarm_rate": _mean(pk["wm_wrong"][:, col], ok),
        "z_right_mean": _mean(zr, ok),
        "z_right_sd": _sd(zr, ok),
        "z_right_min": float(np.min(zr[ok])) if ok.any() else None,
        "z_wrong_mean": _mean(zw, ok),
        "z_wrong_sd": _sd(zw, ok),
        "z_wrong_max": float(np.max(zw[ok])) if ok.any() else None,
        "ratio_right_mean": _mean(dr, ok),
        "ratio_wrong_mean": _mean(dw, ok),
        "axis_drift_deg_mean": float(drift.mean()) if drift.size else None,
        "axis_drift_deg_max": float(drift.max()) if drift.size else None,
        "vertices_mean": float(np.mean(verts)) if verts.size else None,
        "embed_mrms_pct_mean": float(mrms.mean()) if mrms.size else None,
        "embed_mrms_pct_max": float(mrms.max()) if mrms.size else None,
    }
    row.update(summarise_scores(zr[ok], zw[ok]))
    row.update(_calibrated_tpr(zr, pk["n_intervals"][:, col], ok))
    row.update({f"dw_{k}": v for k, v in summarise_scores(-dr[ok], -dw[ok]).items()})
    return row


def _calibrated_tpr(z_right: np.ndarray, n_intervals: np.ndarray, ok: np.ndarray) -> dict:
    """Share of correct keys detected at each false-alarm level f of ``FARS``.

    z is calibrated: the detector's bound p(z) <= f holds whatever the mesh, so "p(z) <= f"
    is a test of false-alarm rate at most f, and the share of correct keys it passes is the
    true-positive rate at f, with no wrong-key sample needed. (The empirical figure needs
    1 / f wrong keys; the Gaussian-fit one extrapolates the wrong keys' spread to f and can
    call 1.0 what the detector calls 0.0 when the keys are few.) At f = ``params.alpha`` it
    is the detection rate.
    """
    passed = (p_value_from_z(z_right) <= np.asarray(FARS)[:, None]) & (n_intervals > 0)
    return {
        f"tpr_at_{_far_tag(f)}_calibrated": _mean(hit.astype(np.float64), ok)
        for f, hit in zip(FARS, passed, strict=True)
    }


def _far_tag(far: float) -> str:
    return f"{far:.0e}".replace("e-0", "e-")  # the tag of ``roc.summarise_scores``' keys


def _fmt(x, digits: int = 6) -> str:
    x = float(x)
    if not math.isfinite(x):
        return ""
    return str(int(x)) if digits == 0 else f"{x:.{digits}g}"


def _num(x, digits: int) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _read_text(path: Path) -> str:
    if path.exists():
        return path.read_text()
    packed = path.with_name(path.name + ".gz")
    if not packed.exists():
        raise MeshFormatError(f"{path} (or {packed.name}) not found")
    with gzip.open(packed, "rt") as fh:
        return fh.read()


def _empty_per_key(n_keys: int, n_att: int) -> dict:
    out = {name: np.full((n_keys, n_att), np.nan) for name in (*KEY_FIELDS, "attack_s")}
    out.update({name: np.full(n_keys, np.nan) for name in ("mrms_pct", "embed_s", "cpu_s")})
    return out


@dataclass
class ExperimentResult:
    """What ``run_experiment`` measured.

    Attributes:
        config: mesh name and size, params, seed, key count, workers, wall time, ...
        attacks: ``A`` labels ``(name, level)``.
        per_key: arrays ``(K, A)`` (``ratio_right``, ``z_right``, ``wm_right``,
            ``ratio_wrong``, ``z_wrong``, ``wm_wrong``, ``n_intervals``, ``axis_drift_deg``,
            ``n_vertices``, ``attack_s``) and ``(K,)`` (``mrms_pct`` NaN where not measured,
            ``embed_s``, ``cpu_s``).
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
        self.summary = [
            _level_summary(self.per_key, col, name, level, mrms)
            for col, (name, level) in enumerate(self.attacks)
        ]
        return self.summary

    def to_json(self) -> dict:
        """Configuration, attack labels, summaries and errors (what results.json holds)."""
        return {
            "config": self.config,
            "attacks": [list(a) for a in self.attacks],
            "summary": self.summary,
            "errors": self.errors,
        }

    def keys_csv(self) -> str:
        """One row per (key, attack level) with every per-key measurement."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(
            [
                "key_index",
                "attack",
                "level",
                *_COLUMNS,
                "embed_mrms_pct",
                "attack_s",
                "embed_s",
                "cpu_s",
            ]
        )
        pk = self.per_key
        for k in range(pk["z_right"].shape[0]):
            for col, (name, level) in enumerate(self.attacks):
                w.writerow(
                    [
                        k,
                        name,
                        level,
                        *(_fmt(pk[c][k, col], dg) for c, dg in _COLUMNS.items()),
                        _fmt(pk["mrms_pct"][k], 5) if col == 0 else "",
                        _fmt(pk["attack_s"][k, col], 4),
                        *(_fmt(pk[c][k], 4) if col == 0 else "" for c in ("embed_s", "cpu_s")),
                    ]
                )
        return buf.getvalue()

    def summary_csv(self) -> str:
        """The per-level summaries as CSV (one row per attack level)."""
        if not self.summary:
            self.summarise()
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(self.summary[0].keys()), lineterminator="\n")
        w.writeheader()
        for row in self.summary:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
        return buf.getvalue()

    def table(self) -> str:
        """The summary as a plain-text table (one line per attack level)."""
        if not self.summary:
            self.summarise()
        head = (
            f"{'attack':<22} {'det':>6} {'FA':>6} {'z right':>13} {'z wrong':>12} "
            f"{'log10 EER':>9} {'EER emp':>8} {'AUC':>6} {'TPR@1e-6':>8} {'drift':>6}"
        )
        lines = [head, "-" * len(head)]
        for s in self.summary:
            zr = f"{_num(s['z_right_mean'], 1)}+-{_num(s['z_right_sd'], 1)}" if s["n_keys"] else "-"
            zw = f"{_num(s['z_wrong_mean'], 2)}+-{_num(s['z_wrong_sd'], 2)}" if s["n_keys"] else "-"
            lines.append(
                f"{s['label']:<22} {_num(s['detection_rate'], 3):>6} "
                f"{_num(s['false_alarm_rate'], 3):>6} {zr:>13} {zw:>12} "
                f"{_num(s['log10_eer_gauss'], 1):>9} {_num(s['eer_empirical'], 4):>8} "
                f"{_num(s['auc_empirical'], 4):>6} {_num(s.get('tpr_at_1e-6_calibrated'), 3):>8} "
                f"{_num(s['axis_drift_deg_mean'], 3):>6}"
            )
        c = self.config
        lines.append(
            "TPR@1e-6: correct keys at p <= 1e-6, the calibrated bound (the Gaussian "
            "fit's figure: summary.csv)"
        )
        lines.append(
            f"{c['n_keys']} keys on {c['mesh']} ({c['n_vertices']} vertices), "
            f"embedding MRMS {_num(self.summary[0]['embed_mrms_pct_mean'], 5)} % "
            f"(mean of {c['mrms_measured']} keys), wall {c['wall_s']:.1f} s "
            f"on {c['workers']} worker(s)"
        )
        return "\n".join(lines)

    @classmethod
    def load(cls, folder: str | os.PathLike) -> ExperimentResult:
        """Read back what ``write`` wrote (``keys.csv`` or ``keys.csv.gz``) from ``folder``.

        Rows are matched to their attack level by (attack, level), not by position; columns
        an older file lacks stay NaN.
        """
        folder = Path(folder)
        data = json.loads(_read_text(folder / "results.json"))
        attacks = [tuple(a) for a in data["attacks"]]
        column = {(str(name), str(level)): i for i, (name, level) in enumerate(attacks)}
        per_key = _empty_per_key(int(data["config"]["n_keys"]), len(attacks))
        for row in csv.DictReader(io.StringIO(_read_text(folder / "keys.csv"))):
            k = int(row["key_index"])
            col = column.get((row["attack"], row["level"]))
            if col is None:
                raise MeshFormatError(
                    f"keys.csv names an unknown attack level {row['attack']} {row['level']!r}"
                )
            for name in (*_COLUMNS, "attack_s"):
                if row.get(name, "") != "":
                    per_key[name][k, col] = float(row[name])
            for csv_name, name in _PER_KEY_COLUMNS.items():
                if row.get(csv_name, "") != "":
                    per_key[name][k] = float(row[csv_name])
        return cls(data["config"], attacks, per_key, data["summary"], data.get("errors", []))

    def write(self, out_dir: str | os.PathLike, *, plot: bool = True) -> dict[str, Path]:
        """Write results.json, keys.csv, summary.csv and (``plot``) roc.png into ``out_dir``.

        Raises:
            MissingExtraError: ``plot`` without matplotlib (the other files are written).
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if not self.summary:
            self.summarise()
        paths = {
            "json": out / "results.json",
            "keys": out / "keys.csv",
            "summary": out / "summary.csv",
        }
        paths["json"].write_text(json.dumps(self.to_json(), indent=1) + "\n")
        paths["keys"].write_text(self.keys_csv())
        paths["summary"].write_text(self.summary_csv())
        if plot:
            from .plots import roc_figure

            paths["roc"] = roc_figure(self, out / "roc.png")
        return paths
