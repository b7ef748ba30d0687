"""Issue 3 with the optimised embedding: the attack set at an embedding MRMS near 0.01 %.

    python benchmarks/optimized_experiment.py [--keys 20] [--meshes fish,stanford-bunny,dilo]
                                              [--max-mrms 0.01] [--operator umbrella]
                                              [--radius 0.01]

Same machinery as benchmarks/run_experiment.py (``run_experiment``), with
``embed(..., method="optimized", config=OptimizeConfig(max_mrms=BUDGET))`` instead of the
G1/G2 rule (the results of the previous optimiser, ``robust=True, lam=LAM`` at commit 0a729cc,
are under the ``-lam`` names), and
``Params(operator=OPERATOR, radius=RADIUS)`` for embedding and detection.
Writes benchmarks/results/experiment-optimized-<mesh>/ (the defaults) or
experiment-optimized-<operator>-r<radius>[-mrms<budget>]-<mesh>/ and prints each summary table.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.params import OPERATORS
from meshmark_jax.embedding.optimize import OptimizeConfig

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
FILES = {"fish": "fish.off", "stanford-bunny": "stanford-bunny.obj", "dilo": "dilo.off"}
ATTACKS = [
    ("none", 0, None),
    ("quadric", 50, partial(attacks.simplify, ratio=0.5)),
    ("quadric", 70, partial(attacks.simplify, ratio=0.7)),
    ("vtk", 50, partial(attacks.simplify, ratio=0.5, method="vtk")),
    ("vtk", 70, partial(attacks.simplify, ratio=0.7, method="vtk")),
    ("noise", 0.3, partial(attacks.noise, amplitude_pct=0.3, seed=3)),
    ("smooth", 30, partial(attacks.smooth, iterations=30)),
    ("quantize", 8, partial(attacks.quantize, bits=8)),
    ("loop", 1, partial(attacks.subdivide, scheme="loop")),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keys", type=int, default=20)
    ap.add_argument("--meshes", default="fish,stanford-bunny,dilo")
    ap.add_argument("--max-mrms", type=float, default=0.01)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--only-50",
        action="store_true",
        help="attacks: none, quadric 50 %% and VTK 50 %% only (for more keys)",
    )
    ap.add_argument("--operator", default="umbrella", choices=OPERATORS)
    ap.add_argument(
        "--radius",
        type=float,
        default=mm.Params().radius,
        help="ball radius, a fraction of sqrt(surface area)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).parent / "results",
        help="the folder that gets the experiment-optimized-* folders",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a quick check that the script runs: the bundled spot mesh, 2 keys, "
        "one worker, attacks none and quadric 50, the optimiser for 2 steps",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    params = mm.Params(operator=args.operator, radius=args.radius)
    specs = [a for a in ATTACKS if a[0] == "none" or a[1] == 50] if args.only_50 else ATTACKS
    files, steps = FILES, {}
    if args.smoke:
        files, specs = {"spot": mm.bundled_mesh_path()}, ATTACKS[:2]
        args.meshes, args.keys, args.workers = "spot", 2, 1
        steps = {"steps": 2, "refresh_every": 1}
    tag = "-50" if args.only_50 else ""
    if (params.operator, params.radius) != (mm.Params().operator, mm.Params().radius):
        tag += f"-{params.operator}-r{params.radius:g}"
    if tag and args.max_mrms != 0.01:
        tag += f"-mrms{args.max_mrms:g}"
    for name in args.meshes.split(","):
        mesh = mm.load_mesh(MESHES / files[name])
        res = mm.run_experiment(
            mesh,
            n_keys=args.keys,
            attacks=specs,
            params=params,
            workers=args.workers,
            seed=7,
            mrms_every=5,
            mesh_name=name,
            embed_options={
                "method": "optimized",
                "config": OptimizeConfig(max_mrms=args.max_mrms, **steps),
            },
        )
        out = args.out / f"experiment-optimized{tag}-{name}"
        res.write(out)
        print(
            f"== {name}: optimized, max_mrms {args.max_mrms}, operator {params.operator}"
            f"{f' radius {params.radius:g}' if params.operator == 'ball' else ''}, "
            f"{args.keys} keys -> {out.name}"
        )
        print(res.table(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
