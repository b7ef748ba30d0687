"""Detection (sec. 3.3): the detection ratio D_w (eqs 14-15) and a calibrated decision.

The paper compares D_w with a fixed threshold near G(-b). NOTES.md (fact 1) measured that
real meshes have null D_w of 0.14-0.28, so no fixed threshold works. We calibrate against the
suspect mesh itself, exactly, conditionally on the key's interval positions:

For an unmarked mesh (or one marked with another key) the labels w_j = +-1 are independent
fair coins given the mesh and the interval positions. With p_r,j and p_l,j the right and left
tail fractions of interval j over the M usable intervals,

    D_w = (1/M) sum_j [w_j = 1] p_r,j + [w_j = -1] p_l,j
        = mu + (1/M) sum_j w_j (p_r,j - p_l,j) / 2,          mu = (1/M) sum_j (p_r,j + p_l,j)/2

so under the null D_w - mu is a Rademacher sum with standard deviation
sd = sqrt(sum_j ((p_r,j - p_l,j)/2)^2) / M. The score is z = (mu - D_w) / sd (embedding
lowers D_w, eq 17). Two classical bounds hold for any weighted Rademacher sum and so bound
the false-alarm probability P(z >= x) whatever the mesh: Hoeffding's exp(-x^2 / 2), and
Pinelis's (1994) (2 e^3 / 9) (1 - Phi(x)), tighter in the far tail. ``p_value`` is the smaller
of the two. No Gaussian assumption is made; the only assumption is that the key's labels are
independent of the mesh, which holds unless the mesh was made with knowledge of the key. The
decision is p_value <= alpha.
"""

from __future__ import annotations

import math
import warnings
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .analysis import Analysis, analyse
from .frame import eigen_gap
from .keys import Key, LabelledIntervals, labelled_intervals, stack_intervals
from .mesh import Mesh
from .params import Params
from .statistics import IntervalStats, interval_statistics, tail_fractions

#: Below this relative eigenvalue gap (l1 - l2)/l1 the principal axis is ill-conditioned.
MIN_EIGEN_GAP = 0.02


class IllConditionedAxisWarning(UserWarning):
    """The principal axis is nearly undefined; detection after rotation may fail."""


class DetectionArrays(NamedTuple):
    """Jit-side detection result for one key (scalars) or many (``(K,)`` arrays)."""

    ratio: jax.Array
    z: jax.Array
    null_mean: jax.Array
    null_sd: jax.Array
    n_intervals: jax.Array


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

    def to_dict(self) -> dict:
        out = self._asdict()
        out["watermarked"] = bool(out["watermarked"])
        return out


def detection_arrays(
    theta: jax.Array,
    d: jax.Array,
    valid: jax.Array,
    intervals: LabelledIntervals,
    b: float,
    min_vertices: int,
) -> DetectionArrays:
    """D_w (eqs 14-15) and its conditional null for one key (pure; jit and vmap it).

    Args:
        theta, d, valid: ``(n,)`` from ``Analysis``.
        intervals: one key's ``(M,)`` labelled intervals.
        b, min_vertices: static settings.
    """
    stats = interval_statistics(theta, d, valid, intervals, b, min_vertices)
    return detection_from_stats(stats, intervals.labels)


def detection_from_stats(stats: IntervalStats, labels: jax.Array) -> DetectionArrays:
    """D_w (eqs 14-15) and its conditional null from one key's ``(M,)`` interval statistics.

    Shared by ``detection_arrays`` and the many-key detector of ``batched``.
    """
    p_r, p_l = tail_fractions(stats)
    use = stats.usable.astype(jnp.float32)
    m = jnp.sum(use)
    labels = jnp.asarray(labels)
    signal = jnp.where(labels == 1, p_r, p_l)  # eq 14
    ratio = jnp.sum(use * signal) / jnp.maximum(m, 1.0)  # eq 15
    null_mean = jnp.sum(use * 0.5 * (p_r + p_l)) / jnp.maximum(m, 1.0)
    null_sd = jnp.sqrt(jnp.sum(use * (0.5 * (p_r - p_l)) ** 2)) / jnp.maximum(m, 1.0)
    z = jnp.where(null_sd > 0, (null_mean - ratio) / jnp.where(null_sd > 0, null_sd, 1.0), 0.0)
    return DetectionArrays(ratio, z, null_mean, null_sd, m.astype(jnp.int32))


_detect_one = jax.jit(detection_arrays, static_argnames=("b", "min_vertices"))


@partial(jax.jit, static_argnames=("b", "min_vertices", "chunk"))
def _detect_batch(theta, d, valid, intervals: LabelledIntervals, b, min_vertices, chunk):
    one = partial(detection_arrays, theta, d, valid, b=b, min_vertices=min_vertices)
    return jax.lax.map(one, intervals, batch_size=chunk)


#: Pinelis's constant: P(sum a_i e_i >= x) <= PINELIS_C (1 - Phi(x)) when sum a_i^2 = 1.
PINELIS_C = 2.0 * math.e**3 / 9.0


def p_value_from_z(z) -> np.ndarray:
    """Bound on P(Z_null >= z): min(1, exp(-z^2/2), PINELIS_C (1 - Phi(z))), elementwise."""
    from scipy.special import ndtr

    z = np.asarray(z, np.float64)
    zp = np.maximum(z, 0.0)
    p = np.minimum(np.exp(-0.5 * zp * zp), PINELIS_C * ndtr(-zp))
    return np.where(z > 0, np.minimum(p, 1.0), 1.0)


def z_threshold(alpha: float) -> float:
    """The smallest z whose ``p_value_from_z`` is <= ``alpha``."""
    from scipy.special import ndtri

    hoeffding = math.sqrt(2.0 * math.log(1.0 / alpha))
    pinelis = float(-ndtri(alpha / PINELIS_C)) if alpha < PINELIS_C / 2 else 0.0
    return min(hoeffding, pinelis) if pinelis > 0 else hoeffding


def _finish(arr: DetectionArrays, params: Params, gap: float) -> Detection:
    z = float(arr.z)
    p = float(p_value_from_z(z))
    return Detection(
        ratio=float(arr.ratio),
        z=z,
        p_value=p,
        watermarked=bool(p <= params.alpha and int(arr.n_intervals) > 0),
        n_intervals=int(arr.n_intervals),
        null_mean=float(arr.null_mean),
        null_sd=float(arr.null_sd),
        alpha=params.alpha,
        eigen_gap=gap,
    )


def _check_axis(analysis: Analysis) -> float:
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
    mesh: Mesh | Analysis, key: Key | str | bytes | int, params: Params | None = None
) -> Detection:
    """Detect one key's watermark in a suspect mesh (blind: no original needed).

    Args:
        mesh: the suspect mesh (or its ``Analysis`` under the same ``params``).
        key: the owner's key (or a secret for ``Key.from_secret``).
        params: must match the embedding's ``t_deg``, ``eps_deg``, ``b``, ``moments`` and
            ``operator``; ``Params()`` if omitted.
    """
    params = params or Params()
    an = mesh if isinstance(mesh, Analysis) else analyse(mesh, params)
    gap = _check_axis(an)
    iv = labelled_intervals(Key.from_secret(key), params)
    arr = _detect_one(an.theta, an.d, an.valid, iv, b=params.b, min_vertices=params.min_vertices)
    return _finish(arr, params, gap)


#: ``detect_many(method="auto")`` uses the sorted detector from this many keys up.
SORTED_MIN_KEYS = 32


class DetectionBatch(NamedTuple):
    """Result of ``detect_many``: one entry per key, NumPy arrays ``(K,)``."""

    ratio: np.ndarray
    z: np.ndarray
    p_value: np.ndarray
    watermarked: np.ndarray
    n_intervals: np.ndarray
    null_mean: np.ndarray
    null_sd: np.ndarray


def detect_many(
    mesh: Mesh | Analysis,
    keys,
    params: Params | None = None,
    *,
    chunk: int | None = None,
    method: str = "auto",
) -> DetectionBatch:
    """``detect`` for many keys at once.

    ``method="sorted"`` (default) builds per-mesh structures once (theta sorted, prefix
    sums, a wavelet matrix of d_r; see ``batched``) and costs O(M log n) per key, ``chunk``
    keys (default 512) per compiled step. ``method="vmap"`` is the plain ``vmap`` of the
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
    """
    params = params or Params()
    an = mesh if isinstance(mesh, Analysis) else analyse(mesh, params)
    _check_axis(an)
    iv = keys if isinstance(keys, LabelledIntervals) else stack_intervals(keys, params)
    if method == "auto":
        method = "sorted" if iv.starts.shape[0] >= SORTED_MIN_KEYS else "vmap"
    if method == "sorted":
        from .batched import DEFAULT_CHUNK, detect_sorted, sorted_mesh

        out = detect_sorted(sorted_mesh(an.theta, an.d, an.valid), iv, params.b,
                            params.min_vertices, chunk=chunk or DEFAULT_CHUNK)  # fmt: skip
        return _batch(out, params)
    if method != "vmap":
        raise ValueError(f"unknown detect_many method {method!r} (auto, sorted, vmap)")
    chunk = chunk or 128
    k = iv.starts.shape[0]
    pad = (-k) % chunk
    if pad:
        iv = LabelledIntervals(*(np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in iv))
    out = _detect_batch(
        an.theta, an.d, an.valid, iv, b=params.b, min_vertices=params.min_vertices, chunk=chunk
    )
    return _batch(jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out), params)


def _batch(out: DetectionArrays, params: Params) -> DetectionBatch:
    p = p_value_from_z(out.z)
    return DetectionBatch(
        ratio=out.ratio.astype(np.float64),
        z=out.z.astype(np.float64),
        p_value=p,
        watermarked=(p <= params.alpha) & (out.n_intervals > 0),
        n_intervals=out.n_intervals,
        null_mean=out.null_mean.astype(np.float64),
        null_sd=out.null_sd.astype(np.float64),
    )
