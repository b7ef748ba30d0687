"""The surface carrier (meshmark_jax.carriers, experimental), session 7 of issue 20.

Parts:

* ``tpr``: for each mesh, ``--keys`` true keys (integers 30000..), each embedded by
  ``embed_surface`` at the given ``SurfaceCells`` and attacked by the set ``ATTACKS`` (none,
  isotropic re-mesh 1x and 2x, re-scan 2N depth 9, SDF 256^3, 50 % quadric, noise 0.3 %,
  10 smoothing steps, 8-bit quantisation; random attacks seeded by the key); per attacked
  mesh the true key's z and the wrong-key z of ``--wrong`` integer keys 10_000_000.. (one
  ``analyse_surface`` and one product, ``score_surface``): counts of p <= 1e-2, 1e-3, 1e-4,
  1e-6. The unmarked mesh and its re-mesh 1x, re-scan and SDF copies are scored too.
* ``remark``: the owner marks with ``embed_surface`` (key ``OWNER``), the pirate marks the
  result again 1, 2, 3 times, either by the default ``mm.embed`` or by ``embed_surface``
  (pirate keys ``pirate 1..3``); owner z after each, the pirate's own z, MRMS.
* ``both``: the mesh marked by both carriers (``mm.embed`` then ``embed_surface``, key
  ``OWNER``), read by ``detect_either`` (weighted Bonferroni, w = 1/2) after the attacks.
* ``mirror``: a reflected copy read with two frames and with ``SurfaceCells(mirrors=True)``.
* ``samples``: z and seconds of ``detect_surface`` at fewer surface samples.
* ``timing``: ``detect_surface`` beside ``mm.detect`` on the same marked mesh, same process
  (median of ``--repeats`` after a first call).

Run: ``nice -n 10 python benchmarks/surface_carrier_session7.py tpr --meshes bunny --keys 10``;
writes ``benchmarks/results/surface_carrier_session7-<part>-<tag>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import trimesh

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
from meshmark_jax.core.score import z_threshold
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
RESULTS = ROOT / "benchmarks" / "results"
MESHES = {
    "bunny": "stanford-bunny.obj",
    "horse": "horse.ply",
    "igea": "igea.ply",
    "dilo": "dilo.off",
    "bob": "bob.obj",
    "fish": "fish.off",
}
OWNER = "issue-20 owner"
#: alpha 1e-6 over the two frames the detector tests
Z_DECIDE = z_threshold(0.5e-6)
ALPHAS = (1e-2, 1e-3, 1e-4, 1e-6)
SMOKE_ATTACKS = ("none", "remesh-1x", "noise-0.3", "crop-30")
BOTH_ATTACKS = (
    "none",
    "remesh-1x",
    "remesh-2x",
    "rescan-2N-d9",
    "sdf-256",
    "simplify-50",
    "noise-0.3",
    "crop-30",
)


def attack_set(seed: int, smoke: bool = False):
    """``(name, attack)`` pairs; ``seed`` seeds the random ones."""
    rows = [
        ("none", lambda m: m),
        ("remesh-1x", lambda m: A.remesh_isotropic(m, 1.0)),
        ("remesh-2x", lambda m: A.remesh_isotropic(m, 2.0)),
        ("rescan-2N-d9", lambda m: A.rescan(m, n_samples=2 * m.n_vertices, depth=9, seed=seed)),
        ("sdf-256", lambda m: A.sdf_extract(m, 256)),
        ("simplify-50", lambda m: A.simplify(m, 0.5)),
        ("noise-0.3", lambda m: A.noise(m, 0.3, seed=seed)),
        ("smooth-10", lambda m: A.smooth(m, 10)),
        ("quantize-8", lambda m: A.quantize(m, 8)),
    ]
    return [r for r in rows if r[0] in SMOKE_ATTACKS] if smoke else rows


def load(name: str) -> mm.Mesh:
    if name == "spot":  # the bundled mesh, midpoint-subdivided once (11.7k vertices)
        mesh = mm.load_mesh(mm.bundled_mesh_path())
        v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        return mm.make_mesh(v, f)
    return mm.load_mesh(SHARED / MESHES[name])


def null_counts(found, wrong_labels: np.ndarray) -> dict:
    """Wrong-key figures of one analysed mesh."""
    hit = score_surface(found, wrong_labels)
    out = {
        "n": int(len(hit.z)),
        "max_z": float(hit.z.max()),
        "mean_z": float(hit.z.mean()),
        "sd_z": float(hit.z.std()),
    }
    for alpha in ALPHAS:
        out[f"p<={alpha:g}"] = int((hit.p_value <= alpha).sum())
    return out


def score_one(mesh, labels_true, wrong_labels, settings) -> dict:
    found = analyse_surface(mesh, settings)
    hit = score_surface(found, labels_true[None, :])
    return {
        "z": float(hit.z[0]),
        "p": float(hit.p_value[0]),
        "n_cells": int(hit.n_cells[0]),
        "n_vertices": int(mesh.n_vertices),
        "null": null_counts(found, wrong_labels),
    }


def tpr_mesh(name: str, args, settings: SurfaceCells) -> dict:
    mesh = load(name)
    wrong = surface_labels_many([10_000_000 + i for i in range(args.wrong)], settings)
    row = {"mesh": name, "n_vertices": mesh.n_vertices, "unmarked": {}, "keys": []}
    some_true = surface_labels_many([30_000], settings)[0]
    for attack, run in attack_set(0, args.smoke):
        if attack in ("none", "remesh-1x", "rescan-2N-d9", "sdf-256"):
            row["unmarked"][attack] = score_one(run(mesh), some_true, wrong, settings)
            print(name, "unmarked", attack, row["unmarked"][attack]["null"], flush=True)
    for k in range(args.keys):
        key = 30_000 + k
        labels = surface_labels_many([key], settings)[0]
        marked = embed_surface(mesh, key, settings)
        dist = distortion_report(mesh, marked)
        entry = {
            "key": key,
            "mrms_pct": dist["mrms_pct"],
            "hausdorff_pct": dist["hausdorff_pct"],
            "attacks": {},
        }
        for attack, run in attack_set(key, args.smoke):
            t0 = time.perf_counter()
            attacked = run(marked)
            seconds = time.perf_counter() - t0
            entry["attacks"][attack] = score_one(attacked, labels, wrong, settings)
            entry["attacks"][attack]["attack_s"] = seconds
        row["keys"].append(entry)
        print(
            name,
            key,
            f"MRMS {entry['mrms_pct']:.4f}",
            {a: round(v["z"], 1) for a, v in entry["attacks"].items()},
            flush=True,
        )
        yield row


def summarise_tpr(row: dict) -> dict:
    out = {}
    for attack in row["keys"][0]["attacks"]:
        z = np.array([e["attacks"][attack]["z"] for e in row["keys"]])
        p = np.array([e["attacks"][attack]["p"] for e in row["keys"]])
        nulls = [e["attacks"][attack]["null"] for e in row["keys"]]
        out[attack] = {
            "n_keys": len(z),
            "mean_z": float(z.mean()),
            "min_z": float(z.min()),
            "sd_z": float(z.std()),
            "tpr_1e-6": float(np.mean(p <= 1e-6)),
            "null_trials": sum(n["n"] for n in nulls),
            "null_max_z": max(n["max_z"] for n in nulls),
            **{f"null_p<={a:g}": sum(n[f"p<={a:g}"] for n in nulls) for a in ALPHAS},
        }
    mrms = [e["mrms_pct"] for e in row["keys"]]
    out["mrms_pct"] = {"mean": float(np.mean(mrms)), "max": float(np.max(mrms))}
    return out


def part_tpr(args, settings) -> dict:
    doc = {"part": "tpr", "settings": vars(settings), "args": vars(args), "rows": []}
    for name in args.meshes:
        for row in tpr_mesh(name, args, settings):
            row["summary"] = summarise_tpr(row)
            doc["rows"] = [r for r in doc["rows"] if r["mesh"] != name] + [row]
            write(args, doc)
    return doc


def remark_chain(marked, settings, how: str, rounds: int, owner_labels) -> list[dict]:
    """Re-mark ``rounds`` times with pirate keys by ``how``; owner and pirate z each time."""
    rows, mesh = [], marked
    for i in range(1, rounds + 1):
        pirate = f"pirate {i}"
        t0 = time.perf_counter()
        if how == "default":
            mesh = mm.embed(mesh, pirate, check=False)
            pirate_z = float(mm.detect(mesh, pirate).z)
        else:
            mesh = embed_surface(mesh, pirate, settings)
            pirate_z = float(detect_surface(mesh, pirate, settings).z)
        seconds = time.perf_counter() - t0
        owner = score_surface(analyse_surface(mesh, settings), owner_labels[None, :])
        rows.append(
            {
                "round": i,
                "owner_z": float(owner.z[0]),
                "owner_p": float(owner.p_value[0]),
                "pirate_z": pirate_z,
                "seconds": seconds,
            }
        )
        print("   ", how, i, f"owner z {owner.z[0]:.2f}", f"pirate z {pirate_z:.2f}", flush=True)
    return rows


def part_remark(args, settings) -> dict:
    variants = [
        dataclasses.replace(settings, cell_deg=c, amplitude=a)  # keeps --monte-carlo
        for c in args.cell_deg
        for a in args.amplitude
    ]
    doc = {"part": "remark", "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        for variant in variants:
            owner_labels = surface_labels_many([OWNER], variant)[0]
            marked = embed_surface(mesh, OWNER, variant)
            row = {
                "mesh": name,
                "settings": vars(variant),
                "mrms_pct": distortion_report(mesh, marked)["mrms_pct"],
                "owner_z": float(detect_surface(marked, OWNER, variant).z),
            }
            print(name, vars(variant), f"MRMS {row['mrms_pct']:.4f} z {row['owner_z']:.2f}")
            for how in args.pirate:
                row[how] = remark_chain(marked, variant, how, args.rounds, owner_labels)
            doc["rows"].append(row)
            write(args, doc)
    return doc


def timed_pair(first_fn, second_fn, repeats: int) -> dict:
    """First calls, then ``repeats`` rounds alternating the two (the machine's load changes
    within a run): medians and the median of the per-round ratios."""
    out = {}
    for name, fn in (("a", first_fn), ("b", second_fn)):
        t0 = time.perf_counter()
        fn()
        out[f"{name}_first"] = time.perf_counter() - t0
    rounds = []
    for _ in range(repeats):
        pair = []
        for fn in (first_fn, second_fn):
            t0 = time.perf_counter()
            fn()
            pair.append(time.perf_counter() - t0)
        rounds.append(pair)
    out["a"] = statistics.median(r[0] for r in rounds)
    out["b"] = statistics.median(r[1] for r in rounds)
    out["ratio"] = statistics.median(r[0] / r[1] for r in rounds)
    return out


def part_timing(args, settings) -> dict:
    doc = {"part": "timing", "settings": vars(settings), "args": vars(args), "rows": []}
    key = Key.from_secret(OWNER)  # derived once: both detectors get the same Key
    for name in args.meshes:
        mesh = load(name)
        marked = embed_surface(mesh, key, settings)
        t = timed_pair(
            lambda m=marked: detect_surface(m, key, settings),
            lambda m=marked: mm.detect(m, key),
            args.repeats,
        )
        row = {
            "mesh": name,
            "n_vertices": mesh.n_vertices,
            "detect_surface_first": t["a_first"],
            "detect_surface": t["a"],
            "mm_detect_first": t["b_first"],
            "mm_detect": t["b"],
            "ratio_median_of_rounds": t["ratio"],
            "load_avg_1min": os.getloadavg()[0],
        }
        print(row, flush=True)
        doc["rows"].append(row)
        write(args, doc)
    return doc


def part_both(args, settings) -> dict:
    """Both carriers on one mesh (``mm.embed`` then ``embed_surface``, one key), read by
    ``detect_either`` unattacked and after the attacks of ``BOTH_ATTACKS``."""
    doc = {"part": "both", "settings": vars(settings), "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        rule = mm.embed(mesh, OWNER)
        both = embed_surface(rule, OWNER, settings)
        row = {
            "mesh": name,
            "mrms_pct_rule": distortion_report(mesh, rule)["mrms_pct"],
            "mrms_pct_both": distortion_report(mesh, both)["mrms_pct"],
            "rule_z_before_surface": float(mm.detect(rule, OWNER).z),
            "attacks": {},
        }
        runs = [*attack_set(0, args.smoke), ("crop-30", lambda m: A.crop(m, 0.3, seed=0))]
        for attack, run in runs:
            if attack not in BOTH_ATTACKS:
                continue
            hit = detect_either(run(both), OWNER, settings=settings)
            row["attacks"][attack] = {
                "p": hit.p_value,
                "carrier": hit.carrier,
                "watermarked": hit.watermarked,
                "z_intervals": float(hit.intervals.z),
                "z_surface": float(hit.surface.z),
            }
            print(name, attack, row["attacks"][attack], flush=True)
        doc["rows"].append(row)
        write(args, doc)
    return doc


def part_samples(args, settings) -> dict:
    """z and seconds of ``detect_surface`` at fewer surface samples (``--sample-counts``), on
    the marked mesh and its re-mesh 2x and SDF copies (the embedding does not use samples)."""
    doc = {"part": "samples", "args": vars(args), "rows": []}
    key = Key.from_secret(OWNER)
    for name in args.meshes:
        mesh = load(name)
        marked = embed_surface(mesh, key, settings)
        copies = [
            ("none", marked),
            ("remesh-2x", A.remesh_isotropic(marked, 2.0)),
            ("sdf-256", A.sdf_extract(marked, 256)),
        ]
        for attack, copy in copies:
            row = {"mesh": name, "attack": attack, "z": {}, "seconds": {}}
            for count in args.sample_counts:
                variant = dataclasses.replace(settings, samples=count)
                t0 = time.perf_counter()
                row["z"][count] = float(detect_surface(copy, key, variant).z)
                row["seconds"][count] = time.perf_counter() - t0
            print(row, flush=True)
            doc["rows"].append(row)
            write(args, doc)
    return doc


def part_mirror(args, settings) -> dict:
    """A reflected copy of the marked mesh read with two frames and with the four of
    ``SurfaceCells(mirrors=True)``; wrong-key figures with four frames."""
    doc = {"part": "mirror", "args": vars(args), "rows": []}
    four = dataclasses.replace(settings, mirrors=True)
    wrong = surface_labels_many([10_000_000 + i for i in range(args.wrong)], settings)
    for name in args.meshes:
        mesh = load(name)
        marked = embed_surface(mesh, 30_000, settings)
        v, f = np.asarray(marked.vertices), np.asarray(marked.faces)
        mirrored = mm.make_mesh(v * [1.0, -1.0, 1.0], f[:, ::-1])
        true = surface_labels_many([30_000], settings)[0]
        row = {"mesh": name}
        for label, copy in (("marked", marked), ("mirrored", mirrored), ("unmarked", mesh)):
            for frames, variant in ((2, settings), (4, four)):
                row[f"{label}-{frames}"] = score_one(copy, true, wrong, variant)
                print(
                    name,
                    label,
                    frames,
                    round(row[f"{label}-{frames}"]["z"], 2),
                    row[f"{label}-{frames}"]["null"],
                    flush=True,
                )
        doc["rows"].append(row)
        write(args, doc)
    return doc


def write(args, doc) -> None:
    path = (
        Path(args.out)
        if args.out
        else RESULTS / f"surface_carrier_session7-{args.part}-{args.tag}.json"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")


def _plain(value):
    return value.tolist() if isinstance(value, np.ndarray | np.generic) else str(value)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "part",
        nargs="?",
        default="tpr",
        choices=["tpr", "remark", "timing", "both", "samples", "mirror"],
    )
    parser.add_argument("--meshes", nargs="+", default=["bunny"])
    parser.add_argument("--keys", type=int, default=10)
    parser.add_argument("--wrong", type=int, default=10_000)
    parser.add_argument("--cell-deg", type=float, nargs="+", default=[10.0])
    parser.add_argument("--amplitude", type=float, nargs="+", default=[2.2e-4])
    parser.add_argument("--pirate", nargs="+", default=["default", "surface"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--sample-counts", type=int, nargs="+", default=[250_000, 150_000, 100_000, 60_000]
    )
    parser.add_argument("--tag", default="run")
    parser.add_argument("--out", default=None)
    parser.add_argument("--smoke", action="store_true", help="spot, 2 keys, 3 attacks, 200 wrong")
    parser.add_argument(
        "--monte-carlo",
        action="store_true",
        help="the session-7 detector (250k random points), as in its tables; default: session 8's",
    )
    args = parser.parse_args(argv)
    if args.smoke:
        args.meshes, args.keys, args.wrong, args.rounds, args.repeats = ["spot"], 2, 200, 1, 1
    make = SurfaceCells.monte_carlo if args.monte_carlo else SurfaceCells
    settings = make(cell_deg=args.cell_deg[0], amplitude=args.amplitude[0])
    {
        "tpr": part_tpr,
        "remark": part_remark,
        "timing": part_timing,
        "both": part_both,
        "samples": part_samples,
        "mirror": part_mirror,
    }[args.part](args, settings)


if __name__ == "__main__":
    main()
