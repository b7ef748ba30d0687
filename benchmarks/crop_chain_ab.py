"""Two trees' crop-chain detection time side by side, interleaved (session 18): for each
suspect, a cold ``meshmark detect --key-file K --carriers crop-chain`` process of each tree in
turn (``--cold-reps`` rounds, after ``--cold-warmup`` untimed ones; wall and CPU seconds),
then a warm process of each tree in turn that times
``mm.detect(suspect, key, carriers="crop-chain")`` ``--reps`` times after a first
call (its median, and the process's CPU seconds for the timed calls), with each of
``--warm-devices`` CPU devices (``core.host_devices``, where the tree has it; the command asks
for two). The trees are folders holding a ``meshmark_jax`` (``--trees OLD,NEW``), so both
meet the same machine load; the load average is written beside every figure. Suspects as
``crop_time_final.py``'s (``unmarked``, ``crop30``, ``chain``; ``--marked-dir``: its saved
marks).

    python benchmarks/crop_chain_ab.py --trees /tmp/base,. --meshes igea.ply --suspects unmarked
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "crop_chain_ab.json"

#: the warm timing, run in a process of the tree on PYTHONPATH
WARM = """
import json, sys, time
import meshmark_jax as mm
try:  # the command's devices (session 18), where the tree has them
    from meshmark_jax.core import host_devices
    host_devices.enable(int(sys.argv[4]))
except ImportError:
    pass
mesh = mm.load_mesh(sys.argv[1])
key, reps = int(sys.argv[2]), int(sys.argv[3])
first = mm.detect(mesh, key, carriers="crop-chain")
wall, cpu = [], []
for _ in range(reps):
    t0, c0 = time.perf_counter(), time.process_time()
    det = mm.detect(mesh, key, carriers="crop-chain")
    wall.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
print(json.dumps({"wall": wall, "cpu": cpu, "p": float(det.p_value), "z": float(det.z)}))
"""


def _env(tree: str) -> dict:
    return dict(os.environ, PYTHONPATH=str(Path(tree).resolve()))


def cold(tree: str, path: Path, keyfile: Path) -> dict:
    """One cold CLI detection with ``tree``'s package: its wall seconds and verdict line."""
    cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
    cmd += ["--key-file", str(keyfile), "--carriers", "crop-chain"]
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(tree), cwd=tree)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    line = proc.stdout.split("\n")[0]
    return {"s": wall, "cpu_s": cpu, "rc": proc.returncode, "load": load, "line": line}


def warm(tree: str, path: Path, key: int, reps: int, devices: int) -> dict:
    """``reps`` warm detections in one process of ``tree``'s package (after a first call),
    with ``devices`` CPU devices where the tree has ``core.host_devices``."""
    load = os.getloadavg()[0]
    cmd = [sys.executable, "-c", WARM, str(path), str(key), str(reps), str(devices)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(tree), cwd=tree)
    if proc.returncode:
        raise SystemExit(proc.stderr)
    row = json.loads(proc.stdout.strip().split("\n")[-1])
    return {**row, "median_s": float(np.median(row["wall"])), "load": load}


def run_suspect(name: str, kind: str, args, trees) -> dict:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from crop_time_final import suspect

    import meshmark_jax as mm
    from meshmark_jax.core.keys import Key

    cut = suspect(name, args.key, kind, args.marked_dir)
    row = {"mesh": name, "suspect": kind, "vertices": cut.n_vertices, "trees": trees}
    with tempfile.TemporaryDirectory() as tmp:
        path, keyfile = Path(tmp) / "cut.ply", Path(tmp) / "owner.key"
        mm.save_mesh(cut, path)
        Key.from_secret(args.key).save(keyfile)
        for t in trees:  # untimed: each tree's compiled programs in the cache first
            for _ in range(args.cold_warmup):
                cold(t, path, keyfile)
        runs = {t: [] for t in trees}
        for _ in range(args.cold_reps):
            for t in trees:
                runs[t].append(cold(t, path, keyfile))
        row["cold"] = runs
        row["cold_median_s"] = {t: float(np.median([r["s"] for r in runs[t]])) for t in trees}
        row["warm"] = {
            f"{t} devices={d}": warm(t, path, args.key, args.reps, d)
            for d in args.warm_devices
            for t in trees
        }
    print(json.dumps({k: row[k] for k in ("mesh", "suspect", "cold_median_s")}), flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", default=f"{ROOT},{ROOT}", help="OLD,NEW: folders with meshmark_jax")
    ap.add_argument("--meshes", default="igea.ply")
    ap.add_argument("--suspects", default="unmarked", help="unmarked, crop30, chain")
    ap.add_argument("--key", type=int, default=20)
    ap.add_argument("--marked-dir", default=None, help="crop_mode_study's saved marks")
    ap.add_argument("--reps", type=int, default=3, help="warm calls timed (0: none)")
    ap.add_argument("--cold-reps", type=int, default=2)
    ap.add_argument(
        "--cold-warmup",
        type=int,
        default=1,
        help="untimed cold runs of each tree first (the persistent compilation cache's key "
        "holds XLA_FLAGS, so the command's two devices compile once a size bucket)",
    )
    ap.add_argument(
        "--warm-devices", default="1,2", help="CPU devices of the warm processes, each in turn"
    )
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    trees = args.trees.split(",")
    args.warm_devices = [int(d) for d in args.warm_devices.split(",") if d] if args.reps else []
    rows = [
        run_suspect(m, k, args, trees)
        for m in args.meshes.split(",")
        for k in args.suspects.split(",")
    ]
    Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
