"""Candidate frames against added geometry, and their weighted Bonferroni combination.

One large triangle beside the model, a few dozen random ones, or a second mesh drag the
area-weighted moments (the added area counts in full) and so the canonical frame (sec. 2).
The candidates of ``robust_candidates`` leave that geometry out: the largest connected
component, the components holding at least ``MAIN_COMPONENT_FRACTION`` of the vertices, and
the surface with every triangle far longer than the mesh's typical ones left out.

A scene (several models in one mesh) hides a marked model that is not its largest part the
same way. ``part_candidates`` adds each sizeable connected component and each group of
components that belong together (bounding boxes that overlap, or lie within ``GROUP_GAP`` of
each other: a model may itself be several components), the largest ``MAX_PART_CANDIDATES``
of them, each named by where it lies, so that the detection says which part is marked.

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

from ..core.analysis import (
    Analysis,
    Connectivity,
    analyse_arrays,
    connectivity,
    neighbourhood_operator,
    padded_inputs,
)
from ..core.frame import normalise, principal_frame, spherical
from ..core.layout import interval_coordinate
from ..core.mesh import Mesh, validate_mesh
from ..core.operator import Neighbourhood, build_neighbourhood, residual
from ..core.params import Params
from .part_analysis import submesh_analysis

__all__ = [
    "EDGE_TRIM_FACTOR",
    "EDGE_TRIM_QUANTILE",
    "GROUP_GAP",
    "GROUP_MAX_COMPONENTS",
    "LOCAL_TRIM_FACTOR",
    "MAIN_COMPONENT_FRACTION",
    "MAX_PART_CANDIDATES",
    "MIN_PART_VERTICES",
    "PLAIN_WEIGHT",
    "SEARCH_WEIGHT",
    "bonferroni_weights",
    "candidate_arrays",
    "CandidateAnalyses",
    "combine_p",
    "component_labels",
    "FrameCandidate",
    "longest_edges",
    "part_candidates",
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
#: Scene parts (a component, or a group of them) with fewer vertices are not tested on their
#: own. With the default settings a model marked alone reaches the 1e-6 level (z 5.05 for one
#: test, more for a part's Bonferroni share) from about 1,400 vertices (spot and cow
#: simplified: z 5.3-5.9 at 1,450 V, 4.6-4.7 at 1,170 V, 3.3-3.9 at 880 V, 2.5-2.8 at 590 V;
#: ``benchmarks/RESULTS-scenes.md``): a part under 1,000 cannot carry a detectable mark, and
#: testing it costs the others weight and the detector time (session 8: 500 before).
MIN_PART_VERTICES = 1000
#: Components whose bounding boxes lie within GROUP_GAP x the smaller box's diagonal of each
#: other belong to one group (single linkage): a model made of several components. Groups of
#: overlapping (or touching) boxes are candidates too: in a packed scene the near groups join
#: neighbouring models, the overlapping ones keep a model's parts apart from its neighbours.
GROUP_GAP = 0.1
#: Only the largest GROUP_MAX_COMPONENTS components are grouped (the gaps are pairwise).
GROUP_MAX_COMPONENTS = 256
#: At most this many scene parts (components and groups, the largest first) are candidates.
MAX_PART_CANDIDATES = 24
#: Share of the Bonferroni weight kept by the plain (canonical) frame.
PLAIN_WEIGHT = 0.5
#: Bonferroni weight of the crop search's test (the plain frame keeps PLAIN_WEIGHT).
SEARCH_WEIGHT = 0.25


class FrameCandidate(NamedTuple):
    """One candidate frame, defined by which triangles the moments integrate.

    Attributes:
        name: a short label (``"plain"``, ``"largest"``, ``"main"``, ``"trimmed"``,
            ``"largest+trimmed"``, ``"main+trimmed"``), or a scene part's description
            (``"component 3 of 7: 2,930 vertices about (x, y, z)"``, ``"group of 2
            components (1, 4): ..."``; components numbered by size, 1 the largest).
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
    """The candidate frames against added geometry and of a scene's parts, duplicates removed.

    Everything here is decided by the mesh alone (never by a key), which is what keeps each
    candidate's p-value exact.

    Args:
        vertices: ``(n, 3)`` positions (any coordinates: only ratios of lengths count; the
            parts' names give their centres in these coordinates).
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
    longest = longest_edges(vertices, faces)
    cap = EDGE_TRIM_FACTOR * float(np.quantile(longest[main], EDGE_TRIM_QUANTILE))
    local = np.full(n, np.inf)
    for k in range(3):
        np.minimum.at(local, faces[:, k], longest)
    corner_scale = np.maximum(
        np.maximum(local[faces[:, 0]], local[faces[:, 1]]), local[faces[:, 2]]
    )
    small = (longest <= cap) & (longest <= LOCAL_TRIM_FACTOR * corner_scale)
    # the scene's parts before the others, so that a part keeps its descriptive name
    masks = [
        ("plain", np.ones(faces.shape[0], bool)),
        *part_candidates(vertices, faces, labels),
        ("largest", largest),
        ("main", main),
        ("trimmed", small),
        ("largest+trimmed", largest & small),
        ("main+trimmed", main & small),
    ]
    out: list[FrameCandidate] = []
    seen: set[bytes] = set()
    for name, mask in masks:
        tag = np.packbits(mask).tobytes()
        if not mask.any() or tag in seen:
            continue
        seen.add(tag)
        out.append(FrameCandidate(name, mask.astype(np.float32)))
    return out


def longest_edges(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each face's longest edge, ``(g,) float64``.

    Gathered one coordinate and one corner at a time from contiguous columns (the
    ``(g, 3, 3)`` corners with ``np.roll`` and ``np.linalg.norm`` took 2-3x as long at 390k
    faces on the 2-core box); the squares are summed in ``np.linalg.norm``'s order, so the
    lengths are the same to the bit.
    """
    x, y, z = np.asarray(vertices, np.float64).T.copy()
    corner = np.asarray(faces, np.int64).T.copy()  # (3, g)
    sq = np.zeros(corner.shape[1], np.float64)
    for k in range(3):
        a, b = corner[k], corner[k - 1]
        dx, dy, dz = x[a] - x[b], y[a] - y[b], z[a] - z[b]
        sq = np.maximum(sq, dx * dx + dy * dy + dz * dz)
    return np.sqrt(sq)


def component_groups(lo: np.ndarray, hi: np.ndarray, gap_factor: float = GROUP_GAP) -> np.ndarray:
    """Group of each component by single linkage on bounding-box gaps, ``(k,) int64``.

    Two components are linked when the gap between their boxes (0 where they overlap) is at
    most ``gap_factor`` times the smaller box's diagonal; groups are numbered by size.

    Args:
        lo, hi: ``(k, 3)`` each component's bounding box.
        gap_factor: ``GROUP_GAP``, or 0 for overlapping (or touching) boxes only.
    """
    diag = np.linalg.norm(hi - lo, axis=1)
    apart = np.maximum(lo[None] - hi[:, None], lo[:, None] - hi[None]).clip(min=0.0)
    gap = np.linalg.norm(apart, axis=2)  # (k, k)
    i, j = np.nonzero(np.triu(gap <= gap_factor * np.minimum(diag[None], diag[:, None]), 1))
    return component_labels(lo.shape[0], np.stack([i, j, j], axis=1))


def part_candidates(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray
) -> list[tuple[str, np.ndarray]]:
    """The scene's parts: sizeable components and groups of components, largest first.

    A part is tested when it holds at least ``MIN_PART_VERTICES`` vertices, a group when it
    joins two components or more (``component_groups``: boxes that overlap, and boxes within
    ``GROUP_GAP``); the largest ``MAX_PART_CANDIDATES`` are kept. A single sizeable
    component is not a part (it is the ``"largest"`` candidate already).

    Args:
        vertices: ``(n, 3)`` positions (the names give the parts' centres in them).
        faces: ``(g, 3) int64`` distinct faces.
        labels: ``(n,)`` ``component_labels`` of the vertices.

    Returns:
        ``[(name, face mask (g,) bool), ...]``.
    """
    face_comp = labels[faces[:, 0]]
    ranks = np.flatnonzero(np.bincount(face_comp))  # by size: the largest first
    comps = ranks[:GROUP_MAX_COMPONENTS]
    slot = np.full(labels.shape[0], -1)
    slot[comps] = np.arange(comps.size)
    vslot = slot[labels]
    used = np.zeros(labels.shape[0], bool)
    used[faces.reshape(-1)] = True
    keep = used & (vslot >= 0)
    v = np.asarray(vertices, np.float64)
    lo = np.full((3, comps.size), np.inf)
    hi = np.full((3, comps.size), -np.inf)
    at = vslot[keep]
    for axis in range(3):  # 1-D ufunc.at: 3x faster than the (n, 3) rows at once
        np.minimum.at(lo[axis], at, v[keep, axis])
        np.maximum.at(hi[axis], at, v[keep, axis])
    lo, hi = lo.T, hi.T
    sizes = np.bincount(vslot[keep], minlength=comps.size)
    sizeable = np.nonzero(sizes >= MIN_PART_VERTICES)[0]
    # one sizeable component alone is the "largest" candidate already
    parts = [(int(sizes[c]), [int(c)]) for c in sizeable] if sizeable.size > 1 else []
    for gap_factor in (0.0, GROUP_GAP):
        group = component_groups(lo, hi, gap_factor)
        for g in np.unique(group):
            members = np.nonzero(group == g)[0].tolist()
            count = int(sizes[members].sum())
            if len(members) >= 2 and count >= MIN_PART_VERTICES and (count, members) not in parts:
                parts.append((count, members))
    parts = sorted(parts, key=lambda part: -part[0])[:MAX_PART_CANDIDATES]
    out = []
    for count, members in parts:
        where = 0.5 * (lo[members].min(axis=0) + hi[members].max(axis=0))
        place = f"{count:,} vertices about ({', '.join(f'{x:.4g}' for x in where)})"
        ids = [int(ranks[m]) + 1 for m in members]
        if len(ids) == 1:
            name = f"component {ids[0]} of {ranks.size}: {place}"
        else:
            listed = ", ".join(map(str, ids[:6])) + (", ..." if len(ids) > 6 else "")
            name = f"group of {len(ids)} components ({listed}): {place}"
        out.append((name, np.isin(face_comp, ranks[members])))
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


@partial(jax.jit, static_argnames=("moments", "layout"))
def candidate_arrays(
    vertices: jax.Array,
    faces: jax.Array,
    op: Neighbourhood,
    face_weights: jax.Array,
    moments: str,
    layout: str = "angle",
):
    """``analysis.analyse_arrays`` with the frame of the weighted faces only.

    Args:
        vertices: ``(n, 3) float32`` normalised positions (padded or not).
        faces: ``(g, 3) int32``.
        op: the candidate's operator H.
        face_weights: ``(g,)`` 0/1 weights; vertices of no weighted face are not counted
            (padding faces have weight 0, so padding vertices are never counted).
        moments: ``"surface"`` or ``"vertex"`` (static).
        layout: the interval layout (static; ``layout.py``): the area quantile counts the
            weighted faces only.

    Returns:
        ``(frame, r, theta, d, valid)`` as ``analyse_arrays``.
    """
    n = vertices.shape[0]
    counted = (
        jax.ops.segment_sum(jnp.repeat(face_weights, 3), faces.reshape(-1), num_segments=n) > 0
    )
    frame = principal_frame(
        vertices,
        faces,
        moments=moments,
        face_weights=face_weights,
        vertex_weights=counted.astype(jnp.float32),
    )
    r, theta = spherical(vertices, frame)
    theta = interval_coordinate(theta, vertices, faces, layout, face_weights)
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


def robust_analyses(
    mesh: Mesh, params: Params | None = None, *, conn: Connectivity | None = None, candidates=None
) -> CandidateAnalyses:
    """Analyse a mesh in its plain frame and in each robust candidate frame.

    The host build (normalisation, operator H) is done once, and every analysis runs at the
    padded shapes of ``analyse(pad=True)``: the plain entry is exactly its result, and the
    candidates (their face weights padded with zeros, a trimmed candidate's operator padded
    to the full operator's edge bucket) share one compiled ``candidate_arrays`` per bucket.

    ``conn`` (``connectivity``, of a mesh the caller validated) and ``candidates``
    (``robust_candidates(mesh.vertices, conn.faces)``) are built here if omitted (a caller
    that tests the mesh in another way too, ``carriers.combined``, passes its own).
    """
    params = params or Params()
    if conn is None:
        validate_mesh(mesh)
        conn = connectivity(mesh, params)
    v32, norm = normalise(mesh.vertices)
    op = neighbourhood_operator(mesh, params, conn)
    faces = np.asarray(conn.faces)
    vertices, faces_pad, op_pad = padded_inputs(v32, faces, op)
    plain = Analysis(
        *analyse_arrays(vertices, faces_pad, op_pad, params.moments, params.layout), norm
    )
    cands = robust_candidates(mesh.vertices, faces) if candidates is None else candidates
    analyses = [plain]
    edges = int(op.senders.shape[0])
    trimmed_ops: dict[bytes, Neighbourhood] = {}
    for cand in cands[1:]:
        sub = submesh_analysis(mesh, faces, cand, params, norm, op)  # whole components
        if sub is not None:
            analyses.append(sub)
            continue
        cand_op = op_pad
        if "trimmed" in cand.name:
            # A large triangle joining distant vertices also gives them far neighbours in H:
            # the trimmed candidates rebuild H without the triangles they leave out.
            kept = cand.face_weights > 0
            tag = np.packbits(kept).tobytes()
            if tag not in trimmed_ops:
                sub = build_neighbourhood(
                    Mesh(v32.astype(np.float64), faces[kept]), params.operator, params.radius
                )
                trimmed_ops[tag] = padded_inputs(v32, faces, sub, min_edges=edges)[2]
            cand_op = trimmed_ops[tag]
        weights = np.zeros(faces_pad.shape[0], np.float32)
        weights[: faces.shape[0]] = cand.face_weights
        arrays = candidate_arrays(
            vertices, faces_pad, cand_op, jax.device_put(weights), params.moments, params.layout
        )
        analyses.append(Analysis(*arrays, norm))
    names = tuple(c.name for c in cands)
    return CandidateAnalyses(
        names, tuple(analyses), bonferroni_weights(len(cands)), vertices, faces_pad
    )
