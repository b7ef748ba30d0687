"""Scene detection time against the detector without scene parts (issue 21, session 8).

The scenes of ``scene_submesh_timing.py`` (the ``TIMED`` marked models of ``scene_study.py``
among 2, 5 and 10 models, spaced layout, the same seeds), detected by the default
``mm.detect`` in two modes taking turns in one process (so that both see the same load):

- ``before``: this package with no scene parts (``candidates.part_candidates`` returns
  nothing, no sub-mesh path): the candidates of the detector before issue 21 (plain,
  largest, main, trimmed), on today's code.
- ``after``: this package as it is.

Each call is timed by the wall clock and by the process's CPU time (all threads; less
disturbed by other work on a shared machine); a row gives the warm median and minimum of
``--reps`` (the first calls apart) and the per-call ratio after / before (median over the
reps of the ratio of the two calls made next to each other).

``--baseline-ref REF`` also times ``before`` on the package of git ``REF`` (``git archive``
into a temporary folder, run in a subprocess on the same saved scenes): the detector as it
stood, without this session's speed-ups of the code both modes share.

Writes ``benchmarks/results/scene_detect_timing.json``; ``--smoke``: one 2-model scene.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
OUT = Path(__file__).resolve().parent / "results" / "scene_detect_timing.json"


def set_mode(mode: str) -> None:
    """``before``: no scene parts, no sub-mesh path; ``after``: the package's defaults."""
    from meshmark_jax.detection import candidates, part_analysis

    if not hasattr(candidates, "_s8_parts"):
        candidates._s8_parts = candidates.part_candidates
        part_analysis._s8_ops = part_analysis.SUBMESH_OPERATORS
    before = mode == "before"
    candidates.part_candidates = (lambda *a: []) if before else candidates._s8_parts
    part_analysis.SUBMESH_OPERATORS = () if before else part_analysis._s8_ops


def one_call(mesh, key):
    import meshmark_jax as mm

    w, c = time.perf_counter(), time.process_time()
    det = mm.detect(mesh, key)
    return time.perf_counter() - w, time.process_time() - c, det


def timed(mesh, key, reps: int, modes=("before", "after")) -> dict:
    for mode in modes:  # first calls (compilations) apart
        set_mode(mode)
        one_call(mesh, key)
    res: dict = {m: {"wall": [], "cpu": []} for m in modes}
    for _ in range(reps):
        for mode in modes:
            set_mode(mode)
            wall, cpu, det = one_call(mesh, key)
            res[mode]["wall"].append(wall)
            res[mode]["cpu"].append(cpu)
            res[mode]["z"] = round(float(det.z), 3)
            res[mode]["frames"] = det.frames_tested
            res[mode]["frame"] = det.frame
    set_mode("after")
    for mode in modes:
        for clock in ("wall", "cpu"):
            ts = res[mode][clock]
            res[mode][f"{clock}_median"] = round(float(np.median(ts)), 4)
            res[mode][f"{clock}_min"] = round(float(np.min(ts)), 4)
    if len(modes) == 2:
        for clock in ("wall", "cpu"):
            pair = np.array(res["after"][clock]) / np.array(res["before"][clock])
            res[f"ratio_{clock}"] = round(float(np.median(pair)), 3)
        res["ratio_wall_min"] = round(res["after"]["wall_min"] / res["before"]["wall_min"], 3)
    return res


def scene_list(smoke: bool):
    import scene_study as S
    from scene_submesh_timing import scenes

    names, sizes = (["spot.obj"], [2]) if smoke else (list(S.TIMED), list(S.SIZES))
    return list(scenes(names, sizes))


def baseline(ref: str, folder: Path, reps: int) -> dict:
    """``before`` on the package of git ``ref``, in a subprocess on the saved scenes."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(
            ["git", "-C", str(repo), "archive", ref, "meshmark_jax"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        env = {**os.environ, "PYTHONPATH": tmp}
        cmd = [sys.executable, __file__, "--saved", str(folder), "--reps", str(reps)]
        done = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_saved(folder: Path, reps: int) -> int:
    """The ``before`` mode alone on saved scenes (the ``--baseline-ref`` subprocess)."""
    import meshmark_jax as mm

    warnings.simplefilter("ignore")
    out = {}
    for path in sorted(folder.glob("*.npz")):
        data = np.load(path)
        mesh = mm.Mesh(data["vertices"], data["faces"])
        out[str(data["name"])] = timed(mesh, int(data["key"]), reps, modes=("before",))["before"]
    print(json.dumps(out))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--reps", type=int, default=9)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--baseline-ref", default=None, help="git ref of the package for 'before'")
    p.add_argument("--saved", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    if args.saved is not None:
        return run_saved(args.saved, args.reps)
    warnings.simplefilter("ignore")
    reps = 2 if args.smoke else args.reps
    out: dict = {"load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, mesh, key) in enumerate(scene_list(args.smoke)):
            row = timed(mesh, key, reps) | {"n_vertices": mesh.n_vertices}
            out[name] = row
            print(name, json.dumps(row, default=str)[:400], flush=True)
            np.savez(
                Path(tmp) / f"{i:02d}.npz",
                vertices=mesh.vertices,
                faces=mesh.faces,
                key=key,
                name=name,
            )
        if args.baseline_ref:
            base = baseline(args.baseline_ref, Path(tmp), reps)
            for name, row in base.items():
                out[name]["before_ref"] = row
                out[name]["ratio_wall_vs_ref"] = round(
                    out[name]["after"]["wall_median"] / row["wall_median"], 3
                )
                print(name, "vs", args.baseline_ref, out[name]["ratio_wall_vs_ref"], flush=True)
    out["load_after"] = os.getloadavg()
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
