"""The surface carrier's per-cell regression (host NumPy; ``surface_stats``'s statistic).

Per cell j, the weighted least squares of the radius r on the columns
[1, u, v, u^2, uv, v^2, psi(u, v)] under the points' solid-angle weights gives s_j (the
coefficient of psi) and sigma_j (the weighted residual rms); ``surface_stats``'s module
docstring states the statistic x_j built from them. The Gram matrix of a cell has 28 distinct
entries but only 22 distinct products (w u^i v^j, i + j <= 4; w psi u^i v^j, i + j <= 2;
w psi^2), each summed over the cells by one ``bincount``.

``regress_frames`` does this for several azimuths of the same points (the frame and the frame
with u2 negated share r, theta and the weights): the polar-angle part (the band, u, the polar
caps, w u^i) is computed once for all of them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .surface_cells import CellGrid, SurfaceCells, bump_factor, locate

__all__ = ["N_COLUMNS", "CellStatistics", "regress_cells", "regress_frames"]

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


def _gram_and_moment(cell, wu, v, psi, r, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell weighted Gram matrices ``(m, 7, 7)`` and moments ``(m, 7)`` of the columns,
    from ``wu`` (w u^i, i <= 4), ``v``, ``psi`` and ``r`` (module docstring)."""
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
    return gram, moment


def regress_cells(r, theta, phi, weight, grid: CellGrid, settings: SurfaceCells) -> CellStatistics:
    """``cell_statistics`` from the samples' ``sample_geometry`` (``(N,)`` arrays)."""
    return regress_frames(r, theta, [phi], weight, grid, settings)[0]


def regress_frames(r, theta, azimuths, weight, grid: CellGrid, settings: SurfaceCells):
    """``regress_cells`` of each azimuth in ``azimuths`` (a list of ``(N,)`` arrays) with the
    same ``r``, ``theta`` and ``weight``; a list of ``CellStatistics``."""
    located = [locate(grid, theta, phi) for phi in azimuths]
    keep = located[0][0] < grid.n_cells  # off the polar caps: a function of theta alone
    r, weight, u = r[keep], weight[keep], located[0][1][keep]
    wu = [weight]
    for _ in range(4):
        wu.append(wu[-1] * u)  # w u^i
    gu = bump_factor(u)  # psi = g(u) g(v): the polar factor is the same in every frame
    return [_one_frame(cell[keep], u, v[keep], r, wu, gu, grid, settings) for cell, _, v in located]


def _one_frame(cell, u, v, r, wu, gu, grid: CellGrid, settings: SurfaceCells) -> CellStatistics:
    """One azimuth's regression (``regress_frames``), on the points off the polar caps."""
    m = grid.n_cells
    psi = gu * bump_factor(v)
    gram, moment = _gram_and_moment(cell, wu, v, psi, r, m)
    count = np.bincount(cell, minlength=m)
    covered = gram[:, 0, 0]
    cover = covered / grid.solid_angle
    used = (count >= settings.min_samples) & (cover >= settings.min_cover)
    ridge = 1e-12 * covered[used, None, None] * np.eye(N_COLUMNS)
    beta = np.zeros((m, N_COLUMNS))
    beta[used] = np.linalg.solve(gram[used] + ridge, moment[used][..., None])[..., 0]
    b = np.ascontiguousarray(beta.T)  # (7, m): one gather a column
    columns = (u, v, u * u, u * v, v * v, psi)
    fit = b[0][cell]
    for a, column in enumerate(columns, start=1):
        fit += b[a][cell] * column
    residual = r - fit
    rss = np.bincount(cell, weights=wu[0] * residual * residual, minlength=m)
    spread = np.sqrt(rss / np.maximum(covered, 1e-300))
    evidence = _evidence(beta[:, -1], spread, used, settings.sigma_floor)
    return CellStatistics(beta[:, -1], spread, used, count, cover, evidence)


def _evidence(coefficient, spread, used, sigma_floor: float) -> np.ndarray:
    """x_j = s_j / max(sigma_j, floor), 0 on unused cells (a function of the mesh only)."""
    if not used.any():
        return np.zeros_like(coefficient)
    floor = max(sigma_floor * float(np.median(spread[used])), 1e-300)
    return np.where(used, coefficient / np.maximum(spread, floor), 0.0)
