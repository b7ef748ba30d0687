"""Key schedules in bulk (``keys.stack_intervals``): v2 and v1 against the 0.1.0 loop and the
hash floors.

    python benchmarks/bench_schedules.py             # 10,000 keys, 3 rounds

One process, methods interleaved over rounds (best kept, CPU time beside wall time):

- ``loop_0.1.0``: one ``hmac.new`` per uniform, the schedule built step by step (timed on
  100 keys and scaled);
- ``bulk v1``: ``stack_intervals`` of new ``Key`` objects with ``Params(schedule="v1")`` (one
  PBKDF2-HMAC-SHA256 C call per key, the recursion as one running sum);
- ``bulk v2``: the same with the default schedule v2 (one SHAKE-256 call per key);
- ``bulk v2, known keys``: the same ``Key`` objects again (their rows are kept while they
  live);
- ``sha256 floor (v1)``: hashlib's SHA-256 over as many 64-byte blocks as stream v1 compresses
  (two per uniform: the inner and the outer hash of HMAC), what any exact implementation of
  v1 costs on this CPU with OpenSSL's code;
- ``shake256 floor (v2)``: one ``hashlib.shake_256`` call per key producing the bytes stream
  v2 needs, nothing else.

Results: benchmarks/results/bench_schedules.json.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.core import keys as keys_module  # noqa: E402


def loop_schedule(material: bytes, params) -> np.ndarray:
    """The 0.1.0 construction (labels only returned; the work is the same)."""
    t, eps = params.t, params.eps

    def u(k):
        digest = hmac.new(
            material, keys_module.SCHEDULE_DOMAIN + k.to_bytes(8, "big"), "sha256"
        ).digest()
        return (int.from_bytes(digest[:8], "big") >> 11) * 2.0**-53

    labels, theta, m = [], eps * u(0), 0
    while theta < math.pi:
        labels.append(1 if u(1 + 2 * m) < 0.5 else -1)
        theta, m = theta + t + eps * u(2 + 2 * m), m + 1
    return np.array(labels, np.int8)


def _clock(fn):
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keys", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_schedules.json")
    args = ap.parse_args(argv)
    params = mm.Params()
    v1 = params.replace(schedule="v1")
    n = args.keys
    steps = min(params.max_intervals + 1, keys_module.likely_intervals(params))
    blocks = n * 2 * (1 + 2 * steps)
    data = bytes(64 * blocks)
    counter = [10**7]

    def fresh():
        counter[0] += n
        return [mm.Key.from_secret(counter[0] + i) for i in range(n)]

    def shake_floor(materials):
        return [
            hashlib.shake_256(b"meshmark-jax/schedule/v2" + m).digest(8 * (1 + 2 * steps))
            for m in materials
        ]

    known = fresh()
    keys_module.stack_intervals(known, params)
    materials = [k.material for k in known]
    loop_keys = materials[:100]
    v1_keys = min(n, 1000)  # v1 is ~30x slower: timed on at most 1000 keys and scaled
    methods = {
        "loop_0.1.0": (lambda: [loop_schedule(m, v1) for m in loop_keys], n / 100),
        "bulk v1": (lambda: keys_module.stack_intervals(fresh()[:v1_keys], v1), n / v1_keys),
        "bulk v2": (lambda: keys_module.stack_intervals(fresh(), params), 1.0),
        "bulk v2, known keys": (lambda: keys_module.stack_intervals(known, params), 1.0),
        "sha256 floor (v1)": (lambda: hashlib.sha256(data).digest(), 1.0),
        "shake256 floor (v2)": (lambda: shake_floor(materials), 1.0),
    }
    best = {k: [math.inf, math.inf] for k in methods}
    load = [os.getloadavg()[0]]
    for _ in range(args.rounds):
        for name, (fn, scale) in methods.items():
            wall, cpu = _clock(fn)
            best[name] = [min(best[name][0], wall * scale), min(best[name][1], cpu * scale)]
    load.append(os.getloadavg()[0])
    rows = {
        k: {"wall_s": w, "cpu_s": c, "us_per_key_wall": 1e6 * w / n, "us_per_key_cpu": 1e6 * c / n}
        for k, (w, c) in best.items()
    }
    report = {
        "keys": n,
        "uniforms_per_key": 1 + 2 * steps,
        "sha256_blocks": blocks,
        "cpu_count": os.cpu_count(),
        "load_average": load,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"{n} keys, {1 + 2 * steps} uniforms per key, load {load[0]:.1f} -> {load[1]:.1f}\n")
    print("| method | s (wall) | s (cpu) | us/key wall | us/key cpu |\n|---|---:|---:|---:|---:|")
    for k, r in rows.items():
        print(
            f"| {k} | {r['wall_s']:.3f} | {r['cpu_s']:.3f} | {r['us_per_key_wall']:.0f} | "
            f"{r['us_per_key_cpu']:.0f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
