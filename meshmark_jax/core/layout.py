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

The area is lumped at the vertices (a third of each incident face), and ``u`` of a vertex
is the lumped area of the vertices of smaller theta plus half its own: a step function
whose steps are one vertex's share, ``1 / n`` of pi on average. The quantile depends on the
suspect mesh alone (never on the key), so for a wrong key the labels are still fair coins
independent of the statistics, and the detector's null stays the one of ``score.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import LAYOUTS

__all__ = ["LAYOUTS", "area_quantile", "interval_coordinate"]


def area_quantile(
    theta: jax.Array,
    vertices: jax.Array,
    faces: jax.Array,
    face_weights: jax.Array | None = None,
) -> jax.Array:
    """``u (n,)`` in [0, pi]: pi times the lumped surface area of smaller polar angle.

    Args:
        theta: ``(n,)`` polar angles.
        vertices: ``(n, 3) float32`` positions (the scale does not matter).
        faces: ``(f, 3) int32``; the padding faces (i, i, i) have zero area.
        face_weights: optional ``(f,)`` weights of the faces (a candidate frame's 0/1
            weights); vertices of no weighted face get no area.
    """
    n = vertices.shape[0]
    tri = vertices[faces]
    area = 0.5 * jnp.linalg.norm(jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if face_weights is not None:
        area = area * face_weights
    lumped = jax.ops.segment_sum(jnp.repeat(area / 3.0, 3), faces.reshape(-1), num_segments=n)
    order = jnp.argsort(theta)
    w = lumped[order] / jnp.maximum(jnp.sum(lumped), 1e-30)
    below = jnp.cumsum(w) - 0.5 * w
    u_sorted = jnp.pi * jnp.clip(below, 0.0, 1.0)
    return jnp.zeros_like(theta).at[order].set(u_sorted.astype(theta.dtype))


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
