"""The default of 0.4.0 measured through the public calls (issue 20, session 10).

``mm.embed`` is now ``carriers.default.embed`` (the interval mark and the surface mark where
the surface mark takes) and ``mm.detect`` tests both carriers. Three parts, each writing
``benchmarks/results/default_switch-PART.json``:

* ``same``: for each mesh and key, ``mm.embed(mesh, key)`` against session 9's
  ``embed_pair(mesh, key)`` (the pair study's mark, benchmarks/RESULTS-resampling.md) and
  against the interval mark alone (``carriers="intervals"``, 0.3's default): bit-identical or
  not, the marks carried, the MRMS, and ``mm.detect``'s z and carrier unattacked and after
  isotropic re-meshing at the mean edge length, beside the interval carrier's own z.
* ``timing``: warm, in one process, alternating, median of ``--repeats``: ``mm.detect``
  (both carriers) and ``mm.detect(carriers="intervals")`` with a ``Key`` object, on the
  marked mesh and on the unmarked one (a null mesh is what a scan mostly sees), and
  ``mm.detect_many`` for 100 keys both ways.
* ``cli``: fresh processes, ``meshmark detect FILE --key-file K`` with ``--carriers auto``
  and ``--carriers intervals``, alternating (the end-to-end call a user makes), with the JAX
  cache off and with a warm cache (the command line's default).

Run: ``nice -n 19 python benchmarks/default_switch.py --part same --keys 2`` (and
``--part timing``, ``--part cli``); ``--smoke``: the bundled spot, one key, one repeat.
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
from meshmark_jax.carriers.pair_embed import embed_pair
from meshmark_jax.core.keys import Key
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parent
SHARED = ROOT.parent.parent / "shared" / "meshes"
OUT = ROOT / "results"


def load(name: str) -> mm.Mesh:
    return mm.load_mesh(mm.bundled_mesh_path() if name == "spot" else SHARED / name)


def same(mesh: mm.Mesh, key: Key, remesh: bool) -> dict:
    """The ``same`` row of one mesh and key (module docstring)."""
    t0 = time.perf_counter()
    marked = mm.embed(mesh, key, check=False)
    seconds = time.perf_counter() - t0
    pair = embed_pair(mesh, key, check=False)
    alone = mm.embed(mesh, key, carriers="intervals", check=False)
    det = mm.detect(marked, key)
    row = {
        "embed_s": seconds,
        "same_as_embed_pair": bool(np.array_equal(marked.vertices, pair.vertices)),
        "same_as_intervals": bool(np.array_equal(marked.vertices, alone.vertices)),
        "mrms_pct": float(distortion_report(mesh, marked)["mrms_pct"]),
        "z": det.z,
        "carrier": det.carrier,
        "surface_z": det.surface_z,
        "z_intervals_only": mm.detect(marked, key, carriers="intervals").z,
    }
    if remesh:
        from meshmark_jax.attacks import remesh_isotropic

        moved = remesh_isotropic(marked, 1.0)
        hit = mm.detect(moved, key)
        row.update(
            remesh_z=hit.z,
            remesh_detected=hit.watermarked,
            remesh_carrier=hit.carrier,
            remesh_z_intervals_only=mm.detect(moved, key, carriers="intervals").z,
        )
    return row


def alternate(calls: dict, repeats: int) -> dict:
    """Median seconds of each call, the calls alternated (one warm-up round first)."""
    for fn in calls.values():
        fn()
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def timing(mesh: mm.Mesh, key: Key, repeats: int, n_keys: int) -> dict:
    marked = mm.embed(mesh, key, check=False)
    keys = [Key.from_secret(i) for i in range(n_keys)]
    calls = {
        "marked_both": lambda: mm.detect(marked, key),
        "marked_intervals": lambda: mm.detect(marked, key, carriers="intervals"),
        "unmarked_both": lambda: mm.detect(mesh, key),
        "unmarked_intervals": lambda: mm.detect(mesh, key, carriers="intervals"),
        "many_both": lambda: mm.detect_many(marked, keys),
        "many_intervals": lambda: mm.detect_many(marked, keys, carriers="intervals"),
    }
    out = alternate(calls, repeats)
    for case in ("marked", "unmarked", "many"):
        out[f"{case}_ratio"] = out[f"{case}_both"] / out[f"{case}_intervals"]
    return out


def cli(name: str, repeats: int) -> dict:
    """Fresh ``meshmark detect`` processes on a marked copy, both ways, alternating: with the
    JAX cache off (everything compiled in each process) and with a warm cache (the command
    line's default: a first call of each fills it)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        key_file, marked = Path(tmp) / "k.key", Path(tmp) / f"marked{Path(name).suffix or '.obj'}"
        key = Key.from_secret(b"default-switch cli".ljust(32, b"\0"))
        key.save(key_file)
        mm.save_mesh(mm.embed(load(name), key, check=False), marked)
        base = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(marked)]
        base += ["--key-file", str(key_file), "--no-record"]
        for cache in ("off", str(Path(tmp) / "cache")):
            env = {**os.environ, "MESHMARK_JAX_CACHE": cache}
            times = {"auto": [], "intervals": []}
            for rep in range(repeats + (cache != "off")):
                for how in times:
                    t0 = time.perf_counter()
                    cmd = [*base, "--carriers", how]
                    subprocess.run(cmd, check=True, env=env, capture_output=True)
                    if cache == "off" or rep > 0:  # the warm cache's first round fills it
                        times[how].append(time.perf_counter() - t0)
            tag = "cold" if cache == "off" else "warm_cache"
            out.update({f"{tag}_{k}_s": statistics.median(v) for k, v in times.items()})
            out[f"{tag}_ratio"] = out[f"{tag}_auto_s"] / out[f"{tag}_intervals_s"]
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("same", "timing", "cli"), default="same")
    ap.add_argument("--meshes", nargs="+", default=["stanford-bunny.obj", "horse.ply"])
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--many", type=int, default=100, help="keys of the many-key timing")
    ap.add_argument("--smoke", action="store_true", help="the bundled spot, one key, one repeat")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if args.smoke:
        args.meshes, args.keys, args.repeats, args.many = ["spot"], 1, 1, 3
    out = args.out or OUT / f"default_switch-{args.part}{'-smoke' if args.smoke else ''}.json"
    doc = {"part": args.part, "load": os.getloadavg()[0], "rows": []}
    for name in args.meshes:
        mesh = load(name)
        if args.part == "cli":
            rows = [dict(mesh=name, **cli(name, args.repeats))]
        else:
            rows = []
            for k in range(args.keys):
                key = Key.from_secret(50_000 + k)
                row = (
                    same(mesh, key, remesh=not args.smoke)
                    if args.part == "same"
                    else timing(mesh, key, args.repeats, args.many)
                )
                rows.append(dict(mesh=name, key=50_000 + k, **row))
        for row in rows:
            print(json.dumps(row), flush=True)
        doc["rows"] += rows
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=2) + "\n")
    doc["load_end"] = os.getloadavg()[0]
    out.write_text(json.dumps(doc, indent=2) + "\n")
    return doc


if __name__ == "__main__":
    main()
