"""Golden vector: the watermarked bundled spot mesh for a fixed raw key, pinned by SHA-256.

The key schedule's golden vectors are in test_keys.py. This one pins the whole embedding:
the float64 bytes of the marked vertices. They are exact (no rounding), and the same with
``JAX_ENABLE_X64`` and ``JAX_THREEFRY_PARTITIONABLE`` on and off, because every kernel is
explicitly float32 and the schedule never uses ``jax.random``. A change of this hash is a
change of the watermark itself: marks made before it may no longer be detected, so update the
value only on purpose, with a note in the changelog.
"""

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import meshmark_jax as mm

GOLDEN_KEY = bytes(range(32))  # raw 32-byte key material, used as it is
# Every setting spelled out, so that retuning the library defaults does not move the vector.
GOLDEN_PARAMS = dict(t_deg=1.4, eps_deg=1.4, b=0.6, min_vertices=10, moments="surface",
                     operator="umbrella", target=0.5, reach=math.inf, passes=4)
GOLDEN_SHA256 = "aeb308af9e5585da52603f51b5b1d230e75787efe23e0be9632a4586c8004061"
GOLDEN_MOVED = 603  # vertices the embedding moves

SNIPPET = f"""
import hashlib, math, numpy as np, jax, meshmark_jax as mm
mesh = mm.load_mesh(mm.bundled_mesh_path())
marked = mm.embed(mesh, bytes(range(32)), mm.Params(**{GOLDEN_PARAMS!r}))
digest = hashlib.sha256(np.ascontiguousarray(marked.vertices, "<f8").tobytes()).hexdigest()
print(jax.config.jax_enable_x64, jax.config.jax_threefry_partitionable, digest)
""".replace("inf", "math.inf")


def vertex_hash(vertices: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(vertices, "<f8").tobytes()).hexdigest()


def test_golden_marked_spot(spot):
    marked = mm.embed(spot, GOLDEN_KEY, mm.Params(**GOLDEN_PARAMS))
    assert int(np.any(marked.vertices != spot.vertices, axis=1).sum()) == GOLDEN_MOVED
    assert vertex_hash(marked.vertices) == GOLDEN_SHA256


def test_golden_identical_with_x64_and_partitionable_threefry_on_and_off():
    root = Path(__file__).resolve().parents[1]
    import jax

    here = (str(int(jax.config.jax_enable_x64)), str(int(jax.config.jax_threefry_partitionable)))
    runs = {}
    for x64 in ("0", "1"):
        for part in ("0", "1"):
            if (x64, part) == here:
                continue  # test_golden_marked_spot ran this combination in this process
            env = dict(os.environ, JAX_ENABLE_X64=x64, JAX_THREEFRY_PARTITIONABLE=part,
                       JAX_PLATFORMS="cpu", PYTHONPATH=str(root))
            runs[x64, part] = subprocess.Popen(
                [sys.executable, "-c", SNIPPET], env=env, cwd=root, text=True,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            )
    for (x64, part), proc in runs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        flags = {"0": "False", "1": "True"}
        assert out.split() == [flags[x64], flags[part], GOLDEN_SHA256], (x64, part, out)
