"""Candidate frames against added geometry, and their weighted Bonferroni combination.

One large triangle beside the model, a few dozen random ones, or a second mesh drag the
area-weighted moments (the added area counts in full) and so the canonical frame (sec. 2).
The candidates of ``robust_candidates`` leave that geometry out: the largest connected
component, the components holding at least ``MAIN_COMPONENT_FRACTION`` of the vertices, and
the surface with every triangle far longer than the mesh's typical ones left out.

Each candidate is decided by the mesh alone (never by a key), so given the mesh its p-value
is exact, and ``combine_p`` makes the multiple test exact too (``search`` explains the
weights). ``robust_analyses`` analyses them all at the detector's padded shapes
(``padding``): one compilation per size bucket serves the plain frame and every candidate.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .analysis import (
    Analysis,
    analyse_arrays,
    connectivity,
    neighbourhood_operator,
    padded_inputs,
)
from .frame import normalise, principal_frame, spherical
from .mesh import Mesh, validate_mesh
from .operator import Neighbourhood, build_neighbourhood, residual
from .params import Params

__all__ = [
    "EDGE_TRIM_FACTOR",
    "EDGE_TRIM_QUANTILE",
    "LOCAL_TRIM_FACTOR",
    "MAIN_COMPONENT_FRACTION",
    "PLAIN_WEIGHT",
    "SEARCH_WEIGHT",
    "bonferroni_weights",
    "candidate_arrays",
    "CandidateAnalyses",
    "combine_p",
    "component_labels",
    "FrameCandidate",
    "robust_analyses",
    "robust_candidates",
]

#: Components holding at least this fraction of the vertices make the "main" candidate.
MAIN_COMPONENT_FRACTION = 0.01
#: Triangles whose longest edge exceeds EDGE_TRIM_FACTOR x (the EDGE_TRIM_QUANTILE quantile
#: of the main components' longest edges) are left out of the "trimmed" candidates (and of
#: their operator H). On the shared meshes the longest edge is 1.1-3.0 times that quantile
#: but on horse (4.9) and foot_vhacd (9.4), so the trimmed candidate coincides with the plain
#: one on all others; a triangle joining random vertices of spot is 7-12 times it.
EDGE_TRIM_FACTOR = 4.0
EDGE_TRIM_QUANTILE = 0.99
#: A triangle is also left out when its longest edge exceeds LOCAL_TRIM_FACTOR x the local
#: scale at each of its corners (the shortest longest-edge among the faces using that
#: vertex): a triangle joining distant vertices of a finely meshed part stands out there even
#: when a coarse part of the mesh has edges as long. Genuine faces of the shared meshes stay
#: under 4.1 (horse 6.2, foot_vhacd 24); triangles joining random vertices of dilo are 10.6+.
LOCAL_TRIM_FACTOR = 8.0
#: Share of the Bonferroni weight kept by the plain (canonical) frame.
PLAIN_WEIGHT = 0.5
#: Bonferroni weight of the crop search's test (the plain frame keeps PLAIN_WEIGHT).
SEARCH_WEIGHT = 0.25


class FrameCandidate(NamedTuple):
    """One candidate frame, defined by which triangles the moments integrate.

    Attributes:
        name: a short label (``"plain"``, ``"largest"``, ``"main"``, ``"trimmed"``,
            ``"largest+trimmed"``, ``"main+trimmed"``).
        face_weights: ``(g,) float32`` in {0, 1} over the distinct faces: the surface
            density of the moments. The vertices of the weighted faces are the ones counted
            by the detector.
    """

    name: str
    face_weights: np.ndarray


def component_labels(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """Connected component of each vertex, ``(n,) int64``, numbered by size (0 = largest).

    Components of equal size are numbered by their lowest vertex. Vertices in no face form
    their own components. NumPy union-find: each round hooks every edge's larger root under
    its smaller one (``np.minimum.at``), then compresses paths by pointer jumping, so every
    root is the lowest vertex of its component.
    """
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    parent = np.arange(n_vertices)
    while a.size:
        ra, rb = parent[a], parent[b]
        apart = ra != rb
        a, b, ra, rb = a[apart], b[apart], ra[apart], rb[apart]
        if not a.size:
            break
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:  # every vertex to its root (parents only ever point lower)
            up = parent[parent]
            if np.array_equal(up, parent):
                break
            parent = up
    sizes = np.bincount(parent, minlength=n_vertices)
    rank = np.empty(n_vertices, np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(n_vertices)
    return rank[parent]


def robust_candidates(vertices: np.ndarray, faces: np.ndarray) -> list[FrameCandidate]:
    """The candidate frames against added geometry, duplicates of the plain frame removed.

    Everything here is decided by the mesh alone (never by a key), which is what keeps each
    candidate's p-value exact.

    Args:
        vertices: ``(n, 3)`` positions (any coordinates: only areas and connectivity count).
        faces: ``(g, 3)`` distinct faces (``analysis.distinct_faces``).

    Returns:
        ``[plain, ...]``: the plain frame first, then the distinct others.
    """
    faces = np.asarray(faces, np.int64)
    n = vertices.shape[0]
    labels = component_labels(n, faces)
    face_comp = labels[faces[:, 0]]
    counts = np.bincount(labels)
    main_comps = np.nonzero(counts >= MAIN_COMPONENT_FRACTION * n)[0]
    largest = face_comp == 0
    main = np.isin(face_comp, main_comps) if main_comps.size else largest
    corners = np.asarray(vertices, np.float64)[faces]  # (g, 3, 3)
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    cap = EDGE_TRIM_FACTOR * float(np.quantile(longest[main], EDGE_TRIM_QUANTILE))
    local = np.full(n, np.inf)
    for k in range(3):
        np.minimum.at(local, faces[:, k], longest)
    small = (longest <= cap) & (longest <= LOCAL_TRIM_FACTOR * local[faces].max(axis=1))
    masks = [("plain", np.ones(faces.shape[0], bool)), ("largest", largest), ("main", main),
             ("trimmed", small), ("largest+trimmed", largest & small),
             ("main+trimmed", main & small)]  # fmt: skip
    out: list[FrameCandidate] = []
    seen: list[np.ndarray] = []
    for name, mask in masks:
        if not mask.any() or any(np.array_equal(mask, s) for s in seen):
            continue
        seen.append(mask)
        out.append(FrameCandidate(name, mask.astype(np.float32)))
    return out


def bonferroni_weights(n_candidates: int, searched: bool = False) -> np.ndarray:
    """Weights summing to 1: ``PLAIN_WEIGHT`` for the first, the rest shared.

    With ``searched``, one more weight (last) for the crop search's test: ``SEARCH_WEIGHT``,
    or all of the rest when there is no other candidate.
    """
    if searched:
        if n_candidates <= 1:
            return np.array([PLAIN_WEIGHT, 1.0 - PLAIN_WEIGHT])
        rest = (1.0 - PLAIN_WEIGHT - SEARCH_WEIGHT) / (n_candidates - 1)
        return np.array([PLAIN_WEIGHT] + [rest] * (n_candidates - 1) + [SEARCH_WEIGHT])
    if n_candidates <= 1:
        return np.ones(1)
    rest = (1.0 - PLAIN_WEIGHT) / (n_candidates - 1)
    return np.array([PLAIN_WEIGHT] + [rest] * (n_candidates - 1))


def combine_p(p_values: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Bonferroni combination over candidates (leading axis).

    Args:
        p_values: ``(k, ...)`` each candidate's p-value bound.
        weights: ``(k,)`` summing to at most 1.

    Returns:
        ``(p (...), best (...) int)``: min(1, min_k p_k / w_k) and the k attaining it.
    """
    p = np.asarray(p_values, np.float64)
    w = np.asarray(weights, np.float64).reshape((-1,) + (1,) * (p.ndim - 1))
    scaled = p / w
    best = np.argmin(scaled, axis=0)
    return np.minimum(1.0, np.take_along_axis(scaled, best[None], 0)[0]), best


@partial(jax.jit, static_argnames=("moments",))
def candidate_arrays(
    vertices: jax.Array,
    faces: jax.Array,
    op: Neighbourhood,
    face_weights: jax.Array,
    moments: str,
):
    """``analysis.analyse_arrays`` with the frame of the weighted faces only.

    Args:
        vertices: ``(n, 3) float32`` normalised positions (padded or not).
        faces: ``(g, 3) int32``.
        op: the candidate's operator H.
        face_weights: ``(g,)`` 0/1 weights; vertices of no weighted face are not counted
            (padding faces have weight 0, so padding vertices are never counted).
        moments: ``"surface"`` or ``"vertex"`` (static).

    Returns:
        ``(frame, r, theta, d, valid)`` as ``analyse_arrays``.
    """
    n = vertices.shape[0]
    counted = jax.ops.segment_sum(jnp.repeat(face_weights, 3), faces.reshape(-1),
                                  num_segments=n) > 0  # fmt: skip
    frame = principal_frame(vertices, faces, moments=moments, face_weights=face_weights,
                            vertex_weights=counted.astype(jnp.float32))  # fmt: skip
    r, theta = spherical(vertices, frame)
    d = residual(op, r)
    valid = op.valid & (r > 1e-9) & counted
    return frame, r, theta, jnp.where(valid, d, 0.0), valid


class CandidateAnalyses(NamedTuple):
    """The analyses of a mesh's candidate frames and their Bonferroni weights.

    Attributes:
        names: ``(k,)`` candidate names, the plain frame first.
        analyses: ``(k,)`` ``Analysis`` of each candidate at the padded shapes
            (``[0]`` is ``analyse(mesh, params, pad=True)``'s).
        weights: ``(k,)`` weights summing to 1 (``bonferroni_weights``).
        vertices: ``(N, 3) float32`` the padded normalised positions the analyses used.
        faces: ``(F, 3) int32`` the padded distinct faces.
    """

    names: tuple[str, ...]
    analyses: tuple[Analysis, ...]
    weights: np.ndarray
    vertices: jax.Array | None = None
    faces: jax.Array | None = None


def robust_analyses(mesh: Mesh, params: Params | None = None) -> CandidateAnalyses:
    """Analyse a mesh in its plain frame and in each robust candidate frame.

    The host build (normalisation, operator H) is done once, and every analysis runs at the
    padded shapes of ``analyse(pad=True)``: the plain entry is exactly its result, and the
    candidates (their face weights padded with zeros, a trimmed candidate's operator padded
    to the full operator's edge bucket) share one compiled ``candidate_arrays`` per bucket.
    """
    params = params or Params()
    validate_mesh(mesh)
    conn = connectivity(mesh, params)
    v32, norm = normalise(mesh.vertices)
    op = neighbourhood_operator(mesh, params, conn)
    faces = np.asarray(conn.faces)
    vertices, faces_pad, op_pad = padded_inputs(v32, faces, op)
    plain = Analysis(*analyse_arrays(vertices, faces_pad, op_pad, params.moments), norm)
    cands = robust_candidates(v32, faces)
    analyses = [plain]
    edges = int(op.senders.shape[0])
    trimmed_ops: dict[bytes, Neighbourhood] = {}
    for cand in cands[1:]:
        cand_op = op_pad
        if "trimmed" in cand.name:
            # A large triangle joining distant vertices also gives them far neighbours in H:
            # the trimmed candidates rebuild H without the triangles they leave out.
            kept = cand.face_weights > 0
            tag = np.packbits(kept).tobytes()
            if tag not in trimmed_ops:
                sub = build_neighbourhood(Mesh(v32.astype(np.float64), faces[kept]),
                                          params.operator, params.radius)  # fmt: skip
                trimmed_ops[tag] = padded_inputs(v32, faces, sub, min_edges=edges)[2]
            cand_op = trimmed_ops[tag]
        weights = np.zeros(faces_pad.shape[0], np.float32)
        weights[: faces.shape[0]] = cand.face_weights
        arrays = candidate_arrays(vertices, faces_pad, cand_op, jax.device_put(weights),
                                  params.moments)  # fmt: skip
        analyses.append(Analysis(*arrays, norm))
    names = tuple(c.name for c in cands)
    return CandidateAnalyses(names, tuple(analyses), bonferroni_weights(len(cands)), vertices,
                             faces_pad)  # fmt: skip
