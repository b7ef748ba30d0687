"""Crop search: the frame of a cropped mesh, chosen on half of a key, tested on the other.

Cropping moves the centroid and turns the principal axis of what is left; the mark, which
lives in the canonical frame (sec. 2, intervals of 0.7 degrees of the polar angle), is then
hidden although the kept vertices still carry it. ``crop_search`` looks for the original
frame around the suspect's own: a grid of tilts and centre offsets about each of its six
signed principal directions, then a pattern search, every candidate scored on the even
intervals of the key (``split_intervals``); the odd intervals, never looked at, test the
frame found, so their p-value stays exact.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.analysis import Analysis
from ..core.frame import surface_moments
from ..core.keys import LabelledIntervals
from ..core.params import Params
from ..core.score import DetectionArrays, detection_arrays, score_one
from ..core.statistics import Samples, Thresholds

__all__ = [
    "CROP_BATCH",
    "CROP_SHIFT",
    "CROP_SHIFT_STEP",
    "CROP_TILT_DEG",
    "CROP_TILT_STEP_DEG",
    "REFINE_ROUNDS",
    "REFINE_SHIFT",
    "REFINE_TILT_DEG",
    "crop_grid",
    "crop_search",
    "CropSearch",
    "frame_scores",
    "polar_angles",
    "principal_directions",
    "split_intervals",
    "SplitIntervals",
]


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
    even = np.arange(labels.shape[-1]) % 2 == 0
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
    scores = np.asarray(
        frame_scores(
            vertices,
            an.d,
            an.valid,
            jnp.asarray(axes),
            jnp.asarray(centers),
            halves.choose,
            thresholds,
        )
    )
    count = axes.shape[0]
    best = int(np.argmax(scores))
    axis, center, score = (
        axes[best].astype(np.float64),
        centers[best].astype(np.float64),
        scores[best],
    )  # noqa: E501
    tilt, shift = np.radians(REFINE_TILT_DEG), REFINE_SHIFT
    for _ in range(REFINE_ROUNDS):
        u, v = _orthonormal(axis)
        moves_a = [axis + tilt * u, axis - tilt * u, axis + tilt * v, axis - tilt * v]
        moves_a = [m / np.linalg.norm(m) for m in moves_a] + [axis] * 6
        moves_c = [center] * 4 + [
            center + sign * shift * e for e in (axis, u, v) for sign in (1.0, -1.0)
        ]
        cand_a = np.asarray(moves_a, np.float32)
        cand_c = np.asarray(moves_c, np.float32)
        got = np.asarray(
            frame_scores(
                vertices,
                an.d,
                an.valid,
                jnp.asarray(cand_a),
                jnp.asarray(cand_c),
                halves.choose,
                thresholds,
                batch=10,
            )
        )
        count += cand_a.shape[0]
        k = int(np.argmax(got))
        if got[k] > score:
            axis, center, score = cand_a[k].astype(np.float64), cand_c[k].astype(np.float64), got[k]
        else:
            tilt, shift = tilt / 2, shift / 2
    theta = polar_angles(vertices, jnp.asarray(axis, jnp.float32), jnp.asarray(center, jnp.float32))
    test = score_one(Samples(theta, an.d, an.valid), halves.test, thresholds)
    return CropSearch(axis, center, float(score), test, count)
