"""Large meshes through the CLI: ``meshmark embed`` and ``meshmark detect`` at 0.8M and 2M vertices.

    python benchmarks/bench_large.py                      # both sizes, CLI runs
    python benchmarks/bench_large.py --sizes 800k         # the 0.8M mesh only
    python benchmarks/bench_large.py --report-error       # sampled vs exact distortion report

The big meshes are made here, not shipped: horse (48k vertices) subdivided twice by
trimesh's midpoint subdivision gives 776k vertices / 1.55M faces; igea (134k) subdivided
twice gives 2.15M vertices / 4.3M faces (more faces than the distance index's 2M-anchor
budget, the size at which the distortion report used to loop for ever). They are cached in
``--cache`` (default a temporary folder) as binary PLY.

Each CLI call runs in a fresh process under ``/usr/bin/time``: wall seconds, CPU seconds
(user + system) and peak RSS. The machine is shared, so the load average (``uptime``) is
recorded beside each run, and the CPU seconds are the figure that does not depend on it.
``--report-error`` measures the distortion report's sampled estimate (``max_vertices``)
against the exact one on the shared meshes (with ``max_vertices`` set to an eighth of the
vertex count, the ratio the default gives at 0.8M) and on the 0.8M mesh (default).
Results: benchmarks/results/bench_large.json (``--report-error``: run with ``--out
benchmarks/results/bench_large_err.json``); summary in benchmarks/RESULTS-large.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
SIZES = {"800k": ("horse.ply", 2), "2m": ("igea.ply", 2)}
#: A run that takes longer than this is stopped and reported as a failure (no hang).
TIME_BUDGET_S = 1800


def _load() -> str:
    return Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"


def make_big(name: str, cache: Path, meshes: Path) -> Path:
    import trimesh

    import meshmark_jax as mm

    src, times = SIZES[name]
    out = cache / f"{Path(src).stem}-x{4**times}.ply"
    if not out.exists():
        mesh = mm.load_mesh(meshes / src)
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        for _ in range(times):
            tm = tm.subdivide()
        mm.save_mesh(mm.make_mesh(np.asarray(tm.vertices), np.asarray(tm.faces)), out)
    return out


def timed_cli(args: list[str], env: dict) -> dict:
    """Run ``meshmark ARGS`` under /usr/bin/time; wall, cpu, peak RSS and the JSON it prints."""
    cmd = [
        "/usr/bin/time",
        "-f",
        "TIME %e %U %S %M",
        sys.executable,
        "-m",
        "meshmark_jax.cli",
        *args,
    ]
    load = _load()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=TIME_BUDGET_S)
    except subprocess.TimeoutExpired:
        return {"args": args, "error": f"did not finish within {TIME_BUDGET_S} s", "load": load}
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("TIME ")][-1].split()
    wall, user, system, rss_kb = float(line[1]), float(line[2]), float(line[3]), int(line[4])
    out = {
        "args": args[:3],
        "rc": proc.returncode,
        "wall_s": wall,
        "cpu_s": user + system,
        "peak_rss_gib": rss_kb / 2**20,
        "load_before": load,
        "load_after": _load(),
    }
    try:
        out["json"] = json.loads(proc.stdout)
    except json.JSONDecodeError:
        out["stdout"] = proc.stdout[-2000:]
    if proc.returncode:
        out["stderr"] = proc.stderr[-2000:]
    return out


def bench_cli(sizes, cache: Path, meshes: Path) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    key = cache / "bench.key"
    if not key.exists():
        subprocess.run(
            [sys.executable, "-m", "meshmark_jax.cli", "keygen", str(key)],
            check=True,
            env=env,
            capture_output=True,
        )
    rows = []
    for name in sizes:
        path = make_big(name, cache, meshes)
        out = cache / f"{path.stem}-marked.ply"
        print(f"[{name}] {path.name}: embed (load {_load()})", flush=True)
        emb = timed_cli(
            [
                "embed",
                str(path),
                str(out),
                "--key-file",
                str(key),
                "--json",
                "--force",
                "--no-record",
            ],
            env,
        )
        print(
            f"  embed {emb.get('wall_s')} s wall, {emb.get('cpu_s')} s cpu, "
            f"{emb.get('peak_rss_gib', 0):.2f} GiB",
            flush=True,
        )
        det = timed_cli(["detect", str(out), "--key-file", str(key), "--json"], env)
        print(
            f"  detect {det.get('wall_s')} s wall, {det.get('cpu_s')} s cpu, "
            f"{det.get('peak_rss_gib', 0):.2f} GiB",
            flush=True,
        )
        rows.append({"size": name, "mesh": path.name, "embed": emb, "detect": det})
    return rows


def report_error(cache: Path, meshes: Path, names, big: bool) -> list[dict]:
    """Sampled vs exact distortion report (the rule's embedding, key 1)."""
    import meshmark_jax as mm
    from meshmark_jax.metrics.report import DEFAULT_MAX_VERTICES, distortion_report

    cases = [(n, None) for n in names]
    if big:
        cases.append(("800k", DEFAULT_MAX_VERTICES))
    rows = []
    for name, max_v in cases:
        path = make_big(name, cache, meshes) if name in SIZES else meshes / name
        mesh = mm.load_mesh(path)
        marked = mm.embed(mesh, 1)
        m = max_v or max(1, mesh.n_vertices // 8)
        t0 = time.process_time()
        exact = distortion_report(mesh, marked, max_vertices=None)
        t1 = time.process_time()
        sampled = distortion_report(mesh, marked, max_vertices=m)
        t2 = time.process_time()
        row = {
            "mesh": path.name,
            "vertices": mesh.n_vertices,
            "max_vertices": m,
            "exact_cpu_s": t1 - t0,
            "sampled_cpu_s": t2 - t1,
            "mrms_pct": [exact["mrms_pct"], sampled["mrms_pct"]],
            "hausdorff_pct": [exact["hausdorff_pct"], sampled["hausdorff_pct"]],
            "mrms_rel_error": sampled["mrms_pct"] / exact["mrms_pct"] - 1,
            "hausdorff_rel_error": sampled["hausdorff_pct"] / exact["hausdorff_pct"] - 1,
            "load": _load(),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", choices=sorted(SIZES), default=["800k", "2m"])
    ap.add_argument("--cache", type=Path, help="folder for the generated meshes")
    ap.add_argument("--meshes", type=Path, default=SHARED, help="the shared test meshes")
    ap.add_argument(
        "--report-error",
        action="store_true",
        help="sampled vs exact distortion report instead of the CLI runs",
    )
    ap.add_argument(
        "--error-meshes",
        nargs="+",
        default=["fish.off", "stanford-bunny.obj", "horse.ply", "igea.ply"],
        help="--report-error: shared meshes (max_vertices = vertices / 8)",
    )
    ap.add_argument(
        "--error-big",
        action="store_true",
        help="--report-error: also the 0.8M mesh at the default max_vertices",
    )
    ap.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "bench_large.json"
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: --report-error on the "
        "bundled spot mesh alone (no big mesh, no CLI run)",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    if args.smoke:
        args.report_error, args.error_big = True, False
        args.meshes, args.error_meshes = ROOT / "meshmark_jax" / "data", ["spot.obj"]
    cache = args.cache or Path(tempfile.gettempdir()) / "meshmark-large"
    cache.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(ROOT))
    result = json.loads(args.out.read_text()) if args.out.exists() else {}
    result["machine"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0]}
    stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    if args.report_error:
        result["report_error"] = {
            "date": stamp,
            "rows": report_error(cache, args.meshes, args.error_meshes, args.error_big),
        }
    else:
        result["cli"] = {"date": stamp, "rows": bench_cli(args.sizes, cache, args.meshes)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
