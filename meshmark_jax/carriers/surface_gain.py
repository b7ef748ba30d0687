"""Per-cell gains of the whitened surface mark: equal evidence in every cell it keeps
(``surface_affine``, ``gain="evidence"``, the default since session 12; issue 21,
benchmarks/RESULTS-stretch.md, session 12).

**Why.** The surface detector's z is self-normalised (``surface``'s module docstring): with
x_j the cell's evidence and l_j its label,

.. math::

    z = \\frac{\\sum_j l_j x_j}{\\sqrt{\\sum_j x_j^2}} = \\sqrt{M}\\,
    \\frac{\\overline{l x}}{\\sqrt{\\overline{(l x)^2}}},

so once the mark dominates the unmarked evidence (rms 0.1 on the horse, against a mark's
0.5-1) z hardly depends on the amplitude: it is set by how *unequal* the cells' contributions
``c_j = l_j x_j`` are. A uniform amplitude gives ``c_j = a s_j / sigma_j`` (``surface_stats``:
the psi-coefficient over the cell's residual spread), and in the whitened frame of an
elongated model the residual spreads are about 3 times the plain frame's and vary more from
cell to cell (the horse's legs, head and body seen from the whitened centroid), so the
coefficient of variation of c is 0.93 against 0.70 and z is 1.9 lower (session 12,
diagnosis).

**What.** The embedder reads its own mark (one whitening and one evidence pass, the
detector's own statistic, the best of its frames) and sets each cell's gain g_j so that the
contributions come out equal, at the same distortion:

1. at g = 1, the mark's own contributions ``c_j`` (l_j x_j of the marked mesh less that of
   the unmarked one, in the same frame: what the mark adds) and each cell's cost ``C_j`` (the
   area-weighted sum of the squared normal component of the displacement over the cell's
   vertices: what a surface distance such as MRMS measures);
2. over thresholds t (``GAIN_QUANTILES`` of c), the cells with ``c_j > t`` get ``g_j
   proportional to 1 / c_j`` (capped at ``GAIN_CAP`` times the median), the others 0; the
   budget ``sum g^2 C = sum C`` (the same normal RMS) fixes the scale; t is the one whose
   predicted ``z = sum g c / sqrt(sum (g c)^2 + B)`` is largest, B the unmarked mesh's
   ``sum x^2``;
3. ``GAIN_STEPS`` corrections: read the marked mesh again and even out its *total*
   contributions ``c_j = l_j x_j`` (the mesh's own evidence included, so a cell whose own
   surface already leans the label's way needs less): ``g_j *= clip(median(c) / c_j, 1/2,
   2)``. On the pair (the interval mark underneath, whose own part in x is fixed) choosing on
   the mark's own part and correcting on the total read 0.4-1.8 higher than either alone
   (fish and spot-subdivided, session 12).

A cell with too little evidence per unit of distortion (a rough cell: several sheets of the
surface in one direction) gets no mark at all; its x_j is the surface's own, as on an
unmarked mesh. Nothing of this touches the test: the detector is unchanged, its null
(labels as fair coins given the suspect) is exact whatever amplitudes the embedding chose.
The gains are a function of the mesh and the key, so a re-marked copy gets its own.
"""

from __future__ import annotations

import numpy as np

from ..core.mesh import Mesh
from .surface_cells import CellGrid, locate
from .surface_stats import SurfaceFrame, spherical_coordinates

__all__ = [
    "GAIN_CAP",
    "GAIN_QUANTILES",
    "GAIN_STEPS",
    "cell_costs",
    "choose_gains",
    "normal_weights",
    "normal_rms",
    "refine_gains",
    "vertex_cells",
]

#: Largest gain, in medians of the kept cells' gains (chosen on fish and spot-subdivided:
#: 1 against 0.5, 0.75, 1.25, 1.5, 2, 4 and 8; benchmarks/RESULTS-stretch.md, session 12): no cell
#: is raised above the median kept cell, the strong ones are turned down to it.
GAIN_CAP = 1.0
#: Thresholds tried, as quantiles of the contributions at g = 1.
GAIN_QUANTILES = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5)
#: Corrections after the first choice (each one whitening and one evidence pass; 2 read
#: 0.1-0.2 higher than 1 on fish and spot-subdivided).
GAIN_STEPS = 2


def vertex_cells(vertices: np.ndarray, frame: SurfaceFrame, grid: CellGrid) -> np.ndarray:
    """``(n,) int64`` the cell of each vertex ``(n, 3)`` in ``frame`` (``grid.n_cells`` on the
    polar caps), as ``surface.surface_displacement`` locates it."""
    _, theta, phi, _ = spherical_coordinates(vertices, frame)
    return locate(grid, theta, phi)[0]


def normal_weights(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(normals (n, 3), areas (n,))``: area-weighted unit vertex normals and a third of the
    area of the faces around each vertex (float64)."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # 2 x area x normal
    normals = np.zeros_like(v)
    areas = np.zeros(len(v))
    double = np.linalg.norm(cross, axis=1)
    for k in range(3):
        np.add.at(normals, f[:, k], cross)
        np.add.at(areas, f[:, k], double / 6.0)
    length = np.linalg.norm(normals, axis=1)
    return normals / np.where(length > 0, length, 1.0)[:, None], areas


def _normal_squares(d: np.ndarray, weights) -> np.ndarray:
    normals, areas = weights
    return areas * np.einsum("ij,ij->i", d, normals) ** 2


def normal_rms(d: np.ndarray, weights) -> float:
    """The area-weighted rms of the normal component of displacements ``d (n, 3)``
    (``weights``: ``normal_weights`` of the mesh)."""
    return float(np.sqrt(np.sum(_normal_squares(d, weights)) / np.sum(weights[1])))


def cell_costs(d: np.ndarray, weights, cell: np.ndarray, n_cells: int) -> np.ndarray:
    """``(M,)`` each cell's share of ``normal_rms(d)^2`` (times the total area)."""
    return np.bincount(cell, _normal_squares(d, weights), n_cells + 1)[:n_cells]


def choose_gains(
    contribution: np.ndarray,
    cost: np.ndarray,
    background: float,
    cap: float = GAIN_CAP,
    quantiles=GAIN_QUANTILES,
) -> np.ndarray:
    """``(M,)`` gains from the contributions ``c (M,)`` and costs ``C (M,)`` at g = 1 and the
    unmarked ``sum x^2`` (``background``): step 2 of the module docstring."""
    c = np.maximum(np.asarray(contribution, np.float64), 1e-6)
    best, gains = -np.inf, np.ones_like(c)
    for t in np.quantile(c, quantiles):
        kept = c > t if t > c.min() else np.ones(c.shape, bool)
        g = np.where(kept, 1.0 / c, 0.0)
        g = np.minimum(g / np.median(g[kept]), cap)
        g *= np.sqrt(np.sum(cost) / max(np.sum(g * g * cost), 1e-300))  # the same budget
        gc = g * c
        predicted = np.sum(gc) / np.sqrt(np.sum(gc * gc) + background)
        if predicted > best:
            best, gains = predicted, g
    return gains


def refine_gains(gains: np.ndarray, contribution: np.ndarray, cap: float = GAIN_CAP):
    """Step 3: ``g_j *= clip(median(c) / c_j, 1/2, 2)`` on the kept cells, capped again at
    ``cap`` medians (the scale is set afterwards by the caller's budget)."""
    kept = gains > 0
    c = np.asarray(contribution, np.float64)
    level = float(np.median(c[kept]))
    step = np.clip(level / np.maximum(c, 1e-3 * max(level, 1e-12)), 0.5, 2.0)
    g = np.where(kept, gains * step, 0.0)
    return np.minimum(g, cap * float(np.median(g[kept])))
