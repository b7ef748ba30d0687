"""Optimised embedding: optax decides how far each vertex moves along its ray.

The G1/G2 rule (``rule.py``) moves every tail vertex by a fixed recipe. Here the per-vertex
radial offsets ``delta = x * unit`` (``unit``: the d_r scale of the vertex's interval, so ``x``
is in sigmas) minimise

.. math::

    L(x) = D(\\delta) - \\lambda \\, \\mathbb{E}_\\pi \\big[ z_{soft}(\\pi(r_0 + \\delta)) \\big]

- ``D`` is what a viewer (and Metro's MRMS) sees, in units of (0.01 % of the bounding-box
  diagonal)^2: the area-weighted mean of the squared *normal* component of the offset,
  (delta_i n_i . u_i)^2 (a radial step along a ray that grazes the surface barely moves it),
  plus ``smooth_weight`` times the area-weighted mean of (delta - U delta)^2, with U the
  umbrella (1-ring mean) whatever ``params.operator`` is: the Laplacian of the displacement
  field, so spikes cost more than smooth bumps, which are also what survives a
  simplification. (With a wider H, (delta - H delta) would be the change of d_r itself,
  the very signal.)
- ``z_soft`` is ``soft.soft_ratio``'s z; the expectation over perturbations ``pi`` is taken
  only with ``robust=True`` (otherwise ``pi`` is the identity): each step draws ``samples``
  random, differentiable attacks: radial noise, a few Laplacian (U) smoothing steps of r, a
  small tilt of the principal axis (theta recomputed, so vertices change interval), a
  widened neighbourhood operator ((1 - c) H + c H^2, the coarser 1-ring a simplification
  leaves) and a random share of vertices dropped from the statistics.

The frame is held fixed while optimising (radial offsets of this size tilt it by far less
than an interval). So is H for ``"umbrella"``; the ``"ball"`` weights (vertex areas and
distances) follow the offsets, recomputed from the positions at every step: held fixed,
they let the optimiser build a mark that the detector, rebuilding H on the marked mesh,
mostly does not see (spot: z 7.7 with the input's H, 3.4 with the marked mesh's). The
result is moved in the input coordinates, the frame recomputed and
the real (hard) detection reported. The step is one ``jax.jit`` of ``check_every`` optax
updates (``lax.scan``), compiled once per mesh size and settings.
"""

from __future__ import annotations

import math
import sys
import time
from functools import lru_cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .analysis import analyse, connectivity, neighbourhood_operator
from .detect import detect
from .errors import MeshmarkError
from .keys import Key, LabelledIntervals, labelled_intervals
from .mesh import Mesh, validate_mesh
from .operator import (
    Neighbourhood,
    ball_neighbourhood,
    build_neighbourhood,
    neighbour_mean,
    residual,
    ring_mask,
)
from .params import Params
from .rule import radial_move, rule_offsets
from .score import detection_arrays
from .soft import soft_ratio
from .statistics import Samples, Thresholds, interval_index, interval_statistics, per_vertex

F32 = jnp.float32


class Problem(NamedTuple):
    """Fixed data of one optimisation (a pytree; normalised coordinates, ``(n,)`` fields).

    Attributes:
        r0: radii before embedding; theta: polar angles; valid: vertices in the statistics.
        directions: ``(n, 3)`` unit vectors from the centroid (to tilt the axis).
        axis: ``(3,)`` principal axis.
        unit: scale of the offsets (sigma of the vertex's interval, else the global RMS d_r).
        area: vertex area / total area (sums to 1).
        normal_cos: |n_i . u_i|, the share of a radial step that moves the surface.
        diag: bounding-box diagonal (normalised units), scalar.
        op: the neighbourhood operator H of ``params`` (operator and radius), built once on
            the input mesh (the offsets are ~1e-4 of its size).
        umbrella: the 1-ring mean U, for the Laplacian in ``D`` and the smoothing attack
            (the same object as ``op`` when ``params.operator`` is ``"umbrella"``).
        intervals: the key's labelled intervals.
        ball: for ``params.operator == "ball"``, what its weights depend on, so that H
            follows the offsets (``current_operator``); else None (H is fixed).
    """

    r0: jax.Array
    theta: jax.Array
    valid: jax.Array
    directions: jax.Array
    axis: jax.Array
    unit: jax.Array
    area: jax.Array
    normal_cos: jax.Array
    diag: jax.Array
    op: Neighbourhood
    umbrella: Neighbourhood
    intervals: LabelledIntervals
    ball: BallGeometry | None = None


class BallGeometry(NamedTuple):
    """The geometry the ball operator's weights follow (a pytree, normalised coordinates).

    Attributes:
        center: ``(3,)`` the fixed frame's centre; a vertex sits at
            ``center + r * direction``.
        faces: ``(f, 3) int32`` the mesh's faces (vertex areas).
        radius: scalar, ``params.radius``.
        ring: ``(e,) float32`` 1 where the operator's pair is a mesh edge.
    """

    center: jax.Array
    faces: jax.Array
    radius: jax.Array
    ring: jax.Array


def current_operator(r: jax.Array, problem: Problem) -> Neighbourhood:
    """H at radii ``r (n,)``: ``problem.op``, or for the ball its weights recomputed from
    the positions ``center + r * direction`` (the pairs stay those of ``problem.op``)."""
    if problem.ball is None:
        return problem.op
    ball = problem.ball
    vertices = ball.center + r[:, None] * problem.directions
    op = problem.op
    return ball_neighbourhood(vertices, ball.faces, op.senders, op.receivers, op.valid,
                              ball.radius, ball.ring)  # fmt: skip


class Settings(NamedTuple):
    """Static settings of the compiled step (hashable; a change recompiles)."""

    b: float
    min_vertices: int
    robust: bool
    samples: int
    smooth_steps: int
    check_every: int


class Weights(NamedTuple):
    """Numeric settings, traced (a change does not recompile), all scalars."""

    tau: jax.Array
    lam: jax.Array
    smooth_weight: jax.Array
    noise: jax.Array
    smooth_max: jax.Array
    tilt_rad: jax.Array
    drop: jax.Array
    coarsen: jax.Array


@lru_cache(maxsize=8)
def default_optimizer(learning_rate: float = 0.05) -> optax.GradientTransformation:
    """``optax.adam(learning_rate)``, cached so repeated calls reuse the compiled step."""
    return optax.adam(learning_rate)


def vertex_geometry(vertices: np.ndarray, faces: np.ndarray, center: np.ndarray):
    """Vertex areas (one third of the incident triangles) and |cos| normal-to-ray, host.

    Args:
        vertices: ``(n, 3)`` positions; faces: ``(f, 3)``; center: ``(3,)``.

    Returns:
        ``area (n,)`` summing to 1 and ``normal_cos (n,)`` in [0, 1].
    """
    v = np.asarray(vertices, np.float64)
    tri = v[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 A n per face
    n = v.shape[0]
    area = np.zeros(n)
    normal = np.zeros((n, 3))
    fa = 0.5 * np.linalg.norm(cross, axis=1)
    for k in range(3):
        np.add.at(area, faces[:, k], fa / 3.0)
        np.add.at(normal, faces[:, k], cross)
    total = area.sum()
    area = area / total if total > 0 else np.full(n, 1.0 / n)
    x = v - center
    nn = np.linalg.norm(normal, axis=1) * np.linalg.norm(x, axis=1)
    cos = np.abs(np.einsum("ij,ij->i", normal, x)) / np.where(nn > 0, nn, 1.0)
    return area.astype(np.float32), np.where(nn > 0, cos, 1.0).astype(np.float32)


def interval_unit(samples: Samples, intervals: LabelledIntervals, thresholds: Thresholds):
    """Per-vertex d_r scale: RMS of (sigma_l, sigma_r) of its interval, else the global RMS."""
    theta, d, valid = samples
    stats = interval_statistics(samples, intervals, thresholds)
    idx = interval_index(theta, valid, intervals)
    glob = jnp.sqrt(jnp.sum(jnp.where(valid, d * d, 0.0)) / jnp.maximum(jnp.sum(valid), 1))
    sig = jnp.sqrt(0.5 * (stats.sigma_l**2 + stats.sigma_r**2))
    sig = jnp.where(stats.count > 0, sig, glob)
    unit = per_vertex(sig, idx, glob)
    return jnp.where(unit > 0, unit, jnp.maximum(glob, 1e-9))


def distortion(delta: jax.Array, problem: Problem, smooth_weight: float) -> jax.Array:
    """D(delta) in (0.01 % of the bbox diagonal)^2: normal offsets plus their Laplacian."""
    lap = delta - neighbour_mean(problem.umbrella, delta)
    scale = (1e-4 * problem.diag) ** 2
    normal_part = jnp.sum(problem.area * (delta * problem.normal_cos) ** 2)
    smooth_part = jnp.sum(problem.area * lap * lap)
    return (normal_part + smooth_weight * smooth_part) / scale


def _tilted_theta(problem: Problem, rng, tilt_rad):
    """Polar angles after tilting the axis by about ``tilt_rad`` in a random direction."""
    perp = jax.random.normal(rng, (3,))
    perp = perp - jnp.dot(perp, problem.axis) * problem.axis
    perp = perp / jnp.maximum(jnp.linalg.norm(perp), 1e-12)
    axis = problem.axis + tilt_rad * perp
    axis = axis / jnp.linalg.norm(axis)
    return jnp.arccos(jnp.clip(problem.directions @ axis, -1.0, 1.0))


def _perturbed_z(r, op: Neighbourhood, problem: Problem, rng, cfg: Settings, wt: Weights):
    """Soft z of one random differentiable attack applied to radii ``r (n,)`` (H = ``op``)."""
    k_noise, k_smooth, k_tilt, k_coarse, k_drop, k_angle = jax.random.split(rng, 6)
    glob = jnp.mean(problem.unit)
    r = r + wt.noise * glob * jax.random.normal(k_noise, r.shape)
    amount = wt.smooth_max * jax.random.uniform(k_smooth)
    for _ in range(cfg.smooth_steps):  # Laplacian smoothing r <- r + a (U r - r)
        r = r + amount * (neighbour_mean(problem.umbrella, r) - r)
    c = wt.coarsen * jax.random.uniform(k_coarse)
    hr = neighbour_mean(op, r)
    wide = (1.0 - c) * hr + c * neighbour_mean(op, hr)
    d = jnp.where(problem.valid, r - wide, 0.0)
    tilt = wt.tilt_rad * jax.random.uniform(k_angle)
    theta = _tilted_theta(problem, k_tilt, tilt)
    keep = (jax.random.uniform(k_drop, r.shape) >= wt.drop).astype(F32)
    out = soft_ratio(Samples(theta, d, problem.valid), problem.intervals,
                     Thresholds(cfg.b, cfg.min_vertices), wt.tau, keep)  # fmt: skip
    return out.z


def loss_fn(x, rng, problem: Problem, cfg: Settings, wt: Weights):
    """Distortion minus ``lam`` times the (perturbation-averaged) soft z; returns aux too."""
    delta = x * problem.unit
    r = problem.r0 + delta
    dist = distortion(delta, problem, wt.smooth_weight)
    if cfg.robust:
        keys = jax.random.split(rng, cfg.samples)
        op = current_operator(r, problem)  # the clean mesh's H, shared by the samples
        zs = jax.vmap(lambda k: _perturbed_z(r, op, problem, k, cfg, wt))(keys)
        z = jnp.mean(zs)
    else:
        d = residual(current_operator(r, problem), r)
        samples = Samples(problem.theta, jnp.where(problem.valid, d, 0.0), problem.valid)
        z = soft_ratio(samples, problem.intervals, Thresholds(cfg.b, cfg.min_vertices),
                       wt.tau).z  # fmt: skip
    return dist - wt.lam * z, (dist, z)


@partial(jax.jit, static_argnames=("optimizer", "cfg"))
def _run_chunk(x, opt_state, rng, problem: Problem, wt: Weights, optimizer, cfg: Settings):
    """``cfg.check_every`` optax steps, then the hard z of the result (fixed frame)."""

    def one(carry, _):
        x, state, rng = carry
        rng, sub = jax.random.split(rng)
        (loss, (dist, z)), g = jax.value_and_grad(loss_fn, has_aux=True)(x, sub, problem, cfg, wt)
        updates, state = optimizer.update(g, state, x)
        return (optax.apply_updates(x, updates), state, rng), (loss, dist, z)

    (x, opt_state, rng), (loss, dist, z) = jax.lax.scan(
        one, (x, opt_state, rng), None, length=cfg.check_every
    )
    r = problem.r0 + x * problem.unit
    d = jnp.where(problem.valid, residual(current_operator(r, problem), r), 0.0)
    hard = detection_arrays(Samples(problem.theta, d, problem.valid), problem.intervals,
                            Thresholds(cfg.b, cfg.min_vertices))  # fmt: skip
    return x, opt_state, rng, loss[-1], dist[-1], z[-1], hard.z


def _progress(step: int, total: int, loss: float, z_soft: float, z_hard: float) -> None:
    width = 24
    done = int(round(width * step / max(total, 1)))
    sys.stderr.write(
        f"\roptimise [{'#' * done}{'.' * (width - done)}] {step:4d}/{total} "
        f"loss {loss:9.4f}  soft z {z_soft:6.2f}  hard z {z_hard:6.2f}"
    )
    sys.stderr.flush()


def build_problem(mesh: Mesh, key: Key, params: Params):
    """Host build: analysis, operator, interval units and vertex geometry.

    H is built once (``params.operator`` and ``params.radius``) and is exactly the operator
    of the returned analysis.
    """
    conn = connectivity(mesh, params)
    op = neighbourhood_operator(mesh, params, conn)  # a fresh build on this geometry
    an = analyse(mesh, params, conn._replace(op=op))
    v32 = (np.asarray(mesh.vertices, np.float64) - an.norm.offset) / an.norm.scale
    umbrella = op
    if params.operator != "umbrella":
        umbrella = build_neighbourhood(Mesh(v32, mesh.faces), "umbrella")
    intervals = labelled_intervals(key, params)
    center = np.asarray(an.frame.center, np.float64)
    area, cos = vertex_geometry(v32, np.asarray(mesh.faces), center)
    x = v32 - center
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    directions = np.where(norm > 0, x / np.where(norm > 0, norm, 1.0), 0.0)
    unit = interval_unit(an.samples, intervals, Thresholds.of(params))
    diag = float(np.linalg.norm(v32.max(axis=0) - v32.min(axis=0)))
    problem = Problem(
        an.r, an.theta, an.valid, jnp.asarray(directions, F32), an.frame.axis, unit,
        jnp.asarray(area), jnp.asarray(cos), jnp.asarray(diag, F32), op, umbrella, intervals,
    )  # fmt: skip
    if params.operator == "ball":
        snd, rcv = np.asarray(op.senders, np.int64), np.asarray(op.receivers, np.int64)
        pairs = np.stack([np.minimum(snd, rcv), np.maximum(snd, rcv)], axis=1)
        ring = ring_mask(pairs, np.asarray(mesh.faces), mesh.n_vertices)
        ball = BallGeometry(jnp.asarray(center, F32), jnp.asarray(mesh.faces, jnp.int32),
                            jnp.asarray(params.radius, F32), jnp.asarray(ring, F32))  # fmt: skip
        problem = problem._replace(ball=ball)
    return problem, an


def embed_optimized(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    optimizer: optax.GradientTransformation | None = None,
    lam: float = 1.0,
    steps: int = 200,
    target_z: float | None = None,
    robust: bool = False,
    progress: bool = True,
    tau: float = 0.15,
    smooth_weight: float = 0.5,
    init: str = "zeros",
    samples: int = 1,
    noise: float = 0.2,
    smooth_steps: int = 2,
    smooth_max: float = 0.05,
    tilt_deg: float = 0.3,
    drop: float = 0.5,
    coarsen: float = 1.0,
    check_every: int = 10,
    seed: int = 0,
    return_info: bool = False,
):
    """Embed by minimising distortion - lam * soft z with optax (see the module docstring).

    Args:
        mesh: the mesh to protect (not modified).
        key: the owner's key or secret.
        params: scheme settings; ``Params()`` if omitted.
        optimizer: any ``optax.GradientTransformation`` over the ``(n,)`` offsets in sigmas;
            default ``optax.adam(0.05)``.
        lam: weight of the margin term (distortion is in (0.01 % of the diagonal)^2).
        steps: maximum number of optimiser steps (rounded up to ``check_every``).
        target_z: stop early once the measured z reaches it (hard z in the fixed frame, or
            with ``robust`` the perturbation-averaged soft z); ``None``: run all steps.
        robust: average the margin over random differentiable attacks each step.
        progress: print a progress bar on stderr.
        tau: sigmoid width of the soft counts, relative to the interval's sigma.
        smooth_weight: weight of the Laplacian of the displacement in the distortion.
        init: ``"zeros"`` or ``"rule"`` (start from one G1/G2 pass's offsets).
        samples, noise, smooth_steps, smooth_max, tilt_deg, drop, coarsen: perturbations of
            ``robust`` (``noise`` in units of the mean sigma; ``drop``: share of vertices
            left out; ``coarsen``: maximum weight c of H^2 in the widened operator).
        check_every: optimiser steps per compiled chunk, between checks and progress updates.
        seed: seed of the perturbations.
        return_info: also return a dict of statistics.

    Returns:
        The watermarked ``Mesh`` (same vertex order and faces), or ``(mesh, info)``.
    """
    params = params or Params()
    validate_mesh(mesh)
    key = Key.from_secret(key)
    if steps < 1 or int(steps) != steps:
        raise MeshmarkError(f"steps must be a positive integer, got {steps}")
    if not (lam >= 0.0):
        raise MeshmarkError(f"lam must be >= 0, got {lam}")
    if not (tau > 0.0):
        raise MeshmarkError(f"tau must be positive, got {tau}")
    if init not in ("zeros", "rule"):
        raise MeshmarkError(f"init must be 'zeros' or 'rule', got {init!r}")
    if not (0.0 <= drop < 1.0):
        raise MeshmarkError(f"drop must lie in [0, 1), got {drop}")
    if optimizer is None:
        optimizer = default_optimizer()
    if not isinstance(optimizer, optax.GradientTransformation):
        raise MeshmarkError(
            f"optimizer must be an optax.GradientTransformation, got {type(optimizer).__name__}"
        )
    check_every = max(1, min(int(check_every), int(steps)))
    cfg = Settings(float(params.b), int(params.min_vertices), bool(robust), int(samples),
                   int(smooth_steps), check_every)  # fmt: skip
    wt = Weights(*(jnp.asarray(v, F32) for v in (
        tau, lam, smooth_weight, noise, smooth_max, math.radians(tilt_deg), drop, coarsen)))
    t0 = time.perf_counter()
    problem, an = build_problem(mesh, key, params)
    if init == "rule":
        delta0 = rule_offsets(an.samples, problem.intervals, Thresholds.of(params),
                              params.target, params.reach)  # fmt: skip
        x = (delta0 / problem.unit).astype(F32)
    else:
        x = jnp.zeros_like(problem.r0)
    opt_state = optimizer.init(x)
    rng = jax.random.PRNGKey(seed)
    chunks = -(-int(steps) // check_every)
    history, done, stopped = [], 0, False
    loss = dist = z_soft = z_hard = float("nan")
    for _ in range(chunks):
        x, opt_state, rng, loss, dist, z_soft, z_hard = _run_chunk(
            x, opt_state, rng, problem, wt, optimizer, cfg
        )
        done += check_every
        loss, dist, z_soft, z_hard = (float(v) for v in (loss, dist, z_soft, z_hard))
        history.append((done, loss, dist, z_soft, z_hard))
        if progress:
            _progress(done, chunks * check_every, loss, z_soft, z_hard)
        if not np.isfinite(loss):
            raise MeshmarkError("the optimisation diverged (non-finite loss); lower the "
                                "optimizer's learning rate")
        measured = z_soft if robust else z_hard
        if target_z is not None and measured >= target_z:
            stopped = True
            break
    if progress:
        sys.stderr.write("\n")
        sys.stderr.flush()
    delta = np.asarray(x * problem.unit, np.float64) * an.norm.scale
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    vertices = radial_move(np.asarray(mesh.vertices, np.float64), center, delta)
    marked = Mesh(vertices, np.array(mesh.faces, copy=True))
    seconds = time.perf_counter() - t0
    if not return_info:
        return marked
    det = detect(marked, key, params)  # frame recomputed: the real statistics
    info = {
        "steps": done, "stopped_early": stopped, "seconds": seconds, "loss": loss,
        "distortion": dist, "soft_z": z_soft, "hard_z_fixed_frame": z_hard,
        "detection": det.to_dict(), "history": history,
    }  # fmt: skip
    return marked, info
