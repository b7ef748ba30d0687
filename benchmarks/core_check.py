"""Issue 2 acceptance: every shared mesh, marked, found after similarity transforms and
reordering; 1000 wrong keys and the original give the stated false-alarm rate.

    python benchmarks/core_check.py [--wrong-keys 1000]

Writes benchmarks/results/core_check.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.metrics import distortion as metrics

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wrong-keys", type=int, default=1000)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "core_check.json"))
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, 8 wrong keys",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    params = mm.Params()
    rows = []
    if args.smoke:
        files, args.wrong_keys = [mm.bundled_mesh_path()], 8
    else:
        files = sorted(p for p in MESHES.iterdir() if p.suffix in (".obj", ".ply", ".off"))
    print(
        "| mesh | vertices | MRMS % | z marked | min z after similarity/reorder (5 cases) "
        "| original z | wrong keys: max z, called marked |"
    )
    print("|---|---|---|---|---|---|---|")
    for path in files:
        t0 = time.perf_counter()
        mesh = mm.load_mesh(path)
        key = mm.Key.from_secret(2024)
        marked = mm.embed(mesh, key, params, check=False)
        cases = {
            "translate": attacks.similarity(marked, rotation=np.eye(3), translation=(5, -2, 9)),
            "rotate": attacks.similarity(marked, rotation=attacks.random_rotation_matrix(3)),
            "flip": attacks.flip(marked),
            "scale": attacks.similarity(marked, rotation=np.eye(3), scale=0.02),
            "reorder": attacks.reorder(marked, seed=1),
        }
        z = {name: mm.detect(m, key, params) for name, m in cases.items()}
        base = mm.detect(marked, key, params)
        orig = mm.detect(mesh, key, params)
        wrong = mm.detect_many(
            marked, [mm.Key.from_secret(10**7 + i) for i in range(args.wrong_keys)], params
        )
        row = {
            "mesh": path.name,
            "vertices": mesh.n_vertices,
            "mrms_pct": metrics.mrms(mesh, marked),
            "z": base.z,
            "p": base.p_value,
            "detected": base.watermarked,
            "cases": {
                k: {"z": d.z, "p": d.p_value, "detected": d.watermarked} for k, d in z.items()
            },
            "original_z": orig.z,
            "original_detected": orig.watermarked,
            "wrong_max_z": float(wrong.z.max()),
            "wrong_detected": int(wrong.watermarked.sum()),
            "wrong_fa_1e-2": float(np.mean(wrong.p_value <= 1e-2)),
            "wrong_fa_1e-3": float(np.mean(wrong.p_value <= 1e-3)),
            "seconds": time.perf_counter() - t0,
        }
        rows.append(row)
        zmin = min(c["z"] for c in row["cases"].values())
        alld = all(c["detected"] for c in row["cases"].values()) and base.watermarked
        print(
            f"| {path.name} | {mesh.n_vertices} | {row['mrms_pct']:.4f} | {base.z:.2f} | "
            f"{zmin:.2f} ({'all detected' if alld else 'NOT all detected'}) | {orig.z:.2f} | "
            f"{row['wrong_max_z']:.2f}, {row['wrong_detected']} of {args.wrong_keys} |",
            flush=True,
        )
    Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
