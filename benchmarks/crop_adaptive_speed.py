"""Session 16: the crop mode's local part with a rho per vertex, before and after its speed-up.

``mm.detect(..., carriers="crop")`` on a marked copy cropped 30 % (x low, so that the local
part is read) spent most of its time in two steps of ``local_adaptive``: the residual
smoother's pairs (``adaptive_pairs``: a Python generator over k-d tree balls and a hashed
``np.unique``) and the per-vertex descriptor pass (``adaptive_sums``: a host loop over the
blocks, each block's chunks dispatched one by one). The baseline is that code as it was at
``--baseline-rev`` (``local_adaptive.py`` and the ``local_kernel.py`` it imports, loaded from
git into this process and swapped in for ``local_adaptive.adaptive_sums`` and
``adaptive_pairs``, and ``local_kernel._sources``; the cold runs use an extract of that
revision's package). Parts
(``--parts``, comma-separated):

* ``profile``: one warm ``mm.detect(carriers="crop")`` under cProfile with each code: the
  cumulative seconds of the stages in ``STAGES``.
* ``equiv``: per mesh, with each code: the radii's h, the patch means and axes, the
  residual's centres, the smoother applied to a fixed vector, the local z of the marked and
  of the unmarked copy (``local.detect_local``; and of the marked copy with its vertices
  renumbered, the scale of the kernel's own rounding) and ``mm.detect``'s p; the largest
  changes.
* ``time``: warm, in one process, interleaved, median of ``--reps``: ``mm.detect(carriers=
  "crop")`` with each code and ``carriers="crop-0.5"`` beside them; then ``meshmark detect
  --key-file K --carriers crop`` as a cold process on the copy saved as PLY, this tree and
  the baseline's extract interleaved, ``--cold-reps`` each after a first run of each (which
  may fill the persistent compilation cache, ``core.compile_cache``; kept apart); the load
  before and after.

Marked meshes: ``{stem}-{key}.npz`` in ``--marked-dir`` (``crop_mode_study``'s format), else
embedded now (``embed_report(..., carriers="crop")``, minutes on igea). Usage::

    nice -n 19 python benchmarks/crop_adaptive_speed.py --marked-dir /tmp/s16speed/marked
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import local, local_adaptive, local_kernel  # noqa: E402
from meshmark_jax.carriers.crop import CROP_LOCAL  # noqa: E402
from meshmark_jax.carriers.local_centre import frames_at  # noqa: E402
from meshmark_jax.carriers.local_units import (  # noqa: E402
    descriptor_radius,
    residual_smoother,
    shape_patches,
)
from meshmark_jax.core.keys import Key  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "crop_adaptive_speed-s16.json"
#: the detector's stages the profile reports (function names, cumulative seconds)
STAGES = (
    "detect_crop",
    "detect_pair_affine",
    "local_evidence",
    "analyse",
    "descriptor_radius",
    "residual_smoother",
    "adaptive_pairs",
    "adaptive_sums",
    "_adaptive_pass",
    "_single_finish",
    "boundary_vertices",
    "local_residual",
    "_samples",
    "sorted_mesh",
    "detect_sorted",
)
#: what the baseline swaps in: (module, name); ``local_kernel._sources`` is what the
#: one-radius and five-factor passes call (session 16 made it a call of ``_sources_many``)
SWAPPED = (
    (local_adaptive, "adaptive_sums"),
    (local_adaptive, "adaptive_pairs"),
    (local_kernel, "_sources"),
)


def baseline_module(rev: str) -> types.ModuleType:
    """``local_adaptive`` as it was at ``rev``, importing ``local_kernel`` as it was then."""

    def source(name):
        path = f"{rev}:meshmark_jax/carriers/{name}.py"
        return subprocess.run(
            ["git", "-C", str(ROOT), "show", path], capture_output=True, text=True, check=True
        ).stdout

    modules = {}
    for name, text in (
        ("_baseline_kernel", source("local_kernel")),
        (
            "_baseline_adaptive",
            source("local_adaptive").replace(".local_kernel", "._baseline_kernel"),
        ),
    ):
        module = types.ModuleType(f"meshmark_jax.carriers.{name}")
        module.__package__ = "meshmark_jax.carriers"
        sys.modules[module.__name__] = module
        exec(compile(text, f"{rev}:{name}", "exec"), module.__dict__)
        modules[name] = module
    return modules["_baseline_adaptive"]


@contextlib.contextmanager
def code(which: str, baseline: types.ModuleType):
    """Run the block with ``which`` (``"new"``: this tree; ``"baseline"``) in place."""
    saved = [(module, name, getattr(module, name)) for module, name in SWAPPED]
    if which == "baseline":
        for module, name in SWAPPED:
            setattr(module, name, getattr(baseline, name))
    try:
        yield
    finally:
        for module, name, fn in saved:
            setattr(module, name, fn)


def load_avg() -> float:
    return float(os.getloadavg()[0])


def copies(name: str, key: int, marked_dir: str | None):
    """The unmarked mesh, and the marked and unmarked copies cropped 30 % (x low)."""
    from meshmark_jax.carriers.default import embed_report

    mesh = mm.load_mesh(MESHES / name)
    path = Path(marked_dir) / f"{Path(name).stem}-{key}.npz" if marked_dir else None
    if path is not None and path.exists():
        got = np.load(path)
        marked = mm.Mesh(got["v"], got["f"])
    else:
        marked = embed_report(mesh, key, carriers="crop").mesh
    cut = attacks.crop(marked, 0.3, axis=0, side="low")
    return cut, attacks.crop(mesh, 0.3, axis=0, side="low")


def part_profile(cut, key, baseline) -> dict:
    out = {}
    for which in ("baseline", "new"):
        with code(which, baseline):
            mm.detect(cut, key, carriers="crop")  # warm: compilation, first reads
            prof = cProfile.Profile()
            prof.enable()
            mm.detect(cut, key, carriers="crop")
            prof.disable()
        stats = pstats.Stats(prof).stats
        cumulative = {}
        for (_, _, fn), (_, _, _, ct, _) in stats.items():
            if fn in STAGES:
                cumulative[fn] = max(cumulative.get(fn, 0.0), ct)
        out[which] = cumulative
    return out


def renumbered(mesh):
    """``mesh`` with its vertices renumbered (a fixed permutation): other blocks and items,
    so other float32 rounding; the size of a change the kernel's own rounding makes."""
    perm = np.random.default_rng(0).permutation(mesh.n_vertices)
    inverse = np.argsort(perm)
    return mm.Mesh(np.asarray(mesh.vertices)[perm], inverse[np.asarray(mesh.faces)])


def _read(cut, clean, key, baseline, which) -> dict:
    with code(which, baseline):
        rho = descriptor_radius(cut, CROP_LOCAL)
        h, mean, normal = shape_patches(cut, rho)
        centres = frames_at(cut, CROP_LOCAL, [rho])[1]
        x = np.random.default_rng(0).normal(size=cut.n_vertices)
        smoothed = residual_smoother(cut, CROP_LOCAL.highpass * rho) @ x
        found = mm.detect(cut, key, carriers="crop")
        return {
            "rho": rho,
            "h": h,
            "mean": mean,
            "normal": normal,
            "centres": centres,
            "smoothed": smoothed,
            "z_local": float(local.detect_local(cut, key, CROP_LOCAL).z),
            "z_local_renumbered": float(local.detect_local(renumbered(cut), key, CROP_LOCAL).z),
            "z_local_unmarked": float(local.detect_local(clean, key, CROP_LOCAL).z),
            "p": float(found.p_value),
            "watermarked": bool(found.watermarked),
        }


def part_equiv(cut, clean, key, baseline) -> dict:
    old, new = (_read(cut, clean, key, baseline, w) for w in ("baseline", "new"))
    rho = old["rho"]
    theta = [np.degrees(np.arctan(r["h"] / CROP_LOCAL.h0)) for r in (old, new)]
    moved = np.abs(theta[1] - theta[0])
    tilt = 1.0 - np.abs(np.sum(old["normal"] * new["normal"], axis=1))
    return {
        "theta_deg_max": float(np.nanmax(moved)),
        "theta_deg_p99": float(np.nanquantile(moved, 0.99)),
        "h_max": float(np.nanmax(np.abs(new["h"] - old["h"]))),
        "mean_over_rho_max": float(np.max(np.abs(new["mean"] - old["mean"]).max(1) / rho)),
        "axis_tilt_max": float(np.nanmax(tilt)),
        "centre_over_rho_max": float(np.max(np.abs(new["centres"] - old["centres"]).max(1) / rho)),
        "smoothed_max": float(np.max(np.abs(new["smoothed"] - old["smoothed"]))),
        "z_local": [old["z_local"], new["z_local"]],
        "z_local_renumbered": [old["z_local_renumbered"], new["z_local_renumbered"]],
        "z_local_unmarked": [old["z_local_unmarked"], new["z_local_unmarked"]],
        "p": [old["p"], new["p"]],
        "watermarked": [old["watermarked"], new["watermarked"]],
    }


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def cold(tree: Path, path: Path, keyfile: Path) -> dict:
    cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
    cmd += ["--key-file", str(keyfile), "--carriers", "crop"]
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    seconds = time.perf_counter() - t0
    return {"s": seconds, "rc": proc.returncode, "watermarked": "WATERMARKED" in proc.stdout}


def part_time(cut, key, baseline, base_tree: Path, args) -> dict:
    def detect(which, carriers="crop"):
        with code(which, baseline):
            return mm.detect(cut, key, carriers=carriers)

    fns = {
        "baseline": lambda: detect("baseline"),
        "new": lambda: detect("new"),
        "crop-0.5 baseline": lambda: detect("baseline", "crop-0.5"),
        "crop-0.5 new": lambda: detect("new", "crop-0.5"),
    }
    found = {label: bool(fn().watermarked) for label, fn in fns.items()}  # first calls
    times = {label: [] for label in fns}
    load_before = load_avg()
    for _ in range(args.reps):
        for label, fn in fns.items():
            times[label].append(_timed(fn))
    row = {
        "watermarked": found,
        "warm_s": times,
        "warm_median_s": {k: float(np.median(v)) for k, v in times.items()},
        "load_before_warm": load_before,
        "load_after_warm": load_avg(),
    }
    with tempfile.TemporaryDirectory() as tmp:
        path, keyfile = Path(tmp) / "cut.ply", Path(tmp) / "owner.key"
        mm.save_mesh(cut, path)
        Key.from_secret(key).save(keyfile)
        first = {"baseline": cold(base_tree, path, keyfile), "new": cold(ROOT, path, keyfile)}
        runs = {"baseline": [], "new": []}  # after a first run each: the compile cache filled
        for _ in range(args.cold_reps):
            runs["baseline"].append(cold(base_tree, path, keyfile))
            runs["new"].append(cold(ROOT, path, keyfile))
    row["cold_cli_first"] = first
    row["cold_cli"] = runs
    row["cold_cli_median_s"] = {k: float(np.median([r["s"] for r in v])) for k, v in runs.items()}
    row["load_after_cold"] = load_avg()
    return row


def extract(rev: str, where: Path) -> Path:
    """The package at ``rev``, extracted under ``where`` (the cold baseline's tree)."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "meshmark_jax"], capture_output=True, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return where


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply,igea.ply")
    ap.add_argument("--key", type=int, default=20)
    ap.add_argument("--marked-dir", default=None, help="saved marks, {stem}-{key}.npz")
    ap.add_argument("--parts", default="equiv,profile,time")
    ap.add_argument("--baseline-rev", default="5de87f1", help="the code before session 16")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cold-reps", type=int, default=2)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    parts = args.parts.split(",")
    baseline = baseline_module(args.baseline_rev)
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    result = {"commit": commit, "baseline_rev": args.baseline_rev, "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = extract(args.baseline_rev, Path(tmp))
        for name in args.meshes.split(","):
            cut, clean = copies(name, args.key, args.marked_dir)
            row = {"mesh": name, "key": args.key, "vertices_after_crop": cut.n_vertices}
            row["load_start"] = load_avg()
            if "equiv" in parts:
                row["equiv"] = part_equiv(cut, clean, args.key, baseline)
            if "profile" in parts:
                row["profile_s"] = part_profile(cut, args.key, baseline)
            if "time" in parts:
                row["time"] = part_time(cut, args.key, baseline, base_tree, args)
            print(json.dumps(row), flush=True)
            result["rows"].append(row)
            Path(args.out).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
