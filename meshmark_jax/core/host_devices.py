"""The host's CPU cores as JAX devices, for the local passes' dispatches (session 18).

XLA runs a CPU program on one core (a dispatch of the crop-chain smooth part's dense kernel,
64 items of 64 targets and 512 sources, takes 0.86 s of CPU for 0.87 s of wall), and the
dispatches to one device run one after the other, so the local passes' kernels
(``local_adaptive._group_dispatch``) used one core of two. XLA can present the host as several
CPU devices (``--xla_force_host_platform_device_count``), whose programs run side by side;
the passes then send their dispatches to the devices in turn. Each item's sums are the same
program on the same inputs, so the results are the same bit for bit (checked on igea cropped
30 %: 38 dispatches of the smooth pass, 0.80-0.84 s on one device, 0.54-0.59 s on two, at load
1.6; benchmarks/RESULTS-crop-chain.md, "Session 18").

The flag must be set before JAX starts its CPU backend (its first computation), so importing
the library never sets it: the ``meshmark`` command calls ``enable`` first thing, and a
program that wants it does the same. ``MESHMARK_HOST_DEVICES`` (a count, at most one a core)
overrides the default of ``DEFAULT`` devices. The default is one (off): on the project's busy
2-core machine two devices saved no wall time and cost up to 0.9 s of CPU where no core was
free (benchmarks/RESULTS-crop-chain.md, "Session 18"), and the flag changes the persistent
compilation cache's key, so a first run recompiles; ``MESHMARK_HOST_DEVICES=2`` asks for two.
"""

from __future__ import annotations

import os

#: Environment variable: how many CPU devices ``enable`` asks XLA for (``1``: off).
ENV = "MESHMARK_HOST_DEVICES"
#: Devices by default: one (off; module docstring). Two halve the passes' kernels' wall
#: time where a second core is free; more than the cores only add threads.
DEFAULT = 1
_FLAG = "--xla_force_host_platform_device_count"


def _started() -> bool:
    """Whether JAX has started a backend already (then the flag would not be read)."""
    import sys

    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def enable(count: int | None = None) -> int:
    """Ask XLA for ``count`` CPU devices (``MESHMARK_HOST_DEVICES``, else ``DEFAULT``, at most
    the cores), by ``XLA_FLAGS``, unless the flags already name a count or JAX has started.
    Returns the count asked for (1: nothing done)."""
    if count is None:
        count = int(os.environ.get(ENV, DEFAULT))
    count = max(1, min(int(count), os.cpu_count() or 1))
    flags = os.environ.get("XLA_FLAGS", "")
    if count == 1 or _FLAG in flags or _started():
        return 1
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()
    return count


def spread() -> list:
    """The CPU devices to send the passes' dispatches to in turn: all of them where JAX has
    more than one (``enable``), else an empty list (every dispatch to the default device)."""
    import jax

    devices = jax.local_devices(backend="cpu")
    return list(devices) if len(devices) > 1 else []
