"""The crop mode's detection time as a user meets it (issue 22, sessions 15-16): a suspect
through ``mm.detect(carriers="crop")`` warm (one process, median of ``--reps`` after a first
call, the default ``mm.detect`` and ``carriers="crop-0.5"`` interleaved beside it) and
through a cold ``meshmark detect --key-file K --carriers crop`` process on the suspect saved
as PLY. Suspects (``--suspects``, comma-separated): ``crop30``, the marked copy cropped 30 %
(x low), so that the pair and the local part are read; ``chain``, the marked copy cropped
10 % (x low), simplified 50 % and moved by a similarity (``crop_mode_study.chain_attack``),
so that every part is read (session 16's smooth part too); ``unmarked``, the unmarked mesh
cropped 30 % (x low), every part read and none finds a mark. ``--mode crop-chain`` adds that
mode warm beside the others and runs the cold process with it.

    python benchmarks/crop_time_final.py --meshes igea.ply --marked-dir /tmp/rho/marked
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.core.keys import Key  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "crop_time_final.json"


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def marked_copy(name: str, key: int, marked_dir: str | None) -> Mesh:
    """The crop mode's mark of ``key`` on the shared mesh ``name`` (``crop_mode_study``'s
    saved marks where ``marked_dir`` holds them, else embedded now)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from crop_mode_study import marked_mesh

    return marked_mesh(name, mm.load_mesh(MESHES / name), key, marked_dir)


def cold(path: Path, keyfile: Path, carriers: str) -> dict:
    cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
    cmd += ["--key-file", str(keyfile), "--carriers", carriers]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    return {
        "s": time.perf_counter() - t0,
        "rc": proc.returncode,
        "watermarked": "WATERMARKED" in proc.stdout,
    }


def suspect(name: str, key: int, kind: str, marked_dir) -> Mesh:
    """The suspect ``kind`` (module docstring) of the shared mesh ``name``."""
    if kind == "unmarked":
        return attacks.crop(mm.load_mesh(MESHES / name), 0.3, axis=0, side="low")
    marked = marked_copy(name, key, marked_dir)
    if kind == "chain":
        from crop_mode_study import chain_attack

        return chain_attack(0)[1](marked)
    if kind != "crop30":
        raise SystemExit(f"unknown suspect {kind!r}")
    return attacks.crop(marked, 0.3, axis=0, side="low")


def run_mesh(name: str, key: int, args, kind: str = "crop30") -> dict:
    cut = suspect(name, key, kind, args.marked_dir)
    fns = {
        "crop": lambda: mm.detect(cut, key, carriers="crop"),
        **(
            {args.mode: lambda: mm.detect(cut, key, carriers=args.mode)}
            if args.mode != "crop"
            else {}
        ),
        "crop-0.5": lambda: mm.detect(cut, key, carriers="crop-0.5"),
        "default": lambda: mm.detect(cut, key),
    }
    found = {label: bool(fn().watermarked) for label, fn in fns.items()}  # first calls
    times = {label: [] for label in fns}
    for _ in range(args.reps):
        for label, fn in fns.items():
            times[label].append(_timed(fn))
    row = {
        "mesh": name,
        "key": key,
        "suspect": kind,
        "vertices_after_crop": cut.n_vertices,
        "watermarked": found,
        "warm_s": times,
        "warm_median_s": {k: float(np.median(v)) for k, v in times.items()},
        "load_before": os.getloadavg()[0],
    }
    with tempfile.TemporaryDirectory() as tmp:
        path, keyfile = Path(tmp) / "cut.ply", Path(tmp) / "owner.key"
        mm.save_mesh(cut, path)
        Key.from_secret(key).save(keyfile)
        runs = [cold(path, keyfile, args.mode) for _ in range(args.cold_reps)]
    row["cold_cli"] = runs
    row["cold_cli_median_s"] = float(np.median([r["s"] for r in runs]))
    row["load_after"] = os.getloadavg()[0]
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply,igea.ply")
    ap.add_argument("--key", type=int, default=20)
    ap.add_argument("--marked-dir", default=None, help="crop_mode_study's saved marks")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cold-reps", type=int, default=2)
    ap.add_argument("--suspects", default="crop30", help="crop30, chain, unmarked")
    ap.add_argument("--mode", default="crop", help="the cold run's mode (and a warm one beside)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    kinds = args.suspects.split(",")
    rows = [run_mesh(m, args.key, args, k) for m in args.meshes.split(",") for k in kinds]
    Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
