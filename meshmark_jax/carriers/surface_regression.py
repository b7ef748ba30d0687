"""The surface carrier's per-cell regression (host NumPy; ``surface_stats``'s statistic).

Per cell j, the weighted least squares of the radius r on the columns
[1, u, v, u^2, uv, v^2, psi(u, v)] under the points' solid-angle weights gives s_j (the
coefficient of psi) and sigma_j (the weighted residual rms); ``surface_stats``'s module
docstring states the statistic x_j built from them. The Gram matrix of a cell has 28 distinct
entries but only 22 distinct products (w u^i v^j, i + j <= 4; w psi u^i v^j, i + j <= 2;
w psi^2), each summed over the cells by one ``bincount``.

``regress_frames`` does this for several azimuths of the same points (the frame and the frame
with u2 negated share r, theta and the weights): the polar-angle part (the band, u, the polar
caps, w u^i) is computed once for all of them. ``regress_flipped`` (the detector's: the frame
and u2 negated) builds both frames' sums from sums over half cells (``surface_halves``): in
the bands of an even number of cells the second frame's cells are the first frame's, half a
turn on; in the others each is two half cells of the first frame.

Each frame is solved from its per-cell sums alone (``cell_sums``, ``solve_cells``): with r
taken about its cell's weighted mean, the residual sum of squares is the quadratic form
sum w r^2 - 2 beta . moment + beta^T G beta, so there is no second pass over the points
(against the residuals summed point by point: 1e-9 of |x| on the shared meshes,
benchmarks/RESULTS-resampling.md, session 11).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .surface_cells import CellGrid, SurfaceCells, bump_factor, bump_parts, locate
from .surface_halves import both_frames, half_sums

__all__ = [
    "N_COLUMNS",
    "CellStatistics",
    "CellSums",
    "cell_sums",
    "regress_cells",
    "regress_flipped",
    "regress_frames",
    "solve_cells",
]

#: Columns of the per-cell regression: 1, u, v, u^2, uv, v^2 and psi.
N_COLUMNS = 7
#: Degrees (i, j) of the monomial columns u^i v^j (the first six columns).
_DEGREES = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))


class CellStatistics(NamedTuple):
    """Per-cell statistics of one frame, ``(M,)`` arrays.

    Attributes:
        coefficient: s_j, the weighted least-squares coefficient of psi_j (mesh units).
        spread: sigma_j, the weighted residual rms (mesh units).
        used: whether the cell counts (enough points, enough solid angle covered).
        count: points in the cell.
        cover: the points' solid angle over the cell's.
        evidence: x_j (module docstring); 0 where not used.
    """

    coefficient: np.ndarray
    spread: np.ndarray
    used: np.ndarray
    count: np.ndarray
    cover: np.ndarray
    evidence: np.ndarray


class CellSums(NamedTuple):
    """The per-cell sums one frame's regression is solved from (``cell_sums``).

    Attributes:
        gram: ``(m, 7, 7)`` the weighted Gram matrices of the columns.
        moment: ``(m, 7)`` the weighted moments of r on the columns.
        square: ``(m,)`` sum of w r^2.
        count: ``(m,)`` points in the cell.
    """

    gram: np.ndarray
    moment: np.ndarray
    square: np.ndarray
    count: np.ndarray


def cell_sums(cell, wu, v, psi, r, m: int) -> CellSums:
    """The ``CellSums`` of points in cells ``cell (N,)`` (``m`` cells), from ``wu`` (w u^i,
    i <= 4), ``v``, ``psi`` and ``r`` (module docstring: 22 distinct products)."""
    v_power = [None, v, v * v]
    v_power += [v_power[2] * v, v_power[2] * v_power[2]]
    binned, terms = {}, {}  # sum over the cell of w u^i v^j, i + j <= 4; the terms, i + j <= 2
    for i in range(5):
        for j in range(5 - i):
            term = wu[i] if j == 0 else wu[i] * v_power[j]
            binned[i, j] = np.bincount(cell, weights=term, minlength=m)
            if i + j <= 2:
                terms[i, j] = term
    gram = np.empty((m, N_COLUMNS, N_COLUMNS))
    moment = np.empty((m, N_COLUMNS))
    wp = terms[0, 0] * psi
    # r about its cell's weighted mean: the same fit but the intercept, and the residual sum
    # of squares below loses to rounding only a part of the cell's spread of r, not of r^2
    mean = np.bincount(cell, weights=terms[0, 0] * r, minlength=m)
    r = r - (mean / np.maximum(binned[0, 0], 1e-300))[cell]
    for a, (ia, ja) in enumerate(_DEGREES):
        moment[:, a] = np.bincount(cell, weights=terms[ia, ja] * r, minlength=m)
        for b in range(a, len(_DEGREES)):
            gram[:, a, b] = binned[ia + _DEGREES[b][0], ja + _DEGREES[b][1]]
        gram[:, a, 6] = np.bincount(
            cell, weights=wp if a == 0 else terms[ia, ja] * psi, minlength=m
        )
    gram[:, 6, 6] = np.bincount(cell, weights=wp * psi, minlength=m)
    moment[:, 6] = np.bincount(cell, weights=wp * r, minlength=m)
    upper = np.triu_indices(N_COLUMNS, 1)
    gram[:, upper[1], upper[0]] = gram[:, upper[0], upper[1]]
    square = np.bincount(cell, weights=terms[0, 0] * r * r, minlength=m)
    return CellSums(gram, moment, square, np.bincount(cell, minlength=m))


def solve_cells(sums: CellSums, grid: CellGrid, settings: SurfaceCells) -> CellStatistics:
    """One frame's ``CellStatistics`` from its ``CellSums``.

    The residual sum of squares is the quadratic form of the sums,
    rss = sum w r^2 - 2 beta . moment + beta^T gram beta, so no second pass over the points
    is needed (its rounding is about 1e-16 of sum w r^2, far below the residuals of a
    scanned or modelled surface; ``sigma_floor`` bounds the cells that fit almost exactly).
    """
    m = grid.n_cells
    gram, moment = sums.gram, sums.moment
    covered = gram[:, 0, 0]
    cover = covered / grid.solid_angle
    used = (sums.count >= settings.min_samples) & (cover >= settings.min_cover)
    ridge = 1e-12 * covered[used, None, None] * np.eye(N_COLUMNS)
    beta = np.zeros((m, N_COLUMNS))
    beta[used] = np.linalg.solve(gram[used] + ridge, moment[used][..., None])[..., 0]
    quadratic = np.einsum("ma,mab,mb->m", beta, gram, beta)
    rss = np.maximum(sums.square - 2.0 * np.einsum("ma,ma->m", beta, moment) + quadratic, 0.0)
    spread = np.sqrt(rss / np.maximum(covered, 1e-300))
    evidence = _evidence(beta[:, -1], spread, used, settings.sigma_floor, settings.evidence_cap)
    return CellStatistics(beta[:, -1], spread, used, sums.count, cover, evidence)


def regress_cells(r, theta, phi, weight, grid: CellGrid, settings: SurfaceCells) -> CellStatistics:
    """``cell_statistics`` from the samples' ``sample_geometry`` (``(N,)`` arrays)."""
    return regress_frames(r, theta, [phi], weight, grid, settings)[0]


def _polar_part(r, theta, phi, weight, grid: CellGrid):
    """The points off the polar caps and what every azimuth shares: ``keep``, their indices, the
    located ``(cell, u, v)`` of ``phi`` there, r, w u^i (i <= 4) and g(u)."""
    cell, u, v = locate(grid, theta, phi)
    keep = np.flatnonzero(cell < grid.n_cells)  # off the polar caps: a function of theta
    cell, u, v, r, w = (np.take(a, keep) for a in (cell, u, v, r, weight))
    wu = [w]
    for _ in range(4):
        wu.append(wu[-1] * u)  # w u^i
    return keep, (cell, u, v), r, wu, bump_factor(u)


def regress_frames(r, theta, azimuths, weight, grid: CellGrid, settings: SurfaceCells):
    """``regress_cells`` of each azimuth in ``azimuths`` (a list of ``(N,)`` arrays) with the
    same ``r``, ``theta`` and ``weight``; a list of ``CellStatistics``."""
    keep, first, r, wu, gu = _polar_part(r, theta, azimuths[0], weight, grid)
    located = [first] + [[part[keep] for part in locate(grid, theta, phi)] for phi in azimuths[1:]]
    m = grid.n_cells
    return [
        solve_cells(cell_sums(cell, wu, v, gu * bump_factor(v), r, m), grid, settings)
        for cell, _, v in located
    ]


def flip_targets(grid: CellGrid) -> tuple[np.ndarray, np.ndarray]:
    """Where each cell's points go when u2 is negated (phi -> phi + pi: half a band on),
    ``(m,) int64`` each: ``(below, above)``, the cell of a point of local v < 0 and of
    v >= 0. In a band of an even number n of cells both are the cell n / 2 on, with the same
    v; in a band of an odd number the flip moves the cell edges by half a cell, and the points
    of v < 0 go (n - 1) / 2 cells on with v + 1/2, those of v >= 0 (n + 1) / 2 on with v - 1/2.
    """
    below = np.zeros(grid.n_cells, np.int64)
    above = np.zeros(grid.n_cells, np.int64)
    for band, n in enumerate(grid.n_phi):
        column, first = np.arange(n), grid.offset[band]
        below[first + column] = first + (column + n // 2) % n
        above[first + column] = first + (column + (n + 1) // 2) % n
    return below, above


def regress_flipped(r, theta, phi, weight, grid: CellGrid, settings: SurfaceCells):
    """``regress_frames(r, theta, [phi, mod(phi + pi, 2 pi)], weight, grid, settings)``, the
    second frame (u2 negated) from the first one's cells (``flip_targets``): in a band of an
    even number of cells its cells are the first frame's, half a turn on, with the same points
    and the same (u, v); in a band of an odd number each is made of two half cells of the
    first frame, v moved by half a cell and g(v +- 1/2) = g(v) - 2 cos(2 pi v). Both frames'
    sums come from one pass of sums over the half cells (``surface_halves``, session 12;
    equal to ``locate`` of the turned azimuth and ``cell_sums`` up to rounding, about 1e-11
    of |x| on the shared meshes)."""
    keep, (cell, u, v), r, wu, gu = _polar_part(r, theta, phi, weight, grid)
    gv, cosine = bump_parts(v)
    sums = half_sums(cell, wu, v, gu, gv, cosine, r, grid.n_cells)
    frames = both_frames(sums, *flip_targets(grid), _DEGREES)
    return [solve_cells(CellSums(*one), grid, settings) for one in frames]


def _evidence(coefficient, spread, used, sigma_floor: float, cap=None) -> np.ndarray:
    """x_j = s_j / max(sigma_j, floor), 0 on unused cells (a function of the mesh only);
    clipped to [-cap, cap] with ``SurfaceCells.evidence_cap`` (session 12, opt-in)."""
    if not used.any():
        return np.zeros_like(coefficient)
    floor = max(sigma_floor * float(np.median(spread[used])), 1e-300)
    x = np.where(used, coefficient / np.maximum(spread, floor), 0.0)
    return x if cap is None else np.clip(x, -cap, cap)
