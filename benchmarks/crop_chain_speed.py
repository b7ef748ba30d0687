"""The crop-chain mode's detection before and after session 17's host work (issue 22): the cell
search's rows cut to the reach (``local_kernel._row_span``), the sources written into their
items by slot (``local_adaptive._group_items``), each block's float64 sums without a float64
copy (``_group_finish``) and the smooth part's kernel pairs from
``local_adaptive.pairs_within`` (``local_smooth.smooth_operators``).

Warm: ``crop.detect_crop(..., early=True)`` with ``crop_mode("crop-chain")``, which is what
``mm.detect(carriers="crop-chain")`` returns, in one process, "before" (the base commit's
versions of those four functions, read with ``git show BASE:path`` and swapped in) and
"after" (this tree) interleaved, median of ``--reps`` after a first call each (wall and CPU
seconds); with ``--proposal`` a third, "proposal": "after" with two changes to
``local.local_evidence`` left to its owner (``Proposal``). Every version's parts are kept,
so that the smooth part's z per factor and the decisions can be compared; ``--stages`` first
clocks each stage (``STAGES``) in one warm call of each version, ``--cprofile`` lists the
functions with the most own time in one more (cProfile). Cold: ``meshmark
detect --key-file K --carriers crop-chain`` in a fresh process, on the suspect saved as PLY,
the base commit's tree (``git archive BASE``) and this one interleaved, median of
``--cold-reps``. Suspects (``--suspects``): ``unmarked`` (the mesh cropped 30 %, x low:
every part read), ``crop30`` and ``chain`` (the crop-chain mark of ``--key`` cropped 30 %,
or after ``crop_mode_study.chain_attack(0)``; marks are read from ``--marked-dir``,
``crop_mode_study``'s ``<stem>-<key>.npz``, else embedded now).

    python benchmarks/crop_chain_speed.py --meshes stanford-bunny.obj,horse.ply,igea.ply
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import jax.numpy as jnp  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import crop, local, local_adaptive, local_smooth  # noqa: E402
from meshmark_jax.carriers.local_adaptive import pairs_within  # noqa: E402
from meshmark_jax.carriers.local_units import PairSmoother, residual_smoother  # noqa: E402
from meshmark_jax.core.keys import Key  # noqa: E402
from meshmark_jax.core.mesh import vertex_areas  # noqa: E402
from meshmark_jax.core.params import Params  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "crop_chain_speed-s17.json"
#: the commit before session 17's changes
BASE = "6df1a85"


def _old_module(name: str, path: str, base: str):
    """The module at ``path`` (``meshmark_jax/carriers/...``) as of ``base``, loaded under
    ``name`` inside the package (so that its relative imports resolve)."""
    text = subprocess.run(
        ["git", "show", f"{base}:{path}"], capture_output=True, text=True, cwd=ROOT, check=True
    ).stdout
    spec = importlib.util.spec_from_loader(f"meshmark_jax.carriers.{name}", loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = "meshmark_jax.carriers"
    exec(compile(text, path, "exec"), module.__dict__)
    return module


class Versions:
    """Swaps the base commit's four functions in (``before``) and out (``after``)."""

    def __init__(self, base: str):
        kernel = _old_module("_old_local_kernel", "meshmark_jax/carriers/local_kernel.py", base)
        adaptive = _old_module(
            "_old_local_adaptive", "meshmark_jax/carriers/local_adaptive.py", base
        )
        adaptive._sources_many = kernel._sources_many
        self.new = (local_adaptive._group_items, local_adaptive._group_finish)
        self.new_smoother = local_smooth._smoother
        self.old = (adaptive._group_items, adaptive._group_finish)
        self.proposal = Proposal()

    def use(self, label: str) -> None:
        self.proposal.use(False)
        items, finish = self.old if label == "before" else self.new
        local_adaptive._group_items, local_adaptive._group_finish = items, finish
        if label == "before":
            local_smooth._smoother = lambda mesh, v, radius: residual_smoother(mesh, radius)
        else:
            local_smooth._smoother = self.new_smoother
        self.proposal.use(label == "proposal")


class Proposal:
    """Two changes to ``local.local_evidence`` for its owner, measured here by patching (not
    in the library): the smooth part's two kernels at 0.25 rho (``_smoother``'s at
    ``highpass`` x rho and ``smooth_operators``' outer one) built once, from
    ``local_adaptive.pairs_within`` (a memo per mesh and radius), and ``_samples``' local
    mean (two products with the smoother) taken once per evidence, not once per factor of
    rho (it does not depend on theta)."""

    def __init__(self):
        self.original = (local.residual_smoother, local._samples, local.local_evidence)
        self.smoothers, self.samples = {}, {}

    def evidence(self, *args, **kwargs):
        """``local.local_evidence`` with both memos emptied first: nothing is kept from one
        evidence (a part, a call) to the next."""
        self.smoothers.clear()
        self.samples.clear()
        return self.original[2](*args, **kwargs)

    def smoother(self, mesh, radius):
        if np.ndim(radius):  # a radius per vertex: the library's own path
            return self.original[0](mesh, radius)
        key = (id(mesh), float(radius))
        if key not in self.smoothers:
            v = np.asarray(mesh.vertices, np.float64)
            self.smoothers[key] = PairSmoother(*pairs_within(v, radius), vertex_areas(mesh))
        return self.smoothers[key]

    def samples_of(self, an, theta, smoother=None, rim=None):
        key = (id(an), id(smoother), id(rim))
        if key not in self.samples:
            self.samples[key] = self.original[1](an, theta, smoother, rim)
            return self.samples[key]
        full = np.full(an.theta.shape[0], 4.0, np.float32)
        full[: theta.shape[0]] = theta
        return self.samples[key]._replace(theta=jnp.asarray(full))

    def use(self, on: bool) -> None:  # since the lead built it (session 17), "after" has it too
        self.smoothers.clear()
        self.samples.clear()
        local.residual_smoother, local._samples, local.local_evidence = (
            (self.smoother, self.samples_of, self.evidence) if on else self.original
        )
        if on:
            local_smooth._smoother = lambda mesh, v, radius: self.smoother(mesh, radius)


def suspect(name: str, key: int, kind: str, marked_dir):
    """The suspect ``kind`` (module docstring) of the shared mesh ``name``."""
    mesh = mm.load_mesh(MESHES / name)
    if kind == "unmarked":
        return attacks.crop(mesh, 0.3, axis=0, side="low")
    import crop_mode_study

    crop_mode_study.MODE[0] = "crop-chain"
    marked = crop_mode_study.marked_mesh(name, mesh, key, marked_dir)
    if kind == "chain":
        return crop_mode_study.chain_attack(0)[1](marked)
    if kind != "crop30":
        raise SystemExit(f"unknown suspect {kind!r}")
    return attacks.crop(marked, 0.3, axis=0, side="low")


def _parts(found) -> dict:
    """The decision and each part's figures of one ``CropDetection``."""
    det = found.detection
    out = {"p": float(det.p_value), "watermarked": bool(det.watermarked)}
    out.update(carrier=str(det.carrier), p_pair=float(found.pair.p_value))
    for label in ("local", "smooth"):
        part = getattr(found, label)
        if part is not None:
            out[f"{label}_z"] = [float(z) for z in np.atleast_1d(part.z_factors)]
            out[f"{label}_p"] = float(part.p_value)
    return out


def _largest_moves(parts: dict) -> dict:
    """The largest change of each part's z over its factors, each version less "before"."""
    before = parts["before"]
    moves = {}
    for version in (v for v in parts if v != "before"):
        after = parts[version]
        for label in ("local_z", "smooth_z"):
            if label in before and label in after:
                move = np.max(np.abs(np.subtract(after[label], before[label])))
                moves[f"{version}_{label}"] = float(move)
        moves[f"{version}_same_decision"] = before["watermarked"] == after["watermarked"]
    return moves


def _cpu() -> float:
    """This process's CPU seconds (user and system, every thread): the work a call did,
    which the other processes on the machine's two cores do not change as they do the wall
    time."""
    t = os.times()
    return t.user + t.system


def warm(cut, key: int, versions: Versions, reps: int, labels) -> dict:
    settings, smooth = crop.crop_mode("crop-chain")
    run = lambda: crop.detect_crop(cut, key, Params(), settings, smooth=smooth, early=True)  # noqa: E731
    parts, times = {}, {label: [] for label in labels}
    cpu = {label: [] for label in labels}
    for label in labels:  # first calls (compilation) and each version's parts
        versions.use(label)
        parts[label] = _parts(run())
    for _ in range(reps):
        for label in labels:
            versions.use(label)
            c0, t0 = _cpu(), time.perf_counter()
            run()
            times[label].append(time.perf_counter() - t0)
            cpu[label].append(_cpu() - c0)
    versions.use("after")
    return {
        "warm_s": times,
        "warm_median_s": {k: float(np.median(v)) for k, v in times.items()},
        "warm_cpu_s": cpu,
        "warm_cpu_median_s": {k: float(np.median(v)) for k, v in cpu.items()},
        "parts": parts,
        "moves": _largest_moves(parts),
    }


#: the stages ``--stages`` clocks: (module, name, label); the local part and the smooth part
#: each call ``local.local_evidence``, whose steps these are
STAGES = (
    (crop, "detect_pair_affine", "pair"),
    (crop, "detect_local", "local part, smooth part"),
    (local, "residual_smoother", "smoother (highpass)"),
    (local, "frames_at", "local part's pass"),
    (local, "local_coordinates", "smooth part's dense pass"),
    (local, "_smooth_ops", "smooth_operators"),
    (local, "smooth_analysis", "smooth_analysis"),
    (local, "_samples", "_samples (each factor)"),
    (local, "detect_sorted", "statistics (each factor)"),
)


def _clocked(clock: dict) -> list:
    """Puts a wall clock on each of ``STAGES`` (as they are now); returns what to put back."""
    originals = []
    for module, name, label in STAGES:
        function = getattr(module, name)
        originals.append((module, name, function))

        def timed(*a, _f=function, _label=label, **k):
            t0 = time.perf_counter()
            out = _f(*a, **k)
            clock.setdefault(_label, []).append(round(time.perf_counter() - t0, 3))
            return out

        setattr(module, name, timed)
    return originals


def stages(cut, key: int, versions: Versions, labels) -> dict:
    """Each stage's wall seconds in one warm call of each version (after a first call)."""
    settings, smooth = crop.crop_mode("crop-chain")
    out = {}
    for label in labels:
        versions.use(label)  # first: the version's functions, then the clocks on them
        clock = {}
        originals = _clocked(clock)
        try:
            crop.detect_crop(cut, key, Params(), settings, smooth=smooth, early=True)
            clock.clear()
            t0 = time.perf_counter()
            crop.detect_crop(cut, key, Params(), settings, smooth=smooth, early=True)
            out[label] = {"total": round(time.perf_counter() - t0, 3), **clock}
        finally:
            for module, name, function in originals:
                setattr(module, name, function)
    versions.use("after")
    return out


def profiled(cut, key: int, versions: Versions, labels, top: int = 15) -> dict:
    """The ``top`` functions by own time (cProfile) of one warm call of each version."""
    import cProfile
    import pstats

    settings, smooth = crop.crop_mode("crop-chain")
    out = {}
    for label in labels:
        versions.use(label)
        crop.detect_crop(cut, key, Params(), settings, smooth=smooth, early=True)
        profile = cProfile.Profile()
        profile.enable()
        crop.detect_crop(cut, key, Params(), settings, smooth=smooth, early=True)
        profile.disable()
        stats = pstats.Stats(profile).stats  # (file, line, name) -> (calls, _, own, cumulative, _)
        rows = sorted(stats.items(), key=lambda item: -item[1][2])[:top]
        out[label] = [
            {"function": f"{Path(f).name}:{line}({name})", "calls": c[0], "own_s": round(c[2], 3)}
            for (f, line, name), c in rows
        ]
    versions.use("after")
    return out


def _tree(base: str, into: Path) -> Path:
    """The base commit's tree in ``into`` (``git archive``), for the cold runs."""
    data = subprocess.run(["git", "archive", base], capture_output=True, cwd=ROOT, check=True)
    with tarfile.open(fileobj=BytesIO(data.stdout)) as tar:
        tar.extractall(into, filter="data")
    return into


def cold(path: Path, keyfile: Path, tree: Path) -> dict:
    cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
    cmd += ["--key-file", str(keyfile), "--carriers", "crop-chain"]
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    return {
        "s": time.perf_counter() - t0,
        "rc": proc.returncode,
        "watermarked": "WATERMARKED" in proc.stdout,
    }


def run_suspect(name: str, kind: str, args, versions: Versions, base_tree: Path) -> dict:
    cut = suspect(name, args.key, kind, args.marked_dir)
    row = {"mesh": name, "key": args.key, "suspect": kind, "vertices": cut.n_vertices}
    row["load_before"] = os.getloadavg()[0]
    labels = ("before", "after", "proposal") if args.proposal else ("before", "after")
    if args.stages:
        row["stages_s"] = stages(cut, args.key, versions, labels)
    if args.cprofile:
        row["cprofile"] = profiled(cut, args.key, versions, labels)
    row.update(warm(cut, args.key, versions, args.reps, labels))
    with tempfile.TemporaryDirectory() as tmp:
        path, keyfile = Path(tmp) / "cut.ply", Path(tmp) / "owner.key"
        mm.save_mesh(cut, path)
        Key.from_secret(args.key).save(keyfile)
        runs = {"before": [], "after": []}
        for _ in range(args.cold_reps):
            for label, tree in (("before", base_tree), ("after", ROOT)):
                runs[label].append(cold(path, keyfile, tree))
    row["cold_cli"] = runs
    row["cold_cli_median_s"] = {k: float(np.median([r["s"] for r in v])) for k, v in runs.items()}
    row["load_after"] = os.getloadavg()[0]
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply,igea.ply")
    ap.add_argument("--key", type=int, default=20)
    ap.add_argument("--suspects", default="unmarked", help="unmarked, crop30, chain")
    ap.add_argument("--marked-dir", default=None, help="crop_mode_study's saved marks")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cold-reps", type=int, default=2)
    ap.add_argument("--base", default=BASE, help="the commit to compare against")
    ap.add_argument("--proposal", action="store_true", help="also time Proposal, warm")
    ap.add_argument("--stages", action="store_true", help="first clock each stage once")
    ap.add_argument("--cprofile", action="store_true", help="and profile one call (cProfile)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    versions = Versions(args.base)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = _tree(args.base, Path(tmp))
        for name in args.meshes.split(","):
            for kind in args.suspects.split(","):
                rows.append(run_suspect(name, kind, args, versions, base_tree))
    Path(args.out).write_text(json.dumps({"base": args.base, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
