"""Embedding (sec. 3.2, eq 5): the G1/G2 rule.

In an interval labelled +1, G1 moves vertices of the right tail (d_r > b sigma_l) into
(0, b sigma_l) by lowering their radius; sigma_l, computed from the negative residuals, is
left (almost) intact. G2 mirrors it for -1 on the left tail. A radial change in the canonical
frame is a scaling about the centroid in the input frame, so a vertex v moves along
(v - K) / |v - K|.

Moving r_i changes the residual of its neighbours (d_j = r_j - H r_j), and moving vertices
shifts the frame slightly, so the rule runs ``params.passes`` times, each pass recomputing the
frame, d_r and the statistics on the current output: the detector's statistics on the output
mesh are what count.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .analysis import Connectivity, analyse, connectivity
from .errors import MeshGeometryError
from .keys import Key, LabelledIntervals, labelled_intervals
from .mesh import Mesh, validate_mesh
from .params import Params
from .statistics import interval_index, interval_statistics


@partial(jax.jit, static_argnames=("b", "min_vertices", "target", "reach"))
def rule_offsets(
    theta: jax.Array,
    d: jax.Array,
    valid: jax.Array,
    intervals: LabelledIntervals,
    b: float,
    min_vertices: int,
    target: float,
    reach: float,
) -> jax.Array:
    """Radial offsets of one G1/G2 pass, ``(n,) float32`` (normalised units).

    A vertex in a usable +1 interval with b sigma_l < d_r < reach b sigma_l gets the offset
    that puts it at d_r = target * b sigma_l (G1); -1 intervals mirror this on the left tail
    with sigma_r (G2); every other vertex keeps its radius.
    """
    stats = interval_statistics(theta, d, valid, intervals, b, min_vertices)
    idx = interval_index(theta, valid, intervals)
    pad0 = jnp.zeros((1,), jnp.float32)
    labels = jnp.concatenate([jnp.asarray(intervals.labels).astype(jnp.float32), pad0])[idx]
    usable = jnp.concatenate([stats.usable, jnp.zeros((1,), bool)])[idx]
    thr_r = b * jnp.concatenate([stats.sigma_l, pad0])[idx]
    thr_l = b * jnp.concatenate([stats.sigma_r, pad0])[idx]
    g1 = usable & (labels > 0) & (d > thr_r) & (d < reach * thr_r)
    g2 = usable & (labels < 0) & (d < -thr_l) & (d > -reach * thr_l)
    delta = jnp.where(g1, target * thr_r - d, 0.0)
    return jnp.where(g2, -target * thr_l - d, delta)


def embed(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    method: str = "rule",
    **options,
) -> Mesh:
    """Embed the key's watermark; returns a new ``Mesh`` (same vertices order and faces).

    Args:
        mesh: the mesh to protect (not modified).
        key: the owner's key or secret.
        params: scheme settings; ``Params()`` if omitted.
        method: ``"rule"`` (G1/G2, default) or ``"optimized"`` (optax, see ``optimize``).
        **options: passed to the optimiser for ``method="optimized"``.

    Raises:
        MeshGeometryError: the mesh is unusable (``validate_mesh``) or no labelled interval of
            this key holds ``params.min_vertices`` vertices with residuals of both signs, so
            there is nothing to embed (a mesh this small or regular cannot carry the mark).
    """
    params = params or Params()
    validate_mesh(mesh)
    key = Key.from_secret(key)
    if method == "optimized":
        from .optimize import embed_optimized

        return embed_optimized(mesh, key, params, **options)
    if method != "rule":
        raise ValueError(f"unknown embedding method {method!r} (rule, optimized)")
    intervals = labelled_intervals(key, params)
    vertices = np.array(mesh.vertices, np.float64, copy=True)
    conn = connectivity(mesh, params, for_moves=True)  # the ball's pair search: once
    first = analyse(mesh, params, conn)
    usable = int(
        _usable_count(first.theta, first.d, first.valid, intervals, b=params.b,
                      min_vertices=params.min_vertices)
    )  # fmt: skip
    if usable == 0:
        raise MeshGeometryError(
            f"no usable interval for this key ({mesh.n_vertices} vertices; each interval "
            f"needs >= {params.min_vertices} vertices with residuals of both signs): "
            "nothing to embed"
        )
    for i in range(params.passes):
        an = first if i == 0 else None
        vertices = _rule_pass(Mesh(vertices, mesh.faces), intervals, params, conn, an)
    return Mesh(vertices, np.array(mesh.faces, copy=True))


def radial_move(vertices: np.ndarray, center: np.ndarray, delta_r: np.ndarray) -> np.ndarray:
    """Move each vertex by ``delta_r`` along its ray from ``center`` (float64, new array)."""
    x = vertices - center
    r = np.linalg.norm(x, axis=1)
    step = np.where((r > 0) & (delta_r != 0), delta_r / np.where(r > 0, r, 1.0), 0.0)
    return vertices + x * step[:, None]  # rows with no offset stay bit-identical


@partial(jax.jit, static_argnames=("b", "min_vertices"))
def _usable_count(theta, d, valid, intervals: LabelledIntervals, b, min_vertices):
    return jnp.sum(interval_statistics(theta, d, valid, intervals, b, min_vertices).usable)


def _rule_pass(
    mesh: Mesh, intervals: LabelledIntervals, params: Params, conn: Connectivity, an=None
) -> np.ndarray:
    an = an if an is not None else analyse(mesh, params, conn)
    delta = rule_offsets(
        an.theta, an.d, an.valid, intervals,
        b=params.b, min_vertices=params.min_vertices,
        target=params.target, reach=params.reach,
    )  # fmt: skip
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    return radial_move(mesh.vertices, center, np.asarray(delta, np.float64) * an.norm.scale)
