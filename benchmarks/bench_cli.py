"""Wall time of the ``meshmark`` command as a user runs it: fresh processes, cache empty and warm.

    python benchmarks/bench_cli.py                    # horse.ply (48k vertices), 3 rounds
    python benchmarks/bench_cli.py --mesh igea.ply --rounds 5

Every figure is a new Python process (``python -m meshmark_jax.cli ...``), timed from spawn
to exit, so it includes interpreter start, imports, loading, compilation and detection:

- ``import jax`` and ``import meshmark_jax; meshmark_jax.detect`` (the library as used);
- ``meshmark --version`` (must not import JAX);
- ``meshmark detect MESH --key-file K`` with one key: ``--no-jax-cache`` (compiles
  everything), the first run into an empty ``--jax-cache`` folder (compiles and writes), and
  later runs with that folder warm (loads compiled programs).

The rounds are interleaved (the machine is shared) and the best and median of each are
reported with the load average, and the best CPU time (user + system of the child).
Results: benchmarks/results/bench_cli.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"


#: CPU seconds (user + system) of each run, beside its wall time: on a loaded machine the
#: CPU time of a mostly serial process is the better guide to its wall time when quiet.
CPU: dict[str, list[float]] = {}


def _run(argv: list[str], name: str = "") -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MESHMARK_JAX_CACHE", None)  # the flags below decide
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.setdefault(name, []).append(
        after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    )
    if res.returncode not in (0, 1):
        raise SystemExit(f"failed: {' '.join(argv)}\n{res.stderr}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", default="horse.ply", help="a mesh of the shared folder")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_cli.json")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a quick check that the script runs: the bundled spot mesh, one round",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    mesh = SHARED / args.mesh
    if args.smoke:
        sys.path.insert(0, str(ROOT))
        from meshmark_jax import bundled_mesh_path

        mesh, args.mesh, args.rounds = bundled_mesh_path(), "spot.obj (bundled)", 1
    sys.path.insert(0, str(ROOT))
    import meshmark_jax as mm

    n_vertices = mm.load_mesh(mesh).n_vertices
    load_start = os.getloadavg()
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        key = Path(tmp) / "owner.key"
        mm.Key.random().save(key)
        cli = ["-m", "meshmark_jax.cli"]
        detect = [*cli, "detect", str(mesh), "--key-file", str(key)]
        cases = {
            "import jax": ["-c", "import jax"],
            "import meshmark_jax; meshmark_jax.detect": [
                "-c",
                "import meshmark_jax; meshmark_jax.detect",
            ],
            "meshmark --version": [*cli, "--version"],
            "meshmark detect, --no-jax-cache": [*detect, "--no-jax-cache"],
        }
        for r in range(args.rounds):
            cache = Path(tmp) / f"cache-{r}"  # empty for the first detect of this round
            for name, case in cases.items():
                times.setdefault(name, []).append(_run(case, name))
            name = "meshmark detect, empty cache"
            times.setdefault(name, []).append(_run([*detect, "--jax-cache", str(cache)], name))
            name = "meshmark detect, warm cache"
            for _ in range(2):
                times.setdefault(name, []).append(_run([*detect, "--jax-cache", str(cache)], name))
            print(
                f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f}" for k, v in times.items()),
                file=sys.stderr,
            )
    import jax

    report = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "mesh": args.mesh,
        "vertices": n_vertices,
        "load_average_at_start": load_start,
        "load_average_at_end": os.getloadavg(),
        "seconds": {
            k: {
                "best": min(v),
                "median": statistics.median(v),
                "all": v,
                "cpu_best": min(CPU[k]),
                "cpu_all": CPU[k],
            }
            for k, v in times.items()
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(
        f"{args.mesh} ({n_vertices} vertices), {report['date']}, load "
        f"{load_start[0]:.1f} -> {report['load_average_at_end'][0]:.1f}\n"
    )
    print(
        "| command (fresh process) | best s wall | median s wall | best s cpu |\n"
        "|---|---:|---:|---:|"
    )
    for k, v in report["seconds"].items():
        print(f"| {k} | {v['best']:.2f} | {v['median']:.2f} | {v['cpu_best']:.2f} |")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
