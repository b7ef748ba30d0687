"""Choose the library defaults by measurement: z after the benchmark's attacks vs MRMS.

    python benchmarks/tune_defaults.py [--keys 2] [--meshes fish.off,stanford-bunny.obj,dilo.off]

For each candidate ``Params`` and mesh, embeds a few keys and reports the embedding MRMS (% of
the bounding-box diagonal) and the mean detection z after each attack. Writes
benchmarks/results/tune_defaults.json. The defaults in params.py come from this table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.metrics import distortion as metrics

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"

ATTACKS = {
    "none": lambda m: m,
    "quadric50": partial(attacks.simplify, ratio=0.5),
    "quadric70": partial(attacks.simplify, ratio=0.7),
    "vtk50": partial(attacks.simplify, ratio=0.5, method="vtk"),
    "noise0.3": partial(attacks.noise, amplitude_pct=0.3, seed=1),
    "smooth30": partial(attacks.smooth, iterations=30),
    "quant8": partial(attacks.quantize, bits=8),
    "loop": partial(attacks.subdivide, scheme="loop"),
    "crop10": partial(attacks.crop, fraction=0.1),
}

BASE = mm.Params(t_deg=0.7, eps_deg=0.35)
CANDIDATES = {
    "paper": mm.Params.paper(),
    "paper-surface": mm.Params(),
    "t0.7": mm.Params(t_deg=0.7, eps_deg=0.7),
    "t0.7-e0.35": BASE,
    "t0.5-e0.25": mm.Params(t_deg=0.5, eps_deg=0.25),
    "reach1.5-target0.7": BASE.replace(reach=1.5, target=0.7),
    "reach1.5-target0.5": BASE.replace(reach=1.5, target=0.5),
    "reach1.5-target0.0": BASE.replace(reach=1.5, target=0.0),
    "reach2-target0.3": BASE.replace(reach=2.0, target=0.3),
    "reach2-target0.0": BASE.replace(reach=2.0, target=0.0),
    "reach1.3-target0.0": BASE.replace(reach=1.3, target=0.0),
    "ball0.02-reach1.5-target0.0": BASE.replace(
        reach=1.5, target=0.0, operator="ball", radius=0.02
    ),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--meshes", default="fish.off,stanford-bunny.obj,dilo.off")
    ap.add_argument("--candidates", default=",".join(CANDIDATES))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "tune_defaults.json"))
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, "
        "one candidate, one key, attacks none and quadric50",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    attack_set = ATTACKS
    if args.smoke:
        args.meshes, args.candidates, args.keys = str(mm.bundled_mesh_path()), "t0.7-e0.35", 1
        attack_set = {a: ATTACKS[a] for a in ("none", "quadric50")}
    rows = []
    for name in args.candidates.split(","):
        params = CANDIDATES[name]
        for mesh_name in args.meshes.split(","):
            mesh = mm.load_mesh(MESHES / mesh_name)
            zs = {a: [] for a in attack_set}
            mrms = []
            t0 = time.perf_counter()
            for k in range(args.keys):
                key = mm.Key.from_secret(777 + k)
                marked = mm.embed(mesh, key, params, check=False)
                mrms.append(metrics.mrms(mesh, marked))
                for a, fn in attack_set.items():
                    zs[a].append(mm.detect(fn(marked), key, params).z)
            row = {
                "candidate": name,
                "mesh": mesh_name,
                "mrms_pct": float(np.mean(mrms)),
                "seconds": time.perf_counter() - t0,
                **{a: float(np.mean(v)) for a, v in zs.items()},
            }
            rows.append(row)
            print(
                f"{name:<20} {mesh_name:<20} mrms {row['mrms_pct']:.4f} "
                + " ".join(f"{a}={row[a]:.1f}" for a in attack_set),
                flush=True,
            )
    Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
