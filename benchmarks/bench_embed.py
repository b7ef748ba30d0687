"""Embedding time of the G1/G2 rule (and the optax embedder) on a 35k-vertex mesh.

    python benchmarks/bench_embed.py                 # stanford-bunny, rule + optimized
    python benchmarks/bench_embed.py --no-optimized  # rule only

Compile time is the first call minus the best warm call; warm calls are repeated and the
best and median kept (the machine is shared). Beside it, in the same run: one ``analyse``
of the mesh (the per-pass floor: every pass re-analyses the moved mesh) and one ``detect``.
Issue 5 target: the rule embeds a 35k-vertex mesh in <= 0.5 s after compile.
Results: benchmarks/results/bench_embed.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        return next(
            ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")
        )
    except (OSError, subprocess.CalledProcessError, StopIteration):
        return platform.processor()


def _time(fn, repeats):
    first_t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - first_t0
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return {
        "first_s": first,
        "compile_s": max(first - min(walls), 0.0),
        "best_s": min(walls),
        "median_s": float(np.median(walls)),
        "best_cpu_s": min(cpus),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", default="stanford-bunny.obj")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-optimized", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_embed.json")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, "
        "one repeat, the rule only",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")

    import jax

    import meshmark_jax as mm

    params = mm.Params()
    if args.smoke:
        args.mesh, args.repeats, args.no_optimized = str(mm.bundled_mesh_path()), 1, True
    mesh = mm.load_mesh(SHARED / args.mesh)
    key = mm.Key.from_secret(2024)
    rows = {
        "analyse": _time(lambda: jax.block_until_ready(mm.analyse(mesh, params).d), args.repeats),
        "detect": _time(lambda: mm.detect(mesh, key, params), args.repeats),
        "embed_rule": _time(lambda: mm.embed(mesh, key, params, check=False), args.repeats),
    }
    marked = mm.embed(mesh, key, params, check=False)
    check = mm.detect(marked, key, params)
    if not args.no_optimized:
        try:
            rows["embed_optimized"] = _time(
                lambda: mm.embed(mesh, key, params, method="optimized", check=False),
                max(args.repeats // 2, 1),
            )
        except Exception as exc:  # noqa: BLE001 - report, do not hide, a failing optimiser
            rows["embed_optimized"] = {"error": f"{exc.__class__.__name__}: {exc}"}
    report = {
        "machine": {
            "cpu": _cpu_model(),
            "cores": os.cpu_count(),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "load_average": os.getloadavg(),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        },
        "mesh": args.mesh,
        "vertices": mesh.n_vertices,
        "passes": params.passes,
        "operator": params.operator,
        "target_s": 0.5,
        "rows": rows,
        "marked_z": check.z,
        "marked_detected": check.watermarked,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    m = report["machine"]
    print(
        f"{args.mesh}: {mesh.n_vertices} vertices, {params.passes} passes, operator "
        f"{params.operator}; {m['cpu']}, {m['cores']} cores, {m['date']}, load "
        f"{m['load_average'][0]:.1f}"
    )
    print("| step | compile s | best s | median s | best CPU s | x analyse |")
    print("|---|---:|---:|---:|---:|---:|")
    base = rows["analyse"]["best_s"]
    for name, r in rows.items():
        if "error" in r:
            print(f"| {name} | failed: {r['error']} | | | | |")
            continue
        print(
            f"| {name} | {r['compile_s']:.2f} | {r['best_s']:.3f} | {r['median_s']:.3f} | "
            f"{r['best_cpu_s']:.3f} | {r['best_s'] / base:.1f} |"
        )
    print(
        f"rule target <= 0.5 s after compile: "
        f"{'met' if rows['embed_rule']['best_s'] <= 0.5 else 'NOT met'}; marked z = "
        f"{check.z:.1f}\nwrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
