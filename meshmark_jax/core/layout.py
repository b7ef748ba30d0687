"""Where the labelled intervals lie on the polar angle: the interval layout.

``Params(layout="angle")`` (the default) lays the key's intervals of ``t_deg`` on theta
itself: interval k holds the vertices whose polar angle lies in ``[start_k, end_k)``.

``Params(layout="area")`` (experimental, made for ``frame="affine"``) lays them on the
area-weighted quantile of theta instead,

.. math::

    u(\\theta) = \\pi \\, \\frac{A(\\theta)}{A}, \\qquad A(\\theta) = \\text{area of the surface
    with polar angle} < \\theta,

so that the interval edges in theta are quantiles of the surface's polar-angle
distribution and every interval of ``t_deg`` covers the same share of the surface
(``t_deg / 180``). The whitened mesh of the affine frame is round, its area density in theta
goes as ``sin(theta)``, and with equal-angle intervals those near the poles hold fewer than
``min_vertices`` vertices (issue 21, ``benchmarks/RESULTS-stretch.md``, session 8); in the
quantile layout none is starved.

Why area and not vertex count: the edges must not move when an attack re-samples the
surface. 50 % quadric simplification removes vertices where the surface is flat and keeps
them where it is curved, so a vertex-count quantile shifts with it; the area below a
polar angle is a property of the surface, not of its sampling, and moves only as far as the
surface does (measured in ``benchmarks/affine_layout_study.py --part edges``).

Each face's area is spread evenly over the polar angles its vertices span (a piecewise
linear distribution function). Lumping it at the vertices instead (a third of each face at
each vertex) moved the edges 0.46 deg RMS in ``u`` under 50 % simplification on dilo, whose
triangle areas vary widely (coefficient of variation 3.3: large triangles are large point
masses, and simplification reshapes them), against 0.08 deg when spread.

The quantile depends on the suspect mesh alone (never on the key), so for a wrong key the
labels are still fair coins independent of the statistics, and the detector's null stays
the one of ``score.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import LAYOUTS

__all__ = ["GRID", "LAYOUTS", "MIN_SPREAD", "area_quantile", "interval_coordinate"]

#: Cells of the distribution function's grid over [0, pi] (0.022 deg each).
GRID = 8192

#: Smallest range of polar angle a face's area is spread over (radians; 0.006 deg): keeps
#: the density of a face whose vertices share one theta finite in float32.
MIN_SPREAD = 1e-4


def area_quantile(
    theta: jax.Array,
    vertices: jax.Array,
    faces: jax.Array,
    face_weights: jax.Array | None = None,
) -> jax.Array:
    """``u (n,)`` in [0, pi]: pi times the share of the surface of smaller polar angle.

    Each face's area ``a`` is spread evenly over the polar angles between its vertices'
    smallest and largest, ``lo`` and ``hi`` (at least ``MIN_SPREAD`` apart), so the
    distribution function is ``A(x) = sum a [(x - lo)+ - (x - hi)+] / (hi - lo)``, piecewise
    linear. It is evaluated exactly on ``GRID`` + 1 nodes over [0, pi] without a sort: the
    second differences of ``(x - c)+`` on the nodes are ``(1 - f) h`` and ``f h`` at the two
    nodes around ``c`` (``c = (i + f) h``), so every kink is put on two nodes and two
    cumulative sums give ``A`` at every node; between nodes it is interpolated linearly
    (exact where no kink falls in the cell).

    Args:
        theta: ``(n,)`` polar angles.
        vertices: ``(n, 3) float32`` positions (the scale does not matter).
        faces: ``(f, 3) int32``; the padding faces (i, i, i) have zero area.
        face_weights: optional ``(f,)`` weights of the faces (a candidate frame's 0/1
            weights); only weighted faces count.
    """
    tri = vertices[faces]
    area = 0.5 * jnp.linalg.norm(jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if face_weights is not None:
        area = area * face_weights
    area = area / jnp.maximum(jnp.sum(area), 1e-30)
    t = theta[faces]
    lo, hi = jnp.min(t, axis=1), jnp.max(t, axis=1)
    hi = jnp.maximum(hi, lo + MIN_SPREAD)
    h = jnp.pi / GRID
    slope = area / (hi - lo) * h  # in units of h: the nodes are 0, 1, ..., GRID + 2
    kinks = jnp.concatenate([lo, hi]) / h
    weight = jnp.concatenate([slope, -slope])
    cell = jnp.clip(jnp.floor(kinks), 0, GRID + 1).astype(jnp.int32)
    frac = kinks - cell
    second = jnp.zeros(GRID + 3, jnp.float32)
    second = second.at[cell].add(weight * (1.0 - frac)).at[cell + 1].add(weight * frac)
    first = jnp.cumsum(second)
    cdf = jnp.concatenate([jnp.zeros(1, jnp.float32), jnp.cumsum(first)])[: GRID + 3]
    cdf = cdf / jnp.maximum(cdf[-1], 1e-30)
    x = jnp.clip(theta / h, 0.0, GRID)
    j = jnp.minimum(jnp.floor(x).astype(jnp.int32), GRID - 1)
    u = cdf[j] + (x - j) * (cdf[j + 1] - cdf[j])
    return (jnp.pi * jnp.clip(u, 0.0, 1.0)).astype(theta.dtype)


def interval_coordinate(
    theta: jax.Array,
    vertices: jax.Array,
    faces: jax.Array,
    layout: str,
    face_weights: jax.Array | None = None,
) -> jax.Array:
    """The coordinate the intervals are laid on: theta (``"angle"``) or ``area_quantile``."""
    if layout == "angle":
        return theta
    if layout == "area":
        return area_quantile(theta, vertices, faces, face_weights)
    raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
