"""Issue 21, session 13: the default of 0.5.0 (the whitened pair) measured through the public
calls only (``mm.embed`` / ``mm.detect`` / ``mm.detect_many``), against 0.4.0's pair by name
(``carriers="pair-0.4"``), so that the plumbing (``carriers/default.py``) is checked end to
end against session 12's direct calls (benchmarks/RESULTS-stretch.md).

Parts (``--part``):

- ``chain``: per mesh and key, ``mm.embed(mesh, key)`` and ``mm.embed(..., carriers=
  "pair-0.4")``: the marks written, the MRMS, the embedding time; unattacked z of each mark
  read by its own detector (``mm.detect`` / ``mm.detect(carriers="pair-0.4")``) and of the
  0.4.0 mark read by the new default with no record (``mm.detect``) and by ``"all"``; then
  stretch 1.05 / 1.10 / shear 0.05 along random axes (seed ``100 + key``), rotation + 50 %
  simplification + 0.1 % noise (seed ``10 + key``; session 12's draws): each mark read by its
  own detector, and the new mark by ``"all"``.
- ``time``: warm, one process, interleaved, median of ``--repeats``: ``mm.detect`` (the
  default), ``mm.detect(carriers="pair-0.4")``, ``"all"`` and ``"intervals"``, on the
  default-marked mesh and on the unmarked one.

Run: ``nice -n 19 python benchmarks/default_affine_switch.py --part chain --meshes
horse.ply,stanford-bunny.obj --keys 1,2,3``; ``--smoke``: the bundled spot subdivided once
(11.7k vertices, whitened gap 0.12), one key, one attack, one repeat (seconds).
Results: ``benchmarks/results/default_affine_switch-PART.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import affine_frame_study as A  # noqa: E402  (linear, chain)
from stretch_surface_study import attack_grid  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402

ROOT = Path(__file__).resolve().parent
SHARED = ROOT.parent.parent / "shared" / "meshes"
OUT = ROOT / "results"
ALPHA = 1e-6


def load(name: str) -> mm.Mesh:
    if name == "spot11k":
        import trimesh

        spot = mm.load_mesh(mm.bundled_mesh_path())
        v, f = trimesh.remesh.subdivide(spot.vertices, spot.faces)
        return mm.make_mesh(v, f)
    return mm.load_mesh(SHARED / name)


def reading(mesh, key, carriers: str) -> dict:
    d = mm.detect(mesh, key, carriers=carriers)
    return dict(
        z=float(d.z),
        detected=bool(d.watermarked),
        carrier=str(d.carrier),
        parts=int(d.carriers_tested),
        surface_z=float(d.surface_z),
    )


def part_chain(name: str, keys, smoke: bool) -> list:
    from meshmark_jax.metrics.distortion import mrms

    m, rows = load(name), []
    for key in keys:
        made = {}
        for mark, carriers in (("0.5", "auto"), ("0.4", "pair-0.4")):
            t = time.perf_counter()
            chosen = embed_report(m, key, carriers=carriers)
            made[mark] = dict(
                mesh=chosen.mesh,
                carriers=list(chosen.carriers),
                mrms_pct=float(mrms(m, chosen.mesh)),
                embed_s=time.perf_counter() - t,
            )
        info = {f"{k}_{mark}": v for mark, d in made.items() for k, v in d.items() if k != "mesh"}
        base = dict(mesh=name, key=key, vertices=m.n_vertices, **info)
        own = {"0.5": "auto", "0.4": "pair-0.4"}
        for mark, reader in (("0.5", "auto"), ("0.4", "pair-0.4"), ("0.4", "auto")):
            for carriers in (reader, "all") if reader == "auto" else (reader,):
                r = reading(made[mark]["mesh"], key, carriers)
                rows.append(dict(base, mark=mark, reader=carriers, attack="none", **r))
                print(rows[-1], flush=True)
        rng = np.random.default_rng(100 + key)
        for label, L in attack_grid(rng, smoke):
            for mark in ("0.5", "0.4"):
                suspect = A.chain(A.linear(made[mark]["mesh"], L), 10 + key)
                for carriers in (own[mark], "all") if mark == "0.5" else (own[mark],):
                    r = reading(suspect, key, carriers)
                    attack = label + " + chain"
                    rows.append(dict(base, mark=mark, reader=carriers, attack=attack, **r))
                    print(rows[-1], flush=True)
    return rows


def part_time(name: str, keys, smoke: bool, repeats: int) -> list:
    m, rows = load(name), []
    key = mm.Key.from_secret(keys[0])
    marked = mm.embed(m, key)
    readers = ("auto", "pair-0.4", "all", "intervals")
    for label, suspect in (("marked", marked), ("unmarked", m)):
        for carriers in readers:  # warm: compile once
            mm.detect(suspect, key, carriers=carriers)
        times = {c: [] for c in readers}
        for _ in range(repeats):
            for carriers in readers:
                t = time.perf_counter()
                mm.detect(suspect, key, carriers=carriers)
                times[carriers].append(time.perf_counter() - t)
        med = {c: statistics.median(v) for c, v in times.items()}
        row = dict(
            mesh=name, suspect=label, repeats=repeats, **{f"{c}_s": s for c, s in med.items()}
        )
        row.update({f"{c}_over_intervals": med[c] / med["intervals"] for c in readers})
        rows.append(row)
        print(row, flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--part", choices=["chain", "time"], default="chain")
    p.add_argument("--meshes", default="horse.ply,stanford-bunny.obj")
    p.add_argument("--keys", default="1,2,3")
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    meshes = ["spot11k"] if args.smoke else args.meshes.split(",")
    keys = [1] if args.smoke else [int(k) for k in args.keys.split(",")]
    repeats = 1 if args.smoke else args.repeats
    rows = []
    for name in meshes:
        if args.part == "chain":
            rows += part_chain(name, keys, args.smoke)
        else:
            rows += part_time(name, keys, args.smoke, repeats)
    out = args.out or OUT / f"default_affine_switch-{args.part}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = dict(part=args.part, meshes=meshes, keys=keys, alpha=ALPHA, smoke=args.smoke, rows=rows)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
