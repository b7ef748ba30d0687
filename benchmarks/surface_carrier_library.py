"""The library's surface carrier (meshmark_jax.carriers, experimental) on real meshes.

For each mesh: MRMS / Hausdorff of ``embed_surface`` at the default ``SurfaceCells()``; z of
``detect_surface`` unattacked and after isotropic re-meshing (1x, 2x the mean edge), re-scan
(2N area-uniform samples, screened Poisson depth 9), SDF extraction and 50 % quadric
simplification; the wrong-key z (``--wrong`` integer keys 10000.., ``detect_surface_many``) on
the unmarked, the marked and every attacked mesh; embed and detect times (first call, which
includes JAX's compilation of the surface moments, apart from the median of ``--repeats``
further calls) beside the default scheme's ``mm.detect`` measured in the same run.

Run: ``nice -n 10 python benchmarks/surface_carrier_library.py --meshes horse igea``;
writes ``benchmarks/results/surface_carrier_library.json`` (rows of earlier meshes are kept).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.carriers import SurfaceCells, detect_surface, detect_surface_many, embed_surface
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import z_threshold
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
RESULT = ROOT / "benchmarks" / "results" / "surface_carrier_library.json"
MESHES = {"bunny": "stanford-bunny.obj", "horse": "horse.ply", "igea": "igea.ply"}
KEY = "issue-20 surface carrier"
#: alpha 1e-6 over the two frames the detector tests
Z_DECIDE = z_threshold(0.5e-6)


def attacks(sdf: int):
    return [
        ("remesh-1x", lambda m: A.remesh_isotropic(m, 1.0)),
        ("remesh-2x", lambda m: A.remesh_isotropic(m, 2.0)),
        ("rescan-2N-d9", lambda m: A.rescan(m, n_samples=2 * m.n_vertices, depth=9)),
        (f"sdf-{sdf}", lambda m: A.sdf_extract(m, sdf)),
        ("simplify-50", lambda m: A.simplify(m, 0.5)),
    ]


def timed(fn, repeats: int) -> tuple[object, float, float]:
    """``fn()``'s value, the first call's seconds and the median of ``repeats`` more."""
    t0 = time.perf_counter()
    value = fn()
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return value, first, statistics.median(runs) if runs else first


def wrong_summary(mesh, keys, settings) -> dict:
    z = detect_surface_many(mesh, keys, settings).z
    return {
        "max": float(z.max()),
        "mean": float(z.mean()),
        "sd": float(z.std()),
        "n": len(z),
        "at_or_above_decision": int((z >= Z_DECIDE).sum()),
    }


def one_mesh(name: str, settings: SurfaceCells, sdf: int, n_wrong: int, repeats: int) -> dict:
    mesh = mm.load_mesh(SHARED / MESHES[name])
    keys = [Key.from_secret(10_000 + i) for i in range(n_wrong)]
    marked, embed_first, embed_s = timed(lambda: embed_surface(mesh, KEY, settings), repeats)
    found, detect_first, detect_s = timed(lambda: detect_surface(marked, KEY, settings), repeats)
    _, many_first, many_s = timed(lambda: detect_surface_many(marked, keys, settings), repeats)
    _, base_first, base_s = timed(lambda: mm.detect(marked, KEY), repeats)
    dist = distortion_report(mesh, marked)
    row = {
        "mesh": name,
        "n_vertices": mesh.n_vertices,
        "settings": vars(settings),
        "mrms_pct": dist["mrms_pct"],
        "hausdorff_pct": dist["hausdorff_pct"],
        "seconds": {
            "embed_first": embed_first,
            "embed": embed_s,
            "detect_first": detect_first,
            "detect": detect_s,
            f"detect_many_{n_wrong}_keys": many_s,
            "baseline_mm_detect_first": base_first,
            "baseline_mm_detect": base_s,
        },
        "unmarked": {
            "z": detect_surface(mesh, KEY, settings).z,
            "wrong": wrong_summary(mesh, keys, settings),
        },
        "unattacked": {
            "z": found.z,
            "n_cells": found.n_cells,
            "z_frames": found.z_frames,
            "wrong": wrong_summary(marked, keys, settings),
        },
    }
    print(
        name,
        {k: row[k] for k in ("n_vertices", "mrms_pct", "hausdorff_pct")},
        "z",
        round(found.z, 2),
        {k: round(v, 2) for k, v in row["seconds"].items()},
        flush=True,
    )
    for attack, run in attacks(sdf):
        t0 = time.perf_counter()
        attacked = run(marked)
        seconds = time.perf_counter() - t0
        hit = detect_surface(attacked, KEY, settings)
        row[attack] = {
            "z": hit.z,
            "watermarked": hit.watermarked,
            "n_cells": hit.n_cells,
            "z_frames": hit.z_frames,
            "n_vertices": attacked.n_vertices,
            "attack_s": seconds,
            "wrong": wrong_summary(attacked, keys, settings),
        }
        print(
            "   ",
            attack,
            f"z {hit.z:.2f}",
            f"cells {hit.n_cells}",
            f"wrong max {row[attack]['wrong']['max']:.2f}",
            f"{attacked.n_vertices} vertices",
            f"{seconds:.0f}s",
            flush=True,
        )
    return row


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=["horse"], choices=sorted(MESHES))
    parser.add_argument("--sdf", type=int, default=256)
    parser.add_argument("--wrong", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    settings = SurfaceCells()
    old = json.loads(RESULT.read_text()) if RESULT.exists() else {"rows": []}
    rows = [r for r in old["rows"] if r["mesh"] not in args.meshes]
    for name in args.meshes:
        rows.append(one_mesh(name, settings, args.sdf, args.wrong, args.repeats))
        doc = {
            "key": KEY,
            "z_decision_alpha_1e-6_two_frames": Z_DECIDE,
            "args": vars(args),
            "rows": rows,
        }
        RESULT.parent.mkdir(parents=True, exist_ok=True)
        RESULT.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")
    print("wrote", RESULT)


def _plain(value):
    """JSON for NumPy scalars and arrays."""
    return value.tolist() if isinstance(value, np.ndarray | np.generic) else str(value)


if __name__ == "__main__":
    main()
