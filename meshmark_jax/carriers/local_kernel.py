"""The local carrier's kernel sums, fast: a cell grid, dense blocks and binned distances.

``local_units.shape_descriptors`` needs, for every vertex i and every radius rho of the
factor search, two windowed-Gaussian means of the surface within rho (``local_units``
module docstring). Session 7 listed the pairs within 1.5 rho with a k-d tree and built one
sparse kernel per radius: 150 s on the bunny, 100 million ordered pairs, 11 radii and two
kernels each (benchmarks/RESULTS-crop-local.md, session 8). Here:

* **Neighbours.** Blocks of ``TARGETS`` vertices consecutive in Z order (so close to each
  other) meet, in chunks of ``SOURCES``, the vertices within R of the block's box (R the
  largest radius; a grid of cells of side R / ``SPLIT`` finds them) in dense float32 arrays
  compiled by JAX: squared distances by one matrix product, the normal's covariance by
  another. The blocks change with the mesh, but a target's sum does not, apart from the
  order of float32 additions.
* **One pass for all radii.** A pair's kernel is a function of d^2 alone, so the kernel is
  taken piecewise linear in d^2 between ``BINS + 1`` knots on [0, R^2] (hat weights). Each
  pair adds its area, and its area times its offset along the target's normal, to the two
  knots around its d^2; each radius then costs one product of the ``(T, BINS + 1)`` knot
  sums with its kernels' knot values instead of a pass over the pairs. The interpolated
  kernel depends on distances only, so the descriptor stays similarity-invariant and a
  crop changes nothing for a vertex farther than rho from the cut (up to float32
  rounding). The embedding and the detection both call this function.

Against the exact float64 kernel of session 7, theta differs by at most 0.01 degrees on
spot subdivided (p99 0.0025 degrees; the units are 1.5 degrees wide). The cost is about
25 ns per candidate pair (about twice as many as the pairs within R), mostly the scatter
of the knot sums (XLA's scatter on the CPU; evaluating the 2 x 11 kernels densely measured
twice that, 54 ns), so it grows as n^2 at a fixed ``scale``.

**One radius** (the default since session 9: rho from the median edge, no factor search):
the knots serve no purpose, and the two exact kernels are evaluated densely instead
(``_single_sums``: per chunk, two matrix products with the sources' 1, y and y y^T, no
scatter). The means and the normal come from the same sums, so one pass replaces two.
Horse, a warm local detection: 7.9 s to 3.3 s (benchmarks/RESULTS-crop-local.md, session 9
part 2); theta within p99 0.001 degree of the knot path.

**A few radii, exactly** (session 15; ``descriptor_sums``' default up to ``DENSE_RADII``):
``_dense_sums`` evaluates the two exact kernels at each of the S radii from one d^2 a chunk
and sums all 2 S of them against the sources' 1 and y in one matrix product (and the y y^T
of the first radius, for the normal): the crop mode's five factors of rho and its centres in
one pass, every block dispatched first. Igea cropped 30 %, its local evidence 17.3 s to
7.4 s (benchmarks/RESULTS-crop-local.md, session 15); at the first radius the sums are the
one-radius path's but for the order of float32 additions.

**Without the host loop** (session 16 part 2): the dense path, at one radius and at a
few, runs ``local_dense.dense_pass``, the per-vertex pass's groups of blocks and items of
sources (``local_adaptive._adaptive_pass``) with these kernels: no Python loop over the
blocks, one compiled shape, each block's items added in float64. ``descriptor_sums``, the
entry point of both paths, moved to ``local_dense`` with it (which imports this module).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["BINS", "kernel_values"]

#: knots of the piecewise-linear kernel in d^2
BINS = 256
#: cells of side R / SPLIT; targets per block; sources per chunk (fixed: two compilations)
SPLIT, TARGETS, SOURCES = 2, 64, 2048
#: the dense kernels serve up to this many radii (``local_dense.descriptor_sums``' "auto";
#: session 15; their sources go in ``local_adaptive.ITEM_SOURCES`` items since session 16)
DENSE_RADII = 8


def kernel_values(d2, sigma: float, radius: float):
    """The windowed Gaussian (1 - d^2 / radius^2)_+^2 exp(-d^2 / 2 sigma^2), elementwise."""
    window = np.maximum(1.0 - d2 / (radius * radius), 0.0) ** 2
    return window * np.exp(-d2 / (2.0 * sigma * sigma))


def _d2(x, y):
    xx = jnp.sum(x * x, axis=1)
    yy = jnp.sum(y * y, axis=1)
    return jnp.maximum(xx[:, None] + yy[None, :] - 2.0 * (x @ y.T), 0.0)


@jax.jit
def _moment_sums(total, x, y, w, r0):
    """``total`` plus, per target, the rho/2 kernel's sums of 1, y and y y^T (10 columns)
    over one chunk of sources."""
    d2 = _d2(x, y)
    k = jnp.maximum(1.0 - d2 / (r0 * r0), 0.0) ** 2 * jnp.exp(-d2 / (0.5 * r0 * r0))
    cols = [w] + [w * y[:, a] for a in range(3)]
    cols += [w * y[:, a] * y[:, b] for a in range(3) for b in range(a, 3)]
    return total + k @ jnp.stack(cols, axis=1)


@functools.partial(jax.jit, static_argnames="bins")
def _knot_sums(total, x, y, w, normal, big2, *, bins):
    """``total`` (``(T (bins + 1), 4)``) plus, per target, hat-weighted sums of the area
    and of the area times the offset along the target's normal at the knots of d^2:
    (lo area, lo offset, hi area, hi offset), at the knot below (lo) a pair's share of
    that knot, and its share of the knot above (hi), added there by ``_block``."""
    d2 = _d2(x, y)
    u = d2 * (bins / big2)
    b = jnp.minimum(u.astype(jnp.int32), bins - 1)
    frac = u - b
    a = jnp.where(d2 < big2, w[None, :], 0.0)
    offset = normal @ y.T - jnp.sum(normal * x, axis=1)[:, None]
    values = jnp.stack([a * (1 - frac), a * (1 - frac) * offset, a * frac, a * frac * offset], -1)
    index = (jnp.arange(x.shape[0], dtype=jnp.int32)[:, None] * (bins + 1) + b).ravel()
    return total.at[index].add(values.reshape(-1, 4), mode="promise_in_bounds")


@jax.jit
def _single_sums(total, x, y, w, r):
    """One radius (session 9 part 2): ``total`` ``(T, 14)`` plus, per target, the rho/4
    kernel's sums of 1 and y (4 columns) and the rho/2 kernel's sums of 1, y and y y^T
    (10 columns), the exact windowed Gaussians evaluated densely: two matrix products,
    no scatter."""
    d2 = _d2(x, y)
    fine, coarse = _kernels(d2, r)
    cols = _columns(y, w)
    return total + jnp.concatenate([fine @ cols[:, :4], coarse @ cols], axis=1)


def _kernels(d2, r):
    """The descriptor's two windowed Gaussians at radius ``r``, elementwise in d^2 (the
    formula of ``kernel_values``, in JAX): sigma = rho / 4 (fine) and rho / 2 (coarse)."""
    window = jnp.maximum(1.0 - d2 / (r * r), 0.0) ** 2
    fine = window * jnp.exp(-8.0 * d2 / (r * r))  # sigma = rho / 4
    coarse = window * jnp.exp(-2.0 * d2 / (r * r))  # sigma = rho / 2
    return fine, coarse


def _columns(y, w):
    """The sources' area-weighted 1, y and y y^T, ``(SOURCES, 10)``."""
    cols = [w] + [w * y[:, a] for a in range(3)]
    cols += [w * y[:, a] * y[:, b] for a in range(3) for b in range(a, 3)]
    return jnp.stack(cols, axis=1)


@jax.jit
def _dense_sums(total, x, y, w, radii):
    """Several radii, exactly (session 15): ``total`` ``(T, 8 S + 6)`` plus, per target and
    radius s, the fine and the coarse kernel's sums of 1 and y (columns 8 s to 8 s + 7),
    then the coarse kernel's sums of y y^T at ``radii[0]`` (the normal's; last 6): one d^2
    a chunk, the 2 S kernels stacked into one matrix product with the sources' 1 and y
    (a fifth faster than a product each), no knots and no scatter."""
    d2 = _d2(x, y)
    cols = _columns(y, w)
    kernels = [k for s in range(radii.shape[0]) for k in _kernels(d2, radii[s])]
    t = x.shape[0]
    first = jnp.concatenate(kernels, axis=0) @ cols[:, :4]  # (2 S T, 4)
    first = first.reshape(len(kernels), t, 4).transpose(1, 0, 2).reshape(t, -1)
    return total + jnp.concatenate([first, kernels[1] @ cols[:, 4:]], axis=1)


def _single_finish(acc, oriented, r):
    """From the ``(m, 14)`` sums of ``_single_sums`` at one radius (any number of rows;
    ``r`` a float, or ``(m,)``, a radius per row): h ``(m, 1)``, n . (m_{rho/4} -
    m_{rho/2}) / rho (n from the same rho/2 sums as in ``_block``), and the patch mean
    m_{rho/2} ``(m, 3)`` (about each block's centre) and normal n ``(m, 3)``."""
    acc = np.asarray(acc, np.float64)
    normal = _normals(acc[:, 4:], oriented)
    with np.errstate(invalid="ignore", divide="ignore"):
        coarse = acc[:, 5:8] / acc[:, 4:5]
    return _h(acc[:, :8], normal, r)[:, None], coarse, normal


def _h(sums, normal, r):
    """h = n . (m_{rho/4} - m_{rho/2}) / rho from one radius's ``(m, 8)`` kernel sums (the
    fine kernel's of 1 and y, then the coarse kernel's), ``(m,)``: the one home of the
    descriptor's last step, at one radius and at several (``_dense_finish``)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = sums[:, 1:4] / sums[:, :1] - sums[:, 5:8] / sums[:, 4:5]
    return np.sum(normal * diff, axis=1) / r


def _dense_finish(acc, oriented, radii):
    """``_single_finish`` for the ``(m, 8 S + 6)`` sums of ``_dense_sums`` at S radii: h
    ``(m, S)`` (n from the rho/2 sums at ``radii[0]``), and the patch mean and normal at
    ``radii[0]``."""
    acc = np.asarray(acc, np.float64)
    first = np.concatenate([acc[:, :8], acc[:, 8 * len(radii) :]], axis=1)  # (m, 14)
    h0, mean, normal = _single_finish(first, oriented, radii[0])
    h = np.empty((len(acc), len(radii)))
    h[:, 0] = h0[:, 0]
    for s in range(1, len(radii)):
        h[:, s] = _h(acc[:, 8 * s : 8 * s + 8], normal, radii[s])
    return h, mean, normal


def _cells(v: np.ndarray, side: float):
    """Vertices sorted by cell (x, then y, then z), and the table ``_sources`` reads: the
    sorted cells' linear codes, the lowest cell and the grid's size."""
    key = np.floor(v / side).astype(np.int64)
    low = key.min(axis=0)
    key -= low
    dims = key.max(axis=0) + 1
    code = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    order = np.argsort(code, kind="stable")
    return order, (code[order], low, dims)


def _morton(v: np.ndarray, side: float) -> np.ndarray:
    """The vertices in Z order of cells of side ``side`` (consecutive vertices lie close)."""
    key = np.floor((v - v.min(axis=0)) / side).astype(np.int64)
    key = np.minimum(key, 2**20 - 1)
    code = np.zeros(len(v), np.int64)
    for bit in range(20):
        for a in range(3):
            code |= ((key[:, a] >> bit) & 1) << (3 * bit + a)
    return np.argsort(code, kind="stable")


def _sources(v, order, table, box, side: float, big: float) -> tuple:
    """The vertices within ``big`` of the box ``(low, high)``, in the order of the cells
    (x, y, z; session 11: one ``searchsorted`` per row of cells along z, not a dict look-up
    per cell, the same sources in the same order), and their squared gaps to the box:
    ``_sources_many`` for one box."""
    low, high = (np.asarray(b, np.float64)[None] for b in box)
    src, gap2, _ = _sources_many(v, order, table, (low, high), side, np.array([big]))
    return src, gap2


def _sources_many(v, order, table, boxes, side: float, bigs: np.ndarray):
    """``_sources`` for B boxes at once (session 16: the per-vertex pass's blocks, a group
    of them a call, no Python loop): the boxes ``(low, high)``, ``(B, 3)`` each, and their reaches
    ``bigs`` ``(B,)``. Returns the sources of every box, box after box, each box's in
    ``_sources``' order, their squared gaps to their box and their box's index ``(m,)``.
    Each row of cells is cut to the cells it can reach (``_row_span``, session 17)."""
    codes, grid_low, dims = table
    low, high = boxes
    reach = np.asarray(bigs, np.float64)[:, None]
    first = np.maximum(np.floor((low - reach) / side).astype(np.int64) - grid_low, 0)
    last = np.minimum(np.floor((high + reach) / side).astype(np.int64) - grid_low, dims - 1)
    across = last[:, 1] - first[:, 1] + 1
    count = (last[:, 0] - first[:, 0] + 1) * across  # rows of cells along z, a box
    box = np.repeat(np.arange(len(low)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    i, j = first[box, 0] + k // across[box], first[box, 1] + k % across[box]
    row = (i * dims[1] + j) * dims[2]
    z_first, z_last = _row_span(i, j, box, boxes, reach[:, 0], side, grid_low, first, last)
    starts = np.searchsorted(codes, row + z_first, side="left")
    stops = np.maximum(np.searchsorted(codes, row + z_last, side="right"), starts)
    lengths = stops - starts
    offsets = np.cumsum(lengths) - lengths
    src = order[np.repeat(starts - offsets, lengths) + np.arange(int(lengths.sum()))]
    runs = np.bincount(box, lengths, minlength=len(low)).astype(np.int64)  # candidates a box
    box = np.repeat(box, lengths)
    gap2 = _gap2(v, src, boxes, runs)
    keep = np.flatnonzero(gap2 < np.repeat(reach[:, 0] ** 2, runs))
    return src[keep], gap2[keep], box[keep]


def _gap2(v, src, boxes, runs):
    """The squared gaps of the vertices ``src`` to their boxes ``(low, high)``, the boxes'
    candidates one run after another (``runs`` a box): axis by axis, in place (a fifth of
    the time of ``(m, 3)`` temporaries), each coordinate gathered from a contiguous copy of
    its axis and each box's bound repeated over its run, not gathered for every candidate
    (session 18: the same gaps bit for bit in about 0.7 of the time)."""
    low, high = boxes
    axes = np.ascontiguousarray(np.asarray(v, np.float64).T)
    gap2 = np.zeros(len(src))
    for a in range(3):
        x = axes[a][src]
        gap = np.repeat(low[:, a], runs)
        np.subtract(gap, x, out=gap)
        np.maximum(gap, x - np.repeat(high[:, a], runs), out=gap)
        np.maximum(gap, 0.0, out=gap)
        gap *= gap
        gap2 += gap
    return gap2


#: the cells' bounds in ``_row_span`` are widened by this fraction of a cell, so that the
#: rounding of ``floor(v / side)`` never leaves out a vertex within reach
CELL_SLACK = 1e-6


def _row_span(i, j, box, boxes, reach, side: float, grid_low, first, last):
    """The cells along z that a row of cells (i, j) of box ``box`` can reach (session 17):
    a row whose x-y gap g to the box is at least the reach holds no source, and the others'
    vertices lie within sqrt(reach^2 - g^2) of the box along z. Both bounds come from cell
    bounds widened by ``CELL_SLACK``, so every vertex that ``_sources_many``'s own test keeps
    lies within them: the same sources in the same order, from fewer candidates (igea cropped
    30 %, the smooth part's four radii: 10.5 million candidates for its 6.8 million sources,
    12.4 million before; the search 0.73 s to 0.47 s). Returns the first and last z cells
    ``(m,)`` (an empty row: last < first)."""
    low, high = boxes
    g2 = np.zeros(len(i))
    for a, cell in ((0, i), (1, j)):
        lo = (cell + grid_low[a] - CELL_SLACK) * side  # the cell's x (y) range, widened
        hi = (cell + grid_low[a] + 1.0 + CELL_SLACK) * side
        gap = np.maximum(np.maximum(lo - high[box, a], low[box, a] - hi), 0.0)
        g2 += gap * gap
    r = reach[box]
    along = np.sqrt(np.maximum(r * r - g2, 0.0)) + 2.0 * CELL_SLACK * side
    z_first = np.maximum(np.floor((low[box, 2] - along) / side).astype(np.int64) - grid_low[2], 0)
    z_last = np.minimum(
        np.floor((high[box, 2] + along) / side).astype(np.int64) - grid_low[2], last[box, 2]
    )
    z_first = np.maximum(z_first, first[box, 2])
    return z_first, np.where(g2 < r * r, z_last, z_first - 1)


def _pad(a: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros((size,) + a.shape[1:], np.float32)
    out[: len(a)] = a
    return out


def _normals(moments: np.ndarray, oriented: np.ndarray) -> np.ndarray:
    """Least-variance axes of the covariances that ``moments`` ``(T, 10)`` give, oriented
    along ``oriented``."""
    m = moments.astype(np.float64)
    total = np.where(m[:, 0] > 0, m[:, 0], 1.0)
    mean = m[:, 1:4] / total[:, None]
    cov = np.empty((len(m), 3, 3))
    c = 4
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = m[:, c] / total - mean[:, a] * mean[:, b]
            c += 1
    normal = np.linalg.eigh(cov)[1][:, :, 0]
    side = np.sign(np.sum(normal * oriented, axis=1))
    return normal * np.where(side == 0, 1.0, side)[:, None]


def _chunks(v, weight, src, centre, size: int = SOURCES):
    """The sources in chunks of ``size`` (positions less ``centre``, areas; zero areas
    pad the last): ``(C, size, 3)``, ``(C, size)``."""
    count = max(1, -(-len(src) // size))
    y = np.zeros((count * size, 3), np.float32)
    w = np.zeros(count * size, np.float32)
    y[: len(src)] = v[src] - centre
    w[: len(src)] = weight[src]
    return y.reshape(count, size, 3), w.reshape(count, size)


def _block(x, near, chunks, oriented, r0: float, big2: float, kernels):
    """h of one block of targets (``(T, S_radii)``): moments over the ``near`` chunks (the
    sources within r0), normals, knot sums over all ``chunks``, kernels."""
    moments = jnp.zeros((TARGETS, 10), jnp.float32)
    for y, w in zip(*near, strict=True):
        moments = _moment_sums(moments, x, y, w, np.float32(r0))
    normal = _normals(np.asarray(moments), oriented).astype(np.float32)
    acc = jnp.zeros((TARGETS * (BINS + 1), 4), jnp.float32)
    for y, w in zip(*chunks, strict=True):
        acc = _knot_sums(acc, x, y, w, normal, np.float32(big2), bins=BINS)
    acc = np.asarray(acc, np.float64).reshape(TARGETS, BINS + 1, 4)
    area = acc[:, :, 0].copy()
    area[:, 1:] += acc[:, :-1, 2]
    moved = acc[:, :, 1].copy()
    moved[:, 1:] += acc[:, :-1, 3]
    fine, coarse, radii = kernels
    with np.errstate(invalid="ignore", divide="ignore"):
        return ((moved @ fine) / (area @ fine) - (moved @ coarse) / (area @ coarse)) / radii


def _knot_pass(v, weight, oriented, radii, order, table, blocks):
    """``descriptor_sums`` through the knots (module docstring), block by block."""
    big = float(radii.max())
    big2, side = big * big, big / SPLIT
    knots = np.arange(BINS + 1) * (big2 / BINS)
    kernels = (
        np.stack([kernel_values(knots, r / 4.0, r) for r in radii], axis=1),
        np.stack([kernel_values(knots, r / 2.0, r) for r in radii], axis=1),
        radii,
    )
    out = np.empty((len(radii), len(v)))
    for lo in range(0, len(v), TARGETS):
        tgt = blocks[lo : lo + TARGETS]
        box = (v[tgt].min(axis=0), v[tgt].max(axis=0))
        src, gap2 = _sources(v, order, table, box, side, big)
        centre = 0.5 * (box[0] + box[1])
        chunks = _chunks(v, weight, src, centre)
        x = _pad(v[tgt] - centre, TARGETS)
        o = _pad(oriented[tgt], TARGETS)
        near = _chunks(v, weight, src[gap2 < radii[0] ** 2], centre)
        out[:, tgt] = _block(x, near, chunks, o, radii[0], big2, kernels)[: len(tgt)].T
    return out
