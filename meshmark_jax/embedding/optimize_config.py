"""The optimiser's settings and results: ``OptimizeConfig``, ``OptimizeCheck``, ``OptimizeResult``.

``optimize`` (the optax loop) reads an ``OptimizeConfig``; its static part (``Static``) is the
compiled step's cache key, its traced part (``Traced``) the scalars of one chunk of steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ..core.params import Params
from ..detection.detect import Detection
from .attack_maps import check_attacks

__all__ = [
    "DEFAULT_ATTACKS",
    "F32",
    "OptimizeCheck",
    "OptimizeConfig",
    "OptimizeResult",
    "Progress",
    "Static",
    "Traced",
]

F32 = jnp.float32

#: The default attack set (Loop subdivision, 4x the vertices, left out; RESULTS-optimize.md).
DEFAULT_ATTACKS = (
    ("quadric", 0.5),
    ("quadric", 0.7),
    ("vtk", 0.5),
    ("smooth", 30),
    ("noise", 0.3),
    ("quantize", 8),
)


@dataclass(frozen=True)
class OptimizeConfig:
    """Settings of the optimised embedding (frozen and hashable).

    The numeric settings (``max_mrms``, ``tau_*``, ``temperature``, ``learning_rate``) are
    traced: changing them does not recompile. ``attacks``, ``refresh_every`` and
    ``optimizer`` are static: one compiled step per distinct value (an optimizer compares by
    identity, so build it once and reuse the config).

    Attributes:
        attacks: ``((name, level), ...)`` attacks in the loop (``attack_maps.ATTACK_KINDS``);
            ``()`` optimises the unattacked z only (``fragile()``).
        max_mrms: distortion budget, MRMS in percent of the bounding-box diagonal.
        steps: optax steps (rounded up to a multiple of ``refresh_every``).
        refresh_every: steps between runs of the real attacks (and hard-z checks).
        tau_start, tau_end: sigmoid width of the soft counts, annealed geometrically.
        temperature: T of the soft minimum over the attack set (in units of z).
        learning_rate: of the default ``optax.adam`` (ignored with ``optimizer``).
        optimizer: any ``optax.GradientTransformation`` over the ``(n,)`` offsets in sigmas.
        smoothing: steps of (I + U)/2 between the variables and the offsets (``offsets``).
        init: ``"rule"`` (one G1/G2 pass, scaled to use the whole budget) or ``"zeros"``.
        verify_mrms: measure the real ``metrics.mrms`` at the end and scale down if over.
        seed: seed of the noise attack's draws.
    """

    attacks: tuple = DEFAULT_ATTACKS
    max_mrms: float = 0.01
    steps: int = 40
    refresh_every: int = 10
    tau_start: float = 0.2
    tau_end: float = 0.05
    temperature: float = 3.0
    learning_rate: float = 0.02
    optimizer: optax.GradientTransformation | None = field(default=None, compare=True)
    smoothing: int = 0
    init: str = "rule"
    verify_mrms: bool = True
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "attacks", check_attacks(self.attacks))
        for name in ("max_mrms", "tau_start", "tau_end", "temperature", "learning_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise MeshmarkError(f"{name} must be a positive number, got {value!r}")
        for name, low in (("steps", 1), ("refresh_every", 1), ("smoothing", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or value < low:
                raise MeshmarkError(f"{name} must be a positive integer, got {value!r}")
        if self.init not in ("rule", "zeros"):
            raise MeshmarkError(f"init must be 'rule' or 'zeros', got {self.init!r}")
        if self.optimizer is not None and not isinstance(
            self.optimizer, optax.GradientTransformation
        ):
            raise MeshmarkError(
                "optimizer must be an optax.GradientTransformation, got "
                f"{type(self.optimizer).__name__}"
            )

    @classmethod
    def fragile(cls, **changes) -> OptimizeConfig:
        """No attack in the loop: the unattacked z only (a mark that simplification breaks)."""
        return cls(attacks=(), **changes)

    def replace(self, **changes) -> OptimizeConfig:
        return replace(self, **changes)

    def static(self, params: Params) -> Static:
        """The hashable part that shapes the compiled step."""
        return Static(
            self.attacks,
            self.refresh_every,
            self.smoothing,
            float(params.b),
            int(params.min_vertices),
        )

    def traced(self, tau: float, budget: float) -> Traced:
        """The numeric part (a pytree of scalars) for one chunk of steps."""
        return Traced(
            jnp.asarray(tau, F32), jnp.asarray(self.temperature, F32), jnp.asarray(budget, F32)
        )

    def tau(self, chunk: int, chunks: int) -> float:
        """Sigmoid width of chunk ``chunk`` of ``chunks`` (geometric from start to end)."""
        frac = chunk / max(chunks - 1, 1)
        return float(self.tau_start * (self.tau_end / self.tau_start) ** frac)


class Static(NamedTuple):
    """Static settings of the compiled step (hashable; a change recompiles)."""

    attacks: tuple
    length: int
    smoothing: int
    b: float
    min_vertices: int


class Traced(NamedTuple):
    """Traced settings of one chunk (scalars): tau, soft-min temperature, proxy budget (%)."""

    tau: jax.Array
    temperature: jax.Array
    budget: jax.Array


class OptimizeCheck(NamedTuple):
    """One check of the optimisation (given to the ``progress`` callback).

    Attributes:
        step, total: optax steps done and planned.
        names: ``("none", "quadric 0.5", ...)``: the unattacked mesh, then the attacks.
        soft_z: soft z of each on the maps refreshed at the previous check, at its start
            (the real attacked meshes) and ``soft_z_end`` at this check (the maps' prediction
            of ``hard_z``), at that chunk's tau; NaN at the first check.
        hard_z: the detector's z on the real (attacked) meshes at this check.
        soft_z_now: the soft z of the same meshes (maps just refreshed, this iterate) at
            ``tau_end``: the soft counterpart of ``hard_z`` (noise: a fresh draw).
        mrms_proxy: the proxy MRMS (percent of the diagonal) of the current offsets.
        tau: sigmoid width of the chunk that starts here.
        best: this check is the best so far (minimum hard z over ``names``).
    """

    step: int
    total: int
    names: tuple
    soft_z: tuple
    soft_z_end: tuple
    hard_z: tuple
    soft_z_now: tuple
    mrms_proxy: float
    tau: float
    best: bool


#: The 0.2.0 name of ``OptimizeCheck`` (``core.progress.Progress`` is the stage counter).
Progress = OptimizeCheck


class OptimizeResult(NamedTuple):
    """What ``optimize`` returns.

    Attributes:
        mesh: the watermarked ``Mesh`` (same vertex order and faces).
        detection: ``detect`` on it (frame recomputed).
        best_step: the step of the kept iterate; hard_z: its check's ``dict`` name -> z;
            soft_z: the same check's soft z at ``tau_end`` (``OptimizeCheck.soft_z_now``).
        mrms: the real MRMS in percent (``metrics.mrms``), None without ``verify_mrms``.
        mrms_proxy: the proxy MRMS of the result, percent.
        history: one ``OptimizeCheck`` per check.
        seconds: wall time.
    """

    mesh: Mesh
    detection: Detection
    best_step: int
    hard_z: dict
    soft_z: dict
    mrms: float | None
    mrms_proxy: float
    history: list
    seconds: float
