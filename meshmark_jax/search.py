"""Frame search: candidate canonical frames for a suspect whose own frame was moved.

The mark lives in the canonical frame (sec. 2): intervals of 0.7 degrees of the polar angle
about the principal axis. Anything that moves the centroid or turns the axis by a fraction of
that hides the mark although every marked vertex is still there. Two such attacks cost the
adversary nothing:

- **Added geometry.** One large triangle beside the model, a few dozen random ones, or a
  second mesh drag the area-weighted moments (the added area counts in full). The candidates
  of ``robust_candidates`` leave it out: the largest connected component, the components
  holding at least ``MAIN_COMPONENT_FRACTION`` of the vertices, and the surface with every
  triangle far larger than the mesh's typical ones left out (area above
  ``AREA_TRIM_FACTOR`` times the ``AREA_TRIM_QUANTILE`` quantile).
- **Cropping** (``crop_search``): see there.

**Exact calibration.** A candidate frame that depends on the suspect mesh alone (not on the
key) keeps the detector's guarantee: given the mesh and the interval positions, the labels
are fair coins, so each candidate's p-value bounds its false-alarm probability. Testing
several candidates is a multiple test; the weighted Bonferroni bound

.. math::

    p = \\min\\Big(1, \\min_k p_k / w_k\\Big), \\qquad \\sum_k w_k = 1

is exact for any dependence between the candidates. The plain frame gets ``w = 1/2`` and the
others share the other half, so an unattacked mesh pays at most a factor 2 in p (a z about
0.05 lower at z = 13). Candidates that coincide with the plain one (same triangles, same
weights: decided from the mesh alone) are dropped before the weights are set, so a mesh with
one component and no outsized triangle keeps its plain p exactly.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .analysis import Analysis, analyse, analyse_arrays, connectivity, neighbourhood_operator
from .errors import MeshmarkError
from .frame import normalise, principal_frame, spherical, surface_moments
from .keys import LabelledIntervals
from .mesh import Mesh, validate_mesh
from .operator import Neighbourhood, build_neighbourhood, residual
from .params import Params
from .score import PINELIS_C, DetectionArrays, detection_arrays, p_value_from_z
from .statistics import Samples, Thresholds

__all__ = [
    "CROP_BATCH",
    "CROP_SHIFT",
    "CROP_SHIFT_STEP",
    "CROP_TILT_DEG",
    "CROP_TILT_STEP_DEG",
    "EDGE_TRIM_FACTOR",
    "EDGE_TRIM_QUANTILE",
    "LOCAL_TRIM_FACTOR",
    "MAIN_COMPONENT_FRACTION",
    "PLAIN_WEIGHT",
    "REFINE_ROUNDS",
    "REFINE_SHIFT",
    "REFINE_TILT_DEG",
    "SEARCH_MODES",
    "SEARCH_WEIGHT",
    "bonferroni_weights",
    "candidate_arrays",
    "CandidateAnalyses",
    "combine_p",
    "component_labels",
    "crop_grid",
    "crop_search",
    "CropSearch",
    "frame_change",
    "frame_scores",
    "FrameCandidate",
    "FrameSearch",
    "polar_angles",
    "principal_directions",
    "robust_analyses",
    "robust_candidates",
    "search_frames",
    "search_frames_many",
    "search_mode",
    "split_intervals",
    "SplitIntervals",
    "z_equivalent",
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

    Vertices in no face form their own components.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    graph = coo_matrix((np.ones(rows.shape[0], np.int8), (rows, cols)),
                       shape=(n_vertices, n_vertices))  # fmt: skip
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(sizes.shape[0])
    return rank[labels]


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
        vertices: ``(n, 3) float32`` normalised positions.
        faces: ``(g, 3) int32``.
        op: the mesh's operator H.
        face_weights: ``(g,)`` 0/1 weights; vertices of no weighted face are not counted.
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
        analyses: ``(k,)`` ``Analysis`` of each candidate (``[0]`` is ``analyse(mesh)``'s).
        weights: ``(k,)`` weights summing to 1 (``bonferroni_weights``).
    """

    names: tuple[str, ...]
    analyses: tuple[Analysis, ...]
    weights: np.ndarray
    vertices: jax.Array | None = None
    faces: jax.Array | None = None


def robust_analyses(
    mesh: Mesh, params: Params | None = None, *, pad: bool = False
) -> CandidateAnalyses:
    """Analyse a mesh in its plain frame and in each robust candidate frame.

    The host build (normalisation, operator H) is done once; the plain entry is exactly
    ``analysis.analyse(mesh, params, pad=pad)`` (the other candidates are never padded).
    """
    params = params or Params()
    validate_mesh(mesh)
    conn = connectivity(mesh, params)
    v32, norm = normalise(mesh.vertices)
    op = neighbourhood_operator(mesh, params, conn)
    vertices = jnp.asarray(v32)
    if pad:
        plain = analyse(mesh, params, conn._replace(op=op), pad=True)
    else:
        plain = Analysis(*analyse_arrays(vertices, conn.faces, op, params.moments), norm)
    faces = np.asarray(conn.faces)
    cands = robust_candidates(v32, faces)
    analyses = [plain]
    trimmed_ops: dict[bytes, Neighbourhood] = {}
    for cand in cands[1:]:
        cand_op = op
        if "trimmed" in cand.name:
            # A large triangle joining distant vertices also gives them far neighbours in H:
            # the trimmed candidates rebuild H without the triangles they leave out.
            kept = cand.face_weights > 0
            tag = np.packbits(kept).tobytes()
            if tag not in trimmed_ops:
                trimmed_ops[tag] = build_neighbourhood(
                    Mesh(v32.astype(np.float64), faces[kept]), params.operator, params.radius)
            cand_op = trimmed_ops[tag]
        arrays = candidate_arrays(vertices, conn.faces, cand_op, jnp.asarray(cand.face_weights),
                                  params.moments)  # fmt: skip
        analyses.append(Analysis(*arrays, norm))
    names = tuple(c.name for c in cands)
    return CandidateAnalyses(names, tuple(analyses), bonferroni_weights(len(cands)), vertices,
                             conn.faces)  # fmt: skip


def frame_change(plain, other) -> tuple[float, float]:
    """Axis turn (degrees, 0-180) and centre shift (fraction of the largest extent).

    Args:
        plain, other: ``(axis (3,), center (3,))`` in normalised coordinates.
    """
    a0, a1 = np.asarray(plain[0], np.float64), np.asarray(other[0], np.float64)
    turn = float(np.degrees(np.arccos(np.clip(a0 @ a1 / np.linalg.norm(a1), -1.0, 1.0))))
    shift = float(np.linalg.norm(np.asarray(other[1], np.float64) - np.asarray(plain[1])))
    return turn, shift


SEARCH_MODES = ("off", "robust", "crop")


def search_mode(search: str | bool) -> str:
    """Normalise ``detect``'s ``search`` argument: True -> "crop", False -> "off"."""
    if search is True:
        return "crop"
    if search is False or search is None:
        return "off"
    if search not in SEARCH_MODES:
        raise MeshmarkError(f"search must be one of {SEARCH_MODES} or a bool, got {search!r}")
    return search


def z_equivalent(p: np.ndarray) -> np.ndarray:
    """The z whose one-test bound (``detect.p_value_from_z``) equals ``p`` (elementwise).

    ``p = 1`` maps to 0.
    """
    from scipy.special import ndtri

    p = np.clip(np.asarray(p, np.float64), 1e-300, 1.0)
    hoeffding = np.sqrt(2.0 * np.log(1.0 / p))
    pinelis = np.where(p < PINELIS_C / 2, -ndtri(np.minimum(p / PINELIS_C, 0.5)), 0.0)
    return np.where(p < 1.0, np.minimum(hoeffding, np.where(pinelis > 0, pinelis, np.inf)),
                    0.0)  # fmt: skip


class FrameSearch(NamedTuple):
    """Outcome of testing a key (or ``K`` keys) in every candidate frame.

    Attributes:
        arrays: ``DetectionArrays`` of the winning candidate (scalars, or ``(K,)``).
        p_value: the combined bound (weighted Bonferroni over the candidates).
        z: the z whose one-test bound equals ``p_value`` (``z_equivalent``); where
            ``p_value`` is 1, the winner's z capped at 0.
        frame: the winning candidate's name (``str``, or ``(K,)`` object array).
        frames_tested: candidates behind ``p_value``.
        turn_deg, shift: the winner's axis turn and centre shift from the plain frame
            (one key only; 0 for many keys).
        plain: the plain ``Analysis``.
    """

    arrays: DetectionArrays
    p_value: np.ndarray
    z: np.ndarray
    frame: object
    frames_tested: int
    turn_deg: float
    shift: float
    plain: Analysis


#: ``score.detection_arrays`` compiled for the crop search's test half.
_score_one = jax.jit(detection_arrays, static_argnames=("thresholds",))


def search_frames(
    mesh: Mesh, iv: LabelledIntervals, params: Params, search: str | bool = "robust"
) -> FrameSearch:
    """Test one key's ``(M,)`` intervals in every candidate frame of ``search``.

    The hook of ``detect(..., search=...)``: the robust candidates (``robust_analyses``),
    and with ``"crop"`` the crop search's test half too, combined by ``combine_p``.
    """
    mode = search_mode(search)
    cands = robust_analyses(mesh, params)
    thresholds = Thresholds.of(params)
    arrays = [_score_one(an.samples, iv, thresholds) for an in cands.analyses]
    names, weights = list(cands.names), cands.weights
    frames = [(np.asarray(an.frame.axis), np.asarray(an.frame.center)) for an in cands.analyses]
    if mode == "crop":
        found = crop_search(cands.vertices, cands.faces, cands.analyses[0], iv, params)
        arrays.append(found.test)
        names.append("crop-search")
        frames.append((found.axis, found.center))
        weights = bonferroni_weights(len(cands.names), searched=True)
    z = np.array([float(a.z) for a in arrays])
    p, best = combine_p(p_value_from_z(z), weights)
    best, p = int(best), float(p)
    turn, shift = frame_change(frames[0], frames[best])
    z_out = float(z_equivalent(p)) if p < 1.0 else min(float(z[best]), 0.0)
    return FrameSearch(arrays[best], np.float64(p), np.float64(z_out), names[best],
                       len(arrays), turn, shift, cands.analyses[0])  # fmt: skip


def search_frames_many(
    mesh: Mesh,
    iv: LabelledIntervals,
    params: Params,
    search: str | bool,
    score_many,
    pad: bool = False,
) -> FrameSearch:
    """``search_frames`` for ``(K, M)`` stacked intervals (the hook of ``detect_many``).

    Args:
        mesh, iv, params, search: as for ``search_frames``.
        score_many: ``(Analysis, LabelledIntervals) -> DetectionArrays`` of ``(K,)`` NumPy
            arrays (the many-key detector, ``detect.many_arrays``).
        pad: pad the plain analysis to bucketed sizes (``analyse(pad=True)``, as ``scan``
            does); ignored with ``"crop"``, whose grid needs the unpadded vertices.
    """
    mode = search_mode(search)
    cands = robust_analyses(mesh, params, pad=pad and mode != "crop")
    outs = [score_many(an, iv) for an in cands.analyses]
    weights, names = cands.weights, list(cands.names)
    if mode == "crop":
        # one search per key (the grid of each key is one vectorised pass)
        tests = [crop_search(cands.vertices, cands.faces, cands.analyses[0],
                             LabelledIntervals(*(np.asarray(a)[k] for a in iv)), params).test
                 for k in range(np.asarray(iv.labels).shape[0])]  # fmt: skip
        outs.append(DetectionArrays(*(np.stack([np.asarray(getattr(t, f)) for t in tests])
                                      for f in DetectionArrays._fields)))  # fmt: skip
        weights = bonferroni_weights(len(cands.names), searched=True)
        names.append("crop-search")
    z = np.stack([np.asarray(o.z, np.float64) for o in outs])
    p, best = combine_p(p_value_from_z(z), weights)
    pick = [np.take_along_axis(np.stack([np.asarray(getattr(o, f)) for o in outs]),
                               best[None], 0)[0] for f in DetectionArrays._fields]  # fmt: skip
    chosen = DetectionArrays(*pick)
    z_best = np.take_along_axis(z, best[None], 0)[0]
    z_out = np.where(p < 1.0, z_equivalent(p), np.minimum(z_best, 0.0))
    return FrameSearch(chosen, p, z_out, np.asarray(names, dtype=object)[best], len(outs),
                       0.0, 0.0, cands.analyses[0])  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Crop search: the frame of a cropped mesh, chosen on half of the key, tested on the other half

#: Tilt cone around each of the suspect's six principal directions (degrees): radius, step.
#: Measured on fish cropped by 10 % (benchmarks/RESULTS-search.md): z in the original frame
#: falls from 12.5 to 9.5 at a tilt of 0.4 deg and to 4.8 at 0.6 deg, and to 7.5 / 1.8 with
#: the centre 0.003 / 0.005 of the extent off along the axis, so the steps are 0.4 deg and
#: 0.003 (worst-case error half of that).
CROP_TILT_DEG = 1.2
CROP_TILT_STEP_DEG = 0.4
#: Centre offsets along the candidate axis (fractions of the largest extent): range, step.
CROP_SHIFT = 0.015
CROP_SHIFT_STEP = 0.003
#: Pattern-search refinement: rounds, and first steps (degrees of tilt, extent of centre).
REFINE_ROUNDS = 12
REFINE_TILT_DEG = 0.2
REFINE_SHIFT = 0.0015
#: Candidates per compiled step of the grid (memory ~ batch x n floats).
CROP_BATCH = 64
#: Bonferroni weight of the crop search's test (the plain frame keeps PLAIN_WEIGHT).
SEARCH_WEIGHT = 0.25


class SplitIntervals(NamedTuple):
    """A key's labelled intervals split in two: alternate intervals, the other half's labels 0.

    Given the mesh and the positions, the labels of ``test`` are fair coins independent of
    those of ``choose`` (each label is its own draw of the key's stream, sec. 3.2), so a
    frame picked with ``choose`` alone leaves ``test``'s p-value exact.
    """

    choose: LabelledIntervals
    test: LabelledIntervals


def split_intervals(iv: LabelledIntervals) -> SplitIntervals:
    """Even-indexed labelled intervals choose, odd-indexed ones test (``(M,)`` or ``(K, M)``)."""
    labels = np.asarray(iv.labels)
    even = (np.arange(labels.shape[-1]) % 2 == 0)
    choose = iv._replace(labels=np.where(even, labels, 0).astype(labels.dtype))
    test = iv._replace(labels=np.where(even, 0, labels).astype(labels.dtype))
    return SplitIntervals(choose, test)


def _orthonormal(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def crop_grid(
    axes: np.ndarray,
    center: np.ndarray,
    tilt_deg: float = CROP_TILT_DEG,
    tilt_step_deg: float = CROP_TILT_STEP_DEG,
    shift: float = CROP_SHIFT,
    shift_step: float = CROP_SHIFT_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate (axis, centre) pairs around the suspect's principal directions (host).

    Args:
        axes: ``(3, 3)`` eigenvectors of the suspect's covariance as columns.
        center: ``(3,)`` the suspect's centroid.
        tilt_deg, tilt_step_deg: radius and step of the square grid of tilts (a disc).
        shift, shift_step: range and step of the centre offsets along each candidate axis.

    Returns:
        ``(axes (C, 3), centres (C, 3))`` float32: the six signed directions, each with its
        cone of tilts and centre offsets; the plain frame's six directions come first.
    """
    steps = np.arange(-tilt_deg, tilt_deg + 1e-9, tilt_step_deg)
    ta, tb = np.meshgrid(np.radians(steps), np.radians(steps), indexing="ij")
    disc = ta**2 + tb**2 <= np.radians(tilt_deg) ** 2 + 1e-12
    ta, tb = ta[disc], tb[disc]
    order = np.argsort(ta**2 + tb**2, kind="stable")
    ta, tb = ta[order], tb[order]
    offsets = np.arange(-shift, shift + 1e-9, shift_step) if shift > 0 else np.zeros(1)
    offsets = offsets[np.argsort(np.abs(offsets), kind="stable")]
    out_a, out_c = [], []
    for k in (2, 1, 0):
        for sign in (1.0, -1.0):
            a0 = sign * np.asarray(axes[:, k], np.float64)
            u, v = _orthonormal(a0)
            cand = a0[None] + np.tan(ta)[:, None] * u + np.tan(tb)[:, None] * v
            cand /= np.linalg.norm(cand, axis=1, keepdims=True)
            for t in offsets:
                out_a.append(cand)
                out_c.append(np.broadcast_to(center + t * a0, cand.shape))
    a = np.concatenate(out_a).astype(np.float32)
    c = np.concatenate(out_c).astype(np.float32)
    # the plain frame's six directions (no tilt, no offset) first
    first = np.zeros(a.shape[0], bool)
    first[:: ta.shape[0] * offsets.shape[0]] = True
    return np.concatenate([a[first], a[~first]]), np.concatenate([c[first], c[~first]])


def polar_angles(vertices: jax.Array, axis: jax.Array, center: jax.Array) -> jax.Array:
    """theta ``(n,)`` of ``vertices (n, 3)`` about a unit ``axis (3,)`` through ``center (3,)``."""
    x = vertices - center
    r = jnp.linalg.norm(x, axis=1)
    return jnp.arccos(jnp.clip((x @ axis) / jnp.maximum(r, 1e-30), -1.0, 1.0))


@partial(jax.jit, static_argnames=("thresholds", "batch"))
def frame_scores(
    vertices: jax.Array,
    d: jax.Array,
    valid: jax.Array,
    axes: jax.Array,
    centers: jax.Array,
    intervals: LabelledIntervals,
    thresholds: Thresholds,
    batch: int = CROP_BATCH,
) -> jax.Array:
    """z of one key (``detect.detection_arrays``) in each of C candidate frames, ``(C,)``.

    The residuals d_r are the suspect's own (computed once): a centre that moves by a small
    fraction of the radius changes r smoothly, and d_r = r - H r hardly at all; only theta
    changes from candidate to candidate.

    Args:
        vertices: ``(n, 3) float32`` normalised positions.
        d, valid: ``(n,)`` residuals and validity of the suspect's analysis.
        axes, centers: ``(C, 3)`` candidate axes (unit) and centres.
        intervals: one key's ``(M,)`` labelled intervals (typically one half of them).
        thresholds: static settings; batch: candidates per vectorised step (static).
    """

    def one(frame):
        theta = polar_angles(vertices, frame[0], frame[1])
        return detection_arrays(Samples(theta, d, valid), intervals, thresholds).z

    return jax.lax.map(one, (axes, centers), batch_size=batch)


class CropSearch(NamedTuple):
    """Result of ``crop_search`` for one key.

    Attributes:
        axis, center: ``(3,)`` the frame chosen (normalised coordinates).
        z_choose: z of the choosing half in that frame (biased upward by the search).
        test: ``DetectionArrays`` of the testing half in that frame (exact null).
        candidates: frames evaluated (grid and refinement).
    """

    axis: np.ndarray
    center: np.ndarray
    z_choose: float
    test: DetectionArrays
    candidates: int


def principal_directions(vertices: jax.Array, faces: jax.Array, moments: str) -> np.ndarray:
    """``(3, 3)`` eigenvectors (columns, ascending eigenvalues) of the frame's covariance."""
    if moments == "vertex":
        x = np.asarray(vertices, np.float64)
        cov = np.cov(x.T, bias=True)
    else:
        _, center, second = surface_moments(vertices, faces)
        c = np.asarray(center, np.float64)
        cov = np.asarray(second, np.float64) - np.outer(c, c)
    return np.linalg.eigh(cov)[1]


def crop_search(
    vertices: jax.Array,
    faces: jax.Array,
    an: Analysis,
    iv: LabelledIntervals,
    params: Params,
) -> CropSearch:
    """Search the frame of a cropped mesh with one half of a key, test it on the other.

    1. ``crop_grid`` around the suspect's six signed principal directions (eigenvector swaps
       and sign flips included), each candidate scored by ``frame_scores`` on the even
       intervals (``split_intervals``), residuals d_r computed once.
    2. A pattern search from the best candidate over the axis (two tilts) and the centre
       (three offsets), steps halved when no neighbour improves. The soft statistic
       (``soft.py``) cannot drive this refinement: its interval membership is hard, so its
       gradient with respect to theta, and hence to the frame, is zero.
    3. The odd intervals' z in the chosen frame: their labels were never looked at, so its
       p-value bound is exact whatever the search did.

    Args:
        vertices: ``(n, 3) float32`` normalised positions; faces: ``(g, 3) int32``.
        an: the suspect's plain ``Analysis`` (its d_r and validity are used).
        iv: one key's labelled intervals.
        params: settings (``b``, ``min_vertices``, ``moments``).
    """
    halves = split_intervals(iv)
    center0 = np.asarray(an.frame.center, np.float64)
    axes, centers = crop_grid(principal_directions(vertices, faces, params.moments), center0)
    thresholds = Thresholds.of(params)
    scores = np.asarray(frame_scores(vertices, an.d, an.valid, jnp.asarray(axes),
                                     jnp.asarray(centers), halves.choose, thresholds))  # fmt: skip
    count = axes.shape[0]
    best = int(np.argmax(scores))
    axis, center, score = axes[best].astype(np.float64), centers[best].astype(np.float64), scores[best]  # noqa: E501
    tilt, shift = np.radians(REFINE_TILT_DEG), REFINE_SHIFT
    for _ in range(REFINE_ROUNDS):
        u, v = _orthonormal(axis)
        moves_a = [axis + tilt * u, axis - tilt * u, axis + tilt * v, axis - tilt * v]
        moves_a = [m / np.linalg.norm(m) for m in moves_a] + [axis] * 6
        moves_c = [center] * 4 + [center + sign * shift * e for e in (axis, u, v)
                                  for sign in (1.0, -1.0)]  # fmt: skip
        cand_a = np.asarray(moves_a, np.float32)
        cand_c = np.asarray(moves_c, np.float32)
        got = np.asarray(frame_scores(vertices, an.d, an.valid, jnp.asarray(cand_a),
                                      jnp.asarray(cand_c), halves.choose, thresholds,
                                      batch=10))  # fmt: skip
        count += cand_a.shape[0]
        k = int(np.argmax(got))
        if got[k] > score:
            axis, center, score = cand_a[k].astype(np.float64), cand_c[k].astype(np.float64), got[k]
        else:
            tilt, shift = tilt / 2, shift / 2
    theta = polar_angles(vertices, jnp.asarray(axis, jnp.float32), jnp.asarray(center, jnp.float32))
    test = _score_one(Samples(theta, an.d, an.valid), halves.test, thresholds)
    return CropSearch(axis, center, float(score), test, count)
