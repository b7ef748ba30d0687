"""The surface carrier's frame search: the default detector's candidate frames, re-read.

Added geometry (one large triangle beside the model, a few dozen random ones, a second mesh)
moves the surface moments, and so the carrier's centre and axes, as it moves the default
detector's frame; a scene hides a marked model that is not its largest part the same way.
``detection.candidates.robust_candidates`` names the surfaces the default detector tests
instead of the whole one: the plain mesh, each sizeable component or group of components,
the largest component, the components holding at least 1 % of the vertices, and the surface
without outsized triangles (and their intersections). The surface carrier tests the same
candidates, each as the surface of its faces (the candidate's own frame and quadrature; read
on the whole mesh's normalisation and from slices of its face table, ``unit_evidence``, which
changes x_j by rounding only), with the same weights (``bonferroni_weights``: 1/2 for the
plain mesh, the rest shared) and the same combination (``combine_p``):

.. math::

    p = \\min\\Big(1,\\ \\min_k p_k / w_k\\Big), \\qquad
    p_k = \\min(1,\\ F\\, p_1(z_k)),

F the frames each candidate tests (2, or 4 with mirrors; ``surface``'s module docstring).
Every candidate is decided by the mesh alone (never by the key), so each p_k is exact given
the mesh and the weighted Bonferroni bound keeps p exact whatever their dependence. A mesh of
one component without outsized triangles has one candidate (the duplicates of the plain one
are dropped before the weights are set) and keeps its plain p exactly.

**Near-duplicate candidates** (``merged_candidates``, session 12). Where a candidate differs
from a strict subset of it by a sliver (at most ``MERGE_AREA`` of its area left out, and the
subset's frame within ``MERGE_FRAME`` of a cell width of its own: centre over the rms radius,
u1, and u2 up to its sign), the two read nearly the same x_j and the larger is not tested:
the subset stands for both. On the horse the "trimmed" candidate leaves out 26 of its 96,966
faces (0.48 % of the area; frame 0.02 cell widths away), so the plain mesh is not tested and
"trimmed" gets the whole weight (1 instead of 1/2). The candidates kept are a function of the
mesh alone, so the weights (``bonferroni_weights`` of the kept ones) and p stay exact;
``merge=(0, 0)`` tests every candidate (sessions 9-11). benchmarks/RESULTS-resampling.md,
session 12, measures what it changes.

``search="off"`` tests the plain mesh alone (the detector of sessions 7-8).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.analysis import distinct_faces
from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ..core.score import p_value_from_z
from ..detection.candidates import bonferroni_weights, combine_p, robust_candidates
from .surface_cells import SurfaceCells
from .surface_quadrature import face_table, table_rows
from .surface_stats import (
    SurfaceEvidence,
    SurfaceFrame,
    _normalised_frame,
    geometry_evidence,
    unit_evidence,
    unit_geometry,
    unit_mesh,
)

__all__ = [
    "SURFACE_SEARCH_MODES",
    "SurfaceCandidates",
    "CandidateScores",
    "MERGE_AREA",
    "MERGE_FRAME",
    "candidate_submesh",
    "frame_distance",
    "frame_norms",
    "merged_candidates",
    "score_evidence",
    "search_enabled",
    "surface_candidates",
    "score_candidates",
]

#: ``search`` values: ``"robust"`` (default; ``"crop"`` and ``True``, the default detector's
#: names for its wider search, read as ``"robust"`` here: the surface carrier has no crop
#: search) and ``"off"`` (or ``False``).
SURFACE_SEARCH_MODES = ("robust", "crop", "off", True, False)
#: ``merged_candidates``: a candidate is left out when a strict subset of it leaves out at most
#: this share of its area ...
MERGE_AREA = 0.01
#: ... and has a frame within this fraction of the cell width of its own (session 12).
MERGE_FRAME = 0.05


class SurfaceCandidates(NamedTuple):
    """The key-independent evidence of every candidate surface of one mesh.

    Attributes:
        names: ``(k,)`` candidate names (``robust_candidates``'), ``"plain"`` first.
        evidence: ``(k,)`` ``SurfaceEvidence`` of each candidate's sub-mesh.
        weights: ``(k,)`` Bonferroni weights summing to 1 (``bonferroni_weights``).
    """

    names: tuple[str, ...]
    evidence: tuple[SurfaceEvidence, ...]
    weights: np.ndarray


def search_enabled(search) -> bool:
    """Whether ``search`` asks for the candidates (``SURFACE_SEARCH_MODES``)."""
    if isinstance(search, bool):
        return search
    if search not in ("robust", "crop", "off"):
        raise MeshmarkError(f"search must be one of {SURFACE_SEARCH_MODES!r}, got {search!r}")
    return search != "off"


def candidate_submesh(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray) -> Mesh:
    """The mesh of the faces ``faces[mask]`` and the vertices they use (renumbered in their
    order: ``np.unique``'s, by a mark and a running count instead of a sort; session 13)."""
    kept = np.asarray(faces, np.int64)[np.asarray(mask) > 0]
    v = np.asarray(vertices, np.float64)
    used = np.zeros(len(v), bool)
    used[kept.reshape(-1)] = True
    number = np.cumsum(used) - 1
    return Mesh(v[used], number[kept])


def surface_candidates(
    mesh: Mesh,
    settings: SurfaceCells,
    search="robust",
    shared=None,
    *,
    merge: tuple[float, float] = (MERGE_AREA, MERGE_FRAME),
) -> SurfaceCandidates:
    """The evidence of each candidate surface of ``mesh`` (module docstring).

    Args:
        mesh: a valid mesh (not validated here).
        settings: the carrier's settings.
        search: ``"robust"`` (default) or ``"off"`` (the plain mesh alone).
        shared: ``(faces, candidates, norm)``: the distinct faces (``distinct_faces(
            mesh.faces)``), ``robust_candidates(mesh.vertices, faces)`` and the
            ``frame.normalise`` of the vertices, computed here if omitted (the default
            detector's, when ``carriers.combined`` runs both).
        merge: ``(area, frame)`` tolerances of ``merged_candidates`` (``(0, 0)``: every
            candidate tested, the detector of sessions 9-11).

    Returns:
        ``SurfaceCandidates``; with ``search="off"`` or one candidate, ``names == ("plain",)``
        and ``weights == [1]``.
    """
    unit, norm = unit_mesh(mesh, None if shared is None else shared[2])
    table = face_table(unit.vertices, unit.faces)
    if not search_enabled(search):
        plain = unit_evidence(unit.vertices, unit.faces, norm, settings, table)
        return SurfaceCandidates(("plain",), (plain,), np.ones(1))
    if shared is None:
        faces = distinct_faces(unit.faces)
        cands = robust_candidates(np.asarray(mesh.vertices, np.float64), faces)
    else:
        faces, cands = np.asarray(shared[0], np.int64), shared[1]
    same = len(faces) == len(unit.faces)  # no repeated face: ``faces`` is ``unit.faces``
    masks = [np.asarray(c.face_weights) > 0 for c in cands]
    parts = [(unit.faces, table)]  # each candidate's faces on the plain mesh's normalisation
    for mask in masks[1:]:
        index = np.flatnonzero(mask)
        parts.append((faces[index], table_rows(table, index) if same else None))
    parts = [(f, face_table(unit.vertices, f) if t is None else t) for f, t in parts]
    frames = [_normalised_frame(unit.vertices, f, t, settings.axes) for f, t in parts]
    area = table.double_area if same else face_table(unit.vertices, faces).double_area
    kept = merged_candidates(masks, area, frames, settings, *merge)
    del table, area  # ``parts`` holds the tables, each let go once its points are taken
    evidence = []
    for k in kept:
        geometry = unit_geometry(unit.vertices, parts[k][0], settings, parts[k][1], frames[k])
        parts[k] = None  # the face table's memory is not held through the regression
        evidence.append(geometry_evidence(geometry, frames[k], norm, settings))
    names = tuple(cands[k].name for k in kept)
    return SurfaceCandidates(names, tuple(evidence), bonferroni_weights(len(kept)))


def frame_distance(a: SurfaceFrame, b: SurfaceFrame) -> float:
    """How far apart two frames of one mesh's normalised coordinates are, in radians: the
    largest of the centres' distance over ``a``'s rms radius, ``|u1_a - u1_b|`` and
    ``min |u2_a -+ u2_b|`` (the detector tests both signs of u2)."""
    rms = max(float(np.sqrt(np.sum(a.eigenvalues))), 1e-300)
    u2 = min(np.linalg.norm(a.axes[1] - b.axes[1]), np.linalg.norm(a.axes[1] + b.axes[1]))
    centre = np.linalg.norm(a.centre - b.centre) / rms
    return float(max(centre, np.linalg.norm(a.axes[0] - b.axes[0]), u2))


def merged_candidates(masks, double_area, frames, settings: SurfaceCells, area_tol, frame_tol):
    """The candidates to test, indices in order (module docstring, "Near-duplicate
    candidates"): candidate i is left out when some candidate j is a strict subset of its
    faces (``masks``: ``(g,)`` bools over the distinct faces) that leaves out at most
    ``area_tol`` of i's area (``double_area``: ``(g,)``) and whose frame is within
    ``frame_tol`` cell widths of i's (``frame_distance``). A function of the mesh alone."""
    width = np.deg2rad(settings.cell_deg)
    sizes = [int(m.sum()) for m in masks]
    kept = []
    for i, mask in enumerate(masks):
        total = float(double_area[mask].sum())
        for j, other in enumerate(masks):
            if sizes[j] >= sizes[i] or np.any(other & ~mask):
                continue  # not a strict subset of candidate i
            left_out = total - float(double_area[other].sum())
            if left_out <= area_tol * total and (
                frame_distance(frames[i], frames[j]) <= frame_tol * width
            ):
                break
        else:
            kept.append(i)
    return kept


def frame_norms(evidence: np.ndarray) -> np.ndarray:
    """sqrt(sum_j x_{f,j}^2) of each frame, ``(F,)``; inf where a frame has no evidence (z 0)."""
    norms = np.sqrt(np.sum(evidence * evidence, axis=1))
    return np.where(norms > 0, norms, np.inf)


def score_evidence(found: SurfaceEvidence, labels: np.ndarray):
    """One surface's scores of ``(K, M)`` label rows: ``(z_frames (K, F), best frame (K,),
    z (K,), p (K,) = min(1, F p_1(z)), n_cells (K,))`` (``surface``'s module docstring)."""
    z_frames = (np.asarray(labels, np.float64) @ found.evidence.T) / frame_norms(found.evidence)
    best = np.argmax(z_frames, axis=1)
    z = z_frames[np.arange(len(z_frames)), best]
    p = np.minimum(1.0, len(found.evidence) * p_value_from_z(z))
    return z_frames, best, z, p, found.used.sum(axis=1)[best]


class CandidateScores(NamedTuple):
    """``score_candidates``' result for K label rows.

    Attributes:
        p_value: ``(K,)`` the combined bound.
        best: ``(K,)`` the candidate that gave it.
        z: ``(K,)`` the larger frame z of that candidate.
        z_frames: ``(K, F)`` that candidate's frame z.
        n_cells: ``(K,)`` cells used in the frame that gave ``z``.
        p_candidates: ``(k, K)`` each candidate's own p (before the weights).
    """

    p_value: np.ndarray
    best: np.ndarray
    z: np.ndarray
    z_frames: np.ndarray
    n_cells: np.ndarray
    p_candidates: np.ndarray


def score_candidates(found: SurfaceCandidates, labels: np.ndarray) -> CandidateScores:
    """Score ``(K, M)`` label rows against every candidate and combine (module docstring)."""
    rows = np.arange(len(labels))
    scored = [score_evidence(ev, labels) for ev in found.evidence]
    p_cand = np.stack([one[3] for one in scored])  # (k, K)
    p, best = combine_p(p_cand, found.weights)
    z_frames = np.stack([one[0] for one in scored])[best, rows]  # (K, F)
    z = np.stack([one[2] for one in scored])[best, rows]
    n_cells = np.stack([one[4] for one in scored])[best, rows]
    return CandidateScores(p, best, z, z_frames, n_cells, p_cand)
