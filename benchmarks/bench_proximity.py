"""The distortion report's distance search: libigl's AABB tree against the old anchor KD-tree.

    python benchmarks/bench_proximity.py                    # the scene, bunny, horse, igea
    python benchmarks/bench_proximity.py --meshes horse.ply --repeats 5

Issue 25.2: ``meshmark embed`` on a scene of ``icosphere(6)`` x 100 and ``icosphere(5)`` x 0.5
moved by (300, 0, 0) wrote its output, then hung in the report. For each case the script
embeds (rule, key 1; compile included, as in a fresh ``meshmark embed``), then times:

* ``new``: ``metrics.distortion_report(mesh, marked)`` with its defaults (the median of
  ``--repeats`` runs);
* ``old``: the same report with the distances of the anchor KD-tree, the ``proximity.py`` of
  commit ba1a630, loaded from git (one run). On the scene that would take minutes, so it is
  timed on a random subset of each side's samples, the tiny sphere's and the rest apart, and
  the whole is extrapolated from the two rates (``old_extrapolated``);
* the largest difference of the two methods' distances on the same points, and of the report's
  figures (MRMS, Hausdorff).

``cli-scene`` runs ``meshmark embed`` on the scene as a two-node glTF file (wall and CPU
seconds of the whole command, report included; the issue's target is <= 30 s).

``nested`` is the tree's own slow case: a unit sphere (``icosphere(6)``) against itself plus a
tiny sphere (``icosphere(5)``, radius 0.01) at its centre, whose 10k samples are equidistant
from every triangle of the big one. Its report is timed with ``max_seconds=NESTED_BUDGET_S``
beside the unbounded time extrapolated from 200 of those samples.

Results: benchmarks/results/bench_proximity.json; summary in benchmarks/RESULTS-speed.md.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
OLD_COMMIT = "ba1a630"  # the last proximity.py with the anchor KD-tree
SCENE = "scene"
NESTED = "nested"
CLI_SCENE = "cli-scene"
DEFAULT_CASES = (CLI_SCENE, SCENE, "stanford-bunny.obj", "horse.ply", "igea.ply", NESTED)
NESTED_BUDGET_S = 10.0
#: On the scene the old search is timed on this many samples of each kind per side.
OLD_SUBSET = 300


def _load() -> str:
    return Path("/proc/loadavg").read_text().split()[0]


def old_proximity():
    """The anchor KD-tree version of ``meshmark_jax.proximity``, loaded from git."""
    command = ["git", "show", f"{OLD_COMMIT}:meshmark_jax/proximity.py"]
    source = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    spec = importlib.util.spec_from_loader("meshmark_jax._anchor_proximity", loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = "meshmark_jax"
    exec(compile(source, f"{OLD_COMMIT}:proximity.py", "exec"), module.__dict__)
    return module


def scene_mesh():
    import trimesh

    import meshmark_jax as mm

    big = trimesh.creation.icosphere(subdivisions=6)
    big.apply_scale(100.0)
    tiny = trimesh.creation.icosphere(subdivisions=5)
    tiny.apply_scale(0.5)
    tiny.apply_translation((300.0, 0.0, 0.0))
    merged = trimesh.util.concatenate([big, tiny])
    return mm.make_mesh(np.asarray(merged.vertices), np.asarray(merged.faces))


def old_report(old, mesh, marked, metrics):
    """``distortion_report`` on the old distances: the same code, its index swapped."""
    saved = metrics.build_surface_index, metrics.distances_within
    metrics.build_surface_index = lambda target: target
    metrics.distances_within = lambda index, points, deadline=None: old.point_to_mesh_distance(
        points, index
    )
    try:
        return metrics.distortion_report(mesh, marked, max_seconds=None)
    finally:
        metrics.build_surface_index, metrics.distances_within = saved


def old_scene_seconds(old, mesh, marked, metrics) -> dict:
    """Old search on the scene, extrapolated from subsets (tiny sphere's samples, the rest)."""
    from meshmark_jax.metrics.proximity import point_to_mesh_distance

    rng = np.random.default_rng(0)
    total, worst = 0.0, 0.0
    for source, target in ((mesh, marked), (marked, mesh)):
        points = metrics.sample_surface(source, metrics.DEFAULT_SAMPLES, 0)
        near_tiny = np.linalg.norm(points - [300.0, 0.0, 0.0], axis=1) < 10.0
        t0 = time.perf_counter()
        old.point_to_mesh_distance(points[:1], target)  # the index alone
        build = time.perf_counter() - t0
        total += build
        for kind in (near_tiny, ~near_tiny):
            pick = rng.choice(np.nonzero(kind)[0], min(OLD_SUBSET, kind.sum()), replace=False)
            t0 = time.perf_counter()
            got = old.point_to_mesh_distance(points[pick], target)
            per_point = (time.perf_counter() - t0 - build) / pick.size
            total += per_point * kind.sum()
            worst = max(
                worst, float(np.abs(got - point_to_mesh_distance(points[pick], target)).max())
            )
    return {"old_extrapolated_s": total, "max_abs_distance_diff_subset": worst}


def bench_nested() -> dict:
    """The budget on the tree's slow case (see the module docstring)."""
    import trimesh

    import meshmark_jax as mm
    from meshmark_jax.metrics import distortion as metrics
    from meshmark_jax.metrics import proximity

    big = trimesh.creation.icosphere(subdivisions=6)
    tiny = trimesh.creation.icosphere(subdivisions=5, radius=0.01)
    sphere = mm.make_mesh(np.asarray(big.vertices), np.asarray(big.faces))
    nested = mm.make_mesh(
        np.concatenate([big.vertices, tiny.vertices]),
        np.concatenate([big.faces, tiny.faces + len(big.vertices)]),
    )
    index = proximity.build_surface_index(sphere)
    t0 = time.perf_counter()
    proximity.surface_distance(index, np.asarray(tiny.vertices[:200]))
    per_tiny_point = (time.perf_counter() - t0) / 200
    t0 = time.perf_counter()
    proximity.surface_distance(index, metrics.sample_surface(nested, metrics.DEFAULT_SAMPLES, 0))
    unbounded = time.perf_counter() - t0 + per_tiny_point * len(tiny.vertices)  # rough
    t0 = time.perf_counter()
    report = metrics.distortion_report(sphere, nested, max_seconds=NESTED_BUDGET_S)
    return {
        "case": NESTED,
        "vertices": nested.n_vertices,
        "faces": nested.n_faces,
        "max_seconds": NESTED_BUDGET_S,
        "bounded_report_s": time.perf_counter() - t0,
        "method": report["method"],
        "vertex_samples": report["vertex_samples"],
        "tree_s_per_tiny_point": per_tiny_point,
        "unbounded_nested_side_extrapolated_s": unbounded,
        "load": _load(),
    }


def bench_cli_scene() -> dict:
    """``meshmark embed`` of the scene as a two-node glTF file, in a fresh process."""
    import resource
    import shutil
    import tempfile

    import trimesh

    big = trimesh.creation.icosphere(subdivisions=6)
    big.apply_scale(100.0)
    tiny = trimesh.creation.icosphere(subdivisions=5)
    tiny.apply_scale(0.5)
    tiny.apply_translation((300.0, 0.0, 0.0))
    scene = trimesh.Scene()
    scene.add_geometry(big, node_name="big")
    scene.add_geometry(tiny, node_name="tiny")
    with tempfile.TemporaryDirectory() as folder:
        src = Path(folder) / "scene.glb"
        scene.export(src)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        res = subprocess.run(
            [
                shutil.which("meshmark") or "meshmark",
                "embed",
                str(src),
                str(Path(folder) / "out.glb"),
                "--key",
                "7",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = json.loads(res.stdout) if res.returncode == 0 else {}
    return {
        "case": CLI_SCENE,
        "returncode": res.returncode,
        "wall_s": wall,
        "cpu_s": after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime,
        "embed_seconds": out.get("embed_seconds"),
        "method": out.get("distortion_method"),
        "stderr_tail": res.stderr[-300:] if res.returncode else "",
        "load": _load(),
    }


def bench_case(name: str, repeats: int, old) -> dict:
    import meshmark_jax as mm
    from meshmark_jax.metrics import distortion as metrics

    if name == NESTED:
        return bench_nested()
    if name == CLI_SCENE:
        return bench_cli_scene()
    mesh = scene_mesh() if name == SCENE else mm.load_mesh(SHARED / name)
    t0 = time.perf_counter()
    marked = mm.embed(mesh, 1, check=False)
    embed_s = time.perf_counter() - t0
    times, cpu, report = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        report = metrics.distortion_report(mesh, marked)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    row = {
        "case": name,
        "vertices": mesh.n_vertices,
        "faces": mesh.n_faces,
        "embed_s_with_compile": embed_s,
        "new_report_s": statistics.median(times),
        "new_report_runs_s": times,
        "new_report_cpu_s": statistics.median(cpu),
        "method": report["method"],
        "new_mrms": report["mrms"],
        "new_hausdorff": report["hausdorff"],
        "load": _load(),
    }
    if name == SCENE:
        row.update(old_scene_seconds(old, mesh, marked, metrics))
        return row
    t0, c0 = time.perf_counter(), time.process_time()
    before = old_report(old, mesh, marked, metrics)
    row.update(
        {
            "old_report_s": time.perf_counter() - t0,
            "old_report_cpu_s": time.process_time() - c0,
            "old_mrms": before["mrms"],
            "old_hausdorff": before["hausdorff"],
            "mrms_rel_diff": abs(report["mrms"] / before["mrms"] - 1),
            "hausdorff_rel_diff": abs(report["hausdorff"] / before["hausdorff"] - 1),
        }
    )
    points = metrics.sample_surface(marked, metrics.DEFAULT_SAMPLES, 0)
    diff = np.abs(
        metrics.point_to_mesh_distance(points, mesh) - old.point_to_mesh_distance(points, mesh)
    )
    row["max_abs_distance_diff"] = float(diff.max())
    row["max_distance_diff_pct_diagonal"] = 100 * float(diff.max()) / metrics.bbox_diagonal(mesh)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--meshes",
        nargs="+",
        default=list(DEFAULT_CASES),
        help=f"shared mesh files, or {SCENE!r} for issue 25's scene",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "benchmarks/results/bench_proximity.json"))
    args = parser.parse_args()
    old = old_proximity()
    rows = []
    for name in args.meshes:
        rows.append(bench_case(name, args.repeats, old))
        print(json.dumps(rows[-1]), flush=True)
    out = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "old": f"anchor KD-tree, proximity.py of {OLD_COMMIT}",
        "new": "igl.AABB (libigl)",
        "rows": rows,
    }
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
