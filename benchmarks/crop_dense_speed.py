"""Session 16 part 2: the dense multi-radius descriptor pass without its host loop.

``local_dense.descriptor_sums(..., method="auto")`` (was ``local_kernel``'s) at up to
``DENSE_RADII`` radii now runs ``local_dense.dense_pass`` (the per-vertex pass's grouped
loop, ``local_adaptive._adaptive_pass``). The baseline is ``local_kernel.py`` as it was at
``--baseline-rev``, loaded from git into this process and swapped in for
``local_dense.descriptor_sums`` (its callers import it at call time). Parts (``--parts``,
comma-separated):

* ``equiv``: on each mesh of ``--meshes`` and 1, 4 and 5 radii (the median-edge rho times
  ``crop.CROP_LOCAL_05``'s factors), h, the patch means (over rho) and the normals
  (1 - |n . n'|) with each code; and ``local.detect_local``'s z on the mesh cropped 30 %
  (x low, unmarked) with ``CROP_SMOOTH`` / ``smooth_key(20)`` and with ``CROP_LOCAL_05``.
* ``time``: igea cropped 30 % (unmarked), warm, interleaved in one process, median of
  ``--reps``: the smooth part (``detect_local(m, smooth_key(20), CROP_SMOOTH)``) and
  ``mm.detect(m, 20, carriers="crop-0.5")``, each code; the load before and after.
* ``chain``: as ``time``, for ``mm.detect(m, 20, carriers="crop-chain")`` alone.
* ``pass``: the same igea, ``descriptor_sums`` alone at 1 and at 4 radii (the median-edge
  rho times ``CROP_SMOOTH``'s factors), warm, interleaved, each code, ``--reps`` runs.

Usage::

    nice -n 19 python benchmarks/crop_dense_speed.py --parts equiv,time
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import local_dense  # noqa: E402
from meshmark_jax.carriers.crop import CROP_LOCAL_05, CROP_SMOOTH, smooth_key  # noqa: E402
from meshmark_jax.carriers.local import detect_local  # noqa: E402
from meshmark_jax.carriers.local_units import (  # noqa: E402
    LocalUnits,
    _oriented_normals,
    descriptor_radius,
)
from meshmark_jax.core.mesh import vertex_areas  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "crop_dense_speed-s16.json"


def baseline_kernel(rev: str) -> types.ModuleType:
    """``local_kernel`` as it was at ``rev``, as a module of its own."""
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:meshmark_jax/carriers/local_kernel.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    module = types.ModuleType("meshmark_jax.carriers._baseline_kernel")
    module.__package__ = "meshmark_jax.carriers"
    sys.modules[module.__name__] = module
    exec(compile(text, f"{rev}:local_kernel", "exec"), module.__dict__)
    return module


@contextlib.contextmanager
def code(which: str, baseline: types.ModuleType):
    """Run the block with ``which`` (``"new"``: this tree; ``"baseline"``) in place."""
    saved = local_dense.descriptor_sums
    if which == "baseline":
        local_dense.descriptor_sums = baseline.descriptor_sums
    try:
        yield
    finally:
        local_dense.descriptor_sums = saved


def load_avg() -> float:
    return float(os.getloadavg()[0])


def part_equiv(names, baseline) -> dict:
    out = {}
    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        v = np.asarray(mesh.vertices, np.float64)
        arrays = (v, vertex_areas(mesh), _oriented_normals(v, mesh.faces))
        rho = descriptor_radius(mesh, LocalUnits())
        row = {"n": int(mesh.n_vertices)}
        for count in (1, 4, 5):
            radii = [rho * g for g in CROP_LOCAL_05.search_factors[:count]]
            got = {}
            for which in ("baseline", "new"):
                with code(which, baseline):
                    got[which] = local_dense.descriptor_sums(*arrays, radii, patches=True)
            (h0, m0, n0), (h1, m1, n1) = got["baseline"], got["new"]
            row[f"radii_{count}"] = {
                "h_max": float(np.nanmax(np.abs(h1 - h0))),
                "h_p999": float(np.nanquantile(np.abs(h1 - h0), 0.999)),
                "h_scale_p50": float(np.nanmedian(np.abs(h0))),
                "mean_max_over_rho": float(np.nanmax(np.linalg.norm(m1 - m0, axis=1)) / rho),
                "normal_max_tilt": float(np.nanmax(1 - np.abs(np.sum(n1 * n0, axis=1)))),
            }
        cut = attacks.crop(mesh, 0.3, axis=0, side="low")
        for label, key, settings in (
            ("smooth", smooth_key(20), CROP_SMOOTH),
            ("crop-0.5", 20, CROP_LOCAL_05),
        ):
            z = {}
            for which in ("baseline", "new"):
                with code(which, baseline):
                    z[which] = float(detect_local(cut, key, settings).z)
            row[f"z_{label}"] = z
        out[name] = row
        print(name, json.dumps(row), flush=True)
    return out


def part_time(reps: int, baseline, chain: bool = False) -> dict:
    mesh = attacks.crop(mm.load_mesh(MESHES / "igea.ply"), 0.3, axis=0, side="low")
    runs = {
        "smooth": lambda: detect_local(mesh, smooth_key(20), CROP_SMOOTH),
        "crop-0.5": lambda: mm.detect(mesh, 20, carriers="crop-0.5"),
    }
    if chain:  # ``--parts chain``: the whole crop-chain detection instead
        runs = {"crop-chain": lambda: mm.detect(mesh, 20, carriers="crop-chain")}
    times = {f"{label}/{which}": [] for label in runs for which in ("baseline", "new")}
    load_before = load_avg()
    for which in ("baseline", "new"):  # warm: compilations, first reads
        with code(which, baseline):
            for fn in runs.values():
                fn()
    for _ in range(reps):
        for label, fn in runs.items():
            for which in ("baseline", "new"):
                with code(which, baseline):
                    start = time.perf_counter()
                    fn()
                    times[f"{label}/{which}"].append(time.perf_counter() - start)
        print({k: round(t[-1], 2) for k, t in times.items()}, flush=True)
    return {
        "n": int(mesh.n_vertices),
        "reps": reps,
        "seconds": times,
        "median": {k: float(np.median(t)) for k, t in times.items()},
        "load_before": load_before,
        "load_after": load_avg(),
    }


def part_pass(reps: int, baseline) -> dict:
    mesh = attacks.crop(mm.load_mesh(MESHES / "igea.ply"), 0.3, axis=0, side="low")
    v = np.asarray(mesh.vertices, np.float64)
    arrays = (v, vertex_areas(mesh), _oriented_normals(v, mesh.faces))
    rho = descriptor_radius(mesh, LocalUnits())
    sets = {"1": [rho], "4": [rho * g for g in CROP_SMOOTH.search_factors]}
    times = {f"{k}/{which}": [] for k in sets for which in ("baseline", "new")}
    load_before = load_avg()
    for rep in range(reps + 1):  # the first round warms (compilations), not kept
        for label, radii in sets.items():
            for which in ("baseline", "new"):
                with code(which, baseline):
                    start = time.perf_counter()
                    local_dense.descriptor_sums(*arrays, radii, patches=True)
                    if rep:
                        times[f"{label}/{which}"].append(time.perf_counter() - start)
    return {
        "seconds": times,
        "median": {k: float(np.median(t)) for k, t in times.items()},
        "load_before": load_before,
        "load_after": load_avg(),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--parts", default="equiv,time", help="equiv,time,chain,pass")
    parser.add_argument("--meshes", default="fish.off,stanford-bunny.obj")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--baseline-rev", default="6fb9732")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
    baseline = baseline_kernel(args.baseline_rev)
    parts = args.parts.split(",")
    result = {"baseline_rev": args.baseline_rev, "date": time.strftime("%Y-%m-%d %H:%M UTC")}
    if "equiv" in parts:
        result["equiv"] = part_equiv(args.meshes.split(","), baseline)
    if "time" in parts:
        result["time"] = part_time(args.reps, baseline)
    if "chain" in parts:
        result["time"] = part_time(args.reps, baseline, chain=True)
    if "pass" in parts:
        result["pass"] = part_pass(args.reps, baseline)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    for part in ("time", "pass"):
        print(part, json.dumps(result.get(part, {}).get("median", {}), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
