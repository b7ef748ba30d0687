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

**Speed** (session 16; benchmarks/RESULTS-local-rho.md, "Session 16"). On igea cropped
30 % (94,040 vertices) the crop mode's detection took 7.7 s warm at load 5, 5.1 s of it in
the smoother's pairs (a Python generator over each vertex's k-d tree ball, then a hashed
``np.unique`` of 6 million pair codes) and 2.5 s in the per-vertex pass (a host loop over
1,470 blocks, each block's chunks of 2,048 sources dispatched one by one, 29 % of their
slots padding); now 3.5 s, 0.7 s and 1.9 s of it. The pairs now come from the k-d tree's
own pair queries, by levels of the radius (``_pair_candidates``), the same pairs in the same
order; the pass builds 256 blocks at a time with array operations
(``local_kernel._sources_many``) and sends items of 512 sources, 64 a dispatch, to one
compiled ``vmap`` of ``_single_sums``, each block's items added in float64 (the sums agree
with session 15's to float32 rounding, and with direct float64 sums at least as well).

Session 17 (benchmarks/RESULTS-crop-chain.md, "Session 17"), for this pass and the dense
pass that shares it (``local_dense``): the cell search reads only the cells within reach of
each box (``local_kernel._row_span``), each block's sources go into their items by one slot
index each, and the items' float64 sums need no float64 copy of them, the same sums bit for
bit; ``pairs_within`` gives the smooth part's kernel pairs (``local_smooth``) at one radius.
Session 18 (the same section's "Session 18"): the items are filled block by block
(``_fill_items``), each block's items added by rank (``_block_sums``: the same float64
additions in order, where ``np.add.reduceat`` took another order for long segments, so the
last bits of the sums move, not a p or a z), and the dispatches go to the host's CPU devices
in turn where there are several (``core.host_devices``, which the command asks for).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.host_devices import spread
from .local_kernel import (
    SPLIT,
    TARGETS,
    _cells,
    _morton,
    _single_finish,
    _single_sums,
    _sources_many,
)

__all__ = ["adaptive_pairs", "adaptive_sums", "local_edge_length", "pairs_within"]

#: sources per item and items per dispatch of the per-vertex pass (session 16; one
#: compiled shape); blocks of ``TARGETS`` a group on the host
ITEM_SOURCES, ITEMS, GROUP = 512, 64, 256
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


def _group_items(v, weight, rho, tgt, order, table, side):
    """One group of blocks of ``TARGETS`` targets ``tgt`` (consecutive in Z order; the last
    block may be short), its sources cut into items of ``ITEM_SOURCES`` (the cell grid's
    ``_sources_many``, all blocks at once): the blocks' targets ``(B, T, 3)`` about their
    boxes' centres ``(B, 3)`` and their radii ``(B, T, 1)`` (a short block's padding rows
    repeat its last target), each item's sources ``(N, ITEM_SOURCES, 3)`` and areas (zero
    areas pad; N whole dispatches of ``ITEMS``), and the items of each block ``(B,)``."""
    blocks = -(-len(tgt) // TARGETS)
    full = np.concatenate([tgt, np.full(blocks * TARGETS - len(tgt), tgt[-1])])
    pos = v[full].reshape(blocks, TARGETS, 3)
    low, high = pos.min(axis=1), pos.max(axis=1)
    big = rho[full].reshape(blocks, TARGETS).max(axis=1)
    centre = 0.5 * (low + high)
    src, _, box = _sources_many(v, order, table, (low, high), side, big)
    per = np.bincount(box, minlength=blocks)  # sources a block
    items = np.maximum(1, -(-per // ITEM_SOURCES))  # a block with no source: one empty item
    count = -(-int(items.sum()) // ITEMS) * ITEMS
    y, w = _fill_items(v, weight, src, per, items, centre, count)
    x = (pos - centre[:, None]).astype(np.float32)
    r = rho[full].reshape(blocks, TARGETS, 1).astype(np.float32)
    return x, r, y, w, items, centre


def _fill_items(v, weight, src, per, items, centre, count):
    """The items' sources ``(count, ITEM_SOURCES, 3)`` about their blocks' centres and their
    areas ``(count, ITEM_SOURCES)`` (zeros pad): each block's ``per`` sources (``src``,
    block after block) fill its ``items`` in order. The positions are taken and moved in
    float64 for all blocks at once and rounded to float32, then copied block by block into
    their items (session 18: the same arrays bit for bit as session 17's scatter through one
    slot index a source, in about half its time: igea cropped 30 %, a group of 256 blocks,
    1.2 million sources, 65 to 30 ms)."""
    moved = np.take(v, src, axis=0)
    moved -= np.repeat(centre, per, axis=0)
    moved = moved.astype(np.float32)
    area = weight[src].astype(np.float32)
    y = np.zeros((count * ITEM_SOURCES, 3), np.float32)
    w = np.zeros(count * ITEM_SOURCES, np.float32)
    into = (np.cumsum(items) - items) * ITEM_SOURCES  # each block's first slot
    stop = np.cumsum(per)
    for at, end, size in zip(into.tolist(), stop.tolist(), per.tolist(), strict=True):
        y[at : at + size] = moved[end - size : end]
        w[at : at + size] = area[end - size : end]
    return y.reshape(count, ITEM_SOURCES, 3), w.reshape(count, ITEM_SOURCES)


@jax.jit
def _item_sums(x, y, w, r):
    """``local_kernel._single_sums`` of ``ITEMS`` items at once (``vmap``, from zero):
    ``(ITEMS, T, 14)``, each item's targets ``x`` ``(ITEMS, T, 3)`` with their radii ``r``
    ``(ITEMS, T, 1)`` against its sources ``y`` ``(ITEMS, ITEM_SOURCES, 3)``, areas ``w``."""
    zero = jnp.zeros((x.shape[1], 14), jnp.float32)
    return jax.vmap(_single_sums, in_axes=(None, 0, 0, 0, 0))(zero, x, y, w, r)


def _group_dispatch(x, r, y, w, items, sums=_item_sums, devices=()):
    """Every dispatch of one group's items (``sums``: ``_item_sums``, or any function of
    the same arguments and layout, ``local_dense``'s), left on the device; with several
    ``devices`` (``core.host_devices.spread``), to each in turn, so that their programs run
    side by side (session 18; each dispatch the same program on the same inputs)."""
    owner = np.repeat(np.arange(len(items)), items)
    owner = np.concatenate([owner, np.full(len(y) - len(owner), owner[-1])])
    out = []
    for k, s in enumerate(range(0, len(y), ITEMS)):
        mine = owner[s : s + ITEMS]
        args = (x[mine], y[s : s + ITEMS], w[s : s + ITEMS], r[mine])
        if devices:
            args = jax.device_put(args, devices[k % len(devices)])
        out.append(sums(*args))
    return out


def _group_finish(pending, items, size):
    """One group's ``(size, 14)`` float64 sums (``(size, C)``, C the columns of the items'
    sums): each block's items added in float64."""
    parts = np.concatenate([np.asarray(p) for p in pending])[: int(items.sum())]
    return _block_sums(parts, items).reshape(-1, parts.shape[-1])[:size]


def _block_sums(parts, items):
    """Each block's items of ``parts`` (``(m, ...)`` float32, block after block, ``items`` a
    block) added in float64, in their order: ``(B, ...)``, the sums of
    ``np.add.reduceat(parts, starts, axis=0, dtype=np.float64)`` bit for bit (each element
    the same float64 additions, item after item), by rank: the blocks' first items, then
    their second items added where they have one, and so on (session 18: a block has at
    most a few tens of items, and reduceat's segments of a few items each were its slow
    case: igea cropped 30 %, the smooth pass's 14,095 items of 64 x 38 sums, 0.7 s to about
    0.2 s)."""
    first = np.cumsum(items) - items
    acc = parts[first].astype(np.float64)
    deep = np.argsort(-items, kind="stable")  # the blocks with the most items first
    for rank in range(1, int(items.max())):
        has = deep[: int(np.count_nonzero(items > rank))]
        acc[has] += parts[first[has] + rank]
    return acc


def _adaptive_pass(v, weight, oriented, rho, sums=_item_sums):
    """The ``(n, 14)`` sums of ``local_kernel._single_sums`` with each target at its own
    radius ``rho`` ``(n,)``, the targets' rows and their blocks' centres ``(n, 3)``; with
    another ``sums`` (``_group_dispatch``), that function's sums (session 16 part 2:
    ``local_dense``, the dense pass at a few radii, ``rho`` then the largest everywhere).

    Session 16: groups of ``GROUP`` blocks at once on the host (``_group_items``), their
    sources cut into items of ``ITEM_SOURCES``, ``ITEMS`` items (of any blocks) a dispatch of
    one compiled shape; a group's sums are read back (each block's items added in float64)
    once the next group is dispatched, so memory stays bounded. Session 15 took the blocks
    one by one on the host and dispatched each block's chunks of ``SOURCES`` one by one: on
    igea cropped 30 % 29 % of the slots were the last chunks' padding and the host's loop
    over 1,470 blocks (their sources and chunks) cost 0.8-0.9 s."""
    typical = float(np.median(rho))
    side = typical / SPLIT
    order, table = _cells(v, side)
    blocks = _morton(v, typical / 8.0)
    step = GROUP * TARGETS
    acc, centres, waiting = [], [], None
    devices = spread()
    for lo in range(0, len(v), step):
        tgt = blocks[lo : lo + step]
        x, r, y, w, items, centre = _group_items(v, weight, rho, tgt, order, table, side)
        pending = (_group_dispatch(x, r, y, w, items, sums, devices), items, len(tgt))
        if waiting is not None:
            acc.append(_group_finish(*waiting))
        waiting = pending
        centres.append(np.repeat(centre, TARGETS, axis=0)[: len(tgt)])
    acc.append(_group_finish(*waiting))
    return np.concatenate(acc), blocks, np.concatenate(centres)


def adaptive_sums(v, weight, oriented, rho):
    """One pass at the per-vertex radii ``rho`` ``(n,)``: h ``(n,)``, the patch means
    m_{rho_i/2} ``(n, 3)`` and the oriented least-variance axes n_i ``(n, 3)``, as
    ``local_dense.descriptor_sums(..., patches=True)`` gives them at one radius.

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
    (on igea cropped 30 %, at load 5: 5.1 s to 0.7 s, the same pairs in the same order)."""
    v = np.asarray(v, np.float64)
    radius = np.asarray(radius, np.float64)
    n = len(v)
    i, j = _pair_candidates(v, radius)
    keep = _squared_distances(v, i, j) < (0.5 * (radius[i] + radius[j])) ** 2
    code = np.sort(i[keep] * np.int64(n) + j[keep])  # the order of session 15's np.unique
    i, j = code // n, code % n
    d2 = _squared_distances(v, i, j)
    return i, j, _pair_kernel(d2, (0.5 * (radius[i] + radius[j])) ** 2)


def _pair_kernel(d2, r2):
    """The residual smoother's kernel (1 - d^2 / r^2)^2 exp(-d^2 / 2 (r / 2)^2) of pairs at
    squared distances ``d2`` within their squared radii ``r2`` (sigma = r / 2)."""
    q = d2 / r2  # once: 2 (d2 / r2) is (2 d2) / r2 bit for bit
    return (1.0 - q) ** 2 * np.exp(-2.0 * q)


def pairs_within(v, radius: float):
    """The residual smoother's pairs at one radius for the whole mesh: unordered (i, j),
    i < j, with d < ``radius``, in the order of the k-d tree's ``query_pairs``, and their
    kernel (``_pair_kernel``), for ``local_units.PairSmoother``: since session 17 the one-radius
    path of ``local_units.residual_smoother`` itself (the pairs and the order of its earlier
    code, the kernel the same to float64 rounding, in 0.7 of its time: its squared distances
    axis by axis, ``_squared_distances``; igea cropped 30 %, the smooth part's 7.1 million
    pairs)."""
    from scipy.spatial import cKDTree

    v = np.asarray(v, np.float64)
    radius = float(radius)
    pairs = cKDTree(v).query_pairs(radius, output_type="ndarray")
    i, j = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
    d2 = _squared_distances(v, i, j)
    keep = d2 < radius * radius
    i, j, d2 = i[keep], j[keep], d2[keep]
    return i, j, _pair_kernel(d2, radius * radius)


def _squared_distances(v, i, j):
    """|x_i - x_j|^2 ``(m,)``, axis by axis (the same sums as ``np.sum(..., axis=1)`` of the
    ``(m, 3)`` differences, bit for bit, at a third of the time: 4.4 million random pairs,
    0.12-0.17 s against 0.31-0.48 s), each coordinate gathered from a contiguous copy of its
    axis (session 18: the same sums, about 0.75 of the time on igea's 7.1 million pairs)."""
    axes = np.ascontiguousarray(np.asarray(v, np.float64).T)
    d2 = np.zeros(len(i))
    for a in range(3):
        step = axes[a][i] - axes[a][j]
        d2 += step * step
    return d2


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
