"""The optimised embedding in the affine frame against the stretch-then-chain attack (issue 21).

    python benchmarks/affine_optimized_chain.py [--mesh horse.ply] [--keys 2,3,1] [--steps 40]

``chain_frame_oracle.py`` found that on horse the chain (simplification 50 %, noise 0.1 %)
costs the affine rule mark most of its z whatever the frame: the loss is the mark's own.
Here the affine mark is made both ways, ``Params(frame="affine")`` with the rule (default)
and with ``method="optimized"`` (``OptimizeConfig`` default attack set: quadric 0.5 and 0.7,
VTK 0.5, smoothing, noise 0.3 %, quantisation; ``max_mrms`` = the rule mark's own MRMS, so
the two are compared at the same distortion), and detected by the default detector with
``frame="affine"`` (search ``"robust"``) after:

- the chain: rotation + simplification 50 % + noise 0.1 % (``affine_frame_study.chain``);
- a stretch 1.10 or a shear 0.05 along random axes (seed 5), then the chain;

``--seeds`` chain draws each. Also ``--null-keys`` wrong keys on each optimised mark
(``detect_many``). Writes ``benchmarks/results/affine_optimized_chain.json``; ``--smoke``:
spot, key 1, 4 steps, one chain, 20 wrong keys.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import affine_frame_study as A  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.embedding.optimize_config import OptimizeConfig  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "affine_optimized_chain.json"
AFF = mm.Params(frame="affine")


def marks(m, key: int, steps: int) -> dict:
    t = time.perf_counter()
    rule = mm.embed(m, key, AFF)
    t_rule = time.perf_counter() - t
    budget = float(mm.metrics.mrms(m, rule))
    t = time.perf_counter()
    cfg = OptimizeConfig(max_mrms=budget, steps=steps)
    opt = mm.embed(m, key, AFF, method="optimized", config=cfg, check=False)
    t_opt = time.perf_counter() - t
    out = {}
    for name, mesh, secs in (("rule", rule, t_rule), ("optimized", opt, t_opt)):
        out[name] = dict(
            mesh=mesh,
            mrms_pct=round(float(mm.metrics.mrms(m, mesh)), 5),
            z_unattacked=round(float(mm.detect(mesh, key, AFF).z), 3),
            embed_s=round(secs, 1),
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", default="horse.ply")
    ap.add_argument("--keys", default="2,3,1")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--null-keys", type=int, default=1000)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(5)
    grid = [
        ("none", np.eye(3)),
        ("scale 1.10", A.stretch_matrix(1.10, A.unit(rng))),
        ("shear 0.05", A.shear_matrix(0.05, A.unit(rng), A.unit(rng))),
    ]
    if args.smoke:
        m, keys, steps, seeds, nulls = mm.load_mesh(mm.bundled_mesh_path()), [1], 4, 1, 20
        grid = grid[:1]
    else:
        m = mm.load_mesh(A.MESHES / args.mesh)
        keys, steps = [int(k) for k in args.keys.split(",")], args.steps
        seeds, nulls = args.seeds, args.null_keys
    result: dict = {"settings": vars(args) | {"out": str(args.out)}, "marks": [], "trials": []}
    for key in keys:
        made = marks(m, key, steps)
        for name, row in made.items():
            result["marks"].append(
                dict(key=key, method=name) | {k: v for k, v in row.items() if k != "mesh"}
            )
            print(result["marks"][-1], flush=True)
        for i, (attack, L) in enumerate(grid):
            for s in range(seeds):
                for name, row in made.items():
                    suspect = A.chain(A.linear(row["mesh"], L), 1000 * key + 10 * i + s)
                    det = mm.detect(suspect, key, AFF)
                    result["trials"].append(
                        dict(
                            key=key,
                            method=name,
                            attack=f"{attack} + chain",
                            seed=s,
                            z=round(float(det.z), 3),
                            detected=bool(det.watermarked),
                        )
                    )
                    print(result["trials"][-1], flush=True)
        if nulls:
            batch = mm.detect_many(made["optimized"]["mesh"], range(10**6, 10**6 + nulls), AFF)
            p = np.asarray(batch.p_value)
            result.setdefault("null", []).append(
                dict(key=key, keys=nulls, max_z=float(np.max(batch.z)), min_p=float(p.min()))
                | {f"p<={x:g}": int(np.sum(p <= x)) for x in (1e-2, 1e-3, 1e-4)}
            )
            print(result["null"][-1], flush=True)
        args.out.parent.mkdir(exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
