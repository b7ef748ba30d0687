"""Scene detection time with part candidates on their own sub-mesh (``part_analysis.py``).

The scenes of ``scene_study.py`` (the ``TIMED`` marked models among 2, 5 and 10 models,
spaced layout, the same seeds), detected in one process by the default ``mm.detect`` with
the part candidates analysed at the whole scene's size (``old``: ``SUBMESH_OPERATORS``
emptied, the session-6 path) and on their own sub-meshes (``new``), taking turns so that
both see the same load, and the plain frame alone (``search="off"``) beside them. Warm
median of ``--reps`` (the first calls apart). Writes
``benchmarks/results/scene_submesh_timing.json``; ``--smoke``: one 2-model scene, one rep.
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
import scene_study as S  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.detection import part_analysis  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "scene_submesh_timing.json"
ON = part_analysis.SUBMESH_OPERATORS


def scenes(names, sizes):
    models = {n: mm.load_mesh(S.MESHES / n) for n in S.FILLERS}
    models["bob.obj+2"] = S.with_balls(models["bob.obj"], 2)
    for name in names:
        key = 7000 + len(name)
        marked = mm.embed(models[name], key)
        pool = [models[n] for n in S.FILLERS if n != name.split("+")[0]]
        for size in sizes:
            rng = np.random.default_rng([21, 0, size, 6, len(name)])
            yield (
                f"{size} models ({name})",
                S.build_scene(marked, pool, size, "spaced", rng)[0],
                key,
            )


def timed(mesh, key, reps):
    modes = {
        "old": dict(ops=(), search="robust"),
        "new": dict(ops=ON, search="robust"),
        "plain": dict(ops=ON, search="off"),
    }
    res = {m: [] for m in modes}
    for spec in modes.values():  # first calls (compilations) apart
        part_analysis.SUBMESH_OPERATORS = spec["ops"]
        mm.detect(mesh, key, search=spec["search"])
    for _ in range(reps):
        for mode, spec in modes.items():
            part_analysis.SUBMESH_OPERATORS = spec["ops"]
            t = time.perf_counter()
            det = mm.detect(mesh, key, search=spec["search"])
            res[mode].append(time.perf_counter() - t)
            res[f"{mode}_z"] = round(float(det.z), 3)
            res[f"{mode}_frames"] = det.frames_tested
    part_analysis.SUBMESH_OPERATORS = ON
    row = {k: round(float(np.median(v)), 3) if isinstance(v, list) else v for k, v in res.items()}
    row["new_over_old"] = round(row["new"] / row["old"], 2)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")
    names, sizes = (["spot.obj"], [2]) if args.smoke else (list(S.TIMED), list(S.SIZES))
    reps = 1 if args.smoke else args.reps
    out = {}
    for name, mesh, key in scenes(names, sizes):
        out[name] = timed(mesh, key, reps) | {"n_vertices": mesh.n_vertices}
        print(name, out[name], flush=True)
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
