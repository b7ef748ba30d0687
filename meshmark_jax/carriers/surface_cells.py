"""The surface carrier's settings, its cell grid, its bump function and its labels.

The cells are a fixed grid of directions about the frame's centre (``surface_frame``): bands of
the polar angle theta (measured from u1) of width ``w = cell_deg``, each band k cut in the
azimuth phi (measured about u1 from u2) into

.. math::

    n_k = \\lfloor 2 \\pi \\sin(\\theta_k) / w \\rfloor

cells of width 2 pi / n_k, so every cell is about w by w on the unit sphere. Bands with
n_k < 4 (the polar caps, where phi is ill-defined) carry no cell. At w = 10 degrees there are
M = 398 cells. A point in cell j has local coordinates (u, v) in [-1/2, 1/2)^2 (u along
theta, v along phi).

The bump of every cell is

.. math::

    \\psi(u, v) = g(u)\\, g(v), \\qquad g(u) = \\cos 2\\pi u + \\cos 4\\pi u,

which vanishes with its first derivative on the cell's edges (so a field made of bumps is C1
across cells and zero on the polar caps), has zero mean, rms 1 and peak 4, and is orthogonal
(uniform measure on the square) to every polynomial of total degree <= 3 in (u, v): the cell's
mean radius, tilt and curvature do not project onto it.

Labels are one fair bit per cell from the key's own SHAKE-256 stream under the domain
``SURFACE_LABEL_DOMAIN`` (FIPS 202; an extendable output, so a grid with more cells extends the
same labels). The domain differs from the interval schedule's (``streams.SCHEDULE_DOMAINS``),
so the labels are independent of every other stream of the key, and, given the mesh, of the
per-cell statistics: the detector's null is exact.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import Key

__all__ = [
    "AXES",
    "SAMPLINGS",
    "SURFACE_LABEL_DOMAIN",
    "CellGrid",
    "SurfaceCells",
    "bump",
    "bump_factor",
    "bump_parts",
    "cell_grid",
    "locate",
    "surface_labels",
    "surface_labels_many",
]

#: Domain string of the surface carrier's label stream (version 1: one bit per cell, the
#: bits of SHAKE-256(domain || key material) most significant first).
SURFACE_LABEL_DOMAIN = b"meshmark-jax/surface-cells/v1"
#: How the detector evaluates its per-cell integrals (``SurfaceCells.sampling``).
SAMPLINGS = ("quadrature", "random")
#: Where the frame's axes come from (``SurfaceCells.axes``; None: the carrier's own choice).
AXES = ("surface", "volume")
#: Bands with fewer cells than this (the polar caps) carry none.
MIN_CELLS_PER_BAND = 4


@dataclass(frozen=True)
class SurfaceCells:
    """Settings of the surface carrier (experimental; frozen and hashable).

    The defaults are those of the prototype (benchmarks/surface_carrier_study.py, chosen on
    fish, reported on the bunny in benchmarks/RESULTS-resampling.md).

    Attributes:
        cell_deg: cell width w on the unit sphere, degrees (10: M = 398 cells).
        amplitude: coefficient a of each cell's bump, as a fraction of the bounding-box
            diagonal. Since rms(psi) = 1 the rms radial displacement is about a; the MRMS
            distortion is 0.5-0.7 x a (2.2e-4: about 0.015 % of the diagonal).
        samples: the detector's point budget. With ``sampling="quadrature"`` (the default)
            it sets the angular scale h = sum_f (A_f / d_f^2) / samples of the fixed rules
            (``surface_quadrature``: by a face's angular size, its corners, its centroid and
            corners, or three points on each sub-triangle of a subdivision); with
            ``sampling="random"`` it is the number of seeded area-uniform random points.
        seed: seed of the random points (NumPy's PCG64, the same stream on every platform);
            unused by the quadrature.
        min_samples: a cell with fewer points is not used (the regression has 7 unknowns).
        min_cover: a cell is used only if its points' solid angles cover at least this
            fraction of the cell's solid angle.
        sigma_floor: the residual spread of a cell is floored at this fraction of the median
            spread of the used cells, so an almost exactly fitted cell cannot dominate z.
        mirrors: the detector also tests the two mirrored frames (u3 negated: phi -> -phi and
            pi - phi), so a reflected copy of a marked mesh is found; four frames instead of
            two, so the p-value's Bonferroni factor is 4 (the embedding is unchanged).
        sampling: how the per-cell integrals are evaluated: ``"quadrature"`` (session 8's
            default: deterministic, no Monte-Carlo noise, benchmarks/RESULTS-resampling.md)
            or ``"random"`` (sessions 5-7: ``samples`` random points; ``monte_carlo()``
            gives those settings, whose z the session-7 tables report). The embedding does
            not depend on it: a mark made under either is read by either.
        evidence_cap: ``None`` (the default) or c > 0: each cell's evidence is clipped to
            [-c, c] before scoring (session 12, experimental), so that cells the mark
            dominates count about equally instead of the few with the smallest residual
            spread filling the norm sqrt(sum_j x_j^2). A function of the mesh alone, so the
            null stays an exact Rademacher sum. The embedding does not depend on it.
        axes: where the frame's axes come from (``AXES``): ``None`` (the default: the
            carrier's own choice: the plain carrier's are ``"surface"``, the whitened
            carrier's ``"volume"``), ``"surface"`` (the eigenvectors of the surface's
            covariance, ``surface_stats``) or ``"volume"`` (those of the closed solid's
            fourth moments, ``solid_axes``; the mesh must be a closed solid: the whitened
            carrier closes it first). The embedding and the detection must use the same.
    """

    cell_deg: float = 10.0
    amplitude: float = 2.2e-4
    samples: int = 30_000
    seed: int = 0
    min_samples: int = 12
    min_cover: float = 0.5
    sigma_floor: float = 0.1
    mirrors: bool = False
    sampling: str = "quadrature"
    evidence_cap: float | None = None
    axes: str | None = None

    @classmethod
    def monte_carlo(cls, **changes) -> SurfaceCells:
        """The session-7 detector: 250,000 seeded random surface points (``changes`` as in
        the constructor)."""
        return cls(**{"sampling": "random", "samples": 250_000, **changes})

    def __post_init__(self):
        checks = (
            ("cell_deg", 2.0 <= self.cell_deg <= 30.0, "lie in [2, 30] degrees"),
            ("amplitude", 0.0 < self.amplitude <= 0.05, "lie in (0, 0.05] (of the diagonal)"),
            ("samples", _is_int(self.samples) and self.samples >= 1000, "be an integer >= 1000"),
            ("seed", _is_int(self.seed) and self.seed >= 0, "be an integer >= 0"),
            (
                "min_samples",
                _is_int(self.min_samples) and self.min_samples >= 8,
                "be an integer >= 8 (the regression has 7 unknowns)",
            ),
            ("min_cover", 0.0 < self.min_cover <= 1.0, "lie in (0, 1]"),
            ("sigma_floor", 0.0 < self.sigma_floor < 1.0, "lie in (0, 1)"),
            ("mirrors", isinstance(self.mirrors, bool), "be a bool"),
            ("sampling", self.sampling in SAMPLINGS, f"be one of {SAMPLINGS}"),
            (
                "evidence_cap",
                self.evidence_cap is None
                or (_is_number(self.evidence_cap) and self.evidence_cap > 0.0),
                "be None or a number > 0",
            ),
            ("axes", self.axes is None or self.axes in AXES, f"be None or one of {AXES}"),
        )
        for name, ok, rule in checks:
            if not ok:
                raise MeshmarkError(f"SurfaceCells.{name} must {rule}, got {getattr(self, name)!r}")


def _is_number(value) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


class CellGrid(NamedTuple):
    """The (theta, phi) cells of a width (host arrays; built by ``cell_grid``).

    Attributes:
        band_width: width of a theta band, radians (pi / number of bands).
        n_phi: ``(B,) int64`` cells in each band (0 on the polar caps).
        offset: ``(B + 1,) int64`` index of each band's first cell; ``offset[-1] = M``.
        solid_angle: ``(M,) float64`` solid angle of each cell, steradians.
    """

    band_width: float
    n_phi: np.ndarray
    offset: np.ndarray
    solid_angle: np.ndarray

    @property
    def n_cells(self) -> int:
        """M, the number of cells."""
        return int(self.offset[-1])


def cell_grid(settings: SurfaceCells) -> CellGrid:
    """The grid of ``settings.cell_deg`` (see the module docstring)."""
    n_bands = int(math.floor(180.0 / settings.cell_deg))
    band_width = math.pi / n_bands
    centres = (np.arange(n_bands) + 0.5) * band_width
    n_phi = np.floor(2.0 * np.pi * np.sin(centres) / band_width).astype(np.int64)
    n_phi[n_phi < MIN_CELLS_PER_BAND] = 0
    offset = np.concatenate([[0], np.cumsum(n_phi)]).astype(np.int64)
    band_omega = 2.0 * np.pi * (np.cos(centres - band_width / 2) - np.cos(centres + band_width / 2))
    solid_angle = np.repeat(band_omega / np.maximum(n_phi, 1), n_phi)
    return CellGrid(band_width, n_phi, offset, solid_angle)


def locate(grid: CellGrid, theta: np.ndarray, phi: np.ndarray):
    """The cell of each direction and its local coordinates.

    Args:
        grid: the cells.
        theta: ``(n,)`` polar angles in [0, pi].
        phi: ``(n,)`` azimuths in [0, 2 pi).

    Returns:
        ``cell (n,) int64`` (``M`` for a direction on a polar cap), ``u (n,)`` and
        ``v (n,)`` in [-1/2, 1/2).
    """
    n_bands = len(grid.n_phi)
    band = np.clip((theta / grid.band_width).astype(np.int64), 0, n_bands - 1)
    u = theta / grid.band_width - band - 0.5
    n = grid.n_phi[band]
    x = phi / (2.0 * np.pi) * np.maximum(n, 1)
    column = np.clip(x.astype(np.int64), 0, np.maximum(n - 1, 0))
    v = x - column - 0.5
    cell = np.where(n > 0, grid.offset[band] + column, grid.n_cells)
    return cell, np.clip(u, -0.5, 0.5), np.clip(v, -0.5, 0.5)


def bump_factor(t: np.ndarray) -> np.ndarray:
    """g(t) = cos 2 pi t + cos 4 pi t, elementwise (cos 4 pi t = 2 cos^2 2 pi t - 1: one
    cosine)."""
    return bump_parts(t)[0]


def bump_parts(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(g(t), cos 2 pi t)`` (``bump_factor``): the cosine gives g half a cell on,
    g(t +- 1/2) = g(t) - 2 cos 2 pi t, without another cosine."""
    c = np.cos(2.0 * np.pi * t)
    return c + (2.0 * c * c - 1.0), c


def bump(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """psi(u, v) = g(u) g(v), g = ``bump_factor``, elementwise."""
    return bump_factor(u) * bump_factor(v)


def surface_labels_many(keys, settings: SurfaceCells | None = None) -> np.ndarray:
    """The labels of many keys, ``(K, M) int8`` in {-1, +1}.

    Args:
        keys: a sequence of keys (``Key``, passphrase, 32 raw bytes or integer each).
        settings: the carrier's settings (``SurfaceCells()`` if omitted); only M matters.

    Raises:
        SecretError: a key cannot be used.
    """
    m = cell_grid(settings or SurfaceCells()).n_cells
    materials = [Key.from_secret(k).material for k in keys]
    raw = b"".join(
        hashlib.shake_256(SURFACE_LABEL_DOMAIN + mat).digest((m + 7) // 8) for mat in materials
    )
    bits = np.unpackbits(np.frombuffer(raw, np.uint8).reshape(len(materials), -1), axis=1)
    return (2 * bits[:, :m].astype(np.int8) - 1).astype(np.int8)


def surface_labels(key, settings: SurfaceCells | None = None) -> np.ndarray:
    """The labels l_j of one key, ``(M,) int8`` in {-1, +1} (``surface_labels_many``)."""
    return surface_labels_many([key], settings)[0]
