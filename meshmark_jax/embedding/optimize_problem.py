"""The fixed data of one optimised embedding and its differentiable distortion budget.

``build_problem`` does the host work once per embedding (analysis, H, interval units, the
geometry of the distortion proxy); ``offsets`` maps the optimiser's variables to radial
offsets; ``mrms_proxy`` is Metro's MRMS (``metrics.mrms``) of those offsets to first order and
``project`` puts them on the budget. Used by ``optimize``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.analysis import analyse, connectivity, neighbourhood_operator
from ..core.keys import Key, LabelledIntervals, labelled_intervals
from ..core.mesh import Mesh
from ..core.operator import (
    Neighbourhood,
    ball_neighbourhood,
    build_neighbourhood,
    neighbour_mean,
    ring_mask,
)
from ..core.params import Params
from ..core.statistics import Samples, Thresholds, interval_index, interval_statistics
from ..metrics.distortion import DEFAULT_SAMPLES
from .rule import radial_move, rule_offsets

__all__ = [
    "F32",
    "BallGeometry",
    "build_problem",
    "current_operator",
    "interval_unit",
    "materialise",
    "mrms_proxy",
    "offsets",
    "Problem",
    "project",
    "rule_start",
    "vertex_geometry",
]

F32 = jnp.float32


class BallGeometry(NamedTuple):
    """What the ball operator's weights follow (normalised coordinates): the frame centre
    ``(3,)``, the faces ``(f, 3)``, the radius and the ``(e,)`` 1-ring mask of its pairs."""

    center: jax.Array
    faces: jax.Array
    radius: jax.Array
    ring: jax.Array


class Problem(NamedTuple):
    """Fixed data of one optimisation (a pytree; normalised coordinates, ``(n,)`` fields).

    Attributes:
        r0, theta, valid: radii, polar angles and validity of the input (fixed frame).
        directions: ``(n, 3)`` unit rays from the frame's centre.
        unit: scale of the offsets (sigma of the vertex's interval, else the global RMS d_r).
        normal_cos: |n_i . u_i| (vertex normal), the share of a radial step that moves the
            surface at the vertex.
        faces: ``(f, 3) int32`` the input's faces; face_cos: ``(f, 3)`` n_f . u_i of their
            corners (face normal).
        face_area: ``(f,)`` face areas / total area.
        vertex_used: ``(n,)`` 1 for vertices that faces use (Metro samples those);
            vertex_share: their share of Metro's samples, scalar.
        diag: bounding-box diagonal (normalised units), scalar.
        op: H of ``params`` built once on the input; umbrella: the 1-ring mean U.
        intervals: the key's labelled intervals.
        ball: for ``"ball"``, what its weights follow (H then follows the offsets); else None.
    """

    r0: jax.Array
    theta: jax.Array
    valid: jax.Array
    directions: jax.Array
    unit: jax.Array
    normal_cos: jax.Array
    faces: jax.Array
    face_cos: jax.Array
    face_area: jax.Array
    vertex_used: jax.Array
    vertex_share: jax.Array
    diag: jax.Array
    op: Neighbourhood
    umbrella: Neighbourhood
    intervals: LabelledIntervals
    ball: BallGeometry | None = None


def current_operator(r: jax.Array, problem: Problem) -> Neighbourhood:
    """H at radii ``r (n,)``: ``problem.op``, or for the ball its weights recomputed from
    the positions ``center + r * direction`` (the pairs stay those of ``problem.op``)."""
    if problem.ball is None:
        return problem.op
    ball, op = problem.ball, problem.op
    vertices = ball.center + r[:, None] * problem.directions
    return ball_neighbourhood(
        vertices, ball.faces, op.senders, op.receivers, op.valid, ball.radius, ball.ring
    )


def mrms_proxy(delta: jax.Array, problem: Problem) -> jax.Array:
    """MRMS (percent of the diagonal) of radial offsets ``delta (n,)``, to first order.

    Metro (``metrics.mrms``) samples the surface area-uniformly and adds the vertices; for a
    small displacement the distance of a sample to the other surface is its normal
    displacement. Inside a face that is linear, e_k = delta_k n_f . u_k at the corners, and
    its mean square is (sum_k e_k^2 + sum_{k<l} e_k e_l) / 6; at a vertex it is
    (delta_i n_i . u_i)^2. Mixed in Metro's proportions of area and vertex samples.
    """
    e = delta[problem.faces] * problem.face_cos  # (f, 3) corner normal displacements
    pair = e[:, 0] * e[:, 1] + e[:, 1] * e[:, 2] + e[:, 2] * e[:, 0]
    area_ms = jnp.sum(problem.face_area * (jnp.sum(e * e, axis=1) + pair)) / 6.0
    used = problem.vertex_used
    vert_ms = jnp.sum(used * (delta * problem.normal_cos) ** 2) / jnp.maximum(jnp.sum(used), 1.0)
    share = problem.vertex_share
    return 100.0 * jnp.sqrt((1.0 - share) * area_ms + share * vert_ms + 1e-30) / problem.diag


def vertex_geometry(vertices: np.ndarray, faces: np.ndarray, center: np.ndarray):
    """Vertex normals' |cos| with the ray, corner cosines with the face normals, face areas.

    Args:
        vertices: ``(n, 3)`` positions; faces: ``(f, 3)``; center: ``(3,)``.

    Returns:
        ``normal_cos (n,)`` in [0, 1], ``face_cos (f, 3)`` (n_f . u of each corner) and
        ``face_area (f,)`` summing to 1.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 A n per face
    normal = np.zeros_like(v)
    for k in range(3):
        np.add.at(normal, f[:, k], cross)
    x = v - center
    rn = np.linalg.norm(x, axis=1)
    u = x / np.where(rn > 0, rn, 1.0)[:, None]
    nn = np.linalg.norm(normal, axis=1)
    cos = np.abs(np.einsum("ij,ij->i", normal, u)) / np.where(nn > 0, nn, 1.0)
    cos = np.where(nn > 0, cos, 1.0)
    fa = np.linalg.norm(cross, axis=1)
    fn = cross / np.where(fa > 0, fa, 1.0)[:, None]
    face_cos = np.einsum("fd,fkd->fk", fn, u[f])
    total = fa.sum()
    face_area = fa / total if total > 0 else np.full(f.shape[0], 1.0 / max(f.shape[0], 1))
    return cos.astype(np.float32), face_cos.astype(np.float32), face_area.astype(np.float32)


def interval_unit(theta, d, valid, intervals: LabelledIntervals, b: float, min_vertices: int):
    """Per-vertex d_r scale: RMS of (sigma_l, sigma_r) of its interval, else the global RMS."""
    stats = interval_statistics(Samples(theta, d, valid), intervals, Thresholds(b, min_vertices))
    idx = interval_index(theta, valid, intervals)
    glob = jnp.sqrt(jnp.sum(jnp.where(valid, d * d, 0.0)) / jnp.maximum(jnp.sum(valid), 1))
    sig = jnp.sqrt(0.5 * (stats.sigma_l**2 + stats.sigma_r**2))
    sig = jnp.where(stats.count > 0, sig, glob)
    unit = jnp.concatenate([sig, glob[None]])[idx]
    return jnp.where(unit > 0, unit, jnp.maximum(glob, 1e-9))


def build_problem(mesh: Mesh, key: Key, params: Params):
    """Host build: analysis, operator H (``params.operator``, ``params.radius``, exactly the
    operator of the returned analysis), interval units and the distortion geometry."""
    conn = connectivity(mesh, params)
    op = neighbourhood_operator(mesh, params, conn)
    an = analyse(mesh, params, conn._replace(op=op))
    v32 = (np.asarray(mesh.vertices, np.float64) - an.norm.offset) / an.norm.scale
    umbrella = op
    if params.operator != "umbrella":
        umbrella = build_neighbourhood(Mesh(v32, mesh.faces), "umbrella")
    intervals = labelled_intervals(key, params)
    center = np.asarray(an.frame.center, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    cos, face_cos, face_area = vertex_geometry(v32, faces, center)
    x = v32 - center
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    directions = np.where(norm > 0, x / np.where(norm > 0, norm, 1.0), 0.0)
    unit = interval_unit(an.theta, an.d, an.valid, intervals, params.b, params.min_vertices)
    diag = float(np.linalg.norm(v32.max(axis=0) - v32.min(axis=0)))
    used = np.zeros(mesh.n_vertices, np.float32)
    used[np.unique(faces)] = 1.0
    share = used.sum() / (used.sum() + DEFAULT_SAMPLES)
    problem = Problem(
        an.r,
        an.theta,
        an.valid,
        jnp.asarray(directions, F32),
        unit,
        jnp.asarray(cos),
        jnp.asarray(faces, jnp.int32),
        jnp.asarray(face_cos),
        jnp.asarray(face_area),
        jnp.asarray(used),
        jnp.asarray(share, F32),
        jnp.asarray(diag, F32),
        op,
        umbrella,
        intervals,
    )
    if params.operator == "ball":
        snd, rcv = np.asarray(op.senders, np.int64), np.asarray(op.receivers, np.int64)
        pairs = np.stack([np.minimum(snd, rcv), np.maximum(snd, rcv)], axis=1)
        ring = ring_mask(pairs, faces, mesh.n_vertices)
        ball = BallGeometry(
            jnp.asarray(center, F32),
            jnp.asarray(faces, jnp.int32),
            jnp.asarray(params.radius, F32),
            jnp.asarray(ring, F32),
        )
        problem = problem._replace(ball=ball)
    return problem, an


def offsets(x: jax.Array, problem: Problem, smoothing: int) -> jax.Array:
    """Radial offsets ``(n,)`` of the variables ``x`` (sigmas): ``(I + U)/2`` applied
    ``smoothing`` times to ``x * unit``, so the field has no energy at the input's finest
    scale, which simplification removes first."""
    delta = x * problem.unit
    for _ in range(smoothing):
        delta = 0.5 * (
            delta
            + jnp.where(problem.umbrella.valid, neighbour_mean(problem.umbrella, delta), delta)
        )
    return delta


def project(
    x: jax.Array, problem: Problem, budget: jax.Array, smoothing: int, fill: bool = False
) -> jax.Array:
    """Scale ``x`` so that ``mrms_proxy`` of its offsets is at most ``budget`` (percent), or
    with ``fill`` exactly ``budget`` (a starting point that uses the whole budget)."""
    p = mrms_proxy(offsets(x, problem, smoothing), problem)
    factor = budget / jnp.maximum(p, 1e-30)
    return x * (jnp.where(p > 0, factor, 1.0) if fill else jnp.minimum(1.0, factor))


def materialise(mesh: Mesh, an, delta: np.ndarray) -> Mesh:
    """The input moved by radial offsets ``delta (n,)`` (normalised units) along its rays."""
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    d = np.asarray(delta, np.float64) * an.norm.scale
    return Mesh(
        radial_move(np.asarray(mesh.vertices, np.float64), center, d),
        np.array(mesh.faces, copy=True),
    )


def rule_start(an, problem: Problem, params: Params) -> jax.Array:
    """One G1/G2 pass (eq 5, ``rule.rule_offsets``) as variables ``(n,)`` in sigmas."""
    delta0 = rule_offsets(
        Samples(an.theta, an.d, an.valid),
        problem.intervals,
        Thresholds.of(params),
        target=params.target,
        reach=params.reach,
    )
    return (delta0 / problem.unit).astype(F32)
