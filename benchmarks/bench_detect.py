"""Many-key detection as users call it: ``detect_many(mesh, [Key, ...])`` end to end, beside
the kernel and two NumPy baselines, all timed in one process.

    python benchmarks/bench_detect.py            # bunny and horse x 1000 keys, igea x 10,000
    python benchmarks/bench_detect.py --quick    # spot and bunny, 200 keys
    python benchmarks/bench_detect.py --runs bunny:1000,igea:1000

Each (mesh, keys) runs in a fresh subprocess that times every method, interleaved over
``--rounds`` rounds (the machine is shared: the best round of each is kept, CPU time is
recorded beside wall time); the peak RSS (``ru_maxrss``) of the end-to-end call comes from
another subprocess that runs nothing else. Methods:

- ``end_to_end``: ``detect_many(mesh, keys)`` from a loaded ``Mesh`` and fresh ``Key``
  objects: key schedules, analysis, per-mesh structures and detection. Its ``cold`` figure is
  the first call of the process (everything compiled then, no compilation cache); the warm
  figure is the best later call, each with new ``Key`` objects (schedules built again).
- ``end_to_end_known_keys``: the same call with ``Key`` objects seen before in the process
  (their schedules are kept while they live: a list of keys tested against many meshes).
- ``detect_many``: the kernel figure: from an ``Analysis`` and prebuilt schedules (the time
  includes building the per-mesh structures); compile time is the first call minus a warm one.
- ``vmap``: ``detect_many(method="vmap")``, the plain ``vmap`` of the one-key detector.
- ``numpy_naive``: a NumPy loop over keys, each a pass over all vertices (searchsorted of
  every theta into the intervals, ``bincount`` per interval), as statistics.py does it;
  schedules and analysis given free.
- ``numpy_sorted``: theta sorted once with float64 prefix sums; per key, searchsorted of the
  interval bounds and a vectorised pass over the vertices inside the intervals; schedules and
  analysis given free.

The end-to-end row also records where its time goes (schedules, analysis, per-mesh build,
detection), each timed alone in the same process. The naive loop and vmap get one warm run on
at most 1000 keys; a 10,000-key row of theirs is that per-key time times 10,000 (marked).
vmap is skipped on igea (minutes). Results: benchmarks/results/bench_detect.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests import reference  # noqa: E402  (the NumPy reference of the formulas)

SHARED = ROOT.parent / "shared" / "meshes"
MESHES = {
    "spot": "spot.obj",
    "fandisk": "fandisk.obj",
    "bunny": "stanford-bunny.obj",
    "horse": "horse.ply",
    "igea": "igea.ply",
    "horse-x4": "horse.ply",
}
#: Meshes built from a shared one: horse with every triangle split in four (194k vertices),
#: the 200k-vertex case of the many-key target.
SUBDIVIDED = {"horse-x4"}
#: (mesh, keys) of the default run: 35-50k vertices at 1000 keys, 134k at 10,000
RUNS = "bunny:1000,horse:1000,igea:10000"


# ---------------------------------------------------------------- NumPy baselines


def _finish(count, n_neg, n_pos, tail_r, tail_l, labels, min_vertices):
    """z from per-interval counts: the reference's ``usable`` and ``score`` (eqs 14-15)."""
    use = reference.usable(labels, count, n_neg, n_pos, min_vertices)
    return reference.score(count, tail_r, tail_l, use, labels)["z"]


def _sigma_thresholds(sq_neg, n_neg, sq_pos, n_pos, b):
    """b sigma_l and b sigma_r (eqs 6-7) in float32, as the detector compares them."""
    sigma_l, sigma_r = reference.sigmas(sq_neg, n_neg, sq_pos, n_pos)
    return np.float32(b) * sigma_l.astype(np.float32), np.float32(b) * sigma_r.astype(np.float32)


def numpy_naive(theta, d, valid, iv, b, min_vertices):
    """Per key: every vertex looked up in the key's intervals, then bincounts."""
    d64 = d.astype(np.float64)
    neg, pos = d < 0, d > 0
    sq_n, sq_p = np.where(neg, d64 * d64, 0.0), np.where(pos, d64 * d64, 0.0)
    out = np.empty(iv.starts.shape[0])
    for k in range(iv.starts.shape[0]):
        starts, ends, labels = iv.starts[k], iv.ends[k], iv.labels[k]
        m = starts.shape[0]
        j = np.searchsorted(starts, theta, side="right") - 1
        jc = np.clip(j, 0, m - 1)
        idx = np.where((j >= 0) & (theta < ends[jc]) & valid, jc, m)

        def seg(w, idx=idx, m=m):
            return np.bincount(idx, weights=w, minlength=m + 1)[:m]

        count, n_neg, n_pos = seg(None), seg(neg), seg(pos)
        thr_r, thr_l = _sigma_thresholds(seg(sq_n), n_neg, seg(sq_p), n_pos, b)
        tail_r = seg(d > np.append(thr_r, np.float32(0))[idx])
        tail_l = seg(d < -np.append(thr_l, np.float32(0))[idx])
        out[k] = _finish(count, n_neg, n_pos, tail_r, tail_l, labels, min_vertices)
    return out


def numpy_sorted(theta, d, valid, iv, b, min_vertices):
    """Theta sorted once, float64 prefix sums; per key, a pass over the in-interval vertices."""
    order = np.argsort(theta[valid], kind="stable")
    th, dd = theta[valid][order], d[valid][order]
    neg, pos = dd < 0, dd > 0
    sq = dd.astype(np.float64) ** 2

    def prefix(x):
        return np.concatenate([[0.0], np.cumsum(x)])

    c_neg, c_pos = prefix(neg), prefix(pos)
    s_neg, s_pos = prefix(np.where(neg, sq, 0.0)), prefix(np.where(pos, sq, 0.0))
    out = np.empty(iv.starts.shape[0])
    for k in range(iv.starts.shape[0]):
        lo = np.searchsorted(th, iv.starts[k], side="left")
        hi = np.searchsorted(th, iv.ends[k], side="left")
        count = hi - lo
        n_neg, n_pos = c_neg[hi] - c_neg[lo], c_pos[hi] - c_pos[lo]
        thr_r, thr_l = _sigma_thresholds(
            s_neg[hi] - s_neg[lo], n_neg, s_pos[hi] - s_pos[lo], n_pos, b
        )
        offs = np.cumsum(count) - count
        x = dd[np.arange(count.sum()) + np.repeat(lo - offs, count)]
        cr = np.concatenate([[0], np.cumsum(x > np.repeat(thr_r, count))])
        cl = np.concatenate([[0], np.cumsum(x < -np.repeat(thr_l, count))])
        tail_r, tail_l = cr[offs + count] - cr[offs], cl[offs + count] - cl[offs]
        out[k] = _finish(count, n_neg, n_pos, tail_r, tail_l, iv.labels[k], min_vertices)
    return out


# ---------------------------------------------------------------- one (mesh, keys) per process


def load(mm, mesh_name: str):
    """A shared mesh by its short name; ``SUBDIVIDED`` ones split once (trimesh's subdivide)."""
    mesh = mm.load_mesh(SHARED / MESHES[mesh_name])
    if mesh_name in SUBDIVIDED:
        import trimesh

        v, f = trimesh.remesh.subdivide(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        mesh = mm.make_mesh(v, f)
    return mesh


def _clock(fn):
    w, c = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - w, time.process_time() - c, result


def worker(mesh_name: str, n_keys: int, methods: list[str], cache: Path, rounds: int) -> list:
    """Time ``methods`` on one mesh, interleaved over ``rounds`` (the machine is shared:
    each method's best round is kept, and CPU time is recorded beside wall time)."""
    import jax

    import meshmark_jax as mm
    from meshmark_jax.core.keys import LabelledIntervals
    from meshmark_jax.detection import batched

    params = mm.Params()
    mesh = load(mm, mesh_name)
    base = 10**6  # fresh Key objects per call: material from a counter never used twice

    def fresh_keys():
        nonlocal base
        base += n_keys
        return [mm.Key.from_secret(base + i) for i in range(n_keys)]

    cold = None
    if "end_to_end" in methods:  # first thing the process does: every compilation inside
        keys = fresh_keys()
        cold = _clock(lambda: mm.detect_many(mesh, keys, params))
    an = mm.analyse(mesh, params)
    jax.block_until_ready(an.d)
    with np.load(cache / "intervals.npz") as z:
        iv = LabelledIntervals(z["starts"][:n_keys], z["ends"][:n_keys], z["labels"][:n_keys])
    known = [mm.Key.from_secret(i) for i in range(1, n_keys + 1)]  # the keys of intervals.npz
    theta, d, valid = (np.asarray(a) for a in (an.theta, an.d, an.valid))
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    slow_keys = min(n_keys, 1000)  # the naive loop and vmap are timed on at most 1000 keys
    slow_iv = LabelledIntervals(*(a[:slow_keys] for a in iv))

    def run(method):
        if method == "end_to_end":
            keys = fresh_keys()
            return mm.detect_many(mesh, keys, params).z
        if method == "end_to_end_known_keys":
            return mm.detect_many(mesh, known, params).z
        if method == "detect_many":
            return mm.detect_many(an, iv, params).z
        if method == "vmap":
            return mm.detect_many(an, slow_iv, params, method="vmap").z
        if method == "numpy_naive":
            return numpy_naive(theta, d, valid, slow_iv, params.b, params.min_vertices)
        return numpy_sorted(theta, d, valid, iv, params.b, params.min_vertices)

    rows = {}
    for method in methods:  # first calls: compilation
        wall, _, z = _clock(lambda m=method: run(m))
        rows[method] = {
            "mesh": mesh_name,
            "vertices": mesh.n_vertices,
            "keys": n_keys,
            "method": method,
            "first_s": wall,
            "walls": [],
            "cpus": [],
        }
        if method == "end_to_end":  # its keys are not those of the others: no z file
            rows[method]["cold_s"], rows[method]["cold_cpu_s"] = cold[0], cold[1]
            continue
        np.save(cache / f"z-{mesh_name}-{n_keys}-{method}.npy", np.asarray(z, np.float64))
    for r in range(rounds):
        for method in methods:
            if method in ("numpy_naive", "vmap") and r > 0:
                continue  # slow: one warm run
            wall, cpu, _ = _clock(lambda m=method: run(m))
            rows[method]["walls"].append(wall)
            rows[method]["cpus"].append(cpu)
    out = []
    for method, row in rows.items():
        timed = slow_keys if method in ("numpy_naive", "vmap") else n_keys
        scale = n_keys / timed
        row["run_s"] = min(row["walls"]) * scale
        row["cpu_s"] = min(row["cpus"]) * scale
        row["compile_s"] = (
            max(row["first_s"] - min(row["walls"]), 0.0)
            if method in ("detect_many", "vmap")
            else 0.0
        )
        if timed != n_keys:
            row["extrapolated_from"] = timed
        out.append(row)
    if "detect_many" in rows:
        wall, _, sm = _clock(
            lambda: jax.block_until_ready(batched.sorted_mesh(an.theta, an.d, an.valid))
        )
        rows["detect_many"].update(build_s=wall, bucket=int(sm.prefix.shape[0] - 1))
    if "end_to_end" in rows:
        rows["end_to_end"]["parts"] = _parts(mm, batched, mesh, fresh_keys, params, rounds)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for row in out:
        row["process_peak_rss_mib"] = peak
        row["rss_before_detection_mib"] = rss_before
    return out


def _parts(mm, batched, mesh, fresh_keys, params, rounds: int) -> dict:
    """Best-of-``rounds`` wall seconds of each stage of the end-to-end call, alone."""
    import jax

    from meshmark_jax.core.keys import stack_intervals
    from meshmark_jax.core.statistics import Thresholds
    from meshmark_jax.detection.detect import check_axis

    best: dict[str, float] = {}

    def clock(name, fn):
        wall, _, out = _clock(fn)
        best[name] = min(best.get(name, wall), wall)
        return out

    for _ in range(max(rounds, 1)):
        keys = fresh_keys()
        iv = clock("schedules_s", lambda k=keys: stack_intervals(k, params))
        an = clock("analysis_s", lambda: jax.block_until_ready(mm.analyse(mesh, params, pad=True)))
        check_axis(an)
        sm = clock(
            "mesh_build_s",
            lambda a=an: jax.block_until_ready(batched.sorted_mesh(a.theta, a.d, a.valid)),
        )
        clock(
            "detection_s",
            lambda s=sm, i=iv: batched.detect_sorted(s, i, Thresholds.of(params), params=params),
        )
    return best


def memory_worker(mesh_name: str, n_keys: int, cache: Path) -> dict:
    """Peak RSS of a process that loads a mesh and runs ``detect_many(mesh, keys)`` (twice)."""
    import meshmark_jax as mm

    params = mm.Params()
    mesh = load(mm, mesh_name)
    keys = [mm.Key.from_secret(i) for i in range(1, n_keys + 1)]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for _ in range(2):
        mm.detect_many(mesh, keys, params)
    return {
        "mesh": mesh_name,
        "keys": n_keys,
        "rss_before_detection_mib": before,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


# ---------------------------------------------------------------- driver


def machine() -> dict:
    model = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = next(
            ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")
        )
    except (OSError, subprocess.CalledProcessError, StopIteration):
        pass
    import jax

    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "load_average_at_start": os.getloadavg(),
    }


def _subprocess(args: list[str]):
    cmd = [sys.executable, __file__, *args]
    res = subprocess.run(
        cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        raise SystemExit(f"worker failed: {' '.join(args)}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="spot and bunny, 200 keys")
    ap.add_argument("--runs", default=RUNS, help=f"MESH:KEYS,... (default {RUNS})")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_detect.json")
    ap.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    ap.add_argument("--memory-worker", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        mesh_name, n_keys, methods, cache, rounds = args.worker
        print(
            json.dumps(worker(mesh_name, int(n_keys), methods.split(","), Path(cache), int(rounds)))
        )
        return 0
    if args.memory_worker:
        mesh_name, n_keys, cache = args.memory_worker
        print(json.dumps(memory_worker(mesh_name, int(n_keys), Path(cache))))
        return 0

    import meshmark_jax as mm
    from meshmark_jax.core.keys import stack_intervals

    plan = "spot:200,bunny:200" if args.quick else args.runs
    runs = [(m, int(k)) for m, k in (r.split(":") for r in plan.split(","))]
    key_counts = [k for _, k in runs]
    info = machine()
    rows, memory = [], []
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp)
        t0 = time.perf_counter()
        iv = stack_intervals(range(1, max(key_counts) + 1), mm.Params())
        schedule_s = time.perf_counter() - t0
        np.savez(cache / "intervals.npz", **iv._asdict())
        print(
            f"key schedules of {max(key_counts)} keys: {schedule_s:.1f} s (host, once)",
            file=sys.stderr,
        )
        for mesh_name, n_keys in runs:
            methods = [
                "end_to_end",
                "end_to_end_known_keys",
                "detect_many",
                "numpy_sorted",
                "numpy_naive",
            ]
            if n_keys <= 1000 and mesh_name != "igea":
                methods.append("vmap")
            got = _subprocess(
                ["--worker", mesh_name, str(n_keys), ",".join(methods), tmp, str(args.rounds)]
            )
            for row in got:
                print(
                    f"  {mesh_name:8s} {n_keys:6d} {row['method']:22s} "
                    f"{row['run_s']:8.3f} s wall {row['cpu_s']:8.3f} s cpu",
                    file=sys.stderr,
                )
            rows += got
            memory.append(_subprocess(["--memory-worker", mesh_name, str(n_keys), tmp]))
            print(
                f"  {mesh_name:8s} {n_keys:6d} peak RSS {memory[-1]['peak_rss_mib']:.0f} MiB"
                f", load {os.getloadavg()[0]:.1f}",
                file=sys.stderr,
            )
        _agreement(rows, cache)
    _ratios(rows)
    report = {
        "machine": info,
        "load_average_at_end": os.getloadavg(),
        "schedule_seconds": schedule_s,
        "rows": rows,
        "memory": memory,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(table(report))
    print(f"\nwrote {args.out}")
    return 0


def _agreement(rows, cache: Path) -> None:
    """Largest |z - z(detect_many)| of each row (the baselines must give the same scores)."""
    for r in rows:
        ref = cache / f"z-{r['mesh']}-{r['keys']}-detect_many.npy"
        own = cache / f"z-{r['mesh']}-{r['keys']}-{r['method']}.npy"
        if ref.exists() and own.exists():
            a, b = np.load(ref), np.load(own)
            k = min(a.size, b.size)  # the slow methods ran on the first 1000 keys
            r["max_abs_dz_vs_detect_many"] = float(np.max(np.abs(a[:k] - b[:k])))


def _ratios(rows) -> None:
    for r in rows:
        r["ms_per_key"] = 1e3 * r["run_s"] / r["keys"]
        r["mkeyvertex_per_s"] = r["keys"] * r["vertices"] / r["run_s"] / 1e6
        same = {x["method"]: x for x in rows if x["mesh"] == r["mesh"] and x["keys"] == r["keys"]}
        for base in ("numpy_sorted", "numpy_naive"):
            if base in same:
                r[f"speedup_vs_{base}"] = same[base]["run_s"] / r["run_s"]
                r[f"cpu_speedup_vs_{base}"] = same[base]["cpu_s"] / r["cpu_s"]


def table(report) -> str:
    m = report["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores, jax {m['jax']} ({m['backend']}), "
        f"{m['date']}, load average {m['load_average_at_start'][0]:.1f} at start, "
        f"{report['load_average_at_end'][0]:.1f} at end",
        "",
        "| mesh | vertices | keys | method | cold s | compile s | run s (wall) | ms/key | "
        "M key-vertex/s | x sorted (wall / cpu) | x naive (wall / cpu) |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["rows"]:
        note = f" (timed on {r['extrapolated_from']} keys)" if "extrapolated_from" in r else ""
        cold = f"{r['cold_s']:.2f}" if "cold_s" in r else "-"
        lines.append(
            f"| {r['mesh']} | {r['vertices']} | {r['keys']} | {r['method']}{note} | {cold} | "
            f"{r['compile_s']:.2f} | {r['run_s']:.3f} | {r['ms_per_key']:.4f} | "
            f"{r['mkeyvertex_per_s']:.0f} | "
            f"{r.get('speedup_vs_numpy_sorted', float('nan')):.1f} / "
            f"{r.get('cpu_speedup_vs_numpy_sorted', float('nan')):.1f} | "
            f"{r.get('speedup_vs_numpy_naive', float('nan')):.1f} / "
            f"{r.get('cpu_speedup_vs_numpy_naive', float('nan')):.1f} |"
        )
    parts = [r for r in report["rows"] if "parts" in r]
    if parts:
        lines += [
            "",
            "| mesh | keys | end to end s | schedules s | analysis s | per-mesh build s "
            "| detection s |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in parts:
            q = r["parts"]
            lines.append(
                f"| {r['mesh']} | {r['keys']} | {r['run_s']:.3f} | "
                f"{q['schedules_s']:.3f} | {q['analysis_s']:.3f} | "
                f"{q['mesh_build_s']:.3f} | {q['detection_s']:.3f} |"
            )
    lines += [
        "",
        "| mesh | keys | RSS before detect_many MiB | peak RSS MiB |",
        "|---|---:|---:|---:|",
    ]
    for r in report["memory"]:
        lines.append(
            f"| {r['mesh']} | {r['keys']} | {r['rss_before_detection_mib']:.0f} | "
            f"{r['peak_rss_mib']:.0f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
