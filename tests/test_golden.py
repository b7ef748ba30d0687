"""Golden vectors: the watermarked bundled spot mesh for a fixed raw key, under both schedules.

The key schedules' golden vectors are in test_keys.py and are exact: they are integer and
IEEE float64 arithmetic in NumPy. This file pins the whole embedding, which runs through
XLA: its float32 kernels are compiled for the CPU at hand (AVX-512, AVX2 or SSE4.2 give
differently ordered sums), so the marked coordinates agree across machines only to rounding.
What is pinned:

- the set of vertices the embedding moves (exact: a vertex either crosses its threshold or
  not, and the rounding is far smaller than any margin the rule leaves);
- their marked positions to ``TOLERANCE`` of the bounding-box diagonal. Measured on one
  machine with ``XLA_FLAGS=--xla_cpu_max_isa=SSE4_2`` against its AVX2 default: at most
  7e-8 of the diagonal, while the mark moves vertices by up to 1.2e-2 of it.

A change beyond that is a change of the watermark itself: marks made before it may no longer
be detected, so regenerate ``data/golden_marked_spot.npz`` only on purpose, with a note in the
changelog. The same values hold with ``JAX_ENABLE_X64`` and ``JAX_THREEFRY_PARTITIONABLE``
on and off, because every kernel is explicitly float32 and the schedule never uses
``jax.random``.
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import meshmark_jax as mm

GOLDEN_KEY = bytes(range(32))  # raw 32-byte key material, used as it is
# Every setting spelled out, so that retuning the library defaults does not move the vector.
GOLDEN_PARAMS = dict(
    t_deg=1.4,
    eps_deg=1.4,
    b=0.6,
    min_vertices=10,
    moments="surface",
    operator="umbrella",
    target=0.5,
    reach=math.inf,
    passes=4,
)
GOLDEN_FILE = Path(__file__).with_name("data") / "golden_marked_spot.npz"
#: Largest deviation of a marked coordinate from the golden one, as a fraction of the
#: bounding-box diagonal: 14x the largest difference measured between instruction sets, and
#: below what a 0.1 % change of ``target`` moves (2.4e-6; 0.02 % moves 4.7e-7).
TOLERANCE = 1e-6

SNIPPET = f"""
import math, sys, numpy as np, jax, meshmark_jax as mm
mesh = mm.load_mesh(mm.bundled_mesh_path())
params = mm.Params(**{GOLDEN_PARAMS!r}, schedule=sys.argv[1])
np.save(sys.argv[2], mm.embed(mesh, bytes(range(32)), params).vertices)
print(jax.config.jax_enable_x64, jax.config.jax_threefry_partitionable)
""".replace("inf", "math.inf")


def golden_deviation(original: np.ndarray, marked: np.ndarray, version: str) -> float:
    """Check the moved set exactly; return the largest coordinate deviation from the golden
    positions as a fraction of the bounding-box diagonal."""
    golden = np.load(GOLDEN_FILE)
    moved = np.nonzero(np.any(marked != original, axis=1))[0]
    np.testing.assert_array_equal(moved, golden[f"{version}_moved"])
    diagonal = float(np.linalg.norm(original.max(0) - original.min(0)))
    return float(np.abs(marked[moved] - golden[f"{version}_positions"]).max()) / diagonal


@pytest.mark.parametrize("version,moved", [("v1", 603), ("v2", 533)])
def test_golden_marked_spot(spot, version, moved):
    marked = mm.embed(spot, GOLDEN_KEY, mm.Params(**GOLDEN_PARAMS, schedule=version))
    assert int(np.any(marked.vertices != spot.vertices, axis=1).sum()) == moved
    assert golden_deviation(spot.vertices, marked.vertices, version) <= TOLERANCE


def test_golden_the_same_with_x64_and_partitionable_threefry_on_and_off(spot, tmp_path):
    root = Path(__file__).resolve().parents[1]
    import jax

    here = (str(int(jax.config.jax_enable_x64)), str(int(jax.config.jax_threefry_partitionable)))
    runs = {}
    for x64 in ("0", "1"):
        for part in ("0", "1"):
            if (x64, part) == here:
                continue  # test_golden_marked_spot ran this combination in this process
            env = dict(
                os.environ,
                JAX_ENABLE_X64=x64,
                JAX_THREEFRY_PARTITIONABLE=part,
                JAX_PLATFORMS="cpu",
                PYTHONPATH=str(root),
            )
            out = tmp_path / f"{x64}{part}.npy"
            runs[x64, part] = (
                out,
                subprocess.Popen(
                    [sys.executable, "-c", SNIPPET, "v2", str(out)],
                    env=env,
                    cwd=root,
                    text=True,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                ),
            )
    flags = {"0": "False", "1": "True"}
    for (x64, part), (out, proc) in runs.items():
        printed, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        assert printed.split() == [flags[x64], flags[part]], (x64, part, printed)
        assert golden_deviation(spot.vertices, np.load(out), "v2") <= TOLERANCE, (x64, part)
