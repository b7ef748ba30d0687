"""The surface mark in the whitened frame: a surface mark that a stretch or shear keeps
(experimental, by name only; issue 21, benchmarks/RESULTS-stretch.md, session 11).

The surface carrier (``carriers.surface``) reads its cells in a frame that is invariant to
similarities only: a stretch of 1.10 along an oblique axis turns the directions by up to
``(s - 1) sin(t) cos(t)``, 2.7 degrees, and moves the frame's axes, so the cells are read
in the wrong places. This carrier puts the volume whitening of ``detection.affine`` in front
of it: with ``w(x) = W (x - c)`` (``affine.whiten``, ``W`` from the solid's volume moments),
the whitened mesh of any affine image ``A X + t`` is a rotation of the whitened mesh of ``X``,
and the surface carrier's own frame (``surface_stats``: the whitened surface's centroid and
principal axes, u2 tested with both signs) fixes that rotation.

**Embedding** (``embed_surface_affine``). The surface carrier's displacement is computed on
the whitened mesh, ``d_w = a D_w l_j psi(u, v) r_hat_w`` (``surface.surface_displacement``
of ``w(X)``: cells, bump, amplitude and labels unchanged), and mapped back to the original
by the *least move*: the smallest displacement ``d`` whose whitened image has the same
radial part, ``r_hat_w . (W d) = |d_w|``, which is

.. math::

    d = \\frac{|d_w|^2}{|W d_w|^2}\\, W d_w

(``W`` symmetric; ``move="ray"``: ``d = W^{-1} d_w``, the whitened ray mapped back, longer
by ``|W^{-1} r_hat_w| |W r_hat_w| >= 1``). Both are smooth functions of the direction, as
``d_w`` is, so a re-sampled copy inherits them. By default (``scale="plain"``) the result
is scaled to the area-weighted rms of the normal component of the plain surface mark's
displacement on the same mesh (what a surface distance such as MRMS measures; session 11
matched the rms over the vertices, ``scale="vertex"``): the whitened mesh of an elongated
model is smaller along its long axis, so its amplitude alone would give less distortion and
less z (horse: MRMS 0.0126 % against 0.0148 %).

**Per-cell gains** (``gain="evidence"``, the default since session 12; ``surface_gain``).
In the whitened frame the cells' residual spreads are larger and more unequal than in the
plain frame (horse: median 1.35 against 0.39 amplitudes), so one amplitude for every cell
gives unequal contributions to the self-normalised z and read 1.9 lower on the horse. The
embedder reads its own mark and evens the contributions out at the same normal rms (the
weakest cells left unmarked), which took the horse from 1.9 below the plain mark to 0.1
above it (benchmarks/RESULTS-stretch.md, session 12). The detector is unchanged.

**Detection** (``detect_surface_affine``). The suspect is whitened by its own volume moments
(no key, no record) and the surface carrier's statistic is read on the whitened mesh. The
frame search is the surface carrier's (``surface_search``: the default detector's candidate
surfaces, weighted Bonferroni), with each candidate whitened by its own moments
(``affine_candidates``: a scene's whitening is not its part's). The labels are fair coins
independent of the whitened mesh, so each frame's z is a Rademacher sum and its bound exact;
the Bonferroni factor is that of the surface detector (2: u2 and -u2; over the candidate
surfaces, their weights).

**Holes.** An open mesh (the bunny's base) is read with its boundary loops closed by the
whitening's own cone caps (``closed_whitened``: each loop to the mean of its vertices), in the
embedding and the detection: re-scanning and SDF extraction close such holes, and without the
caps the added surface turns the whitened frame's axes by 2 degrees (the whitened gap is half
the plain one) and the mark is lost (benchmarks/RESULTS-stretch.md, session 11). The caps are
read, never moved; a closed mesh has none.

**Where it cannot be used.** The whitening needs a solid (``affine.affine_frame`` refuses
sheets, largely open surfaces and inconsistently oriented faces: ``MeshGeometryError``), and
the whitened surface's frame needs a gap between its eigenvalues; ``whitened_gaps`` reports
them, and ``embed_surface_affine`` refuses a mesh whose whitened gap ``(l1 - l2) / l1`` is
under ``min_gap`` (``MIN_WHITENED_GAP``; a decision from the mesh alone).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core.analysis import distinct_faces
from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.mesh import Mesh, validate_mesh
from ..detection.affine import AffineFrame, closed_whitening, whiten
from ..detection.candidates import bonferroni_weights, robust_candidates
from .affine_evidence import WHITENED_AXES, no_evidence, whitened_surface
from .surface import (
    SurfaceDetection,
    SurfaceDetectionBatch,
    decision_level,
    many_detection,
    surface_detection,
    surface_displacement,
    surface_settings,
)
from .surface_cells import SurfaceCells, cell_grid, surface_labels_many
from .surface_gain import (
    GAIN_STEPS,
    cell_costs,
    choose_gains,
    normal_rms,
    normal_weights,
    refine_gains,
    vertex_cells,
)
from .surface_search import (
    SurfaceCandidates,
    candidate_submesh,
    frame_norms,
    search_enabled,
)
from .surface_stats import surface_evidence, surface_frame

__all__ = [
    "MIN_WHITENED_GAP",
    "affine_candidates",
    "closed_whitened",
    "GAINS",
    "MOVES",
    "SCALES",
    "detect_surface_affine",
    "detect_surface_affine_many",
    "embed_surface_affine",
    "WHITENED_AXES",
    "surface_affine_displacement",
    "whitened_gaps",
    "whitened_settings",
]

#: The embedding's refusal: below this (l1 - l2) / l1 of the whitened frame's tensor the
#: whitened frame's first axis is ill-determined (benchmarks/RESULTS-stretch.md, session 11).
MIN_WHITENED_GAP = 0.1
#: How a whitened displacement is mapped back (module docstring).
MOVES = ("least", "ray")
#: How its size is set (``surface_affine_displacement``): the plain surface mark's normal
#: rms (default), its vertex rms (session 11), or the whitened mesh's amplitude as it is.
SCALES = ("plain", "vertex", "whitened")
#: Per-cell gains (``surface_gain``): equal contributions to z (default), or none.
GAINS = ("evidence", "uniform")


def whitened_settings(settings: SurfaceCells | None) -> SurfaceCells:
    """``surface.surface_settings(settings)`` with ``axes`` set to ``WHITENED_AXES`` where it
    is None: the settings the whitened carrier reads and writes its cells with."""
    settings = surface_settings(settings)
    if settings.axes is not None:
        return settings
    return dataclasses.replace(settings, axes=WHITENED_AXES)


def whitened_gaps(mesh: Mesh, settings: SurfaceCells | None = None) -> np.ndarray:
    """``(2,)`` the relative eigen gaps ``(l1 - l2) / l1`` and ``(l2 - l3) / l2`` of the
    tensor that gives the whitened mesh's axes (``whitened_settings(settings).axes``: the
    closed solid's fourth moments by default; ``surface_stats.surface_frame``).

    Raises:
        MeshGeometryError: the mesh cannot be whitened (``affine.affine_frame``).
    """
    validate_mesh(mesh)
    axes = whitened_settings(settings).axes
    l1, l2, l3 = surface_frame(closed_whitened(mesh)[0], axes).eigenvalues
    return np.array([(l1 - l2) / l1, (l2 - l3) / l2])


def closed_whitened(mesh: Mesh, close_holes: bool = True) -> tuple[Mesh, AffineFrame]:
    """The whitened mesh, its boundary loops closed by the whitening's own cone caps (each
    loop to the mean of its vertices, ``affine.boundary_caps``) unless ``close_holes`` is
    False, and the ``AffineFrame``. The first ``mesh.n_vertices`` rows are the mesh's own; a
    closed mesh is returned as ``whiten`` gives it. (``affine.closed_whitening``: the loops
    found once for the solid's moments and the whitened mesh's caps.)"""
    if not close_holes:
        return whiten(mesh)
    return closed_whitening(mesh)


def _map_back(d_w: np.ndarray, frame: AffineFrame, move: str) -> np.ndarray:
    """The original displacement of whitened displacements ``d_w (n, 3)``."""
    if move == "ray":
        return d_w @ np.linalg.inv(frame.matrix).T
    g = d_w @ frame.matrix.T  # W d_w per row
    g2 = np.einsum("ij,ij->i", g, g)
    d2 = np.einsum("ij,ij->i", d_w, d_w)
    return g * np.where(g2 > 0, d2 / np.where(g2 > 0, g2, 1.0), 0.0)[:, None]


def surface_affine_displacement(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    move: str = "least",
    scale: str = "plain",
    gain: str = "evidence",
    min_gap: float | None = MIN_WHITENED_GAP,
    close_holes: bool = True,
) -> np.ndarray:
    """The embedding's displacement of every vertex, ``(n, 3) float64`` in mesh units.

    Args:
        mesh: a valid mesh (validated).
        key: the key.
        settings: ``SurfaceCells()`` if omitted (cells, amplitude: of the whitened mesh).
        move: ``"least"`` (default) or ``"ray"`` (module docstring).
        scale: ``"plain"`` (default): scaled to the area-weighted rms of the normal
            component of the plain surface mark's displacement (``surface.
            surface_displacement`` of ``mesh``, same settings; ``surface_gain.normal_rms``),
            what a surface distance such as MRMS measures, so both marks cost about the same
            distortion; ``"vertex"``: to its rms over the vertices (session 11's rule);
            ``"whitened"``: the amplitude of the whitened mesh's diagonal as it is.
        gain: ``"evidence"`` (default): per-cell gains that equalise the cells'
            contributions to z at the same distortion (``surface_gain``; three more evidence
            passes); ``"uniform"``: one amplitude for every cell (session 11's mark).
        min_gap: refuse a mesh whose whitened gap (l1 - l2) / l1 is under it (``None``: no
            check).
        close_holes: read the frame and cells on the whitened mesh with its holes closed by
            cone caps (``closed_whitened``; default), as the detector does.

    Raises:
        MeshGeometryError: no solid to whiten, or a whitened gap under ``min_gap``.
        MeshmarkError: an unknown ``move``, ``scale`` or ``gain``.
    """
    for name, value, allowed in (("move", move, MOVES), ("scale", scale, SCALES)):
        if value not in allowed:
            raise MeshmarkError(f"{name} must be one of {allowed}, got {value!r}")
    if gain not in GAINS:
        raise MeshmarkError(f"gain must be one of {GAINS}, got {gain!r}")
    validate_mesh(mesh)
    settings = whitened_settings(settings)
    white, frame = closed_whitened(mesh, close_holes)
    if min_gap is not None:
        l1, l2, _ = surface_frame(white, settings.axes).eigenvalues
        if (l1 - l2) / l1 < min_gap:
            raise MeshGeometryError(
                f"the whitened surface's frame is ill-determined here (eigen gap "
                f"{(l1 - l2) / l1:.3f} < {min_gap:g}); use the surface carrier's own frame"
            )
    n = mesh.n_vertices
    d_w = surface_displacement(white, key, settings)[:n]  # no cap apexes
    mark = _Mark(mesh, key, settings, frame, d_w, move, scale, close_holes)
    if gain == "uniform":
        return mark.displacement(None)
    grid = cell_grid(settings)
    cell = vertex_cells(white.vertices[:n], surface_frame(white, settings.axes), grid)
    first = mark.displacement(None)
    costs = cell_costs(first, mark.weights, cell, grid.n_cells)
    mark.unmarked = surface_evidence(white, settings)
    background = float(np.sum(mark.unmarked.evidence[0] ** 2))
    gains = choose_gains(mark.contribution(first), costs, background)
    for _ in range(GAIN_STEPS):
        step = mark.displacement(np.append(gains, 0.0)[cell])  # index M: the polar caps
        gains = refine_gains(gains, mark.contribution(step, own=False))
    return mark.displacement(np.append(gains, 0.0)[cell])


class _Mark:
    """One mesh's whitened mark for one key: its displacement for given per-vertex gains,
    scaled as ``scale`` says, and the cells' contributions l_j x_j it is read with."""

    def __init__(self, mesh, key, settings, frame, d_w, move, scale, close_holes):
        self.mesh, self.settings, self.frame = mesh, settings, frame
        self.d_w, self.move, self.scale, self.close_holes = d_w, move, scale, close_holes
        self.labels = surface_labels_many([key], settings)[0].astype(np.float64)
        self.weights = normal_weights(mesh)  # the scale's and the gains' costs
        self.target, self.unmarked = None, None
        if scale != "whitened":
            # the plain mark's size, read in the plain carrier's own frame
            plain = surface_displacement(mesh, key, dataclasses.replace(settings, axes=None))
            self.target = self._size(plain)

    def _size(self, d: np.ndarray) -> float:
        if self.scale == "plain":
            return normal_rms(d, self.weights)
        return float(np.sqrt(np.mean(np.sum(d * d, 1))))

    def displacement(self, vertex_gains) -> np.ndarray:
        d_w = self.d_w if vertex_gains is None else self.d_w * vertex_gains[:, None]
        d = _map_back(d_w, self.frame, self.move)
        if self.target is None:
            return d
        return d * (self.target / max(self._size(d), 1e-300))

    def contribution(self, d: np.ndarray, own=True) -> np.ndarray:
        """``(M,)`` l_j x_j of the mesh displaced by ``d``, in its best frame; with ``own``
        less the unmarked mesh's l_j x_j (the mark's own part, ``surface_gain`` step 1)."""
        marked = Mesh(np.asarray(self.mesh.vertices, np.float64) + d, self.mesh.faces)
        x = surface_evidence(closed_whitened(marked, self.close_holes)[0], self.settings)
        scores = (x.evidence @ self.labels) / frame_norms(x.evidence)
        best = int(np.argmax(scores))
        total = self.labels * x.evidence[best]
        if not own or self.unmarked is None:
            return total
        # the mark's own part: less the unmarked mesh's evidence in the same frame (the
        # mark may turn u2 over: then row 0 of one is row 1 of the other)
        flipped = int(np.dot(x.frame.axes[1], self.unmarked.frame.axes[1]) < 0)
        return total - self.labels * self.unmarked.evidence[best ^ flipped]


def embed_surface_affine(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    move: str = "least",
    scale: str = "plain",
    gain: str = "evidence",
    min_gap: float | None = MIN_WHITENED_GAP,
    close_holes: bool = True,
) -> Mesh:
    """Mark ``mesh`` with the surface mark in its whitened frame; a new mesh, same faces.

    Args and raises: as ``surface_affine_displacement``.
    """
    d = surface_affine_displacement(
        mesh,
        key,
        settings,
        move=move,
        scale=scale,
        gain=gain,
        min_gap=min_gap,
        close_holes=close_holes,
    )
    vertices = np.asarray(mesh.vertices, np.float64) + d
    return Mesh(vertices, np.array(mesh.faces, np.int64, copy=True))


def affine_candidates(
    mesh: Mesh,
    settings: SurfaceCells,
    search="robust",
    close_holes: bool = True,
    shared=None,
    first=False,
) -> SurfaceCandidates:
    """The key-independent evidence of every candidate surface, each whitened by its *own*
    volume moments (``surface_search``'s candidates, weights and combination otherwise).

    The candidates are those of the default detector (``robust_candidates``, decided on the
    suspect's own coordinates: an affine map keeps components and, to first order, which
    triangles are outsized). A scene's whole-mesh whitening is not the part's, so each
    candidate's sub-mesh is whitened on its own; one that cannot be whitened (a sheet, a
    flat part) has no evidence (z 0, p 1) and keeps its weight, so the bound stays exact.
    ``shared``: ``(faces, candidates, ...)``, the distinct faces and ``robust_candidates`` of
    them (``combined.shared_inputs``' surface part), computed here if omitted. ``first``:
    the plain mesh's ``affine_evidence.whitened_surface`` (None: it cannot be whitened), where
    the caller has it already (``pair_affine`` reads its gap first). The plain candidate's
    ``evidence.frame.eigenvalues`` give the suspect's whitened gaps (``whitened_gaps``; all 1
    where it cannot be whitened). ``settings`` are read as
    ``whitened_settings`` does.
    """
    settings = whitened_settings(settings)
    vertices = np.asarray(mesh.vertices, np.float64)
    if not search_enabled(search):
        first = whitened_surface(mesh, close_holes, settings.axes) if first is False else first
        plain = no_evidence(settings) if first is None else first.evidence(settings)
        return SurfaceCandidates(("plain",), (plain,), np.ones(1))
    if shared is None:
        faces = distinct_faces(np.asarray(mesh.faces, np.int64))
        cands = robust_candidates(vertices, faces)
    else:
        faces, cands = np.asarray(shared[0], np.int64), shared[1]
    evidence = []
    for k, cand in enumerate(cands):
        if k == 0 and first is not False:
            white = first
        else:
            part = mesh if k == 0 else candidate_submesh(vertices, faces, cand.face_weights)
            white = whitened_surface(part, close_holes, settings.axes)
        evidence.append(no_evidence(settings) if white is None else white.evidence(settings))
    names = tuple(c.name for c in cands)
    return SurfaceCandidates(names, tuple(evidence), bonferroni_weights(len(cands)))


def detect_surface_affine(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    alpha: float | None = None,
    *,
    search: str | bool = "robust",
    close_holes: bool = True,
) -> SurfaceDetection:
    """Test ``mesh`` for ``key``'s whitened surface mark (module docstring).

    Args: as ``surface.detect_surface``; each candidate surface (``affine_candidates``) is
    whitened by its own volume moments first (and, with ``close_holes``, the default, its
    holes closed by cone caps, as the embedding did).

    Raises:
        MeshGeometryError, NotAMeshError: an unusable mesh. SecretError: an unusable key.
    """
    alpha, settings = decision_level(alpha), whitened_settings(settings)
    search_enabled(search)
    validate_mesh(mesh)
    found = affine_candidates(mesh, settings, search, close_holes)
    return surface_detection(found, key, settings, alpha)


def detect_surface_affine_many(
    mesh: Mesh,
    keys,
    settings: SurfaceCells | None = None,
    alpha: float | None = None,
    *,
    search: str | bool = "robust",
    close_holes: bool = True,
) -> SurfaceDetectionBatch:
    """``detect_surface_affine`` for K keys: the evidence once, one matrix product a
    candidate (as ``surface.detect_surface_many``)."""
    alpha, settings = decision_level(alpha), whitened_settings(settings)
    search_enabled(search)
    keys = list(keys)
    if not keys:
        raise MeshmarkError("detect_surface_affine_many needs at least one key")
    validate_mesh(mesh)
    return many_detection(
        affine_candidates(mesh, settings, search, close_holes), keys, settings, alpha
    )
