"""Issue 22, session 15: the crop mode's detection time, and what the dense kernel changes.

Session 14 measured ``mm.detect(..., carriers="crop")`` on igea cropped 30 % at 17.9 s (both
parts read; benchmarks/RESULTS-crop-local.md, "Session 14, final"); that mode is now
``carriers="crop-0.5"`` (``MODE``, ``crop.CROP_LOCAL_05``). Session 15 reads the
local part's five factors of rho and its centres from one pass of the exact kernels
(``local.local_evidence(method="dense")``, the default) instead of a pass at factor 1 for
the centres and one through the knots for the factors (``method="knots"``, sessions 10-14,
bit for bit). Parts (``--parts``, comma-separated):

* ``profile``: per mesh, the marked mesh cropped 30 % (x low), one warm
  ``crop.detect_crop(early=True)`` under cProfile with each method: the cumulative seconds
  of the detector's stages (``STAGES``).
* ``time``: warm, in one process, interleaved, median of ``--reps``: ``mm.detect(carriers=
  "crop-0.5")`` on the cropped copy with each method (the knots by swapping the default of
  ``local.local_evidence``) and on the marked copy (the pair decides alone); then cold:
  ``meshmark detect --carriers crop`` on the cropped copy in fresh processes, this tree and
  ``--baseline-tree`` (main's worktree, the session 14 code) interleaved, ``--cold-reps``
  each. The load (``os.getloadavg``) before and after each mesh.
* ``equiv``: per tuning mesh and key (the crop mode's mark), the unattacked copy and crops
  of 10, 30 and 50 % (``--per-key`` ends a fraction and key, as ``crop_mode_study``):
  ``crop.detect_crop`` with each method, the local z and p and the combined p; and the
  knots' local z with the vertices renumbered (``_permuted_local_z``: the kernel's own
  rounding, the scale of a change "within noise").
* ``null``: wrong keys 10^7 + i on the unmarked mesh cropped 30 % (x low) and whole: the
  local part's p with each method (``local.detect_local_many``, the evidence once a
  method), the rate of p <= 1e-2, 1e-3, 1e-4, and the largest z.

Marked meshes come from ``--marked-dir`` (``{stem}-{key}.npz``, as ``crop_mode_study``
saves them) or are embedded (``embed_report(..., carriers="crop-0.5")``). Usage:
``nice -n 19 python benchmarks/crop_speed_study.py --parts time --meshes igea.ply``;
``--smoke``: the bundled spot, every part, one rep, 20 wrong keys, no cold runs.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from crop_mode_study import end_crop  # noqa: E402
from local_triple_study import load  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import local  # noqa: E402
from meshmark_jax.carriers.crop import CROP_LOCAL_05 as CROP_LOCAL  # noqa: E402
from meshmark_jax.carriers.crop import detect_crop  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "crop_speed_study.json"
METHODS = ("dense", "knots")
#: the crop mode whose local part has five factors of rho (0.5.0's, ``crop.CROP_LOCAL_05``;
#: ``"crop"`` has since the rho merge a rho per vertex and one factor, ``local_adaptive``)
MODE = "crop-0.5"
LEVELS = (1e-2, 1e-3, 1e-4)
NULL_BASE = 10**7
#: the detector's stages the profile reports (function names, cumulative seconds)
STAGES = (
    "detect_crop",
    "detect_pair_affine",
    "local_evidence",
    "analyse",
    "descriptor_radius",
    "residual_smoother",
    "rim_band",
    "patches_at",
    "descriptor_sums",
    "_knot_pass",
    "_single_pass",
    "_sources",
    "local_residual",
    "_samples",
    "sorted_mesh",
    "detect_sorted",
)
_EVIDENCE = local.local_evidence


def use(method: str) -> None:
    """Make ``method`` the default of ``local.local_evidence`` (what ``detect_local`` and so
    ``mm.detect(carriers="crop-0.5")`` call)."""
    local.local_evidence = functools.partial(_EVIDENCE, method=method)


def load_avg() -> float:
    return float(os.getloadavg()[0])


def marked_mesh(name, mesh, key, marked_dir):
    """The crop-marked mesh of ``key``: ``{stem}-{key}.npz`` in ``marked_dir`` if there, else
    embedded (and saved there where ``marked_dir`` is given)."""
    path = Path(marked_dir) / f"{Path(name).stem}-{key}.npz" if marked_dir else None
    if path is not None and path.exists():
        got = np.load(path)
        return mm.Mesh(got["v"], got["f"])
    marked = embed_report(mesh, key, carriers=MODE).mesh
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, v=np.asarray(marked.vertices), f=np.asarray(marked.faces))
    return marked


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def part_profile(name, cut, key) -> list:
    rows = []
    for method in METHODS:
        use(method)
        detect_crop(cut, key, local=CROP_LOCAL, early=True)  # warm: compilation, first reads
        prof = cProfile.Profile()
        prof.enable()
        detect_crop(cut, key, local=CROP_LOCAL, early=True)
        prof.disable()
        stats = pstats.Stats(prof).stats  # {(file, line, fn): (cc, nc, tt, ct, callers)}
        stages = {}
        for (_, _, fn), (_, calls, _, cumulative, _) in stats.items():
            if fn in STAGES:
                seconds, count = stages.get(fn, (0.0, 0))
                stages[fn] = (seconds + cumulative, count + calls)
        row = {"mesh": name, "method": method, "load": load_avg()}
        row["stages"] = {fn: {"s": s, "calls": c} for fn, (s, c) in stages.items()}
        print(f"  profile {method}: " + ", ".join(f"{k} {v[0]:.2f}" for k, v in stages.items()))
        rows.append(row)
    use("dense")
    return rows


def _cli(tree: Path, path: Path, key) -> float:
    cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
    cmd += ["--key", str(key), "--carriers", MODE]
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    seconds = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: not detected (the CLI's exit code)
        raise RuntimeError(f"{tree}: {proc.stderr[-2000:]}")
    return seconds


def part_time(name, marked, cut, key, args) -> dict:
    fns = {
        "crop30-dense": ("dense", lambda: mm.detect(cut, key, carriers=MODE)),
        "crop30-knots": ("knots", lambda: mm.detect(cut, key, carriers=MODE)),
        "marked-dense": ("dense", lambda: mm.detect(marked, key, carriers=MODE)),
        # the crop mode of main since the rho merge (a rho per vertex, one factor): its own
        # path (local_adaptive), timed here on the same suspect, not a mark of its own
        "crop30-rho": ("dense", lambda: mm.detect(cut, key, carriers="crop")),
    }
    row = {"mesh": name, "key": key, "vertices": cut.n_vertices, "load_before": load_avg()}
    first = {}
    for label, (method, fn) in fns.items():
        use(method)
        first[label] = _timed(fn)
    times = {label: [] for label in fns}
    for _ in range(args.reps):
        for label, (method, fn) in fns.items():
            use(method)
            times[label].append(_timed(fn))
    use("dense")
    row.update(first_s=first, times_s=times)
    row["median_s"] = {k: float(np.median(v)) for k, v in times.items()}
    if args.cold_reps:
        cold = {"this": [], "baseline": []}
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "cropped.ply"
            mm.save_mesh(cut, path)
            for _ in range(args.cold_reps):
                cold["this"].append(_cli(ROOT, path, key))
                cold["baseline"].append(_cli(Path(args.baseline_tree), path, key))
        row["cold_cli_s"] = cold
        row["cold_median_s"] = {k: float(np.median(v)) for k, v in cold.items()}
    row["load_after"] = load_avg()
    print(f"  time {json.dumps(row)}", flush=True)
    return row


def crop_attacks(index: int, per_key: int, fractions):
    """``crop_mode_study``'s crops of a key: ``per_key`` ends a fraction, shared over keys."""
    out = [("none", lambda m: m)]
    for j, fraction in enumerate(fractions):
        out += [end_crop(fraction, per_key * index + s + 2 * j) for s in range(per_key)]
    return out


def _permuted_local_z(mesh, key) -> float:
    """The knots' local z on the same mesh with its vertices renumbered (a fixed
    permutation): other blocks and chunks, so other float32 rounding; the size of a change
    the kernel's own rounding makes (the scale ``equiv`` compares the methods' change to)."""
    perm = np.random.default_rng(0).permutation(mesh.n_vertices)
    inverse = np.argsort(perm)
    moved = mm.Mesh(np.asarray(mesh.vertices)[perm], inverse[np.asarray(mesh.faces)])
    evidence = _EVIDENCE(moved, CROP_LOCAL, method="knots")
    return float(local.detect_local_many(moved, [key], CROP_LOCAL, evidence=evidence).z[0])


def part_equiv(name, mesh, keys, args, fractions) -> list:
    rows = []
    for index, key in enumerate(keys):
        marked = marked_mesh(name, mesh, key, args.marked_dir)
        for attack, fn in crop_attacks(index, args.per_key, fractions):
            attacked = fn(marked)
            row = {"mesh": name, "key": key, "attack": attack}
            for method in METHODS:
                use(method)
                got = detect_crop(attacked, key, local=CROP_LOCAL)
                row[method] = {
                    "p": float(got.detection.p_value),
                    "local_z": float(got.local.z),
                    "local_p": float(got.local.p_value),
                    "factor": float(got.local.factor),
                    "z_factors": [float(z) for z in got.local.z_factors],
                }
            row["knots_permuted_z"] = float(_permuted_local_z(attacked, key))
            use("dense")
            dz = row["dense"]["local_z"] - row["knots"]["local_z"]
            print(f"  {name} key {key} {attack}: dz {dz:+.3f} {row['dense']}", flush=True)
            rows.append(row)
    return rows


def part_null(name, mesh, args) -> list:
    rows = []
    keys = [NULL_BASE + i for i in range(args.null_keys)]
    suspects = (("crop30-x-low", attacks.crop(mesh, 0.3, axis=0, side="low")), ("whole", mesh))
    for label, suspect in suspects:
        for method in METHODS:
            t0 = time.perf_counter()
            evidence = _EVIDENCE(suspect, CROP_LOCAL, method=method)
            p, z = [], []
            for lo in range(0, len(keys), args.null_block):
                got = local.detect_local_many(
                    suspect, keys[lo : lo + args.null_block], CROP_LOCAL, evidence=evidence
                )
                p.append(np.asarray(got.p_value))
                z.append(np.asarray(got.z))
            p, z = np.concatenate(p), np.concatenate(z)
            row = {"mesh": name, "suspect": label, "method": method, "trials": len(keys)}
            row["rate"] = {str(a): float(np.mean(p <= a)) for a in LEVELS}
            row.update(max_z=float(z.max()), seconds=time.perf_counter() - t0)
            print(f"  null {row}", flush=True)
            rows.append(row)
    return rows


def summarize(paths) -> str:
    """Markdown: per mesh and attack class the local z change (dense - knots) beside the
    knots' change on renumbered vertices, and the detections at 1e-6; the null's rates."""
    docs = [json.loads(Path(path).read_text()) for path in paths]
    rows = [r for d in docs for r in d["equiv"]]
    lines = []
    if rows:
        lines += [
            "| mesh | attack | trials | dz median | dz max abs | renumbered: dz max abs | "
            "detected at 1e-6 dense / knots |",
            "|---|---|---|---|---|---|---|",
        ]
        for mesh in dict.fromkeys(r["mesh"] for r in rows):
            for cls in ("none", "crop10", "crop30", "crop50"):
                got = [r for r in rows if r["mesh"] == mesh and r["attack"].split("-")[0] == cls]
                if not got:
                    continue
                dz = np.array([r["dense"]["local_z"] - r["knots"]["local_z"] for r in got])
                dp = np.array([r["knots_permuted_z"] - r["knots"]["local_z"] for r in got])
                hits = [sum(r[m]["p"] <= 1e-6 for r in got) for m in METHODS]
                lines.append(
                    f"| {mesh.split('.')[0]} | {cls} | {len(got)} | {np.median(dz):+.3f} | "
                    f"{np.abs(dz).max():.3f} | {np.abs(dp).max():.3f} | {hits[0]} / {hits[1]} |"
                )
    nulls = [r for d in docs for r in d["null"]]
    if nulls:
        lines += ["", "| mesh | suspect | method | trials | <= 1e-2 | <= 1e-3 | <= 1e-4 | max z |"]
        lines.append("|---|---|---|---|---|---|---|---|")
        for r in nulls:
            rate = " | ".join(f"{r['rate'][str(a)]:.5f}" for a in LEVELS)
            lines.append(
                f"| {r['mesh'].split('.')[0]} | {r['suspect']} | {r['method']} | {r['trials']} | "
                f"{rate} | {r['max_z']:.2f} |"
            )
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply,igea.ply")
    ap.add_argument("--keys", default="20", help="comma-separated integer keys")
    ap.add_argument("--parts", default="profile,time", help="profile,time,equiv,null")
    ap.add_argument("--marked-dir", default=None)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cold-reps", type=int, default=3)
    ap.add_argument("--baseline-tree", default="/work/main", help="the code to time cold beside")
    ap.add_argument("--per-key", type=int, default=2)
    ap.add_argument("--null-keys", type=int, default=5000)
    ap.add_argument("--null-block", type=int, default=500)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--smoke", action="store_true", help="spot, every part, tiny")
    ap.add_argument("--summarize", nargs="+", default=None, help="result files: print tables")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize))
        return 0
    fractions = (0.1, 0.3, 0.5)
    if args.smoke:
        args.meshes, args.keys, args.parts = "spot.obj", "20", "profile,time,equiv,null"
        args.reps, args.cold_reps, args.per_key = 1, 0, 1
        args.null_keys, args.null_block, fractions = 20, 10, (0.3,)
    parts = args.parts.split(",")
    result = {"args": vars(args), "profile": [], "time": [], "equiv": [], "null": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = [int(k) for k in args.keys.split(",")]
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices, load {load_avg():.2f}", flush=True)
        if "profile" in parts or "time" in parts:
            marked = marked_mesh(name, mesh, keys[0], args.marked_dir)
            cut = attacks.crop(marked, 0.3, axis=0, side="low")
            if "profile" in parts:
                result["profile"] += part_profile(name, cut, keys[0])
            if "time" in parts:
                result["time"].append(part_time(name, marked, cut, keys[0], args))
        if "equiv" in parts:
            result["equiv"] += part_equiv(name, mesh, keys, args, fractions)
        if "null" in parts:
            result["null"] += part_null(name, mesh, args)
        out.write_text(json.dumps(result, indent=1))
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
