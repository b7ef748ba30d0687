"""Blind detection in either frame: today's marks and affine-frame marks with one test.

Experimental, reached by name only (``detection.either_frame``); ``mm.detect`` is unchanged.
If ``Params(frame="affine", layout="area")`` became the default for new marks, a suspect
without its mark record could carry either kind of mark. ``detect_either_frame`` tests the key in
both settings, each with its own frame search (``detect``), and combines the two p-value
bounds by the weighted Bonferroni rule (``candidates.combine_p``):

.. math::

    p = \\min(1, \\min(p_s / w_s, p_a / w_a)), \\qquad w_s + w_a \\le 1,

(s: the similarity frame, a: the affine frame),

exact for any dependence between the two tests (each bound holds under the null, so the
union bound holds for the pair). The weights are fixed, or depend on the suspect alone: a
mesh the affine frame refuses (a sheet, inconsistent orientation: ``MeshGeometryError``)
is tested in the similarity frame alone with weight 1, a choice made without the key, so
the bound stays exact. The cost on a mark of either kind is the weight: ``z`` of a one-test
bound of ``p / w`` instead of ``p`` (about 0.05-0.13 of z at w = 1/2, session 7), and a
second analysis (time about the sum of the two detections).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.frame import canonical_frame, eigen_gap
from ..core.mesh import Mesh
from ..core.params import Params
from ..core.score import decide, z_from_p
from .affine import whiten
from .candidates import combine_p
from .detect import Detection, DetectionBatch, detect, detect_many

__all__ = [
    "MIN_AFFINE_VERTICES",
    "MIN_WHITENED_GAP",
    "NEW",
    "OLD",
    "WEIGHTS",
    "AffineFit",
    "affine_fit",
    "detect_either_frame",
    "detect_many_either_frame",
    "either_settings",
]

#: Today's default setting (old marks) and the candidate default (new marks).
OLD = Params()
NEW = Params(frame="affine", layout="area")
#: Bonferroni weights of (similarity frame, affine frame); they sum to 1.
WEIGHTS = (0.5, 0.5)


#: Below this eigen gap of the *whitened* mesh's surface frame the affine frame's axis is
#: ill-conditioned: rule marks did not take on fandisk (gap 0.073) and foot_vhacd (0.060) and
#: lost up to 1.6 of z on igea (0.017); every mesh from spot's 0.122 up took them
#: (benchmarks/RESULTS-stretch.md, session 10).
MIN_WHITENED_GAP = 0.1
#: Below this vertex count the area layout was under the affine frame's angle layout in
#: unattacked z (cow, spot: 2.9k vertices, 0.3-0.9 below); from bob's 5.3k up it was above.
MIN_AFFINE_VERTICES = 5000


class AffineFit(NamedTuple):
    """Whether a mesh suits ``Params(frame="affine", layout="area")`` (``affine_fit``).

    Attributes:
        suited: every condition below holds.
        n_vertices: the mesh's vertex count.
        whitened_gap: ``(l1 - l2) / l1`` of the whitened mesh's surface frame (0 when the
            affine frame refuses the mesh).
        reason: why not (empty when suited).
    """

    suited: bool
    n_vertices: int
    whitened_gap: float
    reason: str = ""


def affine_fit(mesh: Mesh) -> AffineFit:
    """The size rule and the whitened eigen gap: a measure of the mesh alone.

    The whitened gap is invariant to affine maps of the mesh (the whitened mesh of ``A X``
    is a rotation of that of ``X``), so a stretched copy gets the verdict of its original.
    """
    n = mesh.n_vertices
    try:
        gap = eigen_gap(canonical_frame(whiten(mesh)[0]))
    except MeshGeometryError as e:
        return AffineFit(False, n, 0.0, f"the affine frame refuses the mesh: {e}")
    if gap < MIN_WHITENED_GAP:
        return AffineFit(
            False,
            n,
            gap,
            f"the whitened mesh's eigen gap {gap:.3f} < {MIN_WHITENED_GAP}: its axis is "
            "ill-conditioned",
        )
    if n < MIN_AFFINE_VERTICES:
        return AffineFit(
            False, n, gap, f"{n} vertices < {MIN_AFFINE_VERTICES}: the area layout is weak"
        )
    return AffineFit(True, n, gap)


def either_settings(params: Params | None = None) -> tuple[Params, Params]:
    """The two settings tested: ``params`` (default ``Params()``) in the similarity frame
    with the angle layout, and in the affine frame with the area layout."""
    base = params or Params()
    return base.replace(frame="similarity", layout="angle"), base.replace(
        frame="affine", layout="area"
    )


def detect_either_frame(
    mesh: Mesh,
    key,
    params: Params | None = None,
    *,
    search: str | bool = "robust",
    weights: tuple[float, float] = WEIGHTS,
) -> Detection:
    """``detect`` in both frames, one exact p-value (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the owner's key (or a secret for ``Key.from_secret``).
        params: the scheme's settings apart from ``frame`` and ``layout`` (``Params()``
            if omitted); ``alpha`` is the decision's level.
        search: each frame's search (as ``detect``; ``"crop"`` is refused by the area
            layout, ``search.py``).
        weights: ``(w_similarity, w_affine)``, positive, summing to at most 1.

    Returns:
        The ``Detection`` of the frame attaining the combined bound, with ``p_value`` the
        combined bound, ``z`` its one-test equivalent, ``frame`` prefixed by the setting
        (``"similarity: plain"``, ``"affine+area: plain"``) and ``frames_tested`` the
        hypotheses of both searches.
    """
    sim, aff = either_settings(params)
    w = _check_weights(weights)
    dets = [detect(mesh, key, sim, search=search)]
    try:
        dets.append(detect(mesh, key, aff, search=search))
    except MeshGeometryError:  # decided by the mesh alone: the similarity test, weight 1
        return dets[0]._replace(frame="similarity: " + dets[0].frame)
    p, best = combine_p(np.array([d.p_value for d in dets]), w)
    det, label = dets[int(best)], ("similarity", "affine+area")[int(best)]
    p = float(p)
    return det._replace(
        p_value=p,
        z=float(z_from_p(p)) if p < 1.0 else min(d.z for d in dets),
        watermarked=decide(p, det.n_intervals, sim.alpha),
        frame=f"{label}: {det.frame}",
        frames_tested=sum(d.frames_tested for d in dets),
    )


def detect_many_either_frame(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    *,
    search: str | bool = "robust",
    weights: tuple[float, float] = WEIGHTS,
) -> DetectionBatch:
    """``detect_many`` in both frames, each key's bounds combined as ``detect_either_frame``.

    Returns:
        A ``DetectionBatch`` whose entries are those of the frame attaining each key's
        combined bound (``p_value`` the combined bound, ``z`` its one-test equivalent,
        ``frame`` the setting and frame per key).
    """
    sim, aff = either_settings(params)
    w = _check_weights(weights)
    keys = list(keys)
    batches = [detect_many(mesh, keys, sim, search=search)]
    try:
        batches.append(detect_many(mesh, keys, aff, search=search))
    except MeshGeometryError:
        return batches[0]
    p, best = combine_p(np.stack([np.asarray(b.p_value) for b in batches]), w)

    def pick(field):
        return np.where(best == 0, getattr(batches[0], field), getattr(batches[1], field))

    frames = [
        np.asarray(b.frame) if b.frame is not None else np.full(len(keys), "plain") for b in batches
    ]
    label = np.where(best == 0, "similarity: ", "affine+area: ")
    n = pick("n_intervals")
    worst = np.minimum(batches[0].z, batches[1].z)
    return DetectionBatch(
        ratio=pick("ratio"),
        z=np.where(p < 1.0, z_from_p(p), worst),
        p_value=p,
        watermarked=decide(p, n, sim.alpha),
        n_intervals=n,
        null_mean=pick("null_mean"),
        null_sd=pick("null_sd"),
        frame=np.char.add(label, np.where(best == 0, frames[0], frames[1])),
        frames_tested=sum(b.frames_tested for b in batches),
    )


def _check_weights(weights) -> np.ndarray:
    w = np.asarray(weights, np.float64)
    if w.shape != (2,) or np.any(w < 0) or w.sum() > 1.0 + 1e-12 or np.any(w == 0):
        raise MeshmarkError(
            f"weights must be two positive numbers summing to at most 1, got {weights}"
        )
    return w
