"""False-alarm study: measured false-alarm rates of ``detect`` against random keys.

For every mesh in ../shared/meshes, unwatermarked and watermarked with another key, the
detector is run with K random keys (none of them the embedding key). Each (mesh, key) pair is
a null trial: the measured rate of ``p_value <= alpha`` must not exceed the nominal ``alpha``
by more than its binomial standard error sqrt(alpha (1 - alpha) / N).

The p-value is a bound (Hoeffding / Pinelis, see detect.py), so the measured rate is expected
to sit well below the nominal level; the study also reports the rate of the plain Gaussian
tail 1 - Phi(z), which is *not* a valid bound, to show how much the bound gives away.

    python benchmarks/false_alarm_study.py                      # 10,000 keys (fewer on big)
    python benchmarks/false_alarm_study.py --keys 300 --big-keys 300 --out /tmp/fa.json

Writes benchmarks/results/false_alarm.json (after every mesh, so a partial run survives).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import ndtr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.core.keys import LabelledIntervals, stack_intervals  # noqa: E402

ALPHAS = (1e-2, 1e-3, 1e-4)
MARK_KEY = 987_654_321  # the "other" key used to watermark; never among the trial keys
KEY_BASE = 10**12  # trial keys are KEY_BASE + i


def hoeffding(z):
    z = np.asarray(z, np.float64)
    return np.where(z > 0, np.exp(-0.5 * np.maximum(z, 0) ** 2), 1.0)


def gaussian_tail(z):
    return 1.0 - ndtr(np.asarray(z, np.float64))


def rates(p: np.ndarray) -> dict:
    n = int(p.size)
    out = {}
    for a in ALPHAS:
        k = int(np.count_nonzero(p <= a))
        out[f"{a:g}"] = {
            "count": k,
            "rate": k / n if n else None,
            "binomial_se": math.sqrt(a * (1 - a) / n) if n else None,
        }
    return out


def summarise(z: np.ndarray, p: np.ndarray, n_intervals: np.ndarray, seconds: float) -> dict:
    return {
        "keys": int(z.size),
        "seconds": seconds,
        "z_mean": float(np.mean(z)),
        "z_sd": float(np.std(z)),
        "z_max": float(np.max(z)),
        "n_intervals_median": float(np.median(n_intervals)),
        "p_value": rates(p),
        "hoeffding": rates(hoeffding(z)),
        "gaussian_tail_not_a_bound": rates(gaussian_tail(z)),
    }


def pooled(entries: list[dict], field: str) -> dict:
    n = sum(e["keys"] for e in entries)
    out = {"trials": n}
    for a in ALPHAS:
        k = sum(e[field][f"{a:g}"]["count"] for e in entries)
        se = math.sqrt(a * (1 - a) / n)
        out[f"{a:g}"] = {
            "count": k,
            "rate": k / n,
            "binomial_se": se,
            "within_nominal_plus_se": k / n <= a + se,
        }
    return out


def table(result: dict) -> str:
    """Markdown tables of a study result: per mesh, then pooled with binomial errors."""
    head = "| mesh | vertices | condition | keys | z mean | z sd | z max |"
    head += "".join(f" p<={a:g} |" for a in ALPHAS)
    rows = [head, "|" + " --- |" * (7 + len(ALPHAS))]
    for name, e in result["meshes"].items():
        for cond in ("unwatermarked", "watermarked_other_key"):
            c = e[cond]
            rows.append(
                f"| {name} | {e['vertices']} | {cond.replace('_', ' ')} | {c['keys']} | "
                f"{c['z_mean']:+.3f} | {c['z_sd']:.3f} | {c['z_max']:.2f} |"
                + "".join(f" {c['p_value'][f'{a:g}']['count']} |" for a in ALPHAS)
            )
    out = ["\n".join(rows), ""]
    rows = [
        "| bound | trials | nominal | alarms | measured rate | nominal + 1 binomial se | within |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for field, label in (
        ("p_value", "p_value (Hoeffding/Pinelis, the decision)"),
        ("hoeffding", "Hoeffding exp(-z^2/2) alone"),
        ("gaussian_tail_not_a_bound", "Gaussian 1-Phi(z) (not a bound)"),
    ):
        pooled_ = result["pooled"][field]
        for a in ALPHAS:
            r = pooled_[f"{a:g}"]
            rows.append(
                f"| {label} | {pooled_['trials']} | {a:g} | {r['count']} | "
                f"{r['rate']:.2e} | {a + r['binomial_se']:.2e} | "
                f"{'yes' if r['within_nominal_plus_se'] else 'NO'} |"
            )
    out.append("\n".join(rows))
    return "\n".join(out) + "\n"


def take(iv: LabelledIntervals, k: int) -> LabelledIntervals:
    return LabelledIntervals(*(a[:k] for a in iv))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=Path, default=ROOT.parent / "shared" / "meshes")
    ap.add_argument("--keys", type=int, default=10_000, help="random keys per mesh")
    ap.add_argument(
        "--big-vertices",
        type=int,
        default=30_000,
        help="meshes with more vertices use --big-keys keys",
    )
    ap.add_argument("--big-keys", type=int, default=2_000)
    ap.add_argument("--only", nargs="*", help="mesh file names to include")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/false_alarm.json")
    ap.add_argument("--table", action="store_true", help="print the tables of --out and stop")
    ap.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        help="merge the meshes of these result files into --out and stop",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, 20 keys",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    if args.smoke:
        args.meshes, args.only = mm.bundled_mesh_path().parent, [mm.bundled_mesh_path().name]
        args.keys = args.big_keys = 20
    if args.merge:
        parts = [json.loads(f.read_text()) for f in args.merge]
        result = {**parts[0], "meshes": {}, "merged_from": [str(f.name) for f in args.merge]}
        for part in parts:
            result["meshes"].update(part["meshes"])
        result["meshes"] = dict(sorted(result["meshes"].items()))
        entries = [
            e[c]
            for e in result["meshes"].values()
            for c in ("unwatermarked", "watermarked_other_key")
        ]
        result["pooled"] = {
            f: pooled(entries, f) for f in ("p_value", "hoeffding", "gaussian_tail_not_a_bound")
        }
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(table(result))
        return 0
    if args.table:
        print(table(json.loads(args.out.read_text())))
        return 0

    params = mm.Params()
    files = sorted(
        p
        for p in args.meshes.iterdir()
        if p.suffix.lower() in (".obj", ".ply", ".off", ".stl", ".glb")
    )
    if args.only:
        files = [p for p in files if p.name in args.only]
    t0 = time.perf_counter()
    all_iv = stack_intervals([KEY_BASE + i for i in range(max(args.keys, args.big_keys))], params)
    schedule_seconds = time.perf_counter() - t0
    print(f"schedules of {all_iv.starts.shape[0]} keys: {schedule_seconds:.1f} s", flush=True)
    result = {
        "description": "false-alarm rate of detect() against random int keys "
        "(Key.from_secret(KEY_BASE + i)); meshes unwatermarked and "
        "watermarked with MARK_KEY",
        "params": repr(params),
        "key_base": KEY_BASE,
        "mark_key": MARK_KEY,
        "alphas": list(ALPHAS),
        "jax": __import__("jax").__version__,
        "machine": platform.machine(),
        "schedule_seconds": schedule_seconds,
        "meshes": {},
    }
    for path in files:
        mesh = mm.load_mesh(path)
        k = args.keys if mesh.n_vertices <= args.big_vertices else args.big_keys
        iv = take(all_iv, k)
        entry = {"vertices": mesh.n_vertices, "faces": mesh.n_faces}
        marked = mm.embed(mesh, MARK_KEY, params, check=False)
        entry["mark_self_check_z"] = mm.detect(marked, MARK_KEY, params).z
        for name, m in (("unwatermarked", mesh), ("watermarked_other_key", marked)):
            an = mm.analyse(m, params)
            t = time.perf_counter()  # the first condition of a mesh includes compilation
            batch = mm.detect_many(an, iv, params)
            seconds = time.perf_counter() - t
            entry[name] = summarise(batch.z, batch.p_value, batch.n_intervals, seconds)
            print(
                f"{path.name:<20} {name:<22} {k:6d} keys {seconds:7.1f} s  "
                f"z {np.mean(batch.z):+.2f} +- {np.std(batch.z):.2f} (max {np.max(batch.z):.2f})"
                f"  alarms@1e-2 {int(np.sum(batch.p_value <= 1e-2))}",
                flush=True,
            )
        result["meshes"][path.name] = entry
        entries = [
            e[c]
            for e in result["meshes"].values()
            for c in ("unwatermarked", "watermarked_other_key")
        ]
        result["pooled"] = {
            f: pooled(entries, f) for f in ("p_value", "hoeffding", "gaussian_tail_not_a_bound")
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["pooled"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
