"""A per-vertex rho for the local carrier (session 15, experimental: ``LocalUnits.local_rho``).

With ``LocalUnits.edge_scale`` > 0 the descriptor's radius is one number for the whole
mesh, rho = ``edge_scale`` x the median edge length (``local_units.descriptor_radius``).
Where the mesh is sampled evenly a crop keeps that median within 1.5 %; on an adaptive mesh
(dilo: edges from 0.44 to 5.6 times the median, 5 % to 95 %) a crop moves it by -22 % to
+35 %, and with it every vertex's descriptor, so the units are lost even far from the cut
(benchmarks/RESULTS-crop-local.md, sessions 9 and 14). Here each vertex has its own radius,
set by the edges around it:

.. math::

    g^{(0)}_i = \\frac{1}{|E_i|} \\sum_{e \\in E_i} \\log |e|, \\qquad
    g^{(k+1)}_i = \\frac{g^{(k)}_i + \\sum_{j \\in N(i)} g^{(k)}_j}{1 + |N(i)|}, \\qquad
    \\rho_i = s\\, e^{g^{(K)}_i},

E_i the edges at vertex i, N(i) its 1-ring, K = ``local_rho`` (rings) and s =
``edge_scale``: a geometric mean of the edge lengths, smoothed over K rings (a log-mean,
so one long or short edge moves it little; K rounds of 1-ring averaging make it smooth
over the surface). rho_i depends only on the K-ring of i, so a crop leaves it as it was
(to float64 rounding) for every vertex more than K rings from the cut, and a similarity
scales it with the mesh.

This module works on arrays and imports nothing of ``local_units`` (which calls it where a
radius is an ``(n,)`` array: ``descriptor_radius``, ``shape_descriptors``, ``shape_patches``,
``residual_smoother``).

**The kernel at a per-target radius.** The one-radius dense kernel of ``local_kernel``
(``_single_sums``: the windowed Gaussians of widths rho / 4 and rho / 2, exact, two matrix
products a chunk) takes rho as a value that broadcasts against the ``(T, S)`` squared
distances, so a ``(T, 1)`` column of the targets' own radii gives each target its own
kernels: h_i = n_i . (m_{rho_i/4}(x_i) - m_{rho_i/2}(x_i)) / rho_i, the descriptor of the
``local_units`` module docstring at rho_i. Each block of targets (Z order, as there) reads
the sources within its largest radius; the window zeroes the rest of each row.

**The other radii.** The residual's centres are c_i = m_i - depth rho_i n_i
(``local_centre``); the residual's local mean (``residual_smoother``) takes a pair (i, j)
at the mean radius (r_i + r_j) / 2, so that its kernel stays symmetric; the rim band is
the vertices within ``band`` x rho_i of a boundary vertex. The search factors g multiply
every rho_i alike.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .local_kernel import (
    SPLIT,
    TARGETS,
    _cells,
    _chunks,
    _morton,
    _pad,
    _single_finish,
    _single_sums,
    _sources,
)

__all__ = ["adaptive_pairs", "adaptive_sums", "local_edge_length"]

#: sources per item and items per dispatch of the per-vertex pass (session 16; one
#: compiled shape)
ITEM_SOURCES, ITEMS = 512, 64
#: the residual smoother's pairs are found by levels of radii within this factor (session 16)
PAIR_LEVEL = 1.5


def local_edge_length(vertices: np.ndarray, edges: np.ndarray, rings: int) -> np.ndarray:
    """exp(g^(K)_i), ``(n,) float64``: the geometric mean of the edge lengths at vertex i,
    averaged over ``rings`` rounds of 1-ring means (module docstring). Edges of length 0
    (vertices merged by a quantisation) are left out of the first mean; a vertex with no
    other edge starts from the geometric mean of all edges.

    Args:
        vertices: ``(n, 3)`` positions.
        edges: ``(m, 2)`` int, each edge of the mesh once.
        rings: K >= 0.
    """
    v = np.asarray(vertices, np.float64)
    n = len(v)
    a, b = np.asarray(edges, np.int64).T
    length = np.linalg.norm(v[a] - v[b], axis=1)
    counted = length > 0  # a collapsed edge (8-bit quantisation) has no length to average
    log_length = np.log(np.where(counted, length, 1.0))
    degree = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    own = np.bincount(a, counted, minlength=n) + np.bincount(b, counted, minlength=n)
    total = np.bincount(a, log_length, minlength=n) + np.bincount(b, log_length, minlength=n)
    fill = np.mean(log_length[counted]) if counted.any() else 0.0
    g = np.where(own > 0, total / np.maximum(own, 1), fill)
    for _ in range(int(rings)):
        g = (g + np.bincount(a, g[b], minlength=n) + np.bincount(b, g[a], minlength=n)) / (
            1.0 + degree
        )
    return np.exp(g)


def _block_items(v, weight, rho, blocks, order, table, side):
    """Every block of targets (Z order) cut into items of ``ITEM_SOURCES`` sources: the
    block's targets ``(B, T, 3)`` about its box's centre and their radii ``(B, T, 1)``
    (padding rows: the block's largest, any finite radius), each item's sources ``(N,
    ITEM_SOURCES, 3)`` and areas ``(N, ITEM_SOURCES)`` (zero areas pad) and its block
    ``(N,)``, and the targets' rows and centres in the blocks' order."""
    x, r, ys, ws, owner, rows, centres = [], [], [], [], [], [], []
    for lo in range(0, len(v), TARGETS):
        tgt = blocks[lo : lo + TARGETS]
        big = float(rho[tgt].max())
        box = (v[tgt].min(axis=0), v[tgt].max(axis=0))
        src, _ = _sources(v, order, table, box, side, big)
        centre = 0.5 * (box[0] + box[1])
        y, w = _chunks(v, weight, src, centre, ITEM_SOURCES)
        radii = np.full((TARGETS, 1), big, np.float32)
        radii[: len(tgt), 0] = rho[tgt]
        x.append(_pad(v[tgt] - centre, TARGETS))
        r.append(radii)
        ys.append(y)
        ws.append(w)
        owner.append(np.full(len(y), len(x) - 1))
        rows.append(tgt)
        centres.append(np.broadcast_to(centre, (len(tgt), 3)))
    items = (np.concatenate(ys), np.concatenate(ws), np.concatenate(owner))
    return np.stack(x), np.stack(r), items, np.concatenate(rows), np.concatenate(centres)


@jax.jit
def _item_sums(x, y, w, r):
    """``local_kernel._single_sums`` of ``ITEMS`` items at once (``vmap``, from zero):
    ``(ITEMS, T, 14)``, each item's targets ``x`` ``(ITEMS, T, 3)`` with their radii ``r``
    ``(ITEMS, T, 1)`` against its sources ``y`` ``(ITEMS, ITEM_SOURCES, 3)``, areas ``w``."""
    zero = jnp.zeros((x.shape[1], 14), jnp.float32)
    return jax.vmap(_single_sums, in_axes=(None, 0, 0, 0, 0))(zero, x, y, w, r)


def _adaptive_pass(v, weight, oriented, rho):
    """The ``(n, 14)`` sums of ``local_kernel._single_sums`` with each target at its own
    radius ``rho`` ``(n,)``, the targets' rows and their blocks' centres ``(n, 3)``.

    Session 16: the blocks' sources are cut into items of ``ITEM_SOURCES`` and ``ITEMS``
    items (of any blocks) go in one dispatch of one compiled shape, all dispatched before
    any is read; each block's items are then added in float64. Session 15 dispatched each
    block's chunks of ``SOURCES`` one by one: on igea cropped 30 % a sixth of the pairs were
    the last chunk's padding, and a call's fixed cost (about 0.2 ms) was paid 2,400 times.
    """
    typical = float(np.median(rho))
    side = typical / SPLIT
    order, table = _cells(v, side)
    blocks = _morton(v, typical / 8.0)
    x, r, (y, w, owner), rows, centres = _block_items(v, weight, rho, blocks, order, table, side)
    count = -(-len(y) // ITEMS) * ITEMS  # whole dispatches: zero-area items pad the last
    y, w = _pad(y, count), _pad(w, count)
    block = np.concatenate([owner, np.full(count - len(owner), owner[-1])])
    pending = [
        _item_sums(
            x[block[s : s + ITEMS]], y[s : s + ITEMS], w[s : s + ITEMS], r[block[s : s + ITEMS]]
        )
        for s in range(0, count, ITEMS)
    ]
    parts = np.concatenate([np.asarray(p) for p in pending])[: len(owner)]
    first = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))
    acc = np.add.reduceat(parts.astype(np.float64), first, axis=0)  # (B, T, 14)
    tails = np.bincount(np.arange(len(rows)) // TARGETS)  # the last block may be short
    acc = np.concatenate([a[:k] for a, k in zip(acc, tails, strict=True)])
    return acc, rows, centres


def adaptive_sums(v, weight, oriented, rho):
    """One pass at the per-vertex radii ``rho`` ``(n,)``: h ``(n,)``, the patch means
    m_{rho_i/2} ``(n, 3)`` and the oriented least-variance axes n_i ``(n, 3)``, as
    ``local_kernel.descriptor_sums(..., patches=True)`` gives them at one radius.

    Args:
        v: ``(n, 3)`` positions; weight: ``(n,)`` vertex areas; oriented: ``(n, 3)`` unit
            vertex normals that orient the least-variance axes; rho: ``(n,)`` radii.
    """
    v = np.asarray(v, np.float64)
    rho = np.asarray(rho, np.float64)
    acc, tgt, centre = _adaptive_pass(v, weight, oriented, rho)
    h, mean, normal = _single_finish(acc, oriented[tgt], rho[tgt])
    n = len(v)
    out_h, out_mean, out_normal = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
    out_h[tgt], out_mean[tgt], out_normal[tgt] = h[:, 0], mean + centre, normal
    return out_h, out_mean, out_normal


def adaptive_pairs(v, radius):
    """The residual smoother's pairs with a radius per vertex ``radius`` ``(n,)``: unordered
    (i, j), i < j, with d < r = (r_i + r_j) / 2, in the order of i n + j, and their kernel
    (1 - d^2 / r^2)^2 exp(-d^2 / 2 (r / 2)^2), for ``local_units.PairSmoother`` (symmetric,
    as it needs).

    Session 16: array-based (``_pair_candidates``: the k-d tree's pair queries by levels of
    the radius), not a Python generator over each vertex's ball and a hashed ``np.unique``
    (on igea cropped 30 %: 4.8 s to under 1 s, the same pairs in the same order)."""
    v = np.asarray(v, np.float64)
    radius = np.asarray(radius, np.float64)
    n = len(v)
    i, j = _pair_candidates(v, radius)
    d2 = np.sum((v[i] - v[j]) ** 2, axis=1)
    keep = d2 < (0.5 * (radius[i] + radius[j])) ** 2
    code = np.sort(i[keep] * np.int64(n) + j[keep])  # the order of session 15's np.unique
    i, j = code // n, code % n
    d2 = np.sum((v[i] - v[j]) ** 2, axis=1)
    r2 = (0.5 * (radius[i] + radius[j])) ** 2
    return i, j, (1.0 - d2 / r2) ** 2 * np.exp(-2.0 * d2 / r2)  # sigma = r / 2


def _pair_candidates(v, radius):
    """Unordered pairs (i < j, ``(m,)`` int64 each, each pair once) that hold every pair
    with d < (r_i + r_j) / 2, found by levels of the radius.

    Such a pair lies within the larger radius of its two, max(r_i, r_j), so it is found
    from its vertex of larger radius (its owner). The vertices are cut into levels of radii
    within a factor ``PAIR_LEVEL`` of each other, from the largest down; level L's pairs are
    those within its largest radius R_L among its own vertices (``query_pairs``) and between
    its vertices and those of the smaller levels (``sparse_distance_matrix``): each pair
    once, at its owner's level, and no vertex looks farther than ``PAIR_LEVEL`` x its own
    radius (one query at the largest radius of the mesh would, on dilo, look at 9 x
    the median's radius from every vertex)."""
    from scipy.spatial import cKDTree

    level = np.floor(np.log(radius.max() / radius) / np.log(PAIR_LEVEL)).astype(np.int64)
    found_i, found_j = [], []
    for lv in np.unique(level):
        own = np.flatnonzero(level == lv)
        below = np.flatnonzero(level > lv)
        reach = float(radius[own].max())
        tree = cKDTree(v[own])
        pairs = tree.query_pairs(reach, output_type="ndarray")
        found_i.append(own[pairs[:, 0]])
        found_j.append(own[pairs[:, 1]])
        if len(below):
            cross = tree.sparse_distance_matrix(cKDTree(v[below]), reach, output_type="ndarray")
            found_i.append(own[cross["i"]])
            found_j.append(below[cross["j"]])
    i, j = np.concatenate(found_i), np.concatenate(found_j)
    return np.minimum(i, j), np.maximum(i, j)
