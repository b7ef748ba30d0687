"""Real attacks as differentiable functions of the embedding's radial offsets.

The optimiser (``optimize``) runs the *real* attack (``attacks.simplify`` with
fast-simplification's quadric collapse or VTK's decimate_pro, ``attacks.smooth``,
``attacks.subdivide``, ``attacks.noise``, ``attacks.quantize``) on its current marked mesh
V_ref, then expresses the attacked mesh as a function of the offsets around that point:

.. math::

    P(\\delta) = P_{real} + g \\, A \\, \\big((\\delta - \\delta_{ref}) \\, u\\big)

with ``u`` the unit rays of the input vertices (a radial offset moves a vertex along its ray),
``g`` the ratio of the input's to the attacked mesh's normalisation scale, and ``A`` a sparse
``(m, n)`` map that depends on the attack:

- simplification and re-meshing (``quadric``, ``vtk``, ``loop``, ``midpoint``): each output
  vertex is written as a point of the input surface, the closest point of the closest
  triangle (``correspondence``), and moves with the same barycentric combination of the
  moved corners. Exact for VTK (its vertices are a subset of the input's) and midpoint
  subdivision (points on edges); first order for quadric collapse and Loop.
- ``smooth``: the exact linear map (I + lambda (U - I))^k of ``attacks.smooth``.
- ``noise``: additive, a fresh uniform draw of the attack's amplitude at every step.
- ``quantize``: straight-through rounding: the forward value is the real quantisation of
  P, the derivative the identity.

The attacked mesh's own faces give H; its frame and theta are the real attacked mesh's at the
refresh, held fixed until the next (the offsets tilt the frame by far less than an interval).
Everything is padded (``analysis.bucket_size``): one compilation serves every refresh.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..attacks.registry import REGISTRY, SMOOTH_LAMBDA, check_level
from ..attacks.registry import run as run_attack
from ..core.analysis import (
    _padded,
    analyse_arrays,
    bucket_size,
    connectivity,
    neighbourhood_operator,
)
from ..core.errors import MeshmarkError
from ..core.frame import Normalisation, normalise
from ..core.keys import LabelledIntervals
from ..core.mesh import Mesh
from ..core.operator import Neighbourhood, neighbour_mean
from ..core.params import Params
from ..core.score import detection_arrays
from ..core.statistics import Samples, Thresholds
from ..detection.soft import soft_ratio
from ..metrics.distortion import closest_point_on_triangle

__all__ = [
    "ATTACK_KINDS",
    "F32",
    "SMOOTH_LAMBDA",
    "attacked_positions",
    "attacked_radii",
    "attacked_soft_z",
    "AttackMap",
    "build_map",
    "build_maps",
    "check_attacks",
    "correspondence",
    "Refresh",
    "run_attack",
]

F32 = jnp.float32

#: Attacks the optimiser can put in its loop (those of the registry with a map): name -> level.
ATTACK_KINDS = {k.name: k.level for k in REGISTRY.values() if k.follows}


def check_attacks(attack_set) -> tuple[tuple[str, float], ...]:
    """Validate ``((name, level), ...)`` (``attacks.registry``) and return it as a tuple."""
    out = []
    for item in attack_set:
        try:
            name, level = item
        except (TypeError, ValueError):
            raise MeshmarkError(f"each attack must be a (name, level) pair, got {item!r}") from None
        name, level = check_level(name, level)
        if REGISTRY[name].follows is None:
            raise MeshmarkError(
                f"the optimiser has no map of attack {name!r} (one of {', '.join(ATTACK_KINDS)})"
            )
        out.append((name, level))
    return tuple(out)


def _follows(name: str) -> str:
    return REGISTRY[name].follows


class AttackMap(NamedTuple):
    """One attacked mesh as a function of the offsets (a pytree; ``(m,)`` padded outputs).

    Attributes:
        base: ``(m, 3)`` the attacked positions at the refresh, in the attacked mesh's own
            normalisation (what its detector sees); for noise and quantisation the clean
            positions there (the attack is applied inside the loop).
        rows, cols, coef: ``(k,)`` the sparse map A (gain g folded into ``coef``):
            P = base + segment_sum(coef * D[cols], rows) for input displacements ``D (n, 3)``.
        delta_ref: ``(n,)`` the offsets at the refresh.
        center, axis: ``(3,)`` the attacked mesh's frame at the refresh (held fixed).
        theta: ``(m,)`` its polar angles (interval membership, fixed); valid: ``(m,) bool``.
        op: H of the attacked mesh (padded, weight-0 extra edges).
        noise_amp: scalar uniform noise amplitude (attacked units), 0 if none.
        q_lo, q_step: ``(3,)`` quantisation grid (step 0: none).
        hard_z: scalar, the detector's z on the real attacked mesh at the refresh.
    """

    base: jax.Array
    rows: jax.Array
    cols: jax.Array
    coef: jax.Array
    delta_ref: jax.Array
    center: jax.Array
    axis: jax.Array
    theta: jax.Array
    valid: jax.Array
    op: Neighbourhood
    noise_amp: jax.Array
    q_lo: jax.Array
    q_step: jax.Array
    hard_z: jax.Array


def _incident_faces(faces: np.ndarray, n: int, cap: int = 10) -> np.ndarray:
    """``(n, cap)`` faces incident to each vertex (-1 padded; the first ``cap`` of each)."""
    flat = faces.ravel()
    order = np.argsort(flat, kind="stable")
    vert = flat[order]
    start = np.searchsorted(vert, np.arange(n))
    pos = np.arange(flat.size) - start[vert]
    keep = pos < cap
    table = np.full((n, cap), -1, np.int64)
    table[vert[keep], pos[keep]] = order[keep] // 3
    return table


def correspondence(points: np.ndarray, mesh: Mesh, k: int = 3):
    """Closest triangle and barycentric coordinates of each point on ``mesh``'s surface.

    A point that coincides with a vertex (VTK's decimation keeps a subset of the input's)
    gets that vertex (weight 1 on one corner of an incident face). Otherwise the search looks
    at the triangles incident to the ``k`` nearest vertices (KD-tree), which holds the closest
    triangle for points within about an edge of the surface (the outputs of simplification
    and subdivision).

    Args:
        points: ``(m, 3)`` query points; mesh: the surface.
        k: nearest vertices whose incident triangles are searched.

    Returns:
        ``tri (m,) int64`` triangle indices, ``bary (m, 3)`` barycentric coordinates (>= 0,
        summing to 1) and ``dist (m,)`` distances to the surface.
    """
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    p = np.asarray(points, np.float64)
    k = min(k, v.shape[0])
    dist, near = cKDTree(v).query(p, k=k)
    near, dist = near.reshape(p.shape[0], k), dist.reshape(p.shape[0], k)
    incident = _incident_faces(f, v.shape[0])
    tri = incident[near[:, 0], 0]
    bary = (f[np.maximum(tri, 0)] == near[:, :1]).astype(np.float64)
    out_d = dist[:, 0].copy()
    rest = np.nonzero(dist[:, 0] > 0)[0]
    if rest.size:
        cand = np.sort(incident[near[rest]].reshape(rest.size, -1), axis=1)  # (r, k * cap)
        ok = cand >= 0
        ok[:, 1:] &= cand[:, 1:] != cand[:, :-1]  # each incident triangle once
        owner, slot = np.nonzero(ok)  # the distinct (point, triangle) pairs, point-major
        cf = f[cand[owner, slot]]
        pr = p[rest[owner]]
        q = closest_point_on_triangle(pr, v[cf[:, 0]], v[cf[:, 1]], v[cf[:, 2]])
        d2 = np.sum((q - pr) ** 2, axis=-1)
        order = np.lexsort((d2, owner))  # per point, the nearest pair first
        first = order[np.searchsorted(owner[order], np.arange(rest.size))]
        tri[rest] = cand[owner[first], slot[first]]
        abc = v[cf[first]]
        bary[rest] = _barycentric(q[first], abc[:, 0], abc[:, 1], abc[:, 2])
        out_d[rest] = np.sqrt(d2[first])
    return tri, bary, out_d


def _barycentric(q, a, b, c):
    """Barycentric coordinates of points ``q`` in triangles ``abc`` (clipped, normalised)."""
    v0, v1, v2 = b - a, c - a, q - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    safe = np.where(np.abs(den) > 1e-30, den, 1.0)
    w1 = np.where(np.abs(den) > 1e-30, (d11 * d20 - d01 * d21) / safe, 0.0)
    w2 = np.where(np.abs(den) > 1e-30, (d00 * d21 - d01 * d20) / safe, 0.0)
    bary = np.clip(np.stack([1.0 - w1 - w2, w1, w2], axis=1), 0.0, None)
    return bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-30)


@partial(jax.jit, static_argnames=("thresholds",))
def _hard_z(samples: Samples, intervals: LabelledIntervals, thresholds: Thresholds):
    """The detector's z of one key (``score.detection_arrays``), compiled once per shape."""
    return detection_arrays(samples, intervals, thresholds)


def _pad(x: np.ndarray, size: int, fill=0) -> np.ndarray:
    out = np.full((size,) + x.shape[1:], fill, x.dtype)
    out[: x.shape[0]] = x
    return out


class Refresh(NamedTuple):
    """One attack evaluated on the real attacked mesh: its map and its hard z."""

    amap: AttackMap
    hard_z: float
    n_vertices: int


def _in_loop_settings(
    name: str, level: float, marked: Mesh, norm: Normalisation
) -> tuple[float, np.ndarray, float]:
    """The noise amplitude and the quantisation grid (origin, step) in normalised units.

    Only ``noise`` and ``quantize`` run inside the loop; every other attack gets zeros.
    """
    noise_amp = q_step = 0.0
    q_lo = np.zeros(3)
    if _follows(name) == "noise":
        centre = np.asarray(marked.vertices).mean(axis=0)
        mean_r = np.linalg.norm(np.asarray(marked.vertices) - centre, axis=1).mean()
        noise_amp = level / 100.0 * mean_r / norm.scale
    if _follows(name) == "quantize":
        vv = np.asarray(marked.vertices, np.float64)
        lo, extent = vv.min(axis=0), np.ptp(vv, axis=0)
        q_lo = (lo - norm.offset) / norm.scale
        q_step = np.where(extent > 0, extent / 2 ** int(level), 0.0) / norm.scale
    return noise_amp, q_lo, q_step


def build_map(
    name: str,
    level: float,
    marked: Mesh,
    delta_ref: np.ndarray,
    norm_scale: float,
    params: Params,
    intervals: LabelledIntervals,
    seed: int = 0,
) -> Refresh:
    """Run the real attack on ``marked`` and build its ``AttackMap`` around ``delta_ref``.

    Args:
        name, level: the attack (``ATTACK_KINDS``).
        marked: the current marked mesh (input vertex order and faces).
        delta_ref: ``(n,)`` its radial offsets in the input's normalised units.
        norm_scale: the input's normalisation scale (offsets times it are input units).
        params: the scheme's settings (H, moments, b).
        intervals: the key's labelled intervals (for the hard z).
        seed: seed of the noise attack's real draw.
    """
    attacked = run_attack(marked, name, level, seed)
    v32, norm = normalise(attacked.vertices)
    conn = connectivity(attacked, params)
    op = neighbourhood_operator(attacked, params, conn)
    vp, fp, opp = _padded(v32, np.asarray(conn.faces), op)
    frame, _, theta, d, valid = analyse_arrays(vp, fp, opp, params.moments, params.layout)
    hard = _hard_z(Samples(theta, d, valid), intervals, Thresholds.of(params))
    m, n = attacked.n_vertices, marked.n_vertices
    gain = norm_scale / norm.scale
    if _follows(name) == "surface":
        tri, bary, _ = correspondence(attacked.vertices, marked)
        rows = np.repeat(np.arange(m), 3)
        cols = np.asarray(marked.faces, np.int64)[tri].ravel()
        coef = bary.ravel() * gain
        base = np.asarray(vp)
    else:  # same vertices in the same order: A = I (smoothing iterates it inside the loop)
        if m != n:
            raise MeshmarkError(f"attack {name} changed the vertex count ({n} -> {m})")
        rows = cols = np.arange(n)
        coef = np.full(n, gain)
        base = np.asarray(vp)
        if _follows(name) in ("noise", "quantize"):  # the clean positions; attacked in the loop
            clean = (np.asarray(marked.vertices, np.float64) - norm.offset) / norm.scale
            base = base.copy()
            base[:m] = clean
    noise_amp, q_lo, q_step = _in_loop_settings(name, level, marked, norm)
    k = bucket_size(rows.size)
    amap = AttackMap(
        jnp.asarray(base, F32),
        jnp.asarray(_pad(rows, k), jnp.int32),
        jnp.asarray(_pad(cols, k), jnp.int32),
        jnp.asarray(_pad(coef, k), F32),
        jnp.asarray(delta_ref, F32),
        frame.center,
        frame.axis,
        theta,
        valid,
        opp,
        jnp.asarray(noise_amp, F32),
        jnp.asarray(q_lo, F32),
        jnp.asarray(q_step, F32),
        hard.z,
    )
    return Refresh(amap, float(hard.z), m)


def build_maps(
    attacks: tuple,
    marked: Mesh,
    delta_ref: np.ndarray,
    norm_scale: float,
    params: Params,
    intervals: LabelledIntervals,
    seed: int = 0,
) -> list[Refresh]:
    """``build_map`` of each ``(name, level)`` of ``attacks``, in that order. VTK releases the
    GIL: the VTK attacks run on a side thread while the others run here (fast-simplification
    is not safe to run twice at once, so nothing else runs concurrently)."""

    def one(attack):
        return build_map(*attack, marked, delta_ref, norm_scale, params, intervals, seed)

    side = [a for a in attacks if a[0] == "vtk"]
    with ThreadPoolExecutor(max_workers=1) as pool:
        futures = {a: pool.submit(one, a) for a in side}
        done = {a: one(a) for a in attacks if a[0] != "vtk"}
        done.update((a, f.result()) for a, f in futures.items())
    return [done[a] for a in attacks]


def attacked_radii(
    name: str,
    level: float,
    amap: AttackMap,
    delta: jax.Array,
    directions: jax.Array,
    umbrella: Neighbourhood,
    rng: jax.Array,
) -> jax.Array:
    """Radii ``(m,)`` of the attacked mesh at offsets ``delta (n,)`` (jit side), from the
    frame centre held at the refresh; arguments as for ``attacked_positions``."""
    p = attacked_positions(name, level, amap, delta, directions, umbrella, rng)
    return jnp.linalg.norm(p - amap.center, axis=1)


def attacked_positions(
    name: str,
    level: float,
    amap: AttackMap,
    delta: jax.Array,
    directions: jax.Array,
    umbrella: Neighbourhood,
    rng: jax.Array,
) -> jax.Array:
    """Positions ``(m, 3)`` of the attacked mesh at offsets ``delta (n,)`` (jit side), in
    the attacked mesh's normalisation.

    Args:
        name, level: the attack (static).
        amap: its ``AttackMap``.
        delta: ``(n,)`` current offsets (input normalised units).
        directions: ``(n, 3)`` unit rays of the input vertices.
        umbrella: the input mesh's 1-ring mean (the smoothing attack's operator).
        rng: PRNG key of this step (noise).
    """
    disp = (delta - amap.delta_ref)[:, None] * directions  # (n, 3)
    if _follows(name) == "smooth":  # P = S^k V: the exact linear map of attacks.smooth

        def step(_, disp):
            moved = jax.ops.segment_sum(
                umbrella.weights[:, None] * disp[umbrella.senders],
                umbrella.receivers,
                num_segments=disp.shape[0],
            )
            return disp + SMOOTH_LAMBDA * jnp.where(umbrella.valid[:, None], moved - disp, 0.0)

        disp = jax.lax.fori_loop(0, int(level), step, disp)
    m = amap.base.shape[0]
    p = amap.base + jax.ops.segment_sum(
        amap.coef[:, None] * disp[amap.cols], amap.rows, num_segments=m
    )
    if _follows(name) == "noise":
        p = p + jax.random.uniform(rng, p.shape, F32, -amap.noise_amp, amap.noise_amp)
    if _follows(name) == "quantize":  # straight-through: forward the real rounding, derivative 1
        step = jnp.where(amap.q_step > 0, amap.q_step, 1.0)
        q = amap.q_lo + (jnp.floor((p - amap.q_lo) / step) + 0.5) * step
        p = p + jax.lax.stop_gradient(jnp.where(amap.q_step > 0, q, p) - p)
    return p


def attacked_soft_z(
    name,
    level,
    amap: AttackMap,
    delta,
    directions,
    umbrella,
    rng,
    intervals,
    b: float,
    tau,
    min_vertices: int,
) -> jax.Array:
    """Soft z (``soft.soft_ratio``) of the attacked mesh at offsets ``delta`` (jit side)."""
    r = attacked_radii(name, level, amap, delta, directions, umbrella, rng)
    d = r - neighbour_mean(amap.op, r)
    d = jnp.where(amap.valid, d, 0.0)
    return soft_ratio(
        Samples(amap.theta, d, amap.valid), intervals, Thresholds(b, min_vertices), tau
    ).z
