"""Files per second of ``scan`` over every mesh in ../shared/meshes against 1000 keys.

    python benchmarks/bench_scan.py [--keys 1000]

Engines, one after the other in this process: in-process (a cold scan, then the same scan
again warm, i.e. with every shape compiled), a local process pool of 2, and a Dask
``LocalCluster`` of 2 worker processes on loopback (its own fresh processes: cold). The key
schedules are built once per scan and are timed apart. ``--schedules v1,v2`` adds a warm
in-process scan with each schedule version, alternated over ``--rounds`` (files per second
before and after schedule v2, in one process); ``--engines in-process`` skips the pool and
Dask. Results: benchmarks/results/bench_scan.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keys", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_scan.json")
    ap.add_argument("--schedules", default="", help="e.g. v1,v2: warm scans per version")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--engines", choices=["all", "in-process"], default="all")
    args = ap.parse_args(argv)

    import meshmark_jax as mm
    from meshmark_jax.core.keys import stack_intervals
    from meshmark_jax.detection.scan import NamedKey, find_meshes, scan

    files = find_meshes([SHARED])
    keys = [NamedKey(f"k{i}", mm.Key.from_secret(i)) for i in range(1, args.keys + 1)]
    t0 = time.perf_counter()
    stack_intervals([k.key for k in keys], mm.Params())
    schedule_s = time.perf_counter() - t0
    results = {}

    def run(name, **kw):
        t = time.perf_counter()
        rows = list(scan([SHARED], keys, **kw))
        wall = time.perf_counter() - t
        if name in results:  # a repeated round: keep the best
            wall = min(wall, results[name]["seconds"])
        n_files = len({r["file"] for r in rows})
        errors = sorted({r["file"] for r in rows if r["error"]})
        results[name] = {
            "seconds": wall,
            "files": n_files,
            "rows": len(rows),
            "files_per_s": n_files / wall,
            "errors": errors,
            "files_per_s_excluding_schedules": n_files / max(wall - schedule_s, 1e-9),
        }
        print(f"  {name:24s} {wall:7.1f} s  {n_files / wall:.3f} files/s", file=sys.stderr)

    run("in-process, cold")
    run("in-process, warm")
    versions = [v for v in args.schedules.split(",") if v]
    for _ in range(args.rounds if versions else 0):
        for version in versions:  # new Key objects each scan, as a CLI call reads its KEYFILE
            fresh = [NamedKey(k.name, mm.Key(k.key.material)) for k in keys]
            t = time.perf_counter()
            rows = list(scan([SHARED], fresh, mm.Params(schedule=version)))
            wall = time.perf_counter() - t
            name = f"in-process, warm, schedule {version}"
            best = min(wall, results.get(name, {}).get("seconds", wall))
            n_files = len({r["file"] for r in rows})
            results[name] = {
                "seconds": best,
                "files": n_files,
                "rows": len(rows),
                "files_per_s": n_files / best,
                "errors": sorted({r["file"] for r in rows if r["error"]}),
                "files_per_s_excluding_schedules": None,
            }
            print(f"  {name:24s} {best:7.1f} s  {n_files / best:.3f} files/s", file=sys.stderr)
    if args.engines == "all":
        run(f"process pool x{args.workers}", workers=args.workers)
        from dask.distributed import LocalCluster

        with LocalCluster(
            n_workers=args.workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster:
            run(f"dask LocalCluster x{args.workers}", scheduler=cluster.scheduler_address)
    report = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cores": os.cpu_count(),
        "load_average": os.getloadavg(),
        "keys": args.keys,
        "files": [f.name for f in files],
        "schedule_seconds": schedule_s,
        "engines": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(
        f"{len(files)} files x {args.keys} keys; key schedules {schedule_s:.1f} s per scan; "
        f"load {report['load_average'][0]:.1f}"
    )
    print("| engine | seconds | files/s | files/s without schedules | error files |")
    print("|---|---:|---:|---:|---|")
    for name, r in results.items():
        without = r["files_per_s_excluding_schedules"]
        print(
            f"| {name} | {r['seconds']:.1f} | {r['files_per_s']:.3f} | "
            f"{'-' if without is None else f'{without:.3f}'} | {len(r['errors'])} |"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
