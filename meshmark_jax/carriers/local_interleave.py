"""Interleaved local units (experimental; issue 22, session 13, lever 2): each of the key's
intervals pools several shape ranges that lie far apart, so that a crop which takes every
vertex of one shape (the bunny's base, the horse's end) takes only a part of each unit.

Session 11 found that 3 of the 4 misses of a 30 % crop were crops that emptied whole units:
the local coordinate theta is a shape quantity, and a shape that occurs only in the cut part
takes its intervals with it. Here (0, pi) is cut into N bins of width pi / N, and a fixed
permutation sigma of the bins, the same for every mesh and key (drawn once from the
constant ``INTERLEAVE_SEED``), moves bin b to place sigma(b):

.. math::

    \\theta'_i = (\\sigma(\\lfloor \\theta_i / w \\rfloor) + \\{\\theta_i / w\\})\\, w,
    \\qquad w = \\pi / N, \\quad N = \\mathrm{round}(180\\, k / t),

with k = ``LocalUnits.interleave`` bins to an interval of width t degrees. An interval of
theta' then holds about k bins of theta drawn from all over its range. theta' is still a
function of the mesh alone (the permutation is not keyed), so the labels stay fair coins
given the mesh and the null of ``local`` is unchanged. The price: k times as many bin
edges, so a small move of theta (the embedding's own, or a re-sampling's) sends more
vertices to another unit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["INTERLEAVE_SEED", "interleave_bins", "interleaved"]

#: The permutation's seed: a constant, never the key.
INTERLEAVE_SEED = 20261218


def interleave_bins(pieces: int, t_deg: float) -> np.ndarray:
    """sigma, ``(N,) int``: the place of each bin of theta (module docstring)."""
    count = max(1, int(round(180.0 * pieces / t_deg)))
    return np.random.default_rng(INTERLEAVE_SEED).permutation(count)


def interleaved(theta: np.ndarray, pieces: int, t_deg: float) -> np.ndarray:
    """theta' for theta ``(..., n)`` in (0, pi) (values outside kept as they are: the
    padding 4 > pi), float32."""
    sigma = interleave_bins(pieces, t_deg)
    width = np.pi / len(sigma)
    theta = np.asarray(theta, np.float64)
    inside = (theta >= 0) & (theta < np.pi)
    scaled = np.where(inside, theta, 0.0) / width
    b = np.clip(np.floor(scaled).astype(np.int64), 0, len(sigma) - 1)
    out = (sigma[b] + (scaled - b)) * width
    return np.where(inside, out, theta).astype(np.float32)
