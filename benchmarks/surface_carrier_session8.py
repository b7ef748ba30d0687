"""The surface carrier (meshmark_jax.carriers, experimental), session 8 of issue 20.

Session 8 replaced the detector's 250,000 random surface points by a deterministic quadrature
(``carriers.surface_quadrature``; ``SurfaceCells()`` now, ``SurfaceCells.monte_carlo()`` the
session-7 detector). Parts:

* ``tpr``: for each mesh, ``--keys`` true keys (integers 30000..), each embedded by
  ``embed_surface`` (unchanged) and attacked by session 7's attack set; each attacked mesh is
  read by both detectors (paired: the same copies), and its wrong-key z under the new one for
  ``--wrong`` integer keys 10_000_000.. (one ``analyse_surface``, one product). The unmarked
  mesh and its re-mesh 1x, re-scan and SDF copies are scored with the wrong keys too.
* ``timing``: warm, in one process, alternating: the new ``detect_surface``, the session-7
  one and ``mm.detection.detect`` on the same marked mesh with the same derived ``Key``
  (median of ``--repeats`` rounds after a first call); then cold, end to end: a fresh Python
  process per detector that loads the file and detects once (the wall time of the process).
* ``small``: item 2, the small meshes: z of the marked mesh at several amplitudes and cell
  widths (``--amplitude``, ``--cell-deg``), read by both detectors, with the MRMS.
* ``both``: item 3, both carriers (``mm.embed`` then ``embed_surface``, one key) at lowered
  amplitudes: MRMS and ``detect_either`` after the attacks.

Run: ``nice -n 19 python benchmarks/surface_carrier_session8.py tpr --meshes bunny --keys 3``;
writes ``benchmarks/results/surface_carrier_session8-<part>-<tag>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from meshmark_jax import attacks as A
from meshmark_jax.carriers import (
    SurfaceCells,
    analyse_surface,
    detect_surface,
    embed_surface,
    score_surface,
)
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.carriers.surface_cells import surface_labels_many
from meshmark_jax.core.keys import Key
from meshmark_jax.detection.detect import detect
from meshmark_jax.metrics.report import distortion_report

sys.path.insert(0, str(Path(__file__).resolve().parent))
from surface_carrier_session7 import OWNER, attack_set, null_counts  # noqa: E402
from surface_carrier_session7 import load as load_shared  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
NEW = SurfaceCells()
OLD = SurfaceCells.monte_carlo()
UNMARKED_ATTACKS = ("none", "remesh-1x", "rescan-2N-d9", "sdf-256")


def load(name: str) -> mm.Mesh:
    """Session 7's meshes, and ``spot-raw``: the bundled spot as shipped (2.9k vertices)."""
    if name == "spot-raw":
        return mm.load_mesh(mm.bundled_mesh_path())
    return load_shared(name)


def score_pair(mesh, true_labels, wrong_labels) -> dict:
    """The new detector's z, p and wrong-key counts; the old detector's z; seconds of each."""
    t0 = time.perf_counter()
    found = analyse_surface(mesh, NEW)
    new_s = time.perf_counter() - t0
    hit = score_surface(found, true_labels[None, :])
    t0 = time.perf_counter()
    old = analyse_surface(mesh, OLD)
    old_s = time.perf_counter() - t0
    old_hit = score_surface(old, true_labels[None, :])
    return {
        "z": float(hit.z[0]),
        "p": float(hit.p_value[0]),
        "z_monte_carlo": float(old_hit.z[0]),
        "n_vertices": int(mesh.n_vertices),
        "seconds": new_s,
        "seconds_monte_carlo": old_s,
        "null": null_counts(found, wrong_labels),
    }


def part_tpr(args) -> dict:
    doc = {"part": "tpr", "settings": vars(NEW), "args": vars(args), "rows": []}
    wrong = surface_labels_many([10_000_000 + i for i in range(args.wrong)], NEW)
    some_true = surface_labels_many([30_000], NEW)[0]
    for name in args.meshes:
        mesh = load(name)
        row = {"mesh": name, "n_vertices": mesh.n_vertices, "unmarked": {}, "keys": []}
        doc["rows"].append(row)
        for attack, run in attack_set(0, args.smoke):
            if attack in UNMARKED_ATTACKS:
                row["unmarked"][attack] = score_pair(run(mesh), some_true, wrong)
                print(name, "unmarked", attack, row["unmarked"][attack]["null"], flush=True)
        for k in range(args.keys):
            key = 30_000 + k
            labels = surface_labels_many([key], NEW)[0]
            marked = embed_surface(mesh, key, NEW)
            entry = {"key": key, "mrms_pct": distortion_report(mesh, marked)["mrms_pct"]}
            entry["attacks"] = {}
            for attack, run in attack_set(key, args.smoke):
                entry["attacks"][attack] = score_pair(run(marked), labels, wrong)
            row["keys"].append(entry)
            print(
                name,
                key,
                {
                    a: (round(v["z"], 2), round(v["z_monte_carlo"], 2))
                    for a, v in entry["attacks"].items()
                },
                flush=True,
            )
            write(args, doc)
        write(args, doc)
    return doc


def timed_rounds(functions: dict, repeats: int) -> dict:
    """A first call of each, then ``repeats`` rounds alternating them: medians, and the
    median per-round ratio of each to the last (``mm.detect``)."""
    first = {}
    for name, fn in functions.items():
        t0 = time.perf_counter()
        fn()
        first[name] = time.perf_counter() - t0
    rounds = []
    for _ in range(repeats):
        times = {}
        for name, fn in functions.items():
            t0 = time.perf_counter()
            fn()
            times[name] = time.perf_counter() - t0
        rounds.append(times)
    base = list(functions)[-1]
    out = {"first": first}
    for name in functions:
        out[name] = statistics.median(r[name] for r in rounds)
        out[f"ratio_{name}"] = statistics.median(r[name] / r[base] for r in rounds)
    return out


COLD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.carriers import SurfaceCells, detect_surface
from meshmark_jax.detection.detect import detect
mesh = mm.load_mesh(sys.argv[1])
which = sys.argv[2]
if which == "detect":
    detect(mesh, "issue-20 owner")
else:
    s = SurfaceCells() if which == "quadrature" else SurfaceCells.monte_carlo()
    detect_surface(mesh, "issue-20 owner", s)
print(time.perf_counter() - t0)
"""


def cold_seconds(path: Path, which: str) -> float:
    """Wall time of a fresh process that imports, loads ``path`` and detects once."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", COLD, str(path), which], check=True, capture_output=True)
    return time.perf_counter() - t0


def part_timing(args) -> dict:
    doc = {"part": "timing", "settings": vars(NEW), "args": vars(args), "rows": []}
    key = Key.from_secret(OWNER)
    tmp = Path(tempfile.mkdtemp(prefix="session8-timing-"))
    for name in args.meshes:
        marked = embed_surface(load(name), key, NEW)
        warm = timed_rounds(
            {
                "quadrature": lambda m=marked: detect_surface(m, key, NEW),
                "monte_carlo": lambda m=marked: detect_surface(m, key, OLD),
                "detect": lambda m=marked: detect(m, key),
            },
            args.repeats,
        )
        path = tmp / f"{name}-marked.ply"
        mm.save_mesh(marked, path)
        cold = {w: [] for w in ("quadrature", "monte_carlo", "detect")}
        for _ in range(args.cold):
            for which in cold:
                cold[which].append(cold_seconds(path, which))
        path.unlink()
        row = {
            "mesh": name,
            "n_vertices": marked.n_vertices,
            "warm": warm,
            "cold_median": {w: statistics.median(t) for w, t in cold.items()},
            "cold": cold,
            "load_avg_1min": os.getloadavg()[0],
        }
        print(row, flush=True)
        doc["rows"].append(row)
        write(args, doc)
    tmp.rmdir()
    return doc


def part_small(args) -> dict:
    doc = {"part": "small", "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        for cell in args.cell_deg:
            for amplitude in args.amplitude:
                settings = SurfaceCells(cell_deg=cell, amplitude=amplitude)
                old = dataclasses.replace(OLD, cell_deg=cell, amplitude=amplitude)
                zs, zs_old = [], []
                for key in range(30_000, 30_000 + args.keys):
                    marked = embed_surface(mesh, key, settings)
                    zs.append(float(detect_surface(marked, key, settings).z))
                    zs_old.append(float(detect_surface(marked, key, old).z))
                row = {
                    "mesh": name,
                    "n_vertices": mesh.n_vertices,
                    "cell_deg": cell,
                    "amplitude": amplitude,
                    "mrms_pct": distortion_report(mesh, marked)["mrms_pct"],
                    "z": zs,
                    "z_monte_carlo": zs_old,
                }
                print(row, flush=True)
                doc["rows"].append(row)
                write(args, doc)
    return doc


def part_both(args) -> dict:
    """Both carriers at lowered strengths: the interval mark by ``mm.embed`` with
    ``Params(reach=...)`` (only tail vertices within ``reach`` thresholds move: less
    distortion) and the surface mark at ``--amplitude``; MRMS of the pair and
    ``detect_either`` (w = 1/2) after ``--attacks``."""
    doc = {"part": "both", "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        for reach in args.reach:
            params = mm.Params(reach=reach)
            rule = mm.embed(mesh, OWNER, params)
            for amplitude in args.amplitude:
                settings = SurfaceCells(amplitude=amplitude)
                both = embed_surface(rule, OWNER, settings)
                row = {
                    "mesh": name,
                    "reach": reach,
                    "amplitude": amplitude,
                    "mrms_pct_rule": distortion_report(mesh, rule)["mrms_pct"],
                    "mrms_pct_both": distortion_report(mesh, both)["mrms_pct"],
                    "attacks": {},
                }
                crop = ("crop-30", lambda m: A.crop(m, 0.3, seed=0))
                for attack, run in [*attack_set(0, args.smoke), crop]:
                    if attack not in args.attacks:
                        continue
                    hit = detect_either(run(both), OWNER, params, settings)
                    row["attacks"][attack] = {
                        "p": hit.p_value,
                        "carrier": hit.carrier,
                        "z_intervals": float(hit.intervals.z),
                        "z_surface": float(hit.surface.z),
                    }
                print({k: v for k, v in row.items() if k != "attacks"}, flush=True)
                for attack, hit in row["attacks"].items():
                    print("   ", attack, hit, flush=True)
                doc["rows"].append(row)
                write(args, doc)
    return doc


def write(args, doc) -> None:
    path = (
        Path(args.out)
        if args.out
        else RESULTS / f"surface_carrier_session8-{args.part}-{args.tag}.json"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")


def _plain(value):
    return value.tolist() if isinstance(value, np.ndarray | np.generic) else str(value)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "part", nargs="?", default="tpr", choices=["tpr", "timing", "small", "both"]
    )
    parser.add_argument("--meshes", nargs="+", default=["bunny"])
    parser.add_argument("--keys", type=int, default=3)
    parser.add_argument("--wrong", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cold", type=int, default=3)
    parser.add_argument("--cell-deg", type=float, nargs="+", default=[10.0])
    parser.add_argument("--amplitude", type=float, nargs="+", default=[2.2e-4])
    parser.add_argument("--attacks", nargs="+", default=["none", "remesh-1x", "noise-0.3"])
    parser.add_argument("--reach", type=float, nargs="+", default=[float("inf")])
    parser.add_argument("--tag", default="run")
    parser.add_argument("--out", default=None)
    parser.add_argument("--smoke", action="store_true", help="spot, 1 key, 3 attacks, 200 wrong")
    args = parser.parse_args(argv)
    if args.smoke:
        args.meshes, args.keys, args.wrong, args.repeats, args.cold = ["spot"], 1, 200, 1, 1
    {"tpr": part_tpr, "timing": part_timing, "small": part_small, "both": part_both}[args.part](
        args
    )


if __name__ == "__main__":
    main()
