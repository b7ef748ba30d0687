"""The surface carrier's frame search and the pair of carriers over keys (issue 20, session 9).

Parts:

* ``search``: the surface mark alone (``embed_surface``, keys 30000..), read with the plain
  mesh (``search="off"``) and with the frame search (default), unattacked and after
  ``added_geometry.py``'s four attacks (its ``attack_set``, imported), ``--seeds`` seeds each;
  z, p, the candidate, and the z of one test whose bound equals p/F (F = 2 frames).
* ``pair``: ``combined.embed_pair`` (``choose_pair``: the interval mark at the first reach
  of 3, 2, 1.5 that keeps the pair within MRMS 0.02 %, then the surface mark; the pair
  always, ``min_surface_z=None``, as measured before the self-check; the bunny and
  horse runs predate the ladder and used reach 3, which the ladder picks there), keys
  30000..; MRMS of each mark and of the pair, and ``detect_either`` (w = 1/2, both parts
  with the default frame search) after ``--attacks`` (session 7's re-sampling attacks and
  ``added_geometry``'s, imported; noise 0.1 %, similarity, crop 10 % here).
* ``null``: ``--wrong`` wrong keys (10,000,000..) on the unmarked and the pair-marked mesh:
  the interval part by ``mm.detect_many`` (the many-key path, frame search on), the surface
  part by ``detect_surface_many`` (frame search on), combined per key by ``combine_p``.
* ``timing``: warm, one process, alternating: ``detect_either`` and ``mm.detect`` on the
  pair-marked mesh (session 8's ``timed_rounds``).

Meshes: session 7's names (bunny, horse, fish, dilo, spot = the bundled spot subdivided once,
11.7k vertices), ``spot-raw`` (2.9k), ``rocker``, ``foot``, and ``<name>-<k>k`` (the mesh
quadric-simplified to about k thousand vertices).

Run: ``nice -n 19 python benchmarks/surface_pair_session9.py pair --meshes bunny --keys 5``;
writes ``benchmarks/results/surface_pair_session9-<part>-<tag>.json``. ``--smoke``: spot-raw,
one key, a few attacks, 50 wrong keys, every part but timing, one file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.carriers import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.carriers.pair_embed import choose_pair, embed_pair, pair_params
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import z_from_p
from meshmark_jax.detection.candidates import combine_p
from meshmark_jax.detection.detect import IllConditionedAxisWarning
from meshmark_jax.metrics.report import distortion_report

sys.path.insert(0, str(Path(__file__).resolve().parent))
import added_geometry  # noqa: E402
from surface_carrier_session7 import SHARED  # noqa: E402
from surface_carrier_session7 import attack_set as resampling_set  # noqa: E402
from surface_carrier_session7 import load as load_s7  # noqa: E402
from surface_carrier_session8 import timed_rounds  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
ALPHAS = (1e-2, 1e-3, 1e-4, 1e-6)
ADDED = ("1 triangle", "50 triangles", "50 joined triangles", "second mesh 30 %")
ALL_ATTACKS = (
    "none",
    "simplify-50",
    "noise-0.1",
    "smooth-10",
    "quantize-8",
    "remesh-1x",
    "remesh-2x",
    "rescan-2N-d9",
    "sdf-256",
    *ADDED,
    "similarity",
    "crop-10",
)
SMOKE_ATTACKS = ("none", "noise-0.1", "remesh-1x", "1 triangle", "crop-10")
FILES = {"rocker": "rocker-arm.obj", "foot": "foot_vhacd.off", "cow": "cow.obj"}
OTHER_FILE = {"bunny": "dilo.off", "horse": "fish.off", "fish": "horse.ply"}


def load(name: str) -> mm.Mesh:
    if name == "spot-raw":
        return mm.load_mesh(mm.bundled_mesh_path())
    if name in FILES:
        return mm.load_mesh(SHARED / FILES[name])
    base, _, size = name.rpartition("-")
    if base and size.endswith("k"):
        mesh = load(base)
        keep = 1000 * float(size[:-1]) / mesh.n_vertices
        return A.simplify(mesh, 1.0 - keep) if keep < 1 else mesh
    return load_s7(name)


def other_mesh(name: str, mesh: mm.Mesh) -> mm.Mesh:
    """The second mesh of ``added_geometry``: another model at 30 % of the vertex count."""
    base = name.split("-")[0]
    source = mm.load_mesh(SHARED / OTHER_FILE.get(base, "stanford-bunny.obj"))
    keep = 0.3 * mesh.n_vertices / source.n_vertices
    return A.simplify(source, 1.0 - keep) if keep < 1 else source


def attacked_copies(marked: mm.Mesh, other: mm.Mesh, key: int, names, seed: int = 0):
    """``(name, mesh)`` for each attack in ``names``, made lazily (one in memory at a time);
    ``(name, None)`` where the attack refuses the mesh (re-meshing a non-manifold one)."""
    resample = dict(resampling_set(key))
    for name in names:
        try:
            yield name, one_attack(name, marked, other, key, seed, resample)
        except ValueError as error:
            print(name, "refused:", error, flush=True)
            yield name, None


def one_attack(name: str, marked: mm.Mesh, other: mm.Mesh, key: int, seed: int, resample):
    if name == "noise-0.1":
        return A.noise(marked, 0.1, seed=key)
    if name == "similarity":
        return A.similarity(marked, scale=1.7, translation=(0.3, -2.0, 5.0), seed=key)
    if name == "crop-10":
        return A.crop(marked, 0.1, seed=key)
    if name in ADDED:
        return added_geometry.attack_set(marked, other, seed)[name]
    return resample[name](marked)


def z_one(p: float, frames: int = 2) -> float:
    """The z of one test whose bound equals p / frames (0 where p = 1)."""
    return float(z_from_p(min(1.0, p / frames)))


def part_search(args) -> dict:
    doc = {"part": "search", "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        other = other_mesh(name, mesh)
        for k in range(args.keys):
            key = 30_000 + k
            marked = embed_surface(mesh, key)
            cases = [("none", 0, marked)] + [
                (label, seed, copy)
                for seed in range(args.seeds)
                for label, copy in added_geometry.attack_set(marked, other, seed).items()
            ]
            for label, seed, copy in cases:
                t0 = time.perf_counter()
                off = detect_surface(copy, key, search="off")
                t1 = time.perf_counter()
                on = detect_surface(copy, key)
                t2 = time.perf_counter()
                row = dict(mesh=name, n_vertices=mesh.n_vertices, key=key, attack=label)
                row.update(seed=seed, z_off=off.z, p_off=off.p_value, z_on=on.z, p_on=on.p_value)
                row.update(z1_off=z_one(off.p_value), z1_on=z_one(on.p_value))
                row.update(candidate=on.candidate, candidates=on.candidates_tested)
                row.update(t_off=t1 - t0, t_on=t2 - t1)
                doc["rows"].append(row)
                print(
                    name, key, label, seed, f"{off.z:.2f} -> {on.z:.2f}", on.candidate, flush=True
                )
            write(args, doc)
    return doc


def part_pair(args) -> dict:
    doc = {"part": "pair", "args": vars(args), "rows": []}
    names = [a for a in ALL_ATTACKS if a in args.attacks] if args.attacks else ALL_ATTACKS
    for name in args.meshes:
        mesh = load(name)
        other = other_mesh(name, mesh)
        for k in range(args.keys):
            key = 30_000 + k
            t0 = time.perf_counter()
            # the pair itself, as measured before the self-check (pair_selfcheck.py has it)
            chosen = choose_pair(mesh, key, check=False, min_surface_z=None)
            seconds = time.perf_counter() - t0
            pair, reach = chosen.mesh, chosen.reach
            rule = mm.embed(
                mesh, key, pair_params(reach=reach), carriers="intervals", check=False
            )  # its MRMS
            if args.smoke:  # the named API is these two steps
                assert np.allclose(pair.vertices, embed_surface(rule, key).vertices)
            entry = dict(mesh=name, n_vertices=mesh.n_vertices, key=key, embed_s=seconds)
            entry["reach"] = reach
            entry["mrms_pct_intervals"] = distortion_report(mesh, rule)["mrms_pct"]
            entry["mrms_pct_surface"] = distortion_report(rule, pair)["mrms_pct"]
            entry["mrms_pct_pair"] = chosen.mrms_pct
            entry["attacks"] = {}
            for label, copy in attacked_copies(pair, other, key, names):
                if copy is None:
                    continue
                t0 = time.perf_counter()
                hit = detect_either(copy, key, search=args.search)
                entry["attacks"][label] = dict(
                    p=hit.p_value,
                    carrier=hit.carrier,
                    z_intervals=float(hit.intervals.z),
                    p_intervals=float(hit.intervals.p_value),
                    frame_intervals=str(hit.intervals.frame),
                    z_surface=float(hit.surface.z),
                    p_surface=float(hit.surface.p_value),
                    candidate_surface=hit.surface.candidate,
                    n_vertices=int(copy.n_vertices),
                    seconds=time.perf_counter() - t0,
                )
                a = entry["attacks"][label]
                print(name, key, label, f"I {a['z_intervals']:.2f} S {a['z_surface']:.2f}",
                      f"p {a['p']:.1e}", flush=True)  # fmt: skip
            doc["rows"].append(entry)
            write(args, doc)
    return doc


def null_rates(p: np.ndarray) -> dict:
    return {f"p<={a:g}": int((p <= a).sum()) for a in ALPHAS} | {"n": int(p.size)}


def part_null(args) -> dict:
    doc = {"part": "null", "args": vars(args), "rows": []}
    keys = [10_000_000 + i for i in range(args.wrong)]
    for name in args.meshes:
        mesh = load(name)
        other = other_mesh(name, mesh)
        pair = embed_pair(mesh, "owner s9", check=False, min_surface_z=None)
        copies = [("unmarked", mesh), ("pair-marked", pair)]
        for label, base in list(copies) if args.added else []:  # a frame search with parts
            copies.append((f"{label} + second mesh 30 %", A.add_mesh(base, other, (0.6, 0.2, 0))))
        for label, copy in copies:
            t0 = time.perf_counter()
            iv = mm.detect_many(copy, keys, carriers="intervals")
            t1 = time.perf_counter()
            sf = detect_surface_many(copy, keys)
            t2 = time.perf_counter()
            p, best = combine_p(np.stack([iv.p_value, sf.p_value]), np.array([0.5, 0.5]))
            row = dict(mesh=name, n_vertices=mesh.n_vertices, copy=label, keys=len(keys))
            row.update(t_intervals=t1 - t0, t_surface=t2 - t1)
            row["intervals"] = null_rates(np.asarray(iv.p_value)) | {"max_z": float(iv.z.max())}
            row["surface"] = null_rates(sf.p_value) | {"max_z": float(sf.z.max())}
            row["surface"]["candidates"] = list(sf.candidate_names)
            row["combined"] = null_rates(p) | {"by_surface": int(best.sum())}
            doc["rows"].append(row)
            print(name, label, row["intervals"], row["surface"], row["combined"], flush=True)
            write(args, doc)
    return doc


def part_timing(args) -> dict:
    doc = {"part": "timing", "args": vars(args), "rows": []}
    for name in args.meshes:
        mesh = load(name)
        pair = embed_pair(mesh, 30_000, check=False, min_surface_z=None)
        key = Key.from_secret(30_000)  # derived once: the timing is of the detection
        calls = {
            "detect_either": (detect_either, pair, key),
            "detect_surface": (detect_surface, pair, key),
            "mm.detect": (partial(mm.detect, carriers="intervals"), pair, key),
        }
        rounds = timed_rounds(
            {n: (lambda c=c: c[0](*c[1:])) for n, c in calls.items()}, args.repeats
        )
        doc["rows"].append(dict(mesh=name, n_vertices=mesh.n_vertices, **rounds))
        print(name, rounds, flush=True)
        write(args, doc)
    return doc


def _mean_min(values) -> str:
    return f"{np.mean(values):.2f} / {np.min(values):.2f}"


def search_table(rows) -> list[str]:
    out = ["| mesh | attack | cases | z plain (mean / min) | z search (mean / min) "
           "| detected plain / search | candidate |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        for attack in ("none", *ADDED):
            sel = [r for r in rows if r["mesh"] == mesh and r["attack"] == attack]
            hits = [sum(r[f"p_{s}"] <= 1e-6 for r in sel) for s in ("off", "on")]
            names = sorted({r["candidate"].split(":")[0] for r in sel})
            out.append(
                f"| {mesh} | {attack} | {len(sel)} | {_mean_min([r['z_off'] for r in sel])} "
                f"| {_mean_min([r['z_on'] for r in sel])} | {hits[0]} / {hits[1]} "
                f"| {', '.join(names)} |"
            )
    return out


def pair_table(rows) -> list[str]:
    out = ["| mesh | attack | TPR pair | z intervals (mean / min) | TPR intervals "
           "| z surface (mean / min) | TPR surface |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        sel = [r for r in rows if r["mesh"] == mesh]
        for attack in [a for a in ALL_ATTACKS if a in sel[0]["attacks"]]:
            hit = [r["attacks"][attack] for r in sel if attack in r["attacks"]]
            n = len(hit)
            tpr = [sum(h[k] <= 1e-6 for h in hit) for k in ("p", "p_intervals", "p_surface")]
            out.append(
                f"| {mesh} | {attack} | {tpr[0]}/{n} | {_mean_min([h['z_intervals'] for h in hit])}"
                f" | {tpr[1]}/{n} | {_mean_min([h['z_surface'] for h in hit])} | {tpr[2]}/{n} |"
            )
    return out


def part_tables(args) -> dict:
    """Markdown tables of the ``search`` and ``pair`` results named by ``--inputs``."""
    for path in args.inputs:
        doc = json.loads(Path(path).read_text())
        table = {"search": search_table, "pair": pair_table}[doc["part"]](doc["rows"])
        print(f"\n{path}\n" + "\n".join(table))
        if doc["part"] == "pair":
            for key in ("mrms_pct_intervals", "mrms_pct_surface", "mrms_pct_pair"):
                values = [r[key] for r in doc["rows"]]
                print(f"{key}: mean {np.mean(values):.4f} max {np.max(values):.4f}")
    return {}


def write(args, doc) -> None:
    path = (
        Path(args.out)
        if args.out
        else RESULTS / f"surface_pair_session9-{args.part}-{args.tag}.json"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    if args.smoke and path.exists():  # one file for the smoke's parts
        doc = {**json.loads(path.read_text()), doc["part"]: doc}
    elif args.smoke:
        doc = {doc["part"]: doc}
    path.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")


def _plain(value):
    return value.tolist() if isinstance(value, np.ndarray | np.generic) else str(value)


PARTS = {
    "search": part_search,
    "pair": part_pair,
    "null": part_null,
    "timing": part_timing,
    "tables": part_tables,
}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", nargs="?", default="pair", choices=list(PARTS))
    parser.add_argument("--meshes", nargs="+", default=["bunny"])
    parser.add_argument("--keys", type=int, default=5)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--wrong", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--attacks", nargs="+", default=None, help="a subset of ALL_ATTACKS")
    parser.add_argument("--added", action="store_true", help="null: with added meshes too")
    parser.add_argument("--search", default="robust", help="detect_either's (pair)")
    parser.add_argument("--inputs", nargs="+", default=[], help="result files (tables)")
    parser.add_argument("--tag", default="run")
    parser.add_argument("--out", default=None)
    parser.add_argument("--smoke", action="store_true", help="spot-raw, 1 key, every part")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", IllConditionedAxisWarning)
    if not args.smoke:
        PARTS[args.part](args)
        return
    if not args.out:
        parser.error("--smoke needs --out (a scratch path, never the committed results)")
    Path(args.out).unlink(missing_ok=True)
    args.meshes, args.keys, args.seeds, args.wrong = ["spot-raw"], 1, 1, 50
    args.attacks = list(SMOKE_ATTACKS)
    for part in ("search", "pair", "null"):
        args.part = part
        PARTS[part](args)
    doc = json.loads(Path(args.out).read_text())
    print("\n".join(search_table(doc["search"]["rows"]) + pair_table(doc["pair"]["rows"])))


if __name__ == "__main__":
    main()
