"""Optimised embedding: optax moves every vertex along its ray against the real attacks.

The G1/G2 rule (eq 5) moves tail vertices by a fixed recipe. Here the per-vertex radial
offsets ``delta = x * unit`` (``unit``: the d_r scale of the vertex's interval, so ``x`` is
in sigmas) maximise a soft minimum of the detector's z over the unattacked mesh and a set of
real attacks, under a distortion budget:

.. math::

    \\max_x \\; -T \\log \\frac{1}{A + 1} \\sum_{a} \\exp(-z_{soft}(P_a(\\delta)) / T)
    \\quad \\text{s.t.} \\quad \\mathrm{MRMS}(\\delta) \\le \\text{max\\_mrms}

- ``P_a``: the attacked mesh as a function of the offsets (``attack_maps``), the real
  attacks rerun on the current mark every ``refresh_every`` steps and tied back to the input.
- ``z_soft``: ``soft.soft_ratio``, tau annealed from ``tau_start`` to ``tau_end``; at every
  refresh the hard z of the real attacked meshes is measured, the best worst-case iterate kept.
- MRMS (``metrics.mrms``, % of the diagonal) is a constraint: projection on a closed-form proxy
  (``mrms_proxy``) after every step, the real MRMS checked (and met) at the end.

The unattacked mesh's frame is held fixed. ``OptimizeConfig.fragile()`` (no attacks) is the
plain variant, only when asked for by name."""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core.errors import MeshmarkError
from ..core.keys import Key
from ..core.mesh import Mesh, validate_mesh
from ..core.operator import residual
from ..core.params import Params
from ..core.statistics import Samples, Thresholds
from ..detection.detect import detect
from ..detection.soft import soft_ratio
from ..metrics.distortion import mrms
from .attack_maps import attacked_soft_z, build_maps
from .optimize_config import (
    DEFAULT_ATTACKS,
    F32,
    OptimizeCheck,
    OptimizeConfig,
    OptimizeResult,
    Progress,
    Static,
    Traced,
)
from .optimize_problem import (
    Problem,
    build_problem,
    current_operator,
    materialise,
    mrms_proxy,
    offsets,
    project,
    rule_start,
)

__all__ = [
    "DEFAULT_ATTACKS",
    "F32",
    "compiled_check",
    "compiled_chunk",
    "optimize",
    "OptimizeCheck",
    "OptimizeConfig",
    "OptimizeResult",
    "Progress",
    "soft_minimum",
    "Static",
    "Traced",
]


def _soft_zs(x, rng, problem: Problem, maps, static: Static, tr: Traced):
    """Soft z of the unattacked mesh (fixed frame) and of every mapped attack, ``(A + 1,)``."""
    delta = offsets(x, problem, static.smoothing)
    r = problem.r0 + delta
    d = jnp.where(problem.valid, residual(current_operator(r, problem), r), 0.0)
    thresholds = Thresholds(static.b, static.min_vertices)
    zs = [
        soft_ratio(
            Samples(problem.theta, d, problem.valid), problem.intervals, thresholds, tr.tau
        ).z
    ]
    keys = jax.random.split(rng, max(len(maps), 1))
    for (name, level), amap, k in zip(static.attacks, maps, keys, strict=False):
        zs.append(
            attacked_soft_z(
                name,
                level,
                amap,
                delta,
                problem.directions,
                problem.umbrella,
                k,
                problem.intervals,
                static.b,
                tr.tau,
                static.min_vertices,
            )
        )
    return jnp.stack(zs)


def soft_minimum(z: jax.Array, temperature: jax.Array) -> jax.Array:
    """-T log mean exp(-z / T): the mean for large T, the minimum as T -> 0."""
    return -temperature * (jax.nn.logsumexp(-z / temperature) - jnp.log(z.shape[0]))


@lru_cache(maxsize=16)
def compiled_chunk(static: Static, optimizer: optax.GradientTransformation):
    """The jit-compiled chunk of ``static.length`` optax steps, built once per (static part,
    optimizer): the optimizer is closed over, never a traced or compared argument."""

    def loss(x, rng, problem, maps, tr):
        z = _soft_zs(x, rng, problem, maps, static, tr)
        return -soft_minimum(z, tr.temperature), z

    def chunk(x, opt_state, rng, problem: Problem, maps, tr: Traced):
        def one(carry, _):
            x, state, rng = carry
            rng, sub = jax.random.split(rng)
            (_, z), g = jax.value_and_grad(loss, has_aux=True)(x, sub, problem, maps, tr)
            updates, state = optimizer.update(g, state, x)
            x = project(optax.apply_updates(x, updates), problem, tr.budget, static.smoothing)
            return (x, state, rng), z

        (x, opt_state, rng), z = jax.lax.scan(one, (x, opt_state, rng), None, length=static.length)
        return x, opt_state, rng, z[0], z[-1]

    return jax.jit(chunk)


@lru_cache(maxsize=16)
def compiled_check(static: Static):
    """Soft z ``(A + 1,)`` at one iterate on freshly refreshed maps (no step; compiled once
    per static part): at tau_end it is the soft counterpart of the check's hard z."""
    return jax.jit(lambda x, rng, problem, maps, tr: _soft_zs(x, rng, problem, maps, static, tr))


_offsets_jit = jax.jit(offsets, static_argnames=("smoothing",))
_proxy_jit = jax.jit(mrms_proxy)
_project_jit = jax.jit(project, static_argnames=("smoothing", "fill"))


@lru_cache(maxsize=8)
def _default_optimizer() -> optax.GradientTransformation:
    """Adam with its learning rate in the state (traced: no recompilation per rate)."""
    return optax.inject_hyperparams(optax.adam)(learning_rate=0.02)


def _init_state(optimizer, x, config: OptimizeConfig):
    state = optimizer.init(x)
    if config.optimizer is None:
        state.hyperparams["learning_rate"] = jnp.asarray(config.learning_rate, F32)
    return state


def _initial_x(an, problem: Problem, params: Params, config: OptimizeConfig) -> jax.Array:
    """The start (zeros, or the rule's offsets in sigmas), projected onto the budget."""
    x0 = jnp.zeros_like(problem.r0) if config.init == "zeros" else rule_start(an, problem, params)
    budget = jnp.asarray(config.max_mrms, F32)
    return _project_jit(x0, problem, budget, config.smoothing, fill=True)


def _check(
    mesh: Mesh,
    an,
    problem: Problem,
    x: jax.Array,
    rng: jax.Array,
    key: Key,
    params: Params,
    config: OptimizeConfig,
) -> tuple:
    """At a check: the offsets ``(n,)``, the attacks' refreshed maps, the hard z's and the
    soft z's at ``tau_end`` on those maps (the plain frame: the one the mark is made in)."""
    delta = np.asarray(_offsets_jit(x, problem, config.smoothing), np.float64)
    marked = materialise(mesh, an, delta)
    refreshed = build_maps(
        config.attacks, marked, delta, an.norm.scale, params, problem.intervals, config.seed
    )
    hard = (float(detect(marked, key, params, search="off").z),) + tuple(
        r.hard_z for r in refreshed
    )
    maps = tuple(r.amap for r in refreshed)
    end = config.traced(config.tau_end, config.max_mrms)
    soft = compiled_check(config.static(params))(x, rng, problem, maps, end)
    return delta, maps, hard, tuple(float(v) for v in np.asarray(soft))


def _advance(step_fn, x, opt_state, rng, problem: Problem, maps, traced: Traced) -> tuple:
    """One compiled chunk of steps; the soft z's at its start and end, as floats."""
    x, opt_state, rng, z0, z1 = step_fn(x, opt_state, rng, problem, maps, traced)
    soft, soft_end = (tuple(float(v) for v in np.asarray(z)) for z in (z0, z1))
    if not np.all(np.isfinite(np.asarray(x))):
        raise MeshmarkError(
            "the optimisation diverged (non-finite offsets); lower the optimizer's learning rate"
        )
    return x, opt_state, rng, soft, soft_end


def _final(
    mesh: Mesh, an, problem: Problem, x: jax.Array, config: OptimizeConfig
) -> tuple[Mesh, np.ndarray, float | None]:
    """The marked mesh, offsets ``(n,)`` and real MRMS (None unverified) of ``x``."""
    delta = np.asarray(_offsets_jit(x, problem, config.smoothing), np.float64)
    marked = materialise(mesh, an, delta)
    measured = None
    if config.verify_mrms:
        measured = mrms(mesh, marked)
        if measured > config.max_mrms:  # the proxy was short: scale onto the real budget
            delta = delta * (0.995 * config.max_mrms / measured)
            marked = materialise(mesh, an, delta)
            measured = mrms(mesh, marked)
    return marked, delta, measured


def optimize(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    config: OptimizeConfig | None = None,
    progress: Callable[[OptimizeCheck], None] | None = None,
) -> OptimizeResult:
    """Embed by maximising the soft minimum of z over real attacks under an MRMS budget.

    Args:
        mesh: the mesh to protect (not modified).
        key: the owner's key or secret.
        params: scheme settings; ``Params()`` if omitted.
        config: ``OptimizeConfig()`` if omitted.
        progress: called with an ``OptimizeCheck`` at every check; None: silent.

    Returns:
        ``OptimizeResult`` (``.mesh`` is the watermarked mesh).
    """
    params = params or Params()
    config = config or OptimizeConfig()
    if not isinstance(config, OptimizeConfig):
        raise TypeError(f"config must be an OptimizeConfig, got {type(config).__name__}")
    validate_mesh(mesh)
    key = Key.from_secret(key)
    t0 = time.perf_counter()
    problem, an = build_problem(mesh, key, params)
    optimizer = config.optimizer or _default_optimizer()
    step_fn = compiled_chunk(config.static(params), optimizer)
    x = _initial_x(an, problem, params, config)
    opt_state = _init_state(optimizer, x, config)
    rng = jax.random.PRNGKey(config.seed)
    chunks = -(-config.steps // config.refresh_every)
    names = ("none",) + tuple(f"{n} {lv:g}" for n, lv in config.attacks)
    history, best = [], None
    soft = soft_end = (float("nan"),) * len(names)
    for k in range(chunks + 1):
        delta, maps, hard, now = _check(mesh, an, problem, x, rng, key, params, config)
        is_best = best is None or min(hard) > best[0]
        if is_best:
            best = (min(hard), k * config.refresh_every, x, hard, now)
        tau = config.tau(min(k, chunks - 1), chunks)
        event = OptimizeCheck(
            k * config.refresh_every,
            chunks * config.refresh_every,
            names,
            soft,
            soft_end,
            hard,
            now,
            float(_proxy_jit(jnp.asarray(delta, F32), problem)),
            tau,
            is_best,
        )
        history.append(event)
        if progress is not None:
            progress(event)
        if k == chunks:
            break
        x, opt_state, rng, soft, soft_end = _advance(
            step_fn, x, opt_state, rng, problem, maps, config.traced(tau, config.max_mrms)
        )
    _, best_step, x, hard, now = best
    marked, delta, measured = _final(mesh, an, problem, x, config)
    proxy = float(_proxy_jit(jnp.asarray(delta, F32), problem))
    return OptimizeResult(
        marked,
        detect(marked, key, params, search="off"),
        best_step,
        dict(zip(names, hard, strict=True)),
        dict(zip(names, now, strict=True)),
        measured,
        proxy,
        history,
        time.perf_counter() - t0,
    )
