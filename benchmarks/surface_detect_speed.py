"""Session 9: the surface detector's speed (``detect_surface``, search="robust"), and its z.

Two modes:

* ``--zdump OUT.npz``: z (and every frame's z, every candidate's p) of a few keys on marked
  and attacked copies of each mesh, so that the z of two versions of the code can be compared
  (``--compare A.npz B.npz``: the largest |dz|).
* default: warm timings, ``mm.detect`` and ``detect_surface`` alternating in one process
  (``--rounds`` rounds), on each mesh, written as JSON to ``--out``.

``--smoke``: one small mesh (spot), one round. Run from the repository root with ``nice``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

import meshmark_jax as mm
from meshmark_jax.attacks.cut import add_triangles
from meshmark_jax.attacks.geometry import noise
from meshmark_jax.attacks.remesh import simplify
from meshmark_jax.carriers.surface import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh

MESHES = Path(__file__).resolve().parents[1] / ".." / "shared" / "meshes"


def _mesh(name: str):
    path = Path(name)
    return load_mesh(path if path.exists() else MESHES / name)


def _copies(mesh, key):
    """The marked mesh and attacked copies (noise, simplification, added triangles)."""
    marked = embed_surface(mesh, key)
    return {
        "marked": marked,
        "noise": noise(marked, 0.1, seed=1),
        "simplify50": simplify(marked, 0.5),
        "add3": add_triangles(marked, 3, seed=2),
        "add30small": add_triangles(marked, 30, edge_fraction=0.05, seed=3),
        "unmarked": mesh,
    }


def zdump(names, out: str) -> None:
    keys = [Key.from_passphrase(f"speed-{i}".encode()) for i in range(3)]
    table = {}
    for name in names:
        mesh = _mesh(name)
        for what, copy in _copies(mesh, keys[0]).items():
            hit = detect_surface_many(copy, keys)
            table[f"{name}/{what}/z"] = hit.z
            table[f"{name}/{what}/z_frames"] = hit.z_frames
            table[f"{name}/{what}/p"] = hit.p_value
            print(name, what, np.round(hit.z, 4), hit.candidate_names, flush=True)
    np.savez(out, **table)


def compare(a: str, b: str) -> float:
    one, two = np.load(a), np.load(b)
    worst = 0.0
    for k in one.files:
        if k.endswith("/p"):
            continue
        d = float(np.max(np.abs(one[k] - two[k])))
        worst = max(worst, d)
        print(k, f"max |dz| {d:.2e}")
    print(f"largest |dz| {worst:.2e}")
    return worst


def timings(names, rounds: int) -> dict:
    key = Key.from_passphrase(b"time-key")
    rows = {}
    for name in names:
        marked = embed_surface(_mesh(name), key)
        times = {"mm": [], "surf": []}
        for _ in range(rounds):
            for f in ("mm", "surf"):
                t = time.perf_counter()
                mm.detect(marked, key) if f == "mm" else detect_surface(marked, key)
                times[f].append(time.perf_counter() - t)
        mm_t, surf_t = (
            np.median(times["mm"][1:] or times["mm"]),
            np.median(times["surf"][1:] or times["surf"]),
        )
        rows[name] = {
            "n_vertices": marked.n_vertices,
            "mm_detect_s": times["mm"],
            "detect_surface_s": times["surf"],
            "median_mm_s": float(mm_t),
            "median_surface_s": float(surf_t),
            "ratio": float(surf_t / mm_t),
        }
        print(
            name,
            {k: np.round(v, 3) for k, v in times.items()},
            f"ratio {surf_t / mm_t:.2f}",
            flush=True,
        )
    return rows


_COLD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.carriers.combined import embed_pair  # noqa: F401 (the package's imports)
from meshmark_jax.carriers.surface import detect_surface
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh
marked = load_mesh(sys.argv[1])
key = Key.from_secret(bytes.fromhex(sys.argv[3]))
t1 = time.perf_counter()
(mm.detect(marked, key) if sys.argv[2] == "mm" else detect_surface(marked, key))
t2 = time.perf_counter()
print(t2 - t1, t2 - t0)
"""


def cold(names) -> dict:
    """The first call of ``mm.detect`` and of ``detect_surface`` in a fresh process each
    (the marked mesh written once, so that the child only loads it)."""
    key = Key.from_passphrase(b"time-key")
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            path = Path(folder) / "marked.ply"
            trimesh.Trimesh(*embed_surface(_mesh(name), key), process=False).export(path)
            row = {}
            for f in ("mm", "surf"):
                out = subprocess.run(
                    [sys.executable, "-c", _COLD, str(path), f, key.material.hex()],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                first, total = map(float, out.stdout.split())
                row[f"{f}_first_call_s"], row[f"{f}_process_s"] = first, total
            rows[name] = row
            print(name, {k: round(v, 3) for k, v in row.items()}, flush=True)
    return rows


def alone(names, repeats: int = 6) -> dict:
    """``detect_surface`` alone, ``repeats`` calls a mesh (best and median): for an A/B of two
    versions of the package run one after the other (``PYTHONPATH``) under the same load."""
    key = Key.from_passphrase(b"time-key")
    rows = {}
    for name in names:
        marked = embed_surface(_mesh(name), key)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            detect_surface(marked, key)
            times.append(time.perf_counter() - t)
        rows[name] = {"best_s": min(times), "median_s": float(np.median(times)), "times": times}
        print(name, f"best {min(times):.3f} median {np.median(times):.3f}", flush=True)
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="spot, one round")
    parser.add_argument(
        "--meshes", nargs="*", default=["stanford-bunny.obj", "horse.ply", "igea.ply"]
    )
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--zdump", help="write the z table to this .npz")
    parser.add_argument("--compare", nargs=2, help="two z tables: print the largest |dz|")
    parser.add_argument("--out", help="timings JSON")
    parser.add_argument("--cold", action="store_true", help="also a fresh process per call")
    parser.add_argument("--alone", action="store_true", help="detect_surface alone (an A/B)")
    args = parser.parse_args(argv)
    if args.compare:
        compare(*args.compare)
        return
    names = ["spot.obj"] if args.smoke else args.meshes
    if args.zdump:
        zdump(names, args.zdump)
        return
    if args.alone:
        rows = alone(names, 2 if args.smoke else 6)
        if args.out:
            Path(args.out).write_text(json.dumps({"load": list(os.getloadavg()), "rows": rows}))
        return
    rows = timings(names, 1 if args.smoke else args.rounds)
    if args.cold:
        for name, row in cold(names).items():
            rows[name]["cold"] = row
    if args.out:
        record = {
            "machine": platform.processor() or platform.machine(),
            "load": list(os.getloadavg()),
            "rows": rows,
        }
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
