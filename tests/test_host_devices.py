"""Session 18: the host's cores as JAX CPU devices (meshmark_jax/core/host_devices.py), the
local passes' dispatches sent to them in turn (``local_adaptive._group_dispatch``)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from meshmark_jax.core import host_devices

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def fresh(monkeypatch):
    """``host_devices`` as before JAX starts, two cores, no flags."""
    monkeypatch.setattr(host_devices, "_started", lambda: False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.delenv(host_devices.ENV, raising=False)
    return monkeypatch


def test_enable_asks_for_the_devices_once(fresh):
    """``enable`` adds the device count to ``XLA_FLAGS`` (at most one device a core), keeps
    the flags already there, and does nothing where the flags name a count already, where
    ``MESHMARK_HOST_DEVICES`` is 1 or where JAX has started (the flag would not be read);
    by default (no variable) it asks for nothing, and ``MESHMARK_HOST_DEVICES=2`` for two."""
    assert host_devices.enable() == 1 and "XLA_FLAGS" not in os.environ  # off by default
    fresh.setenv(host_devices.ENV, "2")
    assert host_devices.enable() == 2
    fresh.delenv(host_devices.ENV)
    fresh.setenv("XLA_FLAGS", "--xla_cpu_foo=1")
    assert host_devices.enable(8) == 2
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_foo=1 --xla_force_host_platform_device_count=2"
    assert host_devices.enable(2) == 1  # named already
    fresh.delenv("XLA_FLAGS")
    fresh.setenv(host_devices.ENV, "1")
    assert host_devices.enable() == 1 and "XLA_FLAGS" not in os.environ
    fresh.delenv(host_devices.ENV)
    fresh.setattr(host_devices, "_started", lambda: True)
    assert host_devices.enable() == 1 and "XLA_FLAGS" not in os.environ


SPREAD = """
import numpy as np
from meshmark_jax.core import host_devices
assert host_devices.enable(2) == 2
import meshmark_jax as mm
from meshmark_jax.carriers import local_adaptive as la
from meshmark_jax.carriers.local_units import (
    _oriented_normals, descriptor_radius, vertex_areas)
from meshmark_jax.carriers.crop import CROP_LOCAL
spot = mm.load_mesh(mm.bundled_mesh_path())
v = np.asarray(spot.vertices, np.float64)
args = (v, vertex_areas(spot), _oriented_normals(v, np.asarray(spot.faces)),
        descriptor_radius(spot, CROP_LOCAL))
used = set()
dispatch = la._group_dispatch
def seen(*a):
    out = dispatch(*a)
    used.update(str(next(iter(o.devices()))) for o in out)
    return out
la._group_dispatch = seen
spread = la.adaptive_sums(*args)
la.spread = lambda: []
one = la.adaptive_sums(*args)
print(len(used), max(float(np.max(np.abs(a - b))) for a, b in zip(spread, one)))
"""


def test_dispatches_spread_over_two_devices_give_the_same_sums():
    """In a process with two CPU devices (``enable(2)`` before JAX starts), the per-vertex
    pass on spot (``adaptive_sums``, the crop mode's rho per vertex) sends its dispatches to
    both devices, and its h, patch means and normals are those of every dispatch to one device
    (tol 1e-12: the same programs on the same inputs). Breaks tried: ``spread`` returning no
    device (every dispatch to the default): one device used, fails; the second device's
    dispatches given their items' sources rolled by one item (``np.roll(y[s : s + ITEMS], 1,
    axis=0)``): the sums move, fails."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("XLA_FLAGS", None)
    proc = subprocess.run(
        [sys.executable, "-c", SPREAD], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    devices, move = proc.stdout.split()
    assert int(devices) == 2
    assert float(move) < 1e-12
