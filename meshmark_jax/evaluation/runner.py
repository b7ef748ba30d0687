"""The experiment driver: embed many keys, attack, detect with right and wrong keys.

For each of ``n_keys`` keys k (integer key material derived from the seed, so the study is
reproducible), the mesh is embedded with key k, every attack level is applied to the marked
mesh, and the attacked mesh is tested with the correct key k and a wrong key (k + n_keys).
Each (key, level) records D_w and the calibrated z of both keys, the library's decision, and
the drift of the principal axis between the marked and the attacked mesh; every
``mrms_every``-th key also records the embedding distortion (MRMS, slow). The per-level
summaries (``results.ExperimentResult.summarise``) are ROC figures of the two score samples
(``roc``).

Work is split in blocks of keys over a ``ProcessPoolExecutor`` (``spawn`` start method, which
JAX needs). Attacked meshes have a different vertex count for every level (and slightly
different ones for every key), so each is analysed padded to a bucketed size
(``analyse(pad=True)``): one compilation per bucket and worker instead of one per mesh.
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np

from ..core.analysis import analyse
from ..core.errors import MeshmarkError
from ..core.keys import Key, stack_intervals
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..detection.detect import IllConditionedAxisWarning, detect_many
from ..embedding.embed import embed
from ..metrics import distortion as metrics
from .presets import AttackSpec, resolve_attacks
from .results import KEY_FIELDS, PER_KEY, ExperimentResult

__all__ = ["axis_angle_deg", "experiment_keys", "run_experiment"]


def experiment_keys(seed: int, n_keys: int) -> tuple[list[int], list[int]]:
    """Integer key secrets: correct key k is ``seed * 10**6 + k``, its wrong key ``+ n_keys``."""
    base = int(seed) * 10**6
    return [base + k for k in range(n_keys)], [base + n_keys + k for k in range(n_keys)]


def axis_angle_deg(a, b) -> float:
    """Sign-insensitive angle between two axes in degrees, atan2(|a x b|, |a . b|) in float64."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


@dataclass(frozen=True)
class _Job:
    mesh: Mesh
    params: Params
    attacks: list
    right: list
    wrong: list
    mrms_keys: frozenset = field(default_factory=frozenset)
    mrms_samples: int = 50_000
    embed_options: dict = field(default_factory=dict)


def _new_block(rows: int, a: int) -> dict:
    out = {name: np.full((rows, a), np.nan) for name in KEY_FIELDS}
    out["mrms_pct"] = np.full(rows, np.nan)
    out["embed_s"], out["cpu_s"] = np.zeros(rows), np.zeros(rows)
    out["attack_s"] = np.zeros((rows, a))
    out["errors"] = []
    return out


def _attack_row(job: _Job, out: dict, row: int, k: int, marked: Mesh) -> None:
    """Every attack level of ``job`` on the marked mesh of key ``k``, detected: ``out[row]``."""
    params = job.params
    intervals = stack_intervals(
        [Key.from_secret(job.right[k]), Key.from_secret(job.wrong[k])], params
    )
    marked_an = analyse(marked, params, pad=True)
    axis0 = np.asarray(marked_an.frame.axis)
    for col, (name, level, fn) in enumerate(job.attacks):
        t1 = time.perf_counter()
        try:
            attacked = marked if fn is None else fn(marked)
            an = marked_an if fn is None else analyse(attacked, params, pad=True)
        except Exception as exc:  # a failed attack is recorded, not fatal to the study
            out["errors"].append(f"key {k}, {name} {level}: {type(exc).__name__}: {exc}")
            continue
        det = detect_many(an, intervals, params, chunk=2)
        out["ratio_right"][row, col], out["ratio_wrong"][row, col] = det.ratio
        out["z_right"][row, col], out["z_wrong"][row, col] = det.z
        out["wm_right"][row, col], out["wm_wrong"][row, col] = det.watermarked
        out["n_intervals"][row, col] = det.n_intervals[0]
        out["axis_drift_deg"][row, col] = axis_angle_deg(axis0, an.frame.axis)
        out["n_vertices"][row, col] = attacked.n_vertices
        out["attack_s"][row, col] = time.perf_counter() - t1


def _run_block(job: _Job, indices: Sequence[int]) -> dict:
    """Embed, attack and detect for the keys ``indices`` of ``job``; arrays ``(len, A)``."""
    out = _new_block(len(indices), len(job.attacks))
    with warnings.catch_warnings():  # the caller's filters are left as they were
        warnings.simplefilter("ignore", IllConditionedAxisWarning)
        for row, k in enumerate(indices):
            t0, c0 = time.perf_counter(), time.process_time()
            marked = embed(job.mesh, job.right[k], job.params, check=False, **job.embed_options)
            out["embed_s"][row] = time.perf_counter() - t0
            if k in job.mrms_keys:
                out["mrms_pct"][row] = metrics.mrms(job.mesh, marked, n_samples=job.mrms_samples)
            _attack_row(job, out, row, k, marked)
            out["cpu_s"][row] = time.process_time() - c0
    return out


class _KeyBar:
    """A plain-text progress bar on stderr."""

    def __init__(self, total: int, enabled: bool, label: str = "keys"):
        self.total, self.enabled, self.label = total, enabled, label
        self.done, self.t0 = 0, time.perf_counter()
        self.last = -1.0

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter() - self.t0
        if now - self.last < 0.5 and self.done < self.total:
            return
        self.last = now
        frac = self.done / max(self.total, 1)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        eta = now / frac - now if frac > 0 else float("nan")
        sys.stderr.write(
            f"\r[{bar}] {self.done}/{self.total} {self.label}  {now:6.0f} s  eta {eta:5.0f} s "
        )
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _blocks(n: int, workers: int, max_block: int = 25) -> list[list[int]]:
    size = max(1, min(max_block, math.ceil(n / max(1, 8 * workers))))
    return [list(range(i, min(n, i + size))) for i in range(0, n, size)]


def _run_blocks(job: _Job, blocks: list[list[int]], workers: int, bar: _KeyBar) -> list:
    """Each block's ``_run_block`` result, in block order (``workers`` processes)."""
    parts: dict[int, dict] = {}
    if workers == 1:
        for i, block in enumerate(blocks):
            parts[i] = _run_block(job, block)
            bar.update(len(block))
        return [parts[i] for i in range(len(blocks))]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(_run_block, job, block): i for i, block in enumerate(blocks)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                parts[i] = fut.result()
                bar.update(len(blocks[i]))
    return [parts[i] for i in range(len(blocks))]


def _check_counts(n_keys, workers, mrms_every) -> None:
    if int(n_keys) != n_keys or n_keys < 2:
        raise MeshmarkError(f"n_keys must be an integer >= 2, got {n_keys!r}")
    if int(workers) != workers or workers < 1:
        raise MeshmarkError(f"workers must be a positive integer, got {workers!r}")
    if int(mrms_every) != mrms_every or mrms_every < 0:
        raise MeshmarkError(f"mrms_every must be an integer >= 0 (0: never), got {mrms_every}")


def _params_dict(params: Params) -> dict:
    out = {}
    for k, v in vars(params).items():
        out[k] = v if not (isinstance(v, float) and math.isinf(v)) else "inf"
    return out


def _config(mesh: Mesh, job: _Job, per_key: dict, wall: float, settings: dict) -> dict:
    """The result's ``config``: the study's settings and its timings."""
    return {
        "mesh": settings["mesh_name"],
        "n_vertices": mesh.n_vertices,
        "n_faces": mesh.n_faces,
        "n_keys": len(job.right),
        "seed": int(settings["seed"]),
        "workers": int(settings["workers"]),
        "attacks": settings["attacks"] if isinstance(settings["attacks"], str) else "custom",
        "simplifier": settings["simplifier"],
        "params": _params_dict(job.params),
        "embed_options": {k: repr(v) for k, v in job.embed_options.items()},
        "key_rule": "correct key k: Key.from_secret(seed * 10**6 + k); wrong: + n_keys",
        "mrms_every": int(settings["mrms_every"]),
        "mrms_samples": int(job.mrms_samples),
        "mrms_measured": int(np.isfinite(per_key["mrms_pct"]).sum()),
        "wall_s": wall,
        "embed_s_mean": float(per_key["embed_s"].mean()),
        "cpu_s_per_key_mean": float(per_key["cpu_s"].mean()),
        "cpu_s_per_key_median": float(np.median(per_key["cpu_s"])),
        "attack_s_mean": [float(x) for x in per_key["attack_s"].mean(axis=0)],
    }


def _job(mesh: Mesh, params: Params, specs, seed: int, n_keys: int, mrms: tuple, options):
    """What every worker needs: the mesh, settings, attacks, keys and which keys get MRMS
    (``mrms``: every how many keys, and the area samples per surface)."""
    every, samples = mrms
    right, wrong = experiment_keys(seed, n_keys)
    mrms_keys = frozenset(range(0, n_keys, every)) if every else frozenset()
    clean = Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
    return _Job(clean, params, specs, right, wrong, mrms_keys, samples, dict(options or {}))


def run_experiment(
    mesh: Mesh,
    n_keys: int = 1000,
    attacks: str | Sequence[AttackSpec] = "paper",
    params: Params | None = None,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
    *,
    simplifier: str = "quadric",
    mrms_every: int = 50,
    mrms_samples: int = 50_000,
    mesh_name: str = "mesh",
    embed_options: dict | None = None,
) -> ExperimentResult:
    """Embed ``n_keys`` keys, attack, detect with correct and wrong keys, summarise.

    Args:
        mesh: the original mesh.
        n_keys: number of keys K (correct key k = ``seed * 10**6 + k``, wrong ``+ K``).
        attacks: ``"paper"`` (simplification 0/15/30/40/50 %), ``"benchmark"`` (no attack plus
            ``attacks.standard_attack_set``) or a list of ``(name, level, callable)`` with
            ``callable: Mesh -> Mesh`` (``None``: no attack); callables must pickle
            (``functools.partial`` of module functions) when ``workers > 1``.
        params: scheme settings, ``Params()`` if omitted.
        seed: derives the keys and the random attacks' seed; the whole result is a function
            of (mesh, n_keys, attacks, params, seed).
        workers: processes (``spawn``); 1 runs in this process.
        progress: draw a progress bar on stderr.
        simplifier: for the presets: ``"quadric"``, ``"vtk"`` or ``"both"`` (paper only).
        mrms_every: measure the embedding MRMS on keys 0, mrms_every, 2 mrms_every, ...
        mrms_samples: area samples per surface for MRMS.
        embed_options: keyword arguments of ``embed`` (e.g. ``{"method": "optimized",
            "config": OptimizeConfig(max_mrms=0.01)}``).
        mesh_name: recorded in the result.

    Returns:
        ``ExperimentResult`` with per-key arrays ``(K, A)`` and per-level summaries.
    """
    params = params or Params()
    validate_mesh(mesh)
    _check_counts(n_keys, workers, mrms_every)
    specs = resolve_attacks(attacks, seed, simplifier)
    job = _job(mesh, params, specs, seed, int(n_keys), (mrms_every, mrms_samples), embed_options)
    blocks = _blocks(int(n_keys), int(workers))
    t0 = time.perf_counter()
    parts = _run_blocks(job, blocks, int(workers), _KeyBar(int(n_keys), progress))
    wall = time.perf_counter() - t0
    per_key = {name: np.concatenate([p[name] for p in parts]) for name in PER_KEY}
    errors = [e for p in parts for e in p["errors"]]
    settings = dict(
        mesh_name=mesh_name,
        seed=seed,
        workers=workers,
        attacks=attacks,
        simplifier=simplifier,
        mrms_every=mrms_every,
    )
    config = _config(mesh, job, per_key, wall, settings)
    result = ExperimentResult(config, [(n, lv) for n, lv, _ in specs], per_key, [], errors)
    result.summarise()
    return result
