"""Both frames' per-cell sums from one pass over the points (``surface_regression``'s
``regress_flipped``; host NumPy, session 12).

The detector tests the frame and the frame with u2 negated (phi -> phi + pi). In a band of an
even number of cells the flipped frame's cells are the first frame's, half a turn on; in a
band of an odd number each flipped cell is made of two half cells of the first frame: the
half v < 0 of one cell, its points' v moved by +1/2, and the half v >= 0 of the next, moved by
-1/2 (``surface_regression.flip_targets``), and there the bump's factor g(v) becomes
g(v +- 1/2) = g(v) - 2 cos 2 pi v. So every sum the regression needs, in either frame, is a
combination of sums over *half cells*: with v' = v + s,

.. math::

    \\sum w u^i v'^j = \\sum_{l \\le j} \\binom{j}{l} s^{j - l} \\sum w u^i v^l,

and the bump's columns are psi' = psi - 2 kappa g(u) cos 2 pi v (kappa = 1 in an odd band's
flipped cell, 0 elsewhere), so their sums are those of psi and of k = g(u) cos 2 pi v. One pass
of 41 ``bincount`` over 2M half cells replaces the 32 of the first frame plus 32 again over the
~57 % of the points in odd bands (session 11).

The radius is taken about each half cell's weighted mean (one more ``bincount``) and moved to
the target cell's mean in the combination: the same rounding safeguard as ``cell_sums``'s
centring (the residual sum of squares loses to rounding a part of the cell's spread of r, not
of r^2), since the half cells' means differ from the cell's by about that spread.
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

__all__ = ["HalfSums", "both_frames", "half_sums"]


class HalfSums(dict):
    """Sums over half cells (``half_sums``), ``(2M,)`` arrays keyed by name: ``("t", i, j)``
    sum w u^i v^j (i + j <= 4), ``("p", i, j)`` and ``("k", i, j)`` sum w psi u^i v^j and
    sum w k u^i v^j (i + j <= 2), ``"pp"``, ``"pk"``, ``"kk"`` (w psi^2, w psi k, w k^2),
    ``("m", i, j)`` sum w rho u^i v^j, ``"mp"``, ``"mk"``, ``"mm"`` (w psi rho, w k rho,
    w rho^2), ``"mean"`` (the half's weighted mean of r, rho = r - mean) and ``"count"``."""


def half_sums(cell, wu, v, gu, gv, cosine, r, m: int) -> HalfSums:
    """The ``HalfSums`` of points in cells ``cell (N,)`` of ``m`` cells with local ``v``, ``wu``
    (w u^i, i <= 4), the bump's factors ``gu`` = g(u), ``gv`` = g(v), ``cosine`` = cos 2 pi v
    and the radius ``r``; half 2 j of cell j holds its points of v < 0, half 2 j + 1 the
    others."""
    key = 2 * cell + (v >= 0.0)
    bins = 2 * m

    def total(weights):
        return np.bincount(key, weights=weights, minlength=bins)

    out = HalfSums(count=np.bincount(key, minlength=bins))
    v_power = [None, v, v * v]
    v_power += [v_power[2] * v, v_power[2] * v_power[2]]
    terms = {}
    for i in range(5):
        for j in range(5 - i):
            term = wu[i] if j == 0 else wu[i] * v_power[j]
            out["t", i, j] = total(term)
            if i + j <= 2:
                terms[i, j] = term
    mean = total(terms[0, 0] * r) / np.maximum(out["t", 0, 0], 1e-300)
    rho = r - mean[key]
    out["mean"] = mean
    psi, k = gu * gv, gu * cosine
    for (i, j), term in terms.items():
        out["p", i, j] = total(term * psi)
        out["k", i, j] = total(term * k)
        out["m", i, j] = total(term * rho)
    wp, wk = terms[0, 0] * psi, terms[0, 0] * k
    out.update(pp=total(wp * psi), pk=total(wp * k), kk=total(wk * k))
    out.update(mp=total(wp * rho), mk=total(wk * rho), mm=total(terms[0, 0] * rho * rho))
    return out


_MONOMIALS = [(i, j) for i in range(5) for j in range(5 - i)]  # i + j <= 4
_LOW = [(i, j) for (i, j) in _MONOMIALS if i + j <= 2]
#: The rows of ``_stacked``: each half cell's sums in a fixed order.
_NAMES = (
    [("t", i, j) for i, j in _MONOMIALS]
    + [(x, i, j) for x in "pkm" for i, j in _LOW]
    + ["pp", "pk", "kk", "mp", "mk", "mm", "count"]
)
_ROW = {name: row for row, name in enumerate(_NAMES)}


@lru_cache(maxsize=4)
def _transform(shift: float, kappa: float) -> np.ndarray:
    """The linear map from a half cell's sums (``_NAMES``) to the same sums of its points with
    v moved by ``shift`` and psi by -2 ``kappa`` k (module docstring): ``(Q, Q)``, "p" rows
    giving psi' = psi - 2 kappa k, "pp" psi'^2 and "mp" psi' rho; the rest as they are."""
    out = np.zeros((len(_NAMES), len(_NAMES)))
    for name, row in _ROW.items():
        if isinstance(name, str):
            continue
        x, i, j = name
        for low in range(j + 1):
            c = comb(j, low) * shift ** (j - low)
            out[row, _ROW[x, i, low]] += c
            if x == "p":
                out[row, _ROW["k", i, low]] -= 2.0 * kappa * c
    for name, parts in (
        ("pp", (("pp", 1.0), ("pk", -4.0 * kappa), ("kk", 4.0 * kappa * kappa))),
        ("pk", (("pk", 1.0),)),
        ("kk", (("kk", 1.0),)),
        ("mp", (("mp", 1.0), ("mk", -2.0 * kappa))),
        ("mk", (("mk", 1.0),)),
        ("mm", (("mm", 1.0),)),
        ("count", (("count", 1.0),)),
    ):
        for source, c in parts:
            out[_ROW[name], _ROW[source]] += c
    out.setflags(write=False)
    return out


def _stacked(sums: HalfSums) -> np.ndarray:
    return np.stack([np.asarray(sums[name], np.float64) for name in _NAMES])


def _combined(lo: np.ndarray, hi: np.ndarray, mean_lo, mean_hi, degrees) -> tuple:
    """The sums of cells each made of two half cells whose (moved) sums are the columns of
    ``lo`` and ``hi`` (``(Q, m)``, rows ``_NAMES``) and whose radii were taken about
    ``mean_lo`` and ``mean_hi`` (``(m,)``): r about the cell's mean is rho + delta on each
    half, delta = the half's mean - the cell's. Returns ``(gram (m, c, c), moment (m, c),
    square (m,), count (m,))``, the columns the monomials u^i v^j of ``degrees`` and psi
    last (``surface_regression.CellSums``'s fields)."""
    row = _ROW
    weight = lo[row["t", 0, 0]] + hi[row["t", 0, 0]]
    first = lo[row["t", 0, 0]] * mean_lo + lo[row["m", 0, 0]]  # sum w r of each half
    first += hi[row["t", 0, 0]] * mean_hi + hi[row["m", 0, 0]]
    mean = first / np.maximum(weight, 1e-300)
    d_lo, d_hi = mean_lo - mean, mean_hi - mean
    both = lo + hi
    m = lo.shape[1]
    c = len(degrees)  # psi's column
    gram = np.empty((m, c + 1, c + 1))
    moment = np.empty((m, c + 1))
    for a, (ia, ja) in enumerate(degrees):
        t = row["t", ia, ja]
        moment[:, a] = both[row["m", ia, ja]] + d_lo * lo[t] + d_hi * hi[t]
        for b in range(a, c):
            gram[:, a, b] = both[row["t", ia + degrees[b][0], ja + degrees[b][1]]]
        gram[:, a, c] = both[row["p", ia, ja]]
    p0 = row["p", 0, 0]
    moment[:, c] = both[row["mp"]] + d_lo * lo[p0] + d_hi * hi[p0]
    gram[:, c, c] = both[row["pp"]]
    upper = np.triu_indices(c + 1, 1)
    gram[:, upper[1], upper[0]] = gram[:, upper[0], upper[1]]
    m0 = row["m", 0, 0]
    square = both[row["mm"]] + 2.0 * (d_lo * lo[m0] + d_hi * hi[m0])
    square += d_lo * d_lo * lo[row["t", 0, 0]] + d_hi * d_hi * hi[row["t", 0, 0]]
    return gram, moment, square, both[row["count"]].astype(np.int64)


def both_frames(sums: HalfSums, below, above, degrees) -> tuple[tuple, tuple]:
    """The sums (``_combined``'s) of the frame and of the frame with u2 negated, from
    ``sums``; ``below``, ``above``: where each cell's halves go when u2 is negated
    (``surface_regression.flip_targets``); ``degrees``: the (i, j) of the monomial columns."""
    m = len(below)
    cells = np.arange(m)
    x = _stacked(sums)
    mean = sums["mean"]
    first = _combined(x[:, 0::2], x[:, 1::2], mean[0::2], mean[1::2], degrees)
    source_lo, source_hi = np.empty(m, np.int64), np.empty(m, np.int64)
    source_lo[below], source_hi[above] = cells, cells
    lo, hi = x[:, 2 * source_lo], x[:, 2 * source_hi + 1]
    odd = below[source_lo] != above[source_lo]  # the target cells in bands of an odd number
    lo[:, odd] = _transform(0.5, 1.0) @ lo[:, odd]
    hi[:, odd] = _transform(-0.5, 1.0) @ hi[:, odd]
    flipped = _combined(lo, hi, mean[2 * source_lo], mean[2 * source_hi + 1], degrees)
    return first, flipped
