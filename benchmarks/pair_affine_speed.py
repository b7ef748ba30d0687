"""Issue 21, session 13: the whitened pair's detection time against the interval detector.

``carriers/pair_affine.py``'s ``detect_pair_affine`` (intervals + the whitened surface part,
the parts by the suspect's whitened gap) against ``mm.detect(..., carriers="intervals")``
(the detector the issue's "within 2x of today's" is measured against, issue 20) and
``mm.detect`` (the 0.4.0 pair: intervals + the plain surface part), on a mesh marked by
``choose_pair_affine`` and on the unmarked mesh. Parts (``--part``), each writing
``benchmarks/results/pair_affine_speed-PART[-LABEL].json``:

- ``warm``: in one process, the calls alternated round by round (one warm-up round first),
  median of ``--repeats``; a ``Key`` object, so no passphrase stretching is timed.
- ``many``: ``detect_pair_affine_many`` against ``mm.detect_many(..., carriers=
  "intervals")`` and ``mm.detect_many`` for ``--many`` keys, same harness.
- ``cold``: fresh processes (JAX's persistent cache off), each timing the first call of one
  detector on the marked mesh (its compilations included) and the whole process; the
  detectors alternated process by process, median of ``--repeats``.
- ``gaps``: the whitened gap of every shared mesh, unmarked and under four attacks, and
  which parts ``detect_pair_affine`` tests (three where 0.07 <= gap < 0.14).

``--label``: a tag for the output (the same script run on another checkout with
``PYTHONPATH`` pointed at it gives the before / after in one harness). ``--smoke``: the
bundled spot, two repeats, three keys (seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax.carriers.pair_affine import (
    GAP_AFFINE_ONLY,
    GAP_PLAIN_ONLY,
    detect_pair_affine,
    detect_pair_affine_many,
)
from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine
from meshmark_jax.core.keys import Key

ROOT = Path(__file__).resolve().parent
SHARED = ROOT.parent.parent / "shared" / "meshes"
OUT = ROOT / "results"
KEY = 7_013


def load(name: str) -> mm.Mesh:
    if name == "spot":
        return mm.load_mesh(mm.bundled_mesh_path())
    if name == "spot-subdivided":
        import trimesh

        spot = mm.load_mesh(SHARED / "spot.obj")
        return mm.make_mesh(*trimesh.remesh.subdivide(spot.vertices, spot.faces))
    return mm.load_mesh(SHARED / name)


def alternate(calls: dict, repeats: int) -> dict:
    """Median seconds of each call, alternated round by round (a warm-up round first)."""
    for fn in calls.values():
        fn()
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def _ratios(med: dict, base: str) -> dict:
    return {f"{k}_over_{base}": v / med[base] for k, v in med.items() if k != base}


def part_warm(name: str, repeats: int) -> list:
    mesh, key = load(name), Key.from_secret(KEY)
    marked = choose_pair_affine(mesh, key).mesh
    rows = []
    for suspect, s in (("marked", marked), ("unmarked", mesh)):
        calls = {
            "intervals": lambda s=s: mm.detect(s, key, carriers="intervals"),
            "mm_detect": lambda s=s: mm.detect(s, key),
            "pair_affine": lambda s=s: detect_pair_affine(s, key),
        }
        med = alternate(calls, repeats)
        det = detect_pair_affine(s, key)
        rows.append(
            dict(
                mesh=name,
                suspect=suspect,
                n_vertices=s.n_vertices,
                parts=det.carriers_tested,
                z=det.z,
                median_s=med,
                **_ratios(med, "intervals"),
            )
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def part_many(name: str, repeats: int, n_keys: int) -> list:
    mesh, key = load(name), Key.from_secret(KEY)
    marked = choose_pair_affine(mesh, key).mesh
    keys = [Key.from_secret(KEY + i) for i in range(n_keys)]
    calls = {
        "intervals": lambda: mm.detect_many(marked, keys, carriers="intervals"),
        "mm_detect_many": lambda: mm.detect_many(marked, keys),
        "pair_affine_many": lambda: detect_pair_affine_many(marked, keys),
    }
    med = alternate(calls, repeats)
    row = dict(mesh=name, keys=n_keys, median_s=med, **_ratios(med, "intervals"))
    print(json.dumps(row), flush=True)
    return [row]


_CHILD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.core.keys import Key
from meshmark_jax.carriers.pair_affine import detect_pair_affine
mesh = mm.load_mesh(sys.argv[1]); key = Key.from_secret(int(sys.argv[3]))
t1 = time.perf_counter()
if sys.argv[2] == "intervals":
    mm.detect(mesh, key, carriers="intervals")
elif sys.argv[2] == "mm_detect":
    mm.detect(mesh, key)
else:
    detect_pair_affine(mesh, key)
t2 = time.perf_counter()
print(t2 - t1, t2 - t0)
"""


def part_cold(name: str, repeats: int) -> list:
    mesh, key = load(name), Key.from_secret(KEY)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "marked.ply"
        mm.save_mesh(choose_pair_affine(mesh, key).mesh, path)
        return _cold(name, path, repeats)


def _cold(name: str, path: Path, repeats: int) -> list:
    env = {**os.environ, "MESHMARK_JAX_CACHE": "off", "JAX_ENABLE_COMPILATION_CACHE": "false"}
    first = {k: [] for k in ("intervals", "mm_detect", "pair_affine")}
    process = {k: [] for k in first}
    for _ in range(repeats):
        for how in first:
            cmd = [sys.executable, "-c", _CHILD, str(path), how, str(KEY)]
            out = subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
            call_s, total_s = (float(x) for x in out.stdout.split())
            first[how].append(call_s)
            process[how].append(total_s)
    med = {k: statistics.median(v) for k, v in first.items()}
    row = dict(
        mesh=name,
        first_call_s=med,
        process_s={k: statistics.median(v) for k, v in process.items()},
        **_ratios(med, "intervals"),
    )
    print(json.dumps(row), flush=True)
    return [row]


GAP_MESHES = [
    "bob.obj",
    "cow.obj",
    "dilo.off",
    "fandisk.obj",
    "fish.off",
    "foot_vhacd.off",
    "horse.ply",
    "igea.ply",
    "rocker-arm.obj",
    "spot.obj",
    "spot-subdivided",
    "stanford-bunny.obj",
]


def _gap(mesh) -> float:
    from meshmark_jax.carriers.affine_evidence import whitened_surface

    white = whitened_surface(mesh)
    return 0.0 if white is None else white.gap


def part_gaps(names: list, smoke: bool) -> list:
    from meshmark_jax import attacks

    rows = []
    for name in names:
        mesh = load(name)
        rng = np.random.default_rng(13)
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        c = mesh.vertices.mean(axis=0)
        stretch = np.eye(3) + 0.10 * np.outer(axis, axis)
        copies = {"unattacked": mesh}
        if not smoke:
            copies.update(
                {
                    "noise 0.1 %": attacks.noise(mesh, 0.1, seed=1),
                    "simplify 50 %": attacks.simplify(mesh, 0.5),
                    "scale 1.10": mm.Mesh((mesh.vertices - c) @ stretch.T + c, mesh.faces),
                    "remesh 1x": attacks.remesh_isotropic(mesh, 1.0),
                }
            )
        for attack, m in copies.items():
            gap = _gap(m)
            parts = 3 if GAP_PLAIN_ONLY <= gap < GAP_AFFINE_ONLY else 2
            rows.append(dict(mesh=name, attack=attack, gap=gap, parts=parts))
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("warm", "many", "cold", "gaps"), default="warm")
    ap.add_argument("--meshes", nargs="+", default=["stanford-bunny.obj", "horse.ply", "igea.ply"])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--many", type=int, default=100, help="keys of the many-key part")
    ap.add_argument("--label", default="", help="a tag for the output file")
    ap.add_argument("--smoke", action="store_true", help="the bundled spot, tiny settings")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if args.smoke:
        args.meshes, args.repeats, args.many = ["spot"], 2, 3
    tag = f"-{args.label}" if args.label else ""
    out = (
        args.out or OUT / f"pair_affine_speed-{args.part}{tag}{'-smoke' if args.smoke else ''}.json"
    )
    doc = {"part": args.part, "label": args.label, "load": os.getloadavg()[0], "rows": []}
    if args.part == "gaps":
        doc["rows"] = part_gaps(args.meshes if args.smoke else GAP_MESHES, args.smoke)
    for name in args.meshes if args.part != "gaps" else []:
        if args.part == "warm":
            doc["rows"] += part_warm(name, args.repeats)
        elif args.part == "many":
            doc["rows"] += part_many(name, args.repeats, args.many)
        else:
            doc["rows"] += part_cold(name, args.repeats)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=2) + "\n")
    doc["load_end"] = os.getloadavg()[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    return doc


if __name__ == "__main__":
    main()
