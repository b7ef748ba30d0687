"""Many-key detection in O(M log n) per key: structures built once per mesh, exact statistics.

``score.detection_arrays`` makes a pass over all n vertices for each key (searchsorted of
every theta into the key's intervals, then ``segment_sum``). Here the per-mesh work is done
once, on the host, and each key costs only O(M log n) gathers, where M is the number of
labelled intervals (about 206 at the default t = 0.7 deg):

1. The valid vertices are sorted by theta. Interval j of a key, [start_j, end_j), is then the
   index range [lo_j, hi_j) with lo_j = #{theta < start_j} and hi_j = #{theta < end_j}: two
   binary searches of M boundaries into n sorted angles (M log n), not n into M (n log M).
2. #{d_r < 0}, #{d_r > 0} and the sums of squares of eqs 6-7 are differences of prefix
   sums, accumulated in float64 on the host; the sums are stored as double-float pairs
   (hi, lo) of float32, so a range sum is accurate to float32 rounding of the exact sum even
   on 134k vertices (a float32 prefix sum would cancel), and the counts as float32 (exact
   below 2^24), all in one 32-byte row per position, so one row gather fetches them.
3. The tail counts N(I_r) = #{d_r > b sigma_l} and N(I_l) = #{d_r < -b sigma_r} over an
   index range are rank queries on a *wavelet matrix* of the ranks of d_r (in theta order):
   a threshold becomes a rank c by a search into sorted d_r, and #{v < c in [lo, hi)} is
   read in L = bit_length(P) / 2 steps (radix 4) of a few gathers each.
4. The binary searches (M bounds into theta, 2M thresholds into d_r) start from a lookup
   table on the floats' bit patterns (``GridIndex``), so each takes a handful of probes.

Everything of one key is then as in ``statistics.IntervalStats`` (intervals [start, end),
sigma_l and sigma_r from ``statistics.sigma_estimate``, the same ``statistics.usable_rule``)
and the score is ``score.detection_from_stats``, the very function the one-key detector ends
with.
The sums of squares are more accurate than the reference's float32 ``segment_sum``, so a
vertex lying within float32 rounding of b sigma can, rarely, be counted on the other side.

Vertex counts are padded to size buckets (``padding.padded_size``), so meshes of similar size
share one compilation, and keys are processed ``chunk`` at a time by one compiled function
(the last chunk padded), so every key count runs one compilation per bucket and memory stays
bounded whatever the number of keys.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import LabelledIntervals, likely_intervals
from ..core.padding import padded_size
from ..core.params import Params
from ..core.score import DetectionArrays, detection_from_stats
from ..core.statistics import IntervalStats, Thresholds, sigma_estimate, usable_rule

__all__ = [
    "DEFAULT_CHUNK",
    "GridIndex",
    "SortedMesh",
    "count_below",
    "count_less",
    "detect_sorted",
    "grid_index",
    "sorted_mesh",
    "sorted_statistics",
    "wavelet_matrix",
]

#: theta of padding vertices: above pi and above the padding intervals' 4.0.
PAD_THETA = 8.0
#: Smallest vertex bucket.
MIN_BUCKET = 1024
#: Bits per level of the wavelet matrix: radix 4, ceil(log2(P) / 2) levels. Measured on
#: 35k and 134k vertices, radix 4 beats radix 2 (more levels) and radix 16 (a 4x larger
#: table to build) on build + 1000 keys.
DIGIT_BITS = 2
#: Keys per compiled step, whatever the number of keys (the last chunk is padded), so one
#: compilation serves every key count. Measured on 35k vertices (1000 keys): 512 is 25 %
#: faster than 1024 (the working set of a chunk stays in cache) and no faster than 128.
DEFAULT_CHUNK = 128
#: Interval columns are trimmed to a multiple of this (t = 0.7 deg pads 258 columns for the
#: ~206 labelled intervals a key has; trimming to 224 saves 13 % of the per-key work).
TRIM = 16


class GridIndex(NamedTuple):
    """Sorted float32 values and a lookup table bracketing any query (a pytree).

    A float's bit pattern, mapped to an unsigned key that sorts like the float, shifted right
    by ``shift`` bits, is its cell: a monotone map, so all values of lower cells are below a
    query and all of higher cells above it. ``#{values < x}`` is then ``first[cell(x)]`` plus
    a binary search of at most ``steps`` probes inside the query's cell.

    Attributes:
        values: ``(P,) float32`` sorted; padding ``+inf``.
        first: ``(P + 1,) int32``; ``first[c]`` = #{values whose cell is below c}.
        base: ``() uint32`` key of the smallest value; shift: ``() uint32``.
        steps: ``() int32`` bit length of the largest cell occupancy.
    """

    values: jax.Array
    first: jax.Array
    base: jax.Array
    shift: jax.Array
    steps: jax.Array


class SortedMesh(NamedTuple):
    """Per-mesh structures for many-key detection (a pytree; ``P`` = padded vertex count).

    Attributes:
        theta: ``GridIndex`` of the valid vertices' polar angles (theta order = the
            vertex order used by every other field).
        prefix: ``(P + 1, 8) float32`` prefix sums over theta order: #{d_r < 0},
            #{d_r > 0} (exact integers in float32), then sum d_r^2 [d_r < 0] and
            sum d_r^2 [d_r > 0] each as a double-float pair (hi, lo) accumulated in
            float64, then two zero columns (rows of 32 bytes).
        d: ``GridIndex`` of the valid d_r values.
        wavelet: ``(L, P + 1, R - 1) int32``; ``wavelet[k, i, g - 1]`` = #{entries among
            the first i of level k whose digit is below g} (the radix-R wavelet matrix,
            R = 2^DIGIT_BITS, of the ranks of d_r in theta order, most significant digit
            first; see ``wavelet_matrix``).
    """

    theta: GridIndex
    prefix: jax.Array
    d: GridIndex
    wavelet: jax.Array


def _order_key_np(x: np.ndarray) -> np.ndarray:
    x = np.where(x == 0, np.float32(0.0), x).astype(np.float32)  # -0.0 sorts as +0.0
    u = x.view(np.uint32)
    return np.where(u >> 31 == 1, ~u, u | np.uint32(0x80000000)).astype(np.uint32)


def _order_key(x: jax.Array) -> jax.Array:
    x = jnp.where(x == 0, jnp.float32(0.0), x)
    u = jax.lax.bitcast_convert_type(x, jnp.uint32)
    return jnp.where(jnp.right_shift(u, 31) == 1, ~u, u | jnp.uint32(0x80000000))


def grid_index(values: np.ndarray, size: int) -> GridIndex:
    """Build a ``GridIndex`` (NumPy leaves) of ``values (n,) float32`` padded to ``size``.

    Host side; ``values`` already sorted is cheapest (they are sorted if not).
    """
    vals = np.asarray(values, np.float32)
    if vals.size > 1 and not np.all(vals[1:] >= vals[:-1]):
        vals = np.sort(vals)
    n = vals.shape[0]
    padded = np.full(size, np.inf, np.float32)
    padded[:n] = vals
    if n == 0:
        return GridIndex(
            padded, np.zeros(size + 1, np.int32), np.uint32(0), np.uint32(31), np.int32(0)
        )
    keys = _order_key_np(vals)
    base = keys[0]
    span = int(keys[-1]) - int(base)
    shift = 0
    while (span >> shift) >= size:
        shift += 1
    cells = ((keys - base) >> np.uint32(shift)).astype(np.int32)
    occupancy = np.bincount(cells, minlength=size)
    first = np.zeros(size + 1, np.int32)
    np.cumsum(occupancy, out=first[1:])
    steps = int(occupancy.max()).bit_length()
    return GridIndex(padded, first, np.uint32(base), np.uint32(shift), np.int32(steps))


def _take(table: jax.Array, index: jax.Array) -> jax.Array:
    # every index is in range by construction; this mode lets XLA skip the clamping
    return table.at[index].get(mode="promise_in_bounds")


def count_below(grid: GridIndex, x: jax.Array, inclusive: jax.Array | bool = False) -> jax.Array:
    """#{grid.values < x} (``<=`` where ``inclusive``) for every entry of ``x`` (int32).

    Equals ``jnp.searchsorted(values, x, side="right" if inclusive else "left")``: two
    table gathers, then ``grid.steps`` probes of a branchless binary search inside the
    query's cell (every value of a lower cell is below x, every value of a higher one above).
    """
    size = grid.values.shape[0]
    off = jnp.maximum(_order_key(x), grid.base) - grid.base
    cell = jnp.minimum(jnp.right_shift(off, grid.shift), size - 1).astype(jnp.int32)
    begin, end = _take(grid.first, cell), _take(grid.first, cell + 1)

    def step(k, pos):
        cand = pos + jnp.left_shift(1, grid.steps - 1 - k)
        probe = _take(grid.values, jnp.clip(cand - 1, 0, size - 1))
        below = jnp.where(inclusive, probe <= x, probe < x)
        return jnp.where((cand <= end) & below, cand, pos)

    return jax.lax.fori_loop(0, grid.steps, step, begin)


def wavelet_matrix(values: np.ndarray, levels: int, digit_bits: int = 1) -> np.ndarray:
    """The radix-2^digit_bits wavelet matrix of ``values`` (ints below 2^(bits x levels)).

    Level k reads digit ``levels - 1 - k`` of the sequence left by a stable sort of level
    k - 1 on its own digit (digit_bits = 1 is the classic binary wavelet matrix).

    Returns:
        ``(levels, P + 1, R - 1) int32`` with ``R = 2^digit_bits``: entry ``[k, i, g - 1]``
        is the number of the first i entries of level k whose digit is below g, for
        g = 1 .. R - 1 (g = 0 gives 0 and g = R gives i, so they are not stored).
    """
    cur = np.asarray(values, np.int64)
    p = cur.shape[0]
    radix = 1 << digit_bits
    out = np.empty((levels, p + 1, radix - 1), np.int32)
    out[:, 0] = 0
    # The R - 1 running counts of one level are packed into bit fields of one int64 and
    # accumulated by a single 1-D cumsum (3x fewer passes than a cumsum over (P, R - 1)).
    width = 63 // (radix - 1)
    packed = p < (1 << width)
    fields = np.array(
        [sum(1 << (width * (g - 1)) for g in range(dg + 1, radix)) for dg in range(radix)], np.int64
    )
    below = np.arange(1, radix, dtype=np.uint8)[None, :]
    for k in range(levels):
        digit = ((cur >> (digit_bits * (levels - 1 - k))) & (radix - 1)).astype(np.uint8)
        if packed:
            run = np.cumsum(fields[digit])
            for g in range(1, radix):
                out[k, 1:, g - 1] = (run >> (width * (g - 1))) & ((1 << width) - 1)
        else:
            np.cumsum(digit[:, None] < below, axis=0, dtype=np.int32, out=out[k, 1:])
        cur = cur[np.argsort(digit, kind="stable")]  # a radix sort for uint8 keys
    return out


def count_less(sm: SortedMesh, lo: jax.Array, hi: jax.Array, c: jax.Array) -> jax.Array:
    """#{ranks < c} among theta-order positions [lo, hi) (equal shapes, int32).

    At level k with digit g of c: the entries of the range whose digit is below g are below
    c and counted; the search follows those equal to g into the next level, where they sit
    at ``start[g] + (their rank among the digit-g entries)``.
    """
    levels, width, inner = sm.wavelet.shape
    radix = inner + 1
    bits = radix.bit_length() - 1
    flat = sm.wavelet.reshape(-1)

    def below(row, i, g):  # #{first i entries with digit < g}, g in 0..radix
        got = _take(flat, row + i * inner + jnp.clip(g - 1, 0, inner - 1))
        return jnp.where(g == 0, 0, jnp.where(g == radix, i, got))

    def step(k, carry):
        lo, hi, res = carry
        g = jnp.right_shift(c, bits * (levels - 1 - k)) & (radix - 1)
        row = k * width * inner
        lo_lt, lo_le = below(row, lo, g), below(row, lo, g + 1)
        hi_lt, hi_le = below(row, hi, g), below(row, hi, g + 1)
        start = below(row, width - 1, g)
        res = res + (hi_lt - lo_lt)
        return start + lo_le - lo_lt, start + hi_le - hi_lt, res

    return jax.lax.fori_loop(0, levels, step, (lo, hi, jnp.zeros_like(lo)))[2]


def _prefix_rows(d_s: np.ndarray, size: int) -> np.ndarray:
    """``SortedMesh.prefix`` ``(size + 1, 8) float32`` of ``d_s`` (d_r in theta order)."""
    n = d_s.shape[0]
    neg, pos = d_s < 0, d_s > 0
    sq = np.square(d_s.astype(np.float64))
    out = np.zeros((size + 1, 8), np.float32)
    out[1 : n + 1, 0] = np.cumsum(neg, dtype=np.int32)
    out[1 : n + 1, 1] = np.cumsum(pos, dtype=np.int32)
    for col, side in ((2, neg), (4, pos)):
        run = np.cumsum(np.where(side, sq, 0.0))
        hi = run.astype(np.float32)
        out[1 : n + 1, col] = hi
        out[1 : n + 1, col + 1] = (run - hi).astype(np.float32)
    out[n + 1 :] = out[n]
    return out


def sorted_mesh(theta, d, valid, size: int | None = None) -> SortedMesh:
    """Build the per-mesh structures on the host (O(n log n), once per mesh).

    Args:
        theta, d, valid: ``(n,)`` from ``Analysis`` (float32, float32, bool).
        size: padded vertex count (``padded_size(valid count, MIN_BUCKET)`` if omitted).
    """
    theta = np.asarray(theta, np.float32)
    d = np.asarray(d, np.float32)
    valid = np.asarray(valid, bool)
    theta, d = theta[valid], d[valid]
    n = theta.shape[0]
    size = padded_size(n, MIN_BUCKET) if size is None else int(size)
    if size < n:
        raise MeshmarkError(f"padded size must be >= the {n} valid vertices, got {size}")
    # Tie order is irrelevant: every query is a count by value (ties fall on one side of any
    # bound or threshold), so the faster unstable sort gives the same statistics.
    order = np.argsort(theta)
    theta_s, d_s = theta[order], d[order]
    # ranks of d_r in theta order; padding entries rank above every real value
    by_value = np.argsort(d_s)
    ranks = np.arange(size, dtype=np.int64)
    ranks[by_value] = np.arange(n)
    levels = -(-int(size).bit_length() // DIGIT_BITS)  # a rank query c <= size < R^levels
    # The wavelet matrix is half of the build and independent of the rest; NumPy's sorts and
    # cumsums release the GIL, so it runs beside the prefix sums on a second core.
    with ThreadPoolExecutor(max_workers=1) as pool:
        wavelet = pool.submit(wavelet_matrix, ranks, levels, DIGIT_BITS)
        host = SortedMesh(
            theta=grid_index(theta_s, size),
            prefix=_prefix_rows(d_s, size),
            d=grid_index(d_s[by_value], size),
            wavelet=wavelet.result(),
        )
    return jax.device_put(host)  # one transfer of every leaf


def sorted_statistics(
    sm: SortedMesh, intervals: LabelledIntervals, thresholds: Thresholds
) -> IntervalStats:
    """``IntervalStats`` from the per-mesh structures; fields shaped like the intervals'.

    Works on one key ``(M,)`` or a stack ``(K, M)`` alike (elementwise in the intervals).
    """
    starts = jnp.asarray(intervals.starts, jnp.float32)
    ends = jnp.asarray(intervals.ends, jnp.float32)
    bounds = count_below(sm.theta, jnp.stack([starts, ends]))  # [start, end) -> [lo, hi)
    lo, hi = bounds[0], bounds[1]
    rows = _take(sm.prefix, hi) - _take(sm.prefix, lo)  # (..., 8) range sums
    count_i = hi - lo
    count = count_i.astype(jnp.float32)
    n_neg, n_pos = rows[..., 0], rows[..., 1]
    sq_neg = jnp.maximum(rows[..., 2] + rows[..., 3], 0.0)
    sq_pos = jnp.maximum(rows[..., 4] + rows[..., 5], 0.0)
    sigma_l = sigma_estimate(sq_neg, n_neg)  # eq 6
    sigma_r = sigma_estimate(sq_pos, n_pos)  # eq 7
    thr_r, thr_l = thresholds.b * sigma_l, thresholds.b * sigma_r
    # d > thr  <=>  rank(d) >= #{d <= thr};   d < -thr  <=>  rank(d) < #{d < -thr}
    inclusive = jnp.array([True, False]).reshape((2,) + (1,) * thr_r.ndim)
    ranks = count_below(sm.d, jnp.stack([thr_r, -thr_l]), inclusive)
    below = count_less(sm, jnp.stack([lo, lo]), jnp.stack([hi, hi]), ranks)
    tail_r = (count_i - below[0]).astype(jnp.float32)  # N(I_r), eq 9
    tail_l = below[1].astype(jnp.float32)  # N(I_l), eq 10
    usable = usable_rule(
        jnp.asarray(intervals.labels), count, n_neg, n_pos, thresholds.min_vertices
    )
    return IntervalStats(count, n_neg, n_pos, sigma_l, sigma_r, tail_r, tail_l, usable)


@partial(jax.jit, static_argnames=("thresholds",))
def _chunk_detect(sm: SortedMesh, intervals: LabelledIntervals, thresholds: Thresholds):
    stats = sorted_statistics(sm, intervals, thresholds)
    return jax.vmap(detection_from_stats)(stats, jnp.asarray(intervals.labels))


def detect_sorted(
    sm: SortedMesh,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    chunk: int = DEFAULT_CHUNK,
    params: Params | None = None,
) -> DetectionArrays:
    """``DetectionArrays`` of K keys (``(K, M)`` intervals) as NumPy ``(K,)`` arrays.

    Keys go through one compiled function ``chunk`` at a time (the last chunk is padded by
    repeating its last key), so compilation depends on (bucket, trimmed M, chunk) only.
    ``params`` (the schedule's settings) fixes the trimmed M for nearly every key set.
    """
    k = intervals.starts.shape[0]
    chunk = max(1, int(chunk))
    # Padding columns (label 0, after every key's labelled intervals) cost as much as real
    # ones; keep only up to the longest key, rounded up to TRIM. Nearly every key set fits
    # ``likely_intervals``, so nearly every call has the same width, one compiled shape.
    labels = np.asarray(intervals.labels)
    used = int(np.max(np.nonzero(labels.any(axis=0))[0], initial=-1)) + 1
    if params is not None:
        used = max(used, likely_intervals(params))
    width = min(labels.shape[1], max(TRIM, -(-used // TRIM) * TRIM))
    intervals = LabelledIntervals(*(np.asarray(a)[:, :width] for a in intervals))
    outs = []
    for s in range(0, k, chunk):
        part = [np.asarray(a[s : s + chunk]) for a in intervals]
        pad = chunk - part[0].shape[0]
        if pad:
            part = [np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in part]
        outs.append((_chunk_detect(sm, LabelledIntervals(*part), thresholds), chunk - pad))
    fields = zip(*[[np.asarray(a)[:keep] for a in out] for out, keep in outs], strict=True)
    return DetectionArrays(*(np.concatenate(f) for f in fields))
