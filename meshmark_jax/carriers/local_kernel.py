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
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["BINS", "descriptor_sums", "kernel_values"]

#: knots of the piecewise-linear kernel in d^2
BINS = 256
#: cells of side R / SPLIT; targets per block; sources per chunk (fixed: two compilations)
SPLIT, TARGETS, SOURCES = 2, 64, 2048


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
    window = jnp.maximum(1.0 - d2 / (r * r), 0.0) ** 2
    fine = window * jnp.exp(-8.0 * d2 / (r * r))  # sigma = rho / 4
    coarse = window * jnp.exp(-2.0 * d2 / (r * r))  # sigma = rho / 2
    cols = [w] + [w * y[:, a] for a in range(3)]
    cols += [w * y[:, a] * y[:, b] for a in range(3) for b in range(a, 3)]
    cols = jnp.stack(cols, axis=1)
    return total + jnp.concatenate([fine @ cols[:, :4], coarse @ cols], axis=1)


def _single_dispatch(zero, x, chunks, r: float):
    """One block of targets at one radius: its ``(T, 14)`` sums of ``_single_sums``, left on
    the device (not waited for, so that the host prepares the next block meanwhile);
    ``zero`` is one shared ``(T, 14)`` array of zeros."""
    acc = zero
    for y, w in zip(*chunks, strict=True):
        acc = _single_sums(acc, x, y, w, np.float32(r))
    return acc


def _single_finish(acc, oriented, r: float):
    """From the ``(m, 14)`` sums of ``_single_dispatch`` (any number of rows): h ``(m, 1)``,
    n . (m_{rho/4} - m_{rho/2}) / rho (n from the same rho/2 sums as in ``_block``), and the
    patch mean m_{rho/2} ``(m, 3)`` (about each block's centre) and normal n ``(m, 3)``."""
    acc = np.asarray(acc, np.float64)
    normal = _normals(acc[:, 4:], oriented)
    with np.errstate(invalid="ignore", divide="ignore"):
        coarse = acc[:, 5:8] / acc[:, 4:5]
        diff = acc[:, 1:4] / acc[:, :1] - coarse
    return (np.sum(normal * diff, axis=1) / r)[:, None], coarse, normal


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


def _sources(v, order, table, box, side: float, big: float) -> np.ndarray:
    """The vertices within ``big`` of the box ``(low, high)``, in the order of the cells
    (x, y, z; session 11: one ``searchsorted`` per row of cells along z, not a dict look-up
    per cell, the same sources in the same order)."""
    codes, grid_low, dims = table
    low, high = box
    first = np.maximum(np.floor((low - big) / side).astype(np.int64) - grid_low, 0)
    last = np.minimum(np.floor((high + big) / side).astype(np.int64) - grid_low, dims - 1)
    i, j = np.meshgrid(
        np.arange(first[0], last[0] + 1), np.arange(first[1], last[1] + 1), indexing="ij"
    )
    row = (i.ravel() * dims[1] + j.ravel()) * dims[2]
    starts = np.searchsorted(codes, row + first[2], side="left")
    stops = np.searchsorted(codes, row + last[2], side="right")
    lengths = stops - starts
    offsets = np.cumsum(lengths) - lengths
    src = order[np.repeat(starts - offsets, lengths) + np.arange(int(lengths.sum()))]
    gap = np.maximum(np.maximum(low - v[src], v[src] - high), 0.0)
    gap2 = np.sum(gap * gap, axis=1)
    keep = gap2 < big * big
    return src[keep], gap2[keep]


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


def _chunks(v, weight, src, centre):
    """The sources in chunks of ``SOURCES`` (positions less ``centre``, areas; zero areas
    pad the last): ``(C, SOURCES, 3)``, ``(C, SOURCES)``."""
    count = max(1, -(-len(src) // SOURCES))
    y = np.zeros((count * SOURCES, 3), np.float32)
    w = np.zeros(count * SOURCES, np.float32)
    y[: len(src)] = v[src] - centre
    w[: len(src)] = weight[src]
    return y.reshape(count, SOURCES, 3), w.reshape(count, SOURCES)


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


def descriptor_sums(
    v: np.ndarray, weight: np.ndarray, oriented: np.ndarray, radii, *, patches: bool = False
):
    """h_i at each radius rho of ``radii`` (``local_units`` module docstring), ``(S, n)``.

    Args:
        v: ``(n, 3)`` positions.
        weight: ``(n,)`` vertex areas.
        oriented: ``(n, 3)`` unit vertex normals that orient the least-variance axis.
        radii: S values of rho; the normal is that of the first (rho/2 kernel). With one
            radius the kernels are evaluated exactly and densely (``_single_sums``, two
            matrix products a chunk); with several, through the knots.
        patches: one radius only: also return each vertex's patch mean m_{rho/2} and
            normal n, ``(n, 3)`` each (``local_centre``: the residual's local centre).
    """
    v = np.asarray(v, np.float64)
    radii = np.asarray([float(r) for r in radii])
    big = float(radii.max())
    big2, side = big * big, big / SPLIT
    order, table = _cells(v, side)
    knots = np.arange(BINS + 1) * (big2 / BINS)
    kernels = (
        np.stack([kernel_values(knots, r / 4.0, r) for r in radii], axis=1),
        np.stack([kernel_values(knots, r / 2.0, r) for r in radii], axis=1),
        radii,
    )
    if patches and len(radii) != 1:
        raise ValueError("patches need exactly one radius")
    out = np.empty((len(radii), len(v)))
    blocks = _morton(v, big / 8.0)
    if len(radii) == 1:  # dense exact kernels: no knots, no scatter (part 2)
        return _single_pass(v, weight, oriented, big, order, table, blocks, patches)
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


def _single_pass(v, weight, oriented, big, order, table, blocks, patches):
    """``descriptor_sums`` at one radius ``big``: every block's sums dispatched first, then
    all finished at once (session 11: igea's per-block host waits and small host steps
    were a third of its time)."""
    n = len(v)
    zero = jnp.zeros((TARGETS, 14), jnp.float32)
    pending, rows, centres, tails = [], [], [], []
    for lo in range(0, n, TARGETS):
        tgt = blocks[lo : lo + TARGETS]
        box = (v[tgt].min(axis=0), v[tgt].max(axis=0))
        src, _ = _sources(v, order, table, box, big / SPLIT, big)
        centre = 0.5 * (box[0] + box[1])
        x = _pad(v[tgt] - centre, TARGETS)
        pending.append(_single_dispatch(zero, x, _chunks(v, weight, src, centre), big))
        rows.append(tgt)
        centres.append(np.broadcast_to(centre, (len(tgt), 3)))
        tails.append(len(tgt))
    acc = np.concatenate([np.asarray(a)[:k] for a, k in zip(pending, tails, strict=True)])
    tgt = np.concatenate(rows)
    h, mean, normal = _single_finish(acc, oriented[tgt], big)
    out = np.empty((1, n))
    out[0, tgt] = h[:, 0]
    if not patches:
        return out
    means, normals = np.empty((n, 3)), np.empty((n, 3))
    means[tgt], normals[tgt] = mean + np.concatenate(centres), normal
    return out, means, normals
