"""Issue 22, session 15: a per-vertex rho for the local carrier (``LocalUnits.local_rho``).

Configurations (``--configs``, comma-separated): ``global`` is session 14's ``crop.CROP_LOCAL``
(rho = 16 median edges of the whole mesh, factors 1, .99, 1.01, .98, 1.02); ``localK`` is the
same with ``local_rho=K`` (rho_i from the edges within K rings, ``carriers/local_adaptive.py``),
same factors; ``localK-g1`` with the one factor 1. A further ``-esS`` sets ``edge_scale`` = S
(rho_i = S times the edges' local geometric mean; 16 otherwise), e.g. ``local16-g1-es17``
(session 16).

Parts (``--parts``, comma-separated):

* ``scale``: how a crop (10/30/50 % at the six axis ends), noise 0.1 % and a similarity move
  rho: the whole mesh's median edge (its ratio after / before), and per vertex, over the
  attacked mesh's vertices farther than rho_i from its boundary (the units a crop leaves),
  the median and 99th percentile of |rho_i' / rho_i - 1| and the share within 0.5 % (each
  vertex matched to the nearest original one, as in ``repeat``).
* ``repeat``: unit repeatability per configuration (``local_carrier_study.part_repeat``: the
  share of vertices whose coordinate lies within t/4 of the nearest original vertex's, at
  the best factor and at factor 1), crops 10/30/50 % at every end, 50 % simplification,
  noise 0.1 %, similarity.
* ``time``: warm ``local.detect_local`` (the key-independent evidence and one key) on the
  mesh cropped 30 % (x low), each configuration in turn, ``--reps`` rounds (median), all in
  one process; with it the time of ``descriptor_radius`` (rho) alone.
* ``mark`` / ``null``: ``crop_mode_study``'s parts with the crop mode's local settings
  replaced by the one configuration of ``--configs`` (``crop.CROP_LOCAL``,
  ``crop_embed.CROP_LOCAL`` and ``crop.CROP_MODES["crop"]`` rebound in this process before
  anything runs; session 15's runs, made before ``CROP_MODES`` existed, used the shipped
  settings only, so were not touched by it), its other
  arguments passed through ``--study``.

Usage: ``python benchmarks/local_rho_study.py --meshes stanford-bunny.obj --parts
scale,repeat --configs global,local8-g1``; ``python benchmarks/local_rho_study.py --parts
mark --configs local8-g1 --study "--meshes dilo.off --keys 20,21 --no-default"``;
``--smoke``: the bundled spot, crops of 10 %, two configurations, and one marked key.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from local_carrier_study import ROTATION, crops, part_repeat  # noqa: E402
from local_triple_study import load  # noqa: E402

from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import crop, crop_embed  # noqa: E402
from meshmark_jax.carriers.local_units import (  # noqa: E402
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
    median_edge_length,
)

OUT = ROOT / "benchmarks" / "results" / "local_rho_study.json"
FRACTIONS = (0.1, 0.3, 0.5)
#: session 14's crop-mode local settings (``global``): one rho for the mesh, five factors
SHIPPED = dataclasses.replace(
    crop.CROP_LOCAL, local_rho=0, search_factors=(1.0, 0.99, 1.01, 0.98, 1.02)
)


def config(name: str) -> LocalUnits:
    """The settings a configuration name stands for (module docstring)."""
    if name == "global":
        return SHIPPED
    if not name.startswith("local"):
        raise SystemExit(f"unknown configuration {name!r}")
    rings, *tails = name[len("local") :].split("-")
    extra = {}
    for tail in tails:
        if tail == "g1":
            extra["search_factors"] = (1.0,)
        elif tail.startswith("es"):
            extra["edge_scale"] = float(tail[2:])
        else:
            raise SystemExit(f"unknown configuration {name!r}")
    return dataclasses.replace(SHIPPED, local_rho=int(rings), **extra)


def _attacks(fractions):
    return list(crops(fractions)) + [
        ("noise0.1", lambda m: attacks.noise(m, 0.1, seed=1)),
        (
            "similarity",
            lambda m: attacks.similarity(m, ROTATION, scale=2.7, translation=(1.0, 2.0, 3.0)),
        ),
    ]


def part_scale(name, mesh, rings_list, fractions):
    """Rows per attack: the median edge's ratio and, per ring count, the per-vertex moves."""
    from scipy.spatial import cKDTree

    base_median = median_edge_length(mesh)
    tree = cKDTree(np.asarray(mesh.vertices))
    before = {k: descriptor_radius(mesh, config(f"local{k}")) for k in rings_list}
    rows = []
    for attack, fn in _attacks(fractions):
        attacked = fn(mesh)
        v = np.asarray(attacked.vertices, np.float64)
        scale = 2.7 if attack == "similarity" else 1.0
        if attack == "similarity":
            v = ((v - np.array([1.0, 2.0, 3.0])) / 2.7) @ ROTATION
        _, idx = tree.query(v)
        rim = boundary_vertices(attacked.faces, attacked.n_vertices)
        row = {"mesh": name, "attack": attack}
        row["median_ratio"] = median_edge_length(attacked) / scale / base_median
        for k in rings_list:
            rho = descriptor_radius(attacked, config(f"local{k}")) / scale
            far = np.ones(len(v), bool)
            if rim.any():
                distance, _ = cKDTree(v[rim]).query(v)
                far = distance > rho
            move = np.abs(rho[far] / before[k][idx[far]] - 1.0)
            if not far.any():
                move = np.full(1, np.nan)
            row[f"local{k}"] = {
                "far_share": float(far.mean()),
                "median": float(np.median(move)),
                "p99": float(np.quantile(move, 0.99)),
                "within_0.5pct": float(np.mean(move < 0.005)),
            }
        print(f"  scale {attack}: {row}", flush=True)
        rows.append(row)
    return rows


def part_repeat_configs(name, mesh, names, fractions):
    rows = []
    for label in names:
        print(f"  config {label}", flush=True)
        got = part_repeat(mesh, config(label), fractions)
        rows += [dict(r, mesh=name, config=label) for r in got]
    return rows


def part_time(name, mesh, names, reps: int):
    """Seconds of a warm local detection per configuration, interleaved (module docstring)."""
    import time

    from meshmark_jax.carriers.local import detect_local

    cut = attacks.crop(mesh, 0.3, axis=0, side="low")
    times = {label: [] for label in names}
    rho_s = {label: [] for label in names}
    for label in names:  # compilation and first reads
        detect_local(cut, "time key", config(label))
    for _ in range(reps):
        for label in names:
            t0 = time.perf_counter()
            detect_local(cut, "time key", config(label))
            times[label].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            descriptor_radius(cut, config(label))
            rho_s[label].append(time.perf_counter() - t0)
    row = {
        "mesh": name,
        "vertices": cut.n_vertices,
        "times_s": times,
        "median_s": {k: float(np.median(v)) for k, v in times.items()},
        "rho_median_s": {k: float(np.median(v)) for k, v in rho_s.items()},
        "load": os.getloadavg(),
    }
    print(f"  time {row}", flush=True)
    return row


def run_crop_mode(label: str, study: str, smoke: bool) -> int:
    """``crop_mode_study.main`` with the crop mode's local settings rebound to ``label``'s."""
    import crop_mode_study

    chosen = config(label)
    crop.CROP_LOCAL = crop_embed.CROP_LOCAL = crop_mode_study_local = chosen
    crop.CROP_MODES["crop"] = chosen  # what mm.embed / mm.detect(carriers="crop") look up
    crop_mode_study.crop_local = lambda: crop_mode_study_local
    argv = shlex.split(study) + (["--smoke"] if smoke else [])
    print(f"crop mode with {label}: {chosen}", flush=True)
    code = crop_mode_study.main(argv)
    out = Path(crop_mode_study._parser().parse_args(argv).out)
    doc = json.loads(out.read_text())  # the settings the crop mode ran with, for the record
    doc["local_settings"] = dict(dataclasses.asdict(chosen), config=label)
    out.write_text(json.dumps(doc, indent=1))
    return code


def summarize(path) -> str:
    doc = json.loads(Path(path).read_text())
    lines = []
    for row in doc.get("scale", []):
        cells = [f"median x {row['median_ratio']:.3f}"]
        for key, value in row.items():
            if key.startswith("local"):
                cells.append(
                    f"{key}: median {value['median']:.4f}, p99 {value['p99']:.4f}, "
                    f"within 0.5 % {value['within_0.5pct']:.3f}"
                )
        lines.append(f"| {row['mesh'].split('.')[0]} | {row['attack']} | " + " | ".join(cells))
    rows = doc.get("repeat", [])
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        for label in dict.fromkeys(r["config"] for r in rows if r["mesh"] == mesh):
            got = [r for r in rows if (r["mesh"], r["config"]) == (mesh, label)]
            cells = []
            for cls in dict.fromkeys(r["attack"].split("-")[0] for r in got):
                share = [r["share_within_t4"] for r in got if r["attack"].split("-")[0] == cls]
                one = [r["share_g1"] for r in got if r["attack"].split("-")[0] == cls]
                low, mid = min(share), np.median(share)
                cells.append(f"{cls} {mid:.3f} (lowest {low:.3f}; g1 {np.median(one):.3f})")
            lines.append(f"| {mesh.split('.')[0]} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare(new_path, old_path, level: float = 1e-6) -> str:
    """Markdown: per mesh and attack class, the crop mode's detections at ``level`` and local
    z (median) in ``old_path`` -> ``new_path`` over the (key, attack) rows both hold, and the
    paired median of the local z's change (rows up / rows)."""
    new = [r for r in json.loads(Path(new_path).read_text())["mark"] if r["config"] == "crop"]
    old = {
        (r["mesh"], r["key"], r["attack"]): r
        for r in json.loads(Path(old_path).read_text())["mark"]
        if r["config"] == "crop"
    }
    lines = ["| mesh | attack | at 1e-6: old -> new | local z median: old -> new | paired |"]
    lines.append("|---|---|---|---|---|")
    pairs = [(old[k], r) for r in new if (k := (r["mesh"], r["key"], r["attack"])) in old]
    for mesh in dict.fromkeys(r["mesh"] for _, r in pairs):
        mine = [(a, b) for a, b in pairs if b["mesh"] == mesh]
        for cls in dict.fromkeys(b["attack"].split("-")[0] for _, b in mine):
            got = [(a, b) for a, b in mine if b["attack"].split("-")[0] == cls]
            hit_a = sum(a["p"] <= level for a, _ in got)
            hit_b = sum(b["p"] <= level for _, b in got)
            za = np.median([a["local_z"] for a, _ in got])
            zb = np.median([b["local_z"] for _, b in got])
            diff = [b["local_z"] - a["local_z"] for a, b in got]
            up = sum(d > 0 for d in diff)
            lines.append(
                f"| {mesh.split('.')[0]} | {cls} | {hit_a}/{len(got)} -> {hit_b}/{len(got)} | "
                f"{za:.2f} -> {zb:.2f} | {np.median(diff):+.2f} ({up}/{len(got)} up) |"
            )
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj", help="comma-separated meshes")
    ap.add_argument("--parts", default="scale,repeat", help="scale, repeat, time, mark, null")
    ap.add_argument("--configs", default="global,local8,local8-g1", help="configurations")
    ap.add_argument("--rings", default="2,4,8,16", help="scale: ring counts K")
    ap.add_argument("--reps", type=int, default=3, help="time: rounds")
    ap.add_argument("--study", default="", help="mark/null: crop_mode_study's arguments")
    ap.add_argument("--smoke", action="store_true", help="spot, crops of 10 %%, two configs")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the tables of these results files")
    ap.add_argument("--compare", nargs=2, help="mark: NEW OLD results files, paired")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.compare:
        print(compare(*args.compare))
        return 0
    if args.summarize:
        for path in args.summarize:
            print(summarize(path))
        return 0
    fractions = FRACTIONS
    if args.smoke:
        args.meshes, args.configs, args.rings = "spot.obj", "global,local8-g1", "8"
        args.parts, args.reps, fractions = "scale,repeat,time,mark", 1, (0.1,)
    parts = args.parts.split(",")
    names = args.configs.split(",")
    result = {"args": vars(args), "scale": [], "repeat": [], "time": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    own = [p for p in parts if p in ("scale", "repeat", "time")]
    for name in args.meshes.split(",") if own else []:
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        if "scale" in parts:
            rings = [int(k) for k in args.rings.split(",")]
            result["scale"] += part_scale(name, mesh, rings, fractions)
        if "repeat" in parts:
            result["repeat"] += part_repeat_configs(name, mesh, names, fractions)
        if "time" in parts:
            result["time"].append(part_time(name, mesh, names, args.reps))
        out.write_text(json.dumps(result, indent=1))
    if "mark" in parts or "null" in parts:
        study = args.study
        if args.smoke:
            marked = out.with_name(out.stem + "-mark.json")
            study = f"--out {shlex.quote(str(marked))}"
        return run_crop_mode(names[-1], study, args.smoke)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
