"""One key, one mesh: embed, then z after each attack of the issue-3 set (a quick check).

    python benchmarks/one_key_attacks.py fish.off --operator ball --radius 0.02 \
        --method optimized --max-mrms 0.01

Prints the embedding time, the embedding MRMS (20,000 samples) and the calibrated z of the
right key after: none, quadric 50 / 70 %, uniform noise 0.3 %, 30 smoothing iterations,
8-bit quantisation and one Loop subdivision. For statistics over keys use
run_experiment.py or optimized_experiment.py.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.params import OPERATORS
from meshmark_jax.metrics import distortion as metrics

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
ATTACKS = [
    ("none", None),
    ("quadric 50", lambda m: attacks.simplify(m, 0.5)),
    ("quadric 70", lambda m: attacks.simplify(m, 0.7)),
    ("noise 0.3", lambda m: attacks.noise(m, 0.3, seed=3)),
    ("smooth 30", lambda m: attacks.smooth(m, 30)),
    ("quantize 8", lambda m: attacks.quantize(m, 8)),
    ("loop 1", lambda m: attacks.subdivide(m, "loop")),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", help="file name in ../shared/meshes")
    ap.add_argument("--key", type=int, default=12345)
    ap.add_argument("--operator", default="umbrella", choices=OPERATORS)
    ap.add_argument("--radius", type=float, default=mm.Params().radius)
    ap.add_argument("--method", default="rule", choices=["rule", "optimized"])
    ap.add_argument("--max-mrms", type=float, default=0.01)
    ap.add_argument("--out", type=Path, help="also write the figures to this JSON file")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh "
        "(MESH is ignored), the rule, attacks none and quadric 50",
    )
    args = ap.parse_args(argv)
    attack_set = ATTACKS
    if args.smoke:
        args.mesh, args.method = str(mm.bundled_mesh_path()), "rule"
        attack_set = ATTACKS[:2]
    mesh = mm.load_mesh(MESHES / args.mesh)
    params = mm.Params(operator=args.operator, radius=args.radius)
    options = {}
    if args.method == "optimized":
        from meshmark_jax.embedding.optimize import OptimizeConfig

        options = {"method": "optimized", "config": OptimizeConfig(max_mrms=args.max_mrms)}
    t0 = time.perf_counter()
    marked = mm.embed(mesh, args.key, params, **options)
    seconds = time.perf_counter() - t0
    mrms = metrics.mrms(mesh, marked, n_samples=20_000)
    print(
        f"{args.mesh}: {args.operator} r={args.radius:g}, {args.method} "
        f"max_mrms={args.max_mrms:g}, "
        f"embed {seconds:.1f} s, MRMS {mrms:.4f} %"
    )
    zs = {}
    for name, fn in attack_set:
        attacked = marked if fn is None else fn(marked)
        zs[name] = float(mm.detect(attacked, args.key, params).z)
        print(f"  {name:12s} z = {zs[name]:6.2f}", flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {
                    "mesh": args.mesh,
                    "method": args.method,
                    "embed_s": seconds,
                    "mrms_pct": mrms,
                    "z": zs,
                },
                indent=1,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
