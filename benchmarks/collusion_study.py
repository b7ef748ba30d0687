"""Collusion (issue 21 B): copies of one mesh marked with different keys, averaged.

    nice -n 10 python benchmarks/collusion_study.py [--meshes dilo.off stanford-bunny.obj]
        [--carriers auto|intervals|pair] [--out PATH]

Buyers who hold copies of one model, each marked with their own key (``mm.embed`` with the
defaults), average the vertex positions of 2, 3 or 5 copies (same vertices, same order: the
marks are radial moves of the same vertices). Each colluder's key is then tested on the
average with the default detector (``mm.detect``, ``search="robust"``). Subsets: pairs
(0, 1), (2, 3), (1, 4); triples (0, 1, 2), (2, 3, 4); all five. Reported per copy count:
each key's z (mean, min), how many keys are still detected at 1e-6, beside the single
copies' z (the same keys, unattacked) and a key that is in no copy (the null). ``--carriers``
is ``embed``'s (the default since 0.4.0: ``auto``, the pair where it takes; the committed
``collusion_study.json`` is of 0.3's interval mark, ``intervals``); the default detector tests
both marks, and the surface mark's own z is kept beside the combined one. Writes
benchmarks/results/collusion_study.json, or ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

MESHES = next(
    (
        p / "shared" / "meshes"
        for p in Path(__file__).resolve().parents
        if (p / "shared" / "meshes").is_dir()
    ),
    Path("shared/meshes"),
)
OUT = Path(__file__).resolve().parent / "results" / "collusion_study.json"
SUBSETS = {2: [(0, 1), (2, 3), (1, 4)], 3: [(0, 1, 2), (2, 3, 4)], 5: [(0, 1, 2, 3, 4)]}


def study(path: Path, carriers: str = "auto") -> dict:
    import meshmark_jax as mm

    mesh = mm.load_mesh(path)
    keys = [mm.Key.from_secret(f"collusion-{i}") for i in range(5)]
    outsider = mm.Key.from_secret("collusion-outsider")
    t0 = time.perf_counter()
    copies = [mm.embed(mesh, k, carriers=carriers) for k in keys]
    embed_seconds = time.perf_counter() - t0
    single = [float(mm.detect(c, k).z) for c, k in zip(copies, keys, strict=True)]
    rows = {}
    for count, subsets in SUBSETS.items():
        z, surface_z, detected, null = [], [], [], []
        for subset in subsets:
            average = mm.Mesh(np.mean([copies[i].vertices for i in subset], axis=0), mesh.faces)
            for i in subset:
                det = mm.detect(average, keys[i])
                z.append(float(det.z))
                surface_z.append(float(det.surface_z))
                detected.append(bool(det.watermarked))
            null.append(float(mm.detect(average, outsider).z))
        rows[count] = {
            "z": z,
            "z_mean": float(np.mean(z)),
            "z_min": float(np.min(z)),
            "surface_z": surface_z,
            "detected": int(sum(detected)),
            "tests": len(z),
            "outsider_z": null,
        }
    return {
        "mesh": path.name,
        "vertices": mesh.n_vertices,
        "carriers": carriers,
        "single_z": single,
        "single_z_mean": float(np.mean(single)),
        "single_z_min": float(np.min(single)),
        "averages": rows,
        "embed_seconds": embed_seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--meshes", nargs="+", default=["dilo.off", "stanford-bunny.obj"])
    parser.add_argument("--carriers", default="auto", choices=["auto", "intervals", "pair"])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    t0 = time.perf_counter()
    results = []
    for name in args.meshes:
        res = study(MESHES / name, args.carriers)
        results.append(res)
        print(
            f"{name} ({res['vertices']:,} V): one copy z mean {res['single_z_mean']:.2f} "
            f"min {res['single_z_min']:.2f}",
            flush=True,
        )
        for count, row in res["averages"].items():
            print(
                f"  average of {count}: z mean {row['z_mean']:.2f} min {row['z_min']:.2f}, "
                f"{row['detected']}/{row['tests']} keys detected, outsider z "
                f"{', '.join(f'{z:.2f}' for z in row['outsider_z'])}",
                flush=True,
            )
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"meshes": results, "subsets": SUBSETS, "seconds": time.perf_counter() - t0}, indent=2
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
