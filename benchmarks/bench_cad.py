"""CAD parts: does the mark take, at what distortion, and does it survive 50 % simplification?

    python benchmarks/bench_cad.py                  # fandisk, rocker-arm, a built part
    python benchmarks/bench_cad.py --keys 1 2 3     # more keys per case

Meshes: fandisk and rocker-arm from the shared meshes, and a machined part built here from
trimesh primitives with manifold3d booleans (a 4 x 2 x 1 block with two through holes, a
boss and a centre bore), split with ``trimesh.remesh.subdivide_to_size`` to ~65k vertices so
that its large flat faces carry many vertices on planes. For each embedding setting: the
self-check z, MRMS (% of the bounding-box diagonal, exact Metro figure) and z after 50 %
quadric (fast-simplification) and VTK (decimate_pro) simplification. The decision level
1e-6 needs z >= 5.05. Results: benchmarks/results/bench_cad.json, summary in
benchmarks/RESULTS-large.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"


def machined_part(target_vertices: int = 60_000):
    """A block with holes, a boss and a bore (manifold3d booleans), subdivided."""
    import trimesh
    from trimesh.transformations import rotation_matrix, translation_matrix

    import meshmark_jax as mm

    box = trimesh.creation.box(extents=[4.0, 2.0, 1.0])
    holes = [
        trimesh.creation.cylinder(
            radius=0.35, height=3.0, sections=64, transform=translation_matrix([x, 0, 0])
        )
        for x in (-1.3, 1.3)
    ]
    body = trimesh.boolean.difference([box, *holes], engine="manifold")
    body = trimesh.boolean.union(
        [body, trimesh.creation.cylinder(0.6, 1.6, sections=96)], engine="manifold"
    )
    bore = trimesh.creation.cylinder(0.3, 3.0, sections=64)
    side = trimesh.creation.cylinder(
        0.12, 5.0, sections=32, transform=rotation_matrix(np.pi / 2, [0, 1, 0])
    )
    body = trimesh.boolean.difference([body, bore, side], engine="manifold")
    edge = 3.0 * np.sqrt(body.area / target_vertices)
    v, f = trimesh.remesh.subdivide_to_size(body.vertices, body.faces, max_edge=edge)
    return mm.make_mesh(v, f)


SETTINGS = {
    "rule (default)": ({}, {}),
    "rule reach=4": ({"reach": 4.0}, {}),
    "rule reach=2": ({"reach": 2.0}, {}),
    "rule t=1.4": ({"t_deg": 1.4, "eps_deg": 0.7}, {}),
    "rule t=1.4 reach=4": ({"t_deg": 1.4, "eps_deg": 0.7, "reach": 4.0}, {}),
    "rule passes=2 reach=4": ({"passes": 2, "reach": 4.0}, {}),
    "optimized max_mrms=0.03": ({}, {"method": "optimized", "config": {"max_mrms": 0.03}}),
    "optimized 0.03 simplify-only": (
        {},
        {
            "method": "optimized",
            "config": {"max_mrms": 0.03, "attacks": (("quadric", 0.5), ("vtk", 0.5))},
        },
    ),
    "optimized 0.03 simplify-only 80": (
        {},
        {
            "method": "optimized",
            "config": {"max_mrms": 0.03, "attacks": (("quadric", 0.5), ("vtk", 0.5)), "steps": 80},
        },
    ),
    "optimized 0.03 80": ({}, {"method": "optimized", "config": {"max_mrms": 0.03, "steps": 80}}),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=Path, default=SHARED)
    ap.add_argument("--keys", type=int, nargs="+", default=[1])
    ap.add_argument("--only", nargs="+", help="mesh names to run (fandisk rocker-arm part)")
    ap.add_argument("--settings", nargs="+", help="setting labels to run (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "bench_cad.json")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh "
        "instead of the CAD parts, the default setting, key 1",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    sys.path.insert(0, str(ROOT))
    import meshmark_jax as mm
    from meshmark_jax import attacks
    from meshmark_jax.embedding.optimize import OptimizeConfig
    from meshmark_jax.metrics.report import distortion_report

    meshes = {
        "fandisk": lambda: mm.load_mesh(args.meshes / "fandisk.obj"),
        "rocker-arm": lambda: mm.load_mesh(args.meshes / "rocker-arm.obj"),
        "part": machined_part,
    }
    if args.smoke:
        meshes = {"spot": lambda: mm.load_mesh(mm.bundled_mesh_path())}
        args.only, args.settings, args.keys = None, ["rule (default)"], [1]
    rows = []
    for name, make in meshes.items():
        if args.only and name not in args.only:
            continue
        mesh = make()
        for label, (changes, options) in SETTINGS.items():
            if args.settings and label not in args.settings:
                continue
            params = mm.Params(**changes)
            for key in args.keys:
                t0 = time.process_time()
                call = dict(options)
                if "config" in call:
                    call["config"] = OptimizeConfig(**call["config"])
                marked = mm.embed(mesh, key, params, check=False, **call)
                cpu = time.process_time() - t0
                row = {
                    "mesh": name,
                    "vertices": mesh.n_vertices,
                    "setting": label,
                    "key": key,
                    "z": mm.detect(marked, key, params).z,
                    "mrms_pct": distortion_report(mesh, marked, max_vertices=None)["mrms_pct"],
                    "z_quadric_50": mm.detect(attacks.simplify(marked, 0.5), key, params).z,
                    "z_vtk_50": mm.detect(attacks.simplify(marked, 0.5, "vtk"), key, params).z,
                    "embed_cpu_s": cpu,
                }
                print(json.dumps(row), flush=True)
                rows.append(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
