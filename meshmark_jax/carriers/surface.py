"""A surface-bound carrier: a mark that re-sampling the surface keeps (part of the default
mark since 0.4.0, ``carriers.default``; these functions test it alone).

The paper's interval mark (``embedding.embed`` / ``detection.detect``) moves single vertices
against their neighbours' mean, so re-meshing, re-scanning and SDF extraction
(``attacks.resample``) average it away. This carrier writes a smooth function of the
*direction* into the surface instead, and reads it back from the surface, not from the vertex
list (prototype and measurements: benchmarks/surface_carrier_study.py and
benchmarks/RESULTS-resampling.md).

**Units.** The (theta, phi) cells of the frame ``surface_frame`` (``surface_cells``: about
``cell_deg`` square, polar caps unused; M = 398 at 10 degrees), one label l_j in {-1, +1} per
cell from the key (``surface_labels``).

**Embedding** (``embed_surface``). Every vertex x, at radius r in direction r_hat with local
coordinates (u, v) in cell j, moves radially:

.. math::

    x' = x + a\\, D\\, l_j\\, \\psi(u, v)\\, \\hat r,

a = ``amplitude``, D the bounding-box diagonal. The displacement is a C1 function of the
direction (psi and its slope vanish on the cell edges), so a re-sampled copy of the marked
surface inherits it.

**Detection** (``detect_surface``). x_j, the cell's psi-coefficient over its residual spread,
from a fixed quadrature of the surface (``surface_quadrature``; ``SurfaceCells.monte_carlo()``:
the session-7 seeded random points) by ``surface_stats``, in the frame and with u2 negated
(the sign of u2 is the weakest part of the frame). For each of the two frames f,

.. math::

    z_f = \\frac{\\sum_j l_j x_{f,j}}{\\sqrt{\\sum_j x_{f,j}^2}}, \\qquad
    z = \\max_f z_f, \\qquad p = \\min(1, 2\\, p_1(z)),

with p_1 = ``score.p_value_from_z`` (Hoeffding / Pinelis). Given the mesh, x is fixed and the
labels are fair coins independent of it (their own SHAKE-256 domain), so each sum is a
Rademacher sum and p_1 bounds its tail exactly; the factor 2 is Bonferroni over the two frames.
With ``SurfaceCells(mirrors=True)`` the two mirrored frames (u3 negated, for a reflected copy)
are tested too, and the factor is 4.
z <= sqrt(M) by Cauchy-Schwarz.

**Frame search** (``search="robust"``, the default; ``surface_search``). Added geometry and
scenes move the frame: the candidate surfaces of the default detector
(``detection.candidates.robust_candidates``) are each tested as above, and their p-values
combined by the same weighted Bonferroni rule (``combine_p``, ``bonferroni_weights``). A mesh
of one component without outsized triangles has the plain candidate alone (p unchanged);
``search="off"`` tests the plain mesh alone always.

**Many keys** (``detect_surface_many``). x does not depend on the key: it is computed once, and
the z of K keys is one ``(K, M) @ (M, 2)`` product; ``score_surface`` is that product alone,
for a caller that keeps the evidence (``analyse_surface``) of a mesh and scores keys later.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.score import decide
from .surface_cells import SurfaceCells, bump, cell_grid, locate, surface_labels_many
from .surface_search import (
    SurfaceCandidates,
    score_candidates,
    score_evidence,
    search_enabled,
    surface_candidates,
)
from .surface_stats import (
    SurfaceEvidence,
    _normalised_frame,
    spherical_coordinates,
    surface_evidence,
    unit_mesh,
)

__all__ = [
    "FRAMES_TESTED",
    "analyse_surface",
    "decision_level",
    "SurfaceDetection",
    "SurfaceDetectionBatch",
    "detect_surface",
    "detect_surface_many",
    "embed_surface",
    "score_surface",
    "surface_detection",
    "surface_displacement",
    "surface_settings",
]

#: Frames the detector tests by default (u2 and -u2): the Bonferroni factor of the p-value
#: (4 with ``SurfaceCells(mirrors=True)``).
FRAMES_TESTED = 2


class SurfaceDetection(NamedTuple):
    """Result of ``detect_surface``.

    Attributes:
        z: the larger of the two frames' z.
        p_value: a bound on the false-alarm probability: min(1, 2 p_1(z)) (two frames) for
            one candidate surface, divided by its Bonferroni weight with several
            (``surface_search``).
        watermarked: ``p_value <= alpha``.
        n_cells: cells used in the frame that gave ``z``.
        frames_tested: 2 (u2 and -u2; 4 with ``SurfaceCells.mirrors``).
        alpha: the decision level used.
        z_frames: ``(2,)`` z in the frame and with u2 negated (``(4,)`` with mirrors), of
            the candidate that gave ``p_value``.
        candidate: that candidate surface (``surface_search``): ``"plain"``, or a name of
            ``detection.candidates.robust_candidates`` (``"largest"``, ``"trimmed"``, ...).
        candidates_tested: candidate surfaces behind ``p_value`` (1: the plain mesh alone).
    """

    z: float
    p_value: float
    watermarked: bool
    n_cells: int
    frames_tested: int
    alpha: float
    z_frames: np.ndarray
    candidate: str = "plain"
    candidates_tested: int = 1


class SurfaceDetectionBatch(NamedTuple):
    """Result of ``detect_surface_many``: the fields of ``SurfaceDetection`` per key.

    Attributes:
        z, p_value, watermarked, n_cells: ``(K,)`` arrays.
        frames_tested: 2 (4 with ``SurfaceCells.mirrors``).
        alpha: the decision level used.
        z_frames: ``(K, 2)`` (``(K, 4)`` with mirrors).
        candidate: ``(K,)`` index into ``candidate_names`` of the candidate that gave each
            p (``detect_surface_many``; ``None`` from ``score_surface``).
        candidate_names: the candidates tested (``("plain",)`` without a search).
    """

    z: np.ndarray
    p_value: np.ndarray
    watermarked: np.ndarray
    n_cells: np.ndarray
    frames_tested: int
    alpha: float
    z_frames: np.ndarray
    candidate: np.ndarray | None = None
    candidate_names: tuple = ("plain",)


def surface_settings(settings: SurfaceCells | None) -> SurfaceCells:
    """``settings``, or ``SurfaceCells()`` if None (raises ``MeshmarkError`` for any other
    type): how every surface-carrier entry point reads its ``settings`` argument."""
    if settings is None:
        return SurfaceCells()
    if not isinstance(settings, SurfaceCells):
        raise MeshmarkError(f"settings must be a SurfaceCells, got {type(settings).__name__}")
    return settings


def decision_level(alpha: float | None) -> float:
    """``alpha``, or ``Params().alpha`` (1e-6) if None; raises ``MeshmarkError`` outside
    (0, 1)."""
    alpha = Params().alpha if alpha is None else float(alpha)
    if not 0.0 < alpha < 1.0:
        raise MeshmarkError(f"alpha must lie in (0, 1), got {alpha}")
    return alpha


#: The names of session 11 and before (private; kept for the modules that import them).
_settings = surface_settings
_alpha = decision_level


def surface_displacement(mesh: Mesh, key, settings: SurfaceCells | None = None) -> np.ndarray:
    """The embedding's displacement of every vertex, ``(n, 3) float64`` in mesh units.

    Args:
        mesh: a valid mesh (validated).
        key: the key (``Key``, passphrase, 32 raw bytes or integer).
        settings: ``SurfaceCells()`` if omitted.

    Returns:
        a D l_j psi(u, v) r_hat per vertex (module docstring); 0 on the polar caps.
    """
    settings = _settings(settings)
    validate_mesh(mesh)
    unit, norm = unit_mesh(mesh)
    frame = _normalised_frame(unit.vertices, unit.faces, axes=settings.axes)
    grid = cell_grid(settings)
    labels = surface_labels_many([key], settings)[0].astype(np.float64)
    diagonal = float(np.linalg.norm(np.ptp(unit.vertices, axis=0)))
    _, theta, phi, direction = spherical_coordinates(unit.vertices, frame)
    cell, u, v = locate(grid, theta, phi)
    coefficient = np.append(settings.amplitude * diagonal * labels, 0.0)  # index M: no cell
    radial = coefficient[cell] * bump(u, v)
    return (radial * norm.scale)[:, None] * direction


def embed_surface(mesh: Mesh, key, settings: SurfaceCells | None = None) -> Mesh:
    """Mark ``mesh`` with the surface carrier (module docstring); a new mesh, same faces.

    No solve and no self-check: the cost is one frame and one pass over the vertices. The
    input is not modified.

    Args:
        mesh: a valid mesh.
        key: the key (``Key``, passphrase, 32 raw bytes or integer).
        settings: ``SurfaceCells()`` if omitted.

    Returns:
        ``Mesh`` with the displaced vertices and a copy of the faces.

    Raises:
        MeshGeometryError, NotAMeshError: an unusable mesh. SecretError: an unusable key.
        MeshmarkError: ``settings`` is not a ``SurfaceCells``.
    """
    displacement = surface_displacement(mesh, key, settings)
    vertices = np.asarray(mesh.vertices, np.float64) + displacement
    return Mesh(vertices, np.array(mesh.faces, np.int64, copy=True))


def analyse_surface(mesh: Mesh, settings: SurfaceCells | None = None) -> SurfaceEvidence:
    """Validate ``mesh`` and compute its key-independent evidence (``surface_evidence``)."""
    settings = _settings(settings)
    validate_mesh(mesh)
    return surface_evidence(mesh, settings)


def detect_surface(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    alpha: float | None = None,
    *,
    search: str | bool = "robust",
) -> SurfaceDetection:
    """Test ``mesh`` for ``key``'s surface mark (module docstring).

    Args:
        mesh: a valid mesh (any sampling of the marked surface).
        key: the key.
        settings: those of the embedding (``SurfaceCells()`` if omitted).
        alpha: decision level (``Params().alpha``, 1e-6, if omitted).
        search: ``"robust"`` (default): the default detector's candidate surfaces against
            added geometry and of a scene's parts, combined by the weighted Bonferroni rule
            (``surface_search``); ``"off"``: the plain mesh alone.

    Returns:
        ``SurfaceDetection``.

    Raises:
        MeshGeometryError, NotAMeshError: an unusable mesh. SecretError: an unusable key.
        MeshmarkError: an unknown ``search``.
    """
    alpha = _alpha(alpha)
    settings = _settings(settings)
    search_enabled(search)
    validate_mesh(mesh)
    return surface_detection(surface_candidates(mesh, settings, search), key, settings, alpha)


def surface_detection(
    found: SurfaceCandidates, key, settings: SurfaceCells, alpha: float
) -> SurfaceDetection:
    """``detect_surface``'s result from the candidates' evidence (``surface_candidates``)."""
    labels = surface_labels_many([key], settings)[0].astype(np.float64)
    hit = score_candidates(found, labels[None, :])
    p_value, n_cells, best = float(hit.p_value[0]), int(hit.n_cells[0]), int(hit.best[0])
    return SurfaceDetection(
        float(hit.z[0]),
        p_value,
        bool(decide(p_value, n_cells, alpha)),
        n_cells,
        len(found.evidence[0].evidence),
        alpha,
        hit.z_frames[0],
        found.names[best],
        len(found.names),
    )


def score_surface(
    found: SurfaceEvidence, labels: np.ndarray, alpha: float | None = None
) -> SurfaceDetectionBatch:
    """The detection of K label rows against one mesh's evidence (no geometry work).

    Args:
        found: ``analyse_surface(mesh, settings)``.
        labels: ``(K, M)`` labels in {-1, +1} (``surface_labels_many`` of K keys).
        alpha: decision level (``Params().alpha``, 1e-6, if omitted).

    Returns:
        ``SurfaceDetectionBatch``; ``score_surface(analyse_surface(m), surface_labels_many(
        keys))`` is ``detect_surface_many(m, keys, search="off")`` (the plain mesh's part of
        the frame search; ``surface_search.score_candidates`` scores every candidate).
    """
    alpha = _alpha(alpha)
    z_frames, _, z, p_value, n_cells = score_evidence(found, labels)
    frames = len(found.evidence)
    return SurfaceDetectionBatch(
        z, p_value, decide(p_value, n_cells, alpha), n_cells, frames, alpha, z_frames
    )


def detect_surface_many(
    mesh: Mesh,
    keys,
    settings: SurfaceCells | None = None,
    alpha: float | None = None,
    *,
    search: str | bool = "robust",
) -> SurfaceDetectionBatch:
    """``detect_surface`` for K keys: the evidence once, then one matrix product a candidate.

    Args:
        mesh: a valid mesh.
        keys: a sequence of K keys.
        settings, alpha, search: as in ``detect_surface``.

    Returns:
        ``SurfaceDetectionBatch`` whose entry k equals ``detect_surface(mesh, keys[k])``
        (z to rounding, about 1e-15).
    """
    alpha = _alpha(alpha)
    settings = _settings(settings)
    search_enabled(search)
    keys = list(keys)
    if not keys:
        raise MeshmarkError("detect_surface_many needs at least one key")
    validate_mesh(mesh)
    return many_detection(surface_candidates(mesh, settings, search), keys, settings, alpha)


def many_detection(found: SurfaceCandidates, keys, settings: SurfaceCells, alpha: float):
    """The ``SurfaceDetectionBatch`` of ``keys`` (a non-empty list) on the evidence ``found``
    of a mesh's candidate surfaces (``surface_candidates``, or another frame's, as
    ``surface_affine``'s): one matrix product a candidate (``score_candidates``)."""
    hit = score_candidates(found, surface_labels_many(keys, settings))
    return SurfaceDetectionBatch(
        hit.z,
        hit.p_value,
        decide(hit.p_value, hit.n_cells, alpha),
        hit.n_cells,
        len(found.evidence[0].evidence),
        alpha,
        hit.z_frames,
        hit.best,
        found.names,
    )
