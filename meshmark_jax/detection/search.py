"""Frame search: candidate canonical frames for a suspect whose own frame was moved.

The mark lives in the canonical frame (sec. 2): intervals of 0.7 degrees of the polar angle
about the principal axis. Anything that moves the centroid or turns the axis by a fraction of
that hides the mark although every marked vertex is still there. Two such attacks cost the
adversary nothing:

- **Added geometry.** One large triangle beside the model, a few dozen random ones, or a
  second mesh drag the area-weighted moments (the added area counts in full). The candidates
  of ``candidates.robust_candidates`` leave it out: the largest connected component, the
  components holding at least ``MAIN_COMPONENT_FRACTION`` of the vertices, and the surface
  with every triangle far longer than the mesh's typical ones left out.
- **A scene** (several models in one mesh, the marked one not the largest): each sizeable
  connected component and each group of components that belong together is a candidate
  (``candidates.part_candidates``), named so that the detection says which part is marked.
- **Cropping** (``crop.crop_search``): see there.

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

from typing import NamedTuple

import numpy as np

from ..core.analysis import Analysis
from ..core.errors import MeshmarkError
from ..core.keys import LabelledIntervals
from ..core.mesh import Mesh
from ..core.params import Params
from ..core.score import DetectionArrays, p_value_from_z, score_one, z_from_p
from ..core.statistics import Thresholds
from . import candidates as _candidates
from . import crop as _crop
from .candidates import *  # noqa: F403  (re-exported: the search's parts)
from .candidates import (
    bonferroni_weights,
    combine_p,
    robust_analyses,
)
from .crop import *  # noqa: F403
from .crop import (
    crop_search,
)

# the parts' public names, and the search's own
__all__ = [
    *_candidates.__all__,
    *_crop.__all__,
    "SEARCH_MODES",
    "FrameSearch",
    "frame_change",
    "score_each",
    "search_frames",
    "search_mode",
    "z_equivalent",
]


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


#: The z of one test whose bound equals a combined p-value (``score.z_from_p``).
z_equivalent = z_from_p


class FrameSearch(NamedTuple):
    """Outcome of testing ``K`` keys (one key: K = 1) in every candidate frame.

    Attributes:
        arrays: ``DetectionArrays`` of each key's winning candidate, ``(K,)`` NumPy fields.
        p_value: ``(K,)`` the combined bound (weighted Bonferroni over the candidates).
        z: ``(K,)`` the z whose one-test bound equals ``p_value`` (``z_equivalent``); where
            ``p_value`` is 1, the winner's z capped at 0.
        frame: ``(K,)`` object array, the winning candidate's name.
        frames_tested: candidates behind ``p_value``.
        turn_deg, shift: ``(K,)`` the winner's axis turn and centre shift from the plain frame.
        plain: the plain ``Analysis``.
    """

    arrays: DetectionArrays
    p_value: np.ndarray
    z: np.ndarray
    frame: np.ndarray
    frames_tested: int
    turn_deg: np.ndarray
    shift: np.ndarray
    plain: Analysis


def score_each(params: Params):
    """``(Analysis, (K, M) intervals) -> DetectionArrays (K,)``, one compiled key at a time
    (``score.score_one``): the scorer of a single key, or of a few."""
    thresholds = Thresholds.of(params)

    def score(an: Analysis, iv: LabelledIntervals) -> DetectionArrays:
        rows = [
            score_one(an.samples, LabelledIntervals(*(np.asarray(a)[k] for a in iv)), thresholds)
            for k in range(np.asarray(iv.labels).shape[0])
        ]
        return DetectionArrays(
            *(np.stack([np.asarray(getattr(r, f)) for r in rows]) for f in DetectionArrays._fields)
        )

    return score


def _crop_tests(cands, iv: LabelledIntervals, params: Params):
    """The crop search's test half for each key (each key's grid is one vectorised pass):
    ``DetectionArrays (K,)`` and each key's found frame ``[(axis, center)] * K``."""
    found = [
        crop_search(
            cands.vertices,
            cands.faces,
            cands.analyses[0],
            LabelledIntervals(*(np.asarray(a)[k] for a in iv)),
            params,
        )
        for k in range(np.asarray(iv.labels).shape[0])
    ]
    arrays = DetectionArrays(
        *(
            np.stack([np.asarray(getattr(f.test, name)) for f in found])
            for name in DetectionArrays._fields
        )
    )
    return arrays, [(f.axis, f.center) for f in found]


def search_frames(
    mesh: Mesh,
    iv: LabelledIntervals,
    params: Params,
    search: str | bool = "robust",
    score_many=None,
    analyses=None,
) -> FrameSearch:
    """Test ``(K, M)`` stacked intervals in every candidate frame of ``search``.

    The hook of ``detect(..., search=...)`` (K = 1) and ``detect_many`` : the robust
    candidates (``robust_analyses``), and with ``"crop"`` the crop search's test half too,
    combined by ``combine_p``.

    Args:
        mesh, params, search: the suspect, the settings, the search mode (``SEARCH_MODES``).
        iv: the keys' stacked labelled intervals, ``(K, M)`` fields.
        score_many: ``(Analysis, LabelledIntervals) -> DetectionArrays`` of ``(K,)`` NumPy
            arrays (default ``score_each``; ``detect_many`` passes its many-key detector).

    Every analysis is at the padded shapes (``robust_analyses``); ``analyses``: its result
    for ``mesh`` and ``params``, computed here if omitted (``carriers.combined`` shares it).
    """
    mode = search_mode(search)
    if mode == "crop" and params.layout != "angle":
        raise MeshmarkError("the crop search lays the intervals on the polar angle only")
    cands = robust_analyses(mesh, params) if analyses is None else analyses
    k = np.asarray(iv.labels).shape[0]
    outs = [(score_many or score_each(params))(an, iv) for an in cands.analyses]
    frames = [(np.asarray(an.frame.axis), np.asarray(an.frame.center)) for an in cands.analyses]
    changes = [[frame_change(frames[0], f)] * k for f in frames]  # (C, K, 2)
    weights, names = cands.weights, list(cands.names)
    if mode == "crop":
        tests, found = _crop_tests(cands, iv, params)
        outs.append(tests)
        changes.append([frame_change(frames[0], f) for f in found])
        weights = bonferroni_weights(len(cands.names), searched=True)
        names.append("crop-search")
    z = np.stack([np.asarray(o.z, np.float64) for o in outs])
    p, best = combine_p(p_value_from_z(z), weights)

    def winner(stacked):
        return np.take_along_axis(stacked, best.reshape((1, -1) + (1,) * (stacked.ndim - 2)), 0)[0]

    chosen = DetectionArrays(
        *(
            winner(np.stack([np.asarray(getattr(o, f)) for o in outs]))
            for f in DetectionArrays._fields
        )
    )
    z_out = np.where(p < 1.0, z_equivalent(p), np.minimum(winner(z), 0.0))
    turn_shift = winner(np.asarray(changes, np.float64))  # (K, 2)
    return FrameSearch(
        chosen,
        p,
        z_out,
        np.asarray(names, dtype=object)[best],
        len(outs),
        turn_shift[:, 0],
        turn_shift[:, 1],
        cands.analyses[0],
    )
