"""The surface carrier's frame, surface samples and per-cell statistics (host NumPy).

Everything here is a function of the mesh alone (never of a key), so the detector computes it
once per mesh and scores any number of keys against it (``surface.detect_surface_many``).

**Frame.** The library's surface moments (``frame.surface_moments``: exact moments of a
uniform density on the triangles) give the centre c and the covariance C, on the box-normalised
coordinates of ``frame.normalise``; its eigenvectors are u1 (largest eigenvalue) and u2 (middle
one), each signed so that the third central moment along it is >= 0 (the sign rule of
``frame.principal_frame``'s axis and its ``_cubic_sum``); u3 = u1 x u2. ``frame.py`` exposes
u1 only, and its moments run in float32 under ``jit``, where the axes move by ~1e-6 with the
order of the faces (a different reduction order), enough to reorder faces whose centroids
nearly tie and so change ~0.3 % of the surface points below; so the same formulas run here on
the host in float64 (``_table_covariance``), once per mesh.

**Points.** By default (``SurfaceCells.sampling = "quadrature"``) the fixed rules of
``surface_quadrature``, each point with the area it stands for. With ``"random"`` (the
session-7 detector, ``SurfaceCells.monte_carlo()``), ``samples`` area-uniform points on the
triangles: faces chosen by inverse CDF of
their areas, barycentric coordinates by the square-root-free fold (a + b > 1 -> 1 - a, 1 - b),
from ``numpy.random.default_rng(seed)`` (PCG64, bit-identical on every platform). The faces
are first put in a canonical order (their centroids' coordinate along u1) and each face's
corners turned to start at the highest along u1, so that the points do not depend on how the
file orders its faces, their corners or its vertices. What can differ between machines
is rounding only (float64 sums in another order, libm's trigonometry): it moves the frame and
the points by ~1e-15, which changes a point's cell only within that of a cell edge (where the
bump and its slope vanish) and a face's place in the order only on a near-exact tie, so z
agrees to far below its sampling spread (another seed: ~0.1).

**Statistic** (a surface integral, so the vertex density cancels). Sample i at radius r_i in
direction (theta_i, phi_i) of cell j with local (u_i, v_i) gets the solid angle it subtends,

.. math::

    \\omega_i = \\frac{A}{N} \\frac{|n_i \\cdot \\hat r_i|}{r_i^2},

and per cell the weighted least squares of r on the columns [1, u, v, u^2, uv, v^2, psi(u, v)]
gives s_j, the coefficient of psi, and sigma_j, the weighted residual rms. A radial
displacement a_j psi_j adds exactly a_j to s_j. The cell's evidence is

.. math::

    x_j = s_j / \\max(\\sigma_j, \\text{sigma\\_floor} \\cdot \\mathrm{median}_k\\,\\sigma_k)

for the used cells (at least ``min_samples`` points, at least ``min_cover`` of the cell's solid
angle covered) and 0 for the others.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.frame import Normalisation, _cubic_sum, normalise
from ..core.mesh import Mesh
from .solid_axes import fourth_moment_axes
from .surface_cells import CellGrid, SurfaceCells, cell_grid
from .surface_quadrature import face_table, quadrature_rows
from .surface_regression import CellStatistics, regress_cells, regress_flipped

__all__ = [
    "CellStatistics",
    "SurfaceEvidence",
    "SurfaceFrame",
    "cell_statistics",
    "flip_u2",
    "regress_cells",
    "row_geometry",
    "sample_geometry",
    "spherical_coordinates",
    "surface_evidence",
    "surface_frame",
    "surface_samples",
    "geometry_evidence",
    "unit_evidence",
    "unit_geometry",
    "unit_mesh",
]


class SurfaceFrame(NamedTuple):
    """The carrier's frame, in the mesh's own units.

    Attributes:
        centre: ``(3,) float64`` surface centroid c.
        axes: ``(3, 3) float64`` rows u1, u2, u3 (orthonormal, right-handed); u1 and u2 signed
            by their third moments.
        skewness: ``(2,) float64`` |third moment| / second^(3/2) along u1 and u2; near 0 the
            sign of that axis is ill-determined (the detector tests both signs of u2).
        eigenvalues: ``(3,) float64`` of the covariance, descending (squared mesh units).
    """

    centre: np.ndarray
    axes: np.ndarray
    skewness: np.ndarray
    eigenvalues: np.ndarray


def _table_covariance(table, area: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(3,)`` and covariance ``(3, 3)`` of a uniform density on the triangles of a
    ``face_table`` of areas ``area (f,)``: ``frame.surface_moments``'s formulas, in float64
    (corner rows ``(3, f)``: every product a (3, f) by (f, 3) one)."""
    total = float(np.sum(area))
    s = 3.0 * table.centroid  # (3, f): the sum of the corners
    centre = (s @ area) / (3.0 * total)
    second = (s * area) @ s.T
    for c in table.corners:
        second += (c * area) @ c.T
    cov = second / (12.0 * total) - np.outer(centre, centre)
    return centre, 0.5 * (cov + cov.T)


def _turn_rows(p: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``(p @ rows.T).T``, ``(k, N)`` contiguous, for ``p (N, 3)`` and ``rows (k, 3)``, written
    out per component: OpenBLAS's threaded product of an (N, 3) by a (3, k) matrix took 20 ms
    for N = 94k on a loaded 2-core machine, the three multiply-adds 0.5 ms."""
    pt = np.ascontiguousarray(np.asarray(p, np.float64).T)
    return np.stack([row[0] * pt[0] + row[1] * pt[1] + row[2] * pt[2] for row in rows])


def _normalised_frame(
    unit: np.ndarray, faces: np.ndarray, table=None, axes: str | None = None
) -> SurfaceFrame:
    """``surface_frame`` on box-normalised float64 positions ``unit (n, 3)`` (``table``:
    ``face_table(unit, faces)``, computed if omitted). ``axes``: ``SurfaceCells.axes``;
    ``"volume"`` takes the eigenvectors of the closed solid's fourth moments
    (``solid_axes``) instead of the surface covariance's, and signs them as those."""
    table = face_table(unit, faces) if table is None else table
    return _signed_frame(unit, faces, *_table_eigen(table, unit, faces, axes))


def _table_eigen(table, unit=None, faces=None, axes: str | None = None):
    """``(area (f,), centre (3,), eigenvalues (3,) descending, eigenvectors (3, 3) columns)``
    of a ``face_table``'s surface covariance: ``_normalised_frame``'s first half (the whitened
    pair's detector reads the eigen gap alone first; session 13). With ``axes="volume"`` the
    eigen decomposition is that of the closed solid of ``unit`` and ``faces``
    (``solid_axes.fourth_moment_axes``), the centre still the surface's."""
    area = 0.5 * table.double_area
    centre, cov = _table_covariance(table, area)
    if axes == "volume":
        return (area, centre, *fourth_moment_axes(unit, faces))
    evals, evecs = np.linalg.eigh(cov)
    return area, centre, evals[::-1], evecs[:, ::-1]


def _signed_frame(unit, faces, area, centre, evals, evecs) -> SurfaceFrame:
    """``_normalised_frame``'s second half: the axes signed by their third moments."""
    axes, skew = [], []
    along = _turn_rows(unit - centre, evecs[:, :2].T)  # (2, n)
    for k in range(2):
        corners = along[k][faces.T]  # (3, f): contiguous rows for _cubic_sum's columns
        m3 = float(np.sum(area * _cubic_sum(corners.T)) / (10.0 * np.sum(area)))
        axes.append(evecs[:, k] if m3 >= 0 else -evecs[:, k])
        skew.append(abs(m3) / max(evals[k], 1e-300) ** 1.5)
    axes.append(np.cross(axes[0], axes[1]))
    return SurfaceFrame(centre, np.stack(axes), np.asarray(skew), evals)


def surface_frame(mesh: Mesh, axes: str | None = None) -> SurfaceFrame:
    """The carrier's frame of ``mesh`` (see the module docstring), in the mesh's units.

    Args:
        mesh: a valid mesh (not validated here).
        axes: ``SurfaceCells.axes`` (``"volume"``: the mesh must be a closed solid).

    Returns:
        ``SurfaceFrame``.
    """
    unit, norm = unit_mesh(mesh)
    return _to_mesh_units(_normalised_frame(unit.vertices, unit.faces, axes=axes), norm)


def unit_mesh(mesh: Mesh, norm: Normalisation | None = None) -> tuple[Mesh, Normalisation]:
    """The mesh in float64 box-normalised coordinates (``frame.normalise``'s similarity), so
    that squares of radii neither overflow nor underflow whatever the mesh's units
    (``norm``: ``normalise(mesh.vertices)``'s, computed if omitted)."""
    if norm is None:
        _, norm = normalise(mesh.vertices)
    unit = Mesh(
        (np.asarray(mesh.vertices, np.float64) - norm.offset) / norm.scale,
        np.asarray(mesh.faces, np.int64),
    )
    return unit, norm


def _to_mesh_units(frame: SurfaceFrame, norm: Normalisation) -> SurfaceFrame:
    return frame._replace(
        centre=frame.centre * norm.scale + norm.offset,
        eigenvalues=frame.eigenvalues * norm.scale**2,
    )


def flip_u2(frame: SurfaceFrame) -> SurfaceFrame:
    """The frame with u2 (and so u3) negated: phi -> phi + pi."""
    return frame._replace(axes=frame.axes * np.array([[1.0], [-1.0], [-1.0]]))


def spherical_coordinates(points: np.ndarray, frame: SurfaceFrame):
    """Radius, polar angle, azimuth and unit direction of points about the frame's centre.

    Args:
        points: ``(n, 3)`` positions in the frame's units.
        frame: ``SurfaceFrame``.

    Returns:
        ``r (n,)``, ``theta (n,)`` in [0, pi] from u1, ``phi (n,)`` in [0, 2 pi) about u1
        from u2, ``direction (n, 3)`` (zero where r = 0).
    """
    p = np.asarray(points, np.float64) - frame.centre
    r = np.linalg.norm(p, axis=1)
    safe = np.where(r > 0, r, 1.0)
    q = p @ frame.axes.T
    theta = np.arccos(np.clip(q[:, 0] / safe, -1.0, 1.0))
    phi = np.mod(np.arctan2(q[:, 2], q[:, 1]), 2.0 * np.pi)
    return r, theta, phi, p / safe[:, None]


def surface_samples(mesh: Mesh, frame: SurfaceFrame, n: int, seed: int):
    """``n`` seeded area-uniform points on the surface (see the module docstring).

    Args:
        mesh: the mesh.
        frame: its ``SurfaceFrame`` (orders the faces canonically).
        n: number of points.
        seed: seed of ``numpy.random.default_rng``.

    Returns:
        ``points (n, 3)``, ``normals (n, 3)`` (unit normals of their faces) and the total
        area (float).
    """
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    height = ((v - frame.centre) @ frame.axes[0])[f]  # (f, 3) corners along u1
    order = np.argsort(height.mean(axis=1), kind="stable")
    first = np.argmax(height[order], axis=1)  # each face from its highest corner, same turn
    turn = (first[:, None] + np.arange(3)) % 3
    f = np.take_along_axis(f[order], turn, axis=1)
    corner, edge1, edge2 = v[f[:, 0]], v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    cross = np.cross(edge1, edge2)
    double_area = np.linalg.norm(cross, axis=1)
    unit_normal = cross / np.maximum(double_area, 1e-300)[:, None]
    cdf = np.cumsum(double_area)
    total = float(cdf[-1])
    rng = np.random.default_rng(seed)
    query = rng.random(n) * total
    rank = np.argsort(query)  # sorted queries: a cache-friendly search, the same faces
    face = np.empty(n, np.int64)
    face[rank] = np.minimum(np.searchsorted(cdf, query[rank], side="right"), len(f) - 1)
    a, b = rng.random(n), rng.random(n)
    fold = a + b > 1.0
    a, b = np.where(fold, 1.0 - a, a), np.where(fold, 1.0 - b, b)
    table = np.concatenate([corner, edge1, edge2, unit_normal], axis=1)[face]  # one gather
    points = table[:, 0:3] + a[:, None] * table[:, 3:6] + b[:, None] * table[:, 6:9]
    normals = np.ascontiguousarray(table[:, 9:12])
    return points, normals, 0.5 * total


def sample_geometry(points, normals, area, frame: SurfaceFrame):
    """Radius, polar angle, azimuth and solid-angle weight of every point in ``frame``.

    Args:
        points: ``(N, 3)``; normals: ``(N, 3)`` their faces' unit normals.
        area: the total area of N equal-area random points (a float), or the area each
            point stands for (``(N,)``, the quadrature's).
        frame: ``SurfaceFrame``.

    Returns:
        ``r, theta, phi, weight``, ``(N,)`` each. Negating u2 (``flip_u2``) changes phi
        only, to phi + pi (mod 2 pi), so the two frames share r, theta and the weights.
    """
    p = np.ascontiguousarray(np.asarray(points, np.float64).T)
    return row_geometry(p, np.ascontiguousarray(np.asarray(normals, np.float64).T), area, frame)


def _azimuth(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``mod(arctan2(y, x), 2 pi)`` in [0, 2 pi], from the arctangent of a ratio of at most 1
    (NumPy's ``arctan`` is vectorised, its ``arctan2`` not: 1 ms against 6 ms for 94k
    points; the two agree to about 1e-15)."""
    ax, ay = np.abs(x), np.abs(y)
    big = np.maximum(ax, ay)
    angle = np.arctan(np.minimum(ax, ay) / np.where(big > 0, big, 1.0))  # [0, pi / 4]
    angle = np.where(ay > ax, 0.5 * np.pi - angle, angle)
    angle = np.where(x < 0, np.pi - angle, angle)
    return np.where(y < 0, 2.0 * np.pi - angle, angle)


def row_geometry(points, normals, area, frame: SurfaceFrame):
    """``sample_geometry`` of points and normals given as rows, ``(3, N)`` each (every
    product on contiguous rows)."""
    p = points - frame.centre[:, None]
    q = [a[0] * p[0] + a[1] * p[1] + a[2] * p[2] for a in frame.axes]  # |q| = |p|
    r = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    safe = np.where(r > 0, r, 1.0)
    theta = np.arccos(np.clip(q[0] / safe, -1.0, 1.0))
    phi = _azimuth(q[1], q[2])
    point_area = area / len(r) if np.ndim(area) == 0 else np.asarray(area, np.float64)
    cosine = np.abs(normals[0] * p[0] + normals[1] * p[1] + normals[2] * p[2])  # |n . r_hat| r
    weight = point_area * cosine / np.where(r > 0, r * r * safe, np.inf)
    return r, theta, phi, weight


def cell_statistics(
    points, normals, area: float, frame: SurfaceFrame, grid: CellGrid, settings: SurfaceCells
) -> CellStatistics:
    """The per-cell regression of one frame (module docstring).

    Args:
        points: ``(N, 3)`` surface samples; normals: ``(N, 3)`` their unit normals.
        area: the surface's total area.
        frame: the frame; grid: its cells; settings: the thresholds.

    Returns:
        ``CellStatistics``.
    """
    r, theta, phi, weight = sample_geometry(points, normals, area, frame)
    return regress_cells(r, theta, phi, weight, grid, settings)


class SurfaceEvidence(NamedTuple):
    """What the detector needs of a mesh, for every key: the evidence of both frames.

    Attributes:
        evidence: ``(F, M) float64`` x_j in the frame (row 0) and with u2 negated (row 1);
            with ``SurfaceCells.mirrors`` also with u3 negated (rows 2, 3: phi -> -phi,
            pi - phi).
        used: ``(F, M) bool`` the cells used in each frame.
        frame: the ``SurfaceFrame`` (row 0's).
    """

    evidence: np.ndarray
    used: np.ndarray
    frame: SurfaceFrame


def surface_evidence(mesh: Mesh, settings: SurfaceCells) -> SurfaceEvidence:
    """The per-cell evidence of ``mesh`` in both frames (one set of samples for both).

    The work is done in the box-normalised coordinates (``unit_mesh``); x_j is scale-free.

    Args:
        mesh: a valid mesh (not validated here).
        settings: the carrier's settings.
    """
    unit, norm = unit_mesh(mesh)
    return unit_evidence(unit.vertices, unit.faces, norm, settings)


def unit_evidence(
    unit, faces, norm: Normalisation, settings: SurfaceCells, table=None, frame=None
) -> SurfaceEvidence:
    """``surface_evidence`` of the surface of ``faces`` on normalised positions ``unit (n, 3)``.

    The faces may use only some of the vertices: the frame search (``surface_search``) reads
    each candidate, a subset of the faces, on the whole mesh's normalisation ``norm`` (x_j is
    invariant under a similarity, so only rounding differs from the candidate's own).
    ``table``: ``face_table(unit, faces)`` (or a slice of the whole mesh's; computed if
    omitted); ``frame``: ``_normalised_frame(unit, faces, table)`` (computed if omitted).
    It is ``unit_geometry`` then ``geometry_evidence``.
    """
    table = face_table(unit, faces) if table is None else table
    if frame is None:
        frame = _normalised_frame(unit, faces, table, settings.axes)
    geometry = unit_geometry(unit, faces, settings, table, frame)
    return geometry_evidence(geometry, frame, norm, settings)


def unit_geometry(unit, faces, settings: SurfaceCells, table, frame: SurfaceFrame):
    """The samples' ``(r, theta, phi, weight)`` of ``unit_evidence`` (the quadrature's or the
    random points'), in the normalised ``frame``. A caller that lets go of ``table`` before
    ``geometry_evidence`` keeps the face table's and the points' memory out of the
    regression's peak (session 12: the surface part's fresh memory is a large share of its
    time on the bunny, benchmarks/RESULTS-resampling.md)."""
    if settings.sampling == "quadrature":
        points, normals, area = quadrature_rows(
            Mesh(unit, faces), settings.samples, frame.centre, table
        )
        return row_geometry(points, normals, area, frame)
    # "random": the session-7 statistic
    points, normals, area = surface_samples(
        Mesh(unit, faces), frame, settings.samples, settings.seed
    )
    return sample_geometry(points, normals, area, frame)


def geometry_evidence(
    geometry, frame: SurfaceFrame, norm: Normalisation, settings: SurfaceCells
) -> SurfaceEvidence:
    """The ``SurfaceEvidence`` of the samples ``geometry = (r, theta, phi, weight)``
    (``unit_geometry``) in the normalised ``frame``: both frames' regression, and the two
    mirrored ones with ``settings.mirrors``."""
    r, theta, phi, weight = geometry
    grid = cell_grid(settings)
    stats = regress_flipped(r, theta, phi, weight, grid, settings)  # frame, flip_u2(frame)
    if settings.mirrors:  # u3 negated (a reflection keeps u1, u2 and turns phi the other way)
        mirrored = np.mod(-phi, 2.0 * np.pi)  # and pi - phi, its flip
        stats += regress_flipped(r, theta, mirrored, weight, grid, settings)
    return SurfaceEvidence(
        np.stack([s.evidence for s in stats]),
        np.stack([s.used for s in stats]),
        _to_mesh_units(frame, norm),
    )
