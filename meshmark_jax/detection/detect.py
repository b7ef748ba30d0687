"""Detection (sec. 3.3): ``detect`` and ``detect_many``, a calibrated decision on D_w.

The score (D_w of eqs 14-15, its conditional null, z and the p-value bound) is ``score``'s;
this module analyses the suspect mesh, picks the one-key or the many-key path (``batched``)
and turns the arrays into ``Detection`` records. The decision is p_value <= alpha.

These are the interval carrier's detectors. Since 0.4.0 the package's ``mm.detect`` and
``mm.detect_many`` are ``carriers.default``'s, which run these and the surface carrier's and
combine them (``carriers="intervals"`` there is this module alone).
"""

from __future__ import annotations

import warnings
from functools import partial
from typing import NamedTuple

import jax
import numpy as np

from ..core.analysis import Analysis, analyse
from ..core.errors import MeshmarkError
from ..core.frame import eigen_gap
from ..core.keys import Key, LabelledIntervals, labelled_intervals, stack_intervals
from ..core.mesh import Mesh
from ..core.padding import padded_size
from ..core.params import Params
from ..core.score import (
    DetectionArrays,
    decide,
    detection_arrays,
    p_value_from_z,
    score_one,
    z_threshold,
)
from ..core.statistics import Thresholds
from .affine import to_similarity
from .batched import DEFAULT_CHUNK, detect_sorted, sorted_mesh

__all__ = [
    "MIN_EIGEN_GAP",
    "SORTED_MIN_KEYS",
    "Detection",
    "DetectionBatch",
    "IllConditionedAxisWarning",
    "detect",
    "detect_many",
    "p_value_from_z",
    "z_threshold",
]

#: Below this relative eigenvalue gap (l1 - l2)/l1 the principal axis is ill-conditioned.
MIN_EIGEN_GAP = 0.02


class IllConditionedAxisWarning(UserWarning):
    """The principal axis is nearly undefined; detection after rotation may fail."""


class Detection(NamedTuple):
    """Result of ``detect``.

    Attributes:
        ratio: D_w (eq 15).
        z: (null_mean - ratio) / null_sd; large when the mark is present.
        p_value: bound on the false-alarm probability (Hoeffding / Pinelis; 1 if z <= 0).
        watermarked: ``p_value <= alpha``.
        n_intervals: usable labelled intervals (N(M) in eq 15).
        null_mean, null_sd: mean and standard deviation of D_w under the null.
        alpha: the decision level used.
        eigen_gap: (l1 - l2) / l1 of the frame's covariance; small means the axis is
            ill-conditioned (a warning is issued below ``MIN_EIGEN_GAP``).
        frame: the frame the statistics come from: ``"plain"`` (the canonical frame) or a
            candidate of the frame search (``search.py``); in a scene, the part that carries
            the mark (``"component 2 of 5: 2,930 vertices about (x, y, z)"``).
        frames_tested: hypotheses behind ``p_value`` (1: the plain test alone); with more,
            ``p_value`` is the search's corrected bound and ``z`` the z whose one-test bound
            equals it.
        axis_turn_deg, center_shift: how far ``frame`` lies from the plain frame (degrees;
            fraction of the largest extent).
        carrier: the carrier that gave ``p_value``: ``"intervals"`` (this module's), or
            ``"surface"`` where the default detector (``carriers.default.detect``) tests both.
        carriers_tested: carriers behind ``p_value`` (2 for the default detector: then
            ``p_value`` is their weighted Bonferroni bound and ``z`` the z whose one-test
            bound equals it, as for a frame search).
        surface_z: the surface carrier's own z (None where it was not tested).
    """

    ratio: float
    z: float
    p_value: float
    watermarked: bool
    n_intervals: int
    null_mean: float
    null_sd: float
    alpha: float
    eigen_gap: float
    frame: str = "plain"
    frames_tested: int = 1
    axis_turn_deg: float = 0.0
    center_shift: float = 0.0
    carrier: str = "intervals"
    carriers_tested: int = 1
    surface_z: float | None = None

    def to_dict(self) -> dict:
        out = self._asdict()
        out["watermarked"] = bool(out["watermarked"])
        return out


#: ``detection_arrays`` compiled once (``score.score_one``: the frame search shares it).
detect_one_arrays = score_one


@partial(jax.jit, static_argnames=("thresholds", "chunk"))
def _detect_batch(samples, intervals: LabelledIntervals, thresholds: Thresholds, chunk: int):
    one = partial(detection_arrays, samples, thresholds=thresholds)
    return jax.lax.map(one, intervals, batch_size=chunk)


def finish_detection(arr: DetectionArrays, params: Params, gap: float) -> Detection:
    """The ``Detection`` of one key's jit-side result: ``finish_batch`` of K = 1."""
    batch = finish_batch(DetectionArrays(*(np.asarray(a)[None] for a in arr)), params)
    return Detection(
        ratio=float(batch.ratio[0]),
        z=float(batch.z[0]),
        p_value=float(batch.p_value[0]),
        watermarked=bool(batch.watermarked[0]),
        n_intervals=int(batch.n_intervals[0]),
        null_mean=float(batch.null_mean[0]),
        null_sd=float(batch.null_sd[0]),
        alpha=params.alpha,
        eigen_gap=gap,
    )


def check_axis(analysis: Analysis) -> float:
    """Eigen gap of the analysis's frame; warns (``IllConditionedAxisWarning``) when small."""
    gap = eigen_gap(analysis.frame)
    if gap < MIN_EIGEN_GAP:
        warnings.warn(
            f"principal axis is ill-conditioned (eigenvalue gap {gap:.3g} < {MIN_EIGEN_GAP}); "
            "detection after a rotation of this mesh is unreliable",
            IllConditionedAxisWarning,
            stacklevel=3,
        )
    return gap


def detect(
    mesh: Mesh | Analysis,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    search: str | bool = "robust",
) -> Detection:
    """Detect one key's watermark in a suspect mesh (blind: no original needed).

    Args:
        mesh: the suspect mesh (or its ``Analysis`` under the same ``params``).
        key: the owner's key (or a secret for ``Key.from_secret``).
        params: must match the embedding's ``t_deg``, ``eps_deg``, ``b``, ``moments``,
            ``operator`` and ``frame``; ``Params()`` if omitted. An ``Analysis`` is taken
            as it is (for ``frame="affine"``, analyse the whitened mesh).
        search: which frames to test (``search.py``; the p-value stays exact):
            ``"robust"`` (default) the plain frame and the few candidates that leave added
            geometry out; ``"crop"`` (or ``True``) those and a search for the frame of a
            cropped mesh (seconds); ``"off"`` (or ``False``) the plain frame alone. An
            ``Analysis`` has only its own frame.
    """
    params = params or Params()
    if not isinstance(mesh, Analysis):  # frame="affine": the whitened mesh, from here on
        mesh, params = to_similarity(mesh, params)
    if not isinstance(mesh, Analysis) and search not in (False, "off"):
        from .search import search_frames

        found = search_frames(mesh, stack_intervals([key], params), params, search)
        return searched_detection(found, params)
    an = mesh if isinstance(mesh, Analysis) else analyse(mesh, params, pad=True)
    gap = check_axis(an)
    iv = labelled_intervals(Key.from_secret(key), params)
    arr = detect_one_arrays(an.samples, iv, Thresholds.of(params))
    return finish_detection(arr, params, gap)


def searched_detection(found, params: Params) -> Detection:
    """One key's ``Detection`` from its ``search.search_frames`` result: the winning frame's
    numbers with the search's p-value, z and frame (``detect``'s searched branch; the pair's
    detector, ``carriers.combined.detect_either``, runs the search itself)."""
    det = finish_detection(
        DetectionArrays(*(a[0] for a in found.arrays)), params, check_axis(found.plain)
    )
    if found.frames_tested == 1:
        return det
    p = float(found.p_value[0])
    return det._replace(
        z=float(found.z[0]),
        p_value=p,
        frame=str(found.frame[0]),
        watermarked=decide(p, det.n_intervals, params.alpha),
        frames_tested=found.frames_tested,
        axis_turn_deg=float(found.turn_deg[0]),
        center_shift=float(found.shift[0]),
    )


#: ``detect_many(method="auto")`` uses the sorted detector from this many keys up.
SORTED_MIN_KEYS = 32


class DetectionBatch(NamedTuple):
    """Result of ``detect_many``: one entry per key, NumPy arrays ``(K,)``; ``carrier``,
    ``carriers_tested`` and ``surface_z`` as in ``Detection`` (per key)."""

    ratio: np.ndarray
    z: np.ndarray
    p_value: np.ndarray
    watermarked: np.ndarray
    n_intervals: np.ndarray
    null_mean: np.ndarray
    null_sd: np.ndarray
    frame: np.ndarray | None = None  # (K,) str, with a frame search (see ``Detection``)
    frames_tested: int = 1
    carrier: np.ndarray | None = None  # (K,) str, from the default detector
    carriers_tested: int = 1
    surface_z: np.ndarray | None = None


def detect_many(
    mesh: Mesh | Analysis,
    keys,
    params: Params | None = None,
    *,
    chunk: int | None = None,
    method: str = "auto",
    search: str | bool = "robust",
    pad: bool = True,
    analyses=None,
) -> DetectionBatch:
    """``detect`` for many keys at once.

    ``method="sorted"`` (default) builds per-mesh structures once (theta sorted, prefix
    sums, a wavelet matrix of d_r; see ``batched``) and costs O(M log n) per key, ``chunk``
    keys (default 128) per compiled step. ``method="vmap"`` is the plain ``vmap`` of the
    one-key detector, ``chunk`` keys (default 128) at a time with ``lax.map``, scratch
    memory about ``chunk * n`` values. Both give ``detect``'s numbers for every key.
    ``method="auto"`` (default) takes "sorted" from ``SORTED_MIN_KEYS`` keys up, where the
    once-per-mesh build pays off, and "vmap" below.

    Args:
        mesh: suspect mesh or its ``Analysis``.
        keys: iterable of ``Key``/secrets, or a stacked ``LabelledIntervals`` ``(K, M)``.
        params: as for ``detect``.
        chunk: keys per vectorised step.
        method: ``"auto"``, ``"sorted"`` or ``"vmap"``.
        search: as for ``detect``; every key is tested in every candidate frame.
        pad: analyse a ``Mesh`` padded to bucketed sizes (``analyse(pad=True)``, default),
            so meshes of similar size share one compilation; the frame search always pads.
        analyses: with a frame search, ``candidates.robust_analyses(mesh, params)`` computed
            by the caller (``carriers.combined.shared_inputs``: the default detector shares
            it with the surface carrier); computed here if omitted.
    """
    params = params or Params()
    iv = keys if isinstance(keys, LabelledIntervals) else stack_intervals(keys, params)
    if not isinstance(mesh, Analysis):  # frame="affine": the whitened mesh, from here on
        mesh, params = to_similarity(mesh, params)
    if not isinstance(mesh, Analysis) and search not in (False, "off"):
        return _many_searched(
            mesh, iv, params, search, chunk=chunk, method=method, analyses=analyses
        )
    an = mesh if isinstance(mesh, Analysis) else analyse(mesh, params, pad=pad)
    check_axis(an)
    return finish_batch(many_arrays(an, iv, params, chunk=chunk, method=method), params)


def _many_searched(mesh, iv, params, search, *, chunk=None, method="auto", analyses=None):
    from .search import search_frames

    def score(an, intervals):
        return many_arrays(an, intervals, params, chunk=chunk, method=method)

    found = search_frames(mesh, iv, params, search, score, analyses)
    check_axis(found.plain)
    base = finish_batch(found.arrays, params)
    if found.frames_tested == 1:
        return base
    return base._replace(
        z=found.z,
        p_value=found.p_value,
        frame=found.frame,
        watermarked=decide(found.p_value, base.n_intervals, params.alpha),
        frames_tested=found.frames_tested,
    )


def many_arrays(
    an: Analysis, iv: LabelledIntervals, params: Params, *, chunk=None, method="auto"
) -> DetectionArrays:
    """``DetectionArrays`` ``(K,)`` (NumPy) of stacked intervals in one analysis's frame."""
    if method == "auto":
        method = "sorted" if iv.starts.shape[0] >= SORTED_MIN_KEYS else "vmap"
    if method == "sorted":
        return detect_sorted(
            sorted_mesh(an.theta, an.d, an.valid),
            iv,
            Thresholds.of(params),
            chunk=chunk or DEFAULT_CHUNK,
            params=params,
        )
    if method != "vmap":
        raise MeshmarkError(f"unknown detect_many method {method!r} (auto, sorted, vmap)")
    k = iv.starts.shape[0]
    chunk = min(chunk or 128, padded_size(k))  # key counts of one bucket share a compilation
    pad = -(-padded_size(k) // chunk) * chunk - k
    if pad:
        iv = LabelledIntervals(*(np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in iv))
    out = _detect_batch(an.samples, iv, Thresholds.of(params), chunk)
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out)


def finish_batch(out: DetectionArrays, params: Params) -> DetectionBatch:
    """The ``DetectionBatch`` of many keys' results (p-value bounds and decisions)."""
    p = p_value_from_z(out.z)
    return DetectionBatch(
        ratio=out.ratio.astype(np.float64),
        z=out.z.astype(np.float64),
        p_value=p,
        watermarked=decide(p, out.n_intervals, params.alpha),
        n_intervals=out.n_intervals,
        null_mean=out.null_mean.astype(np.float64),
        null_sd=out.null_sd.astype(np.float64),
    )
