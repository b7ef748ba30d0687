"""Detection for any carrier (``core.carrier``): K keys in one pass, one key as K = 1.

The paper's carrier has its own faster paths (``detect``: the frame search against added
geometry and cropping; ``detect_many``: the sorted kernel of ``batched``). This module is the
path every carrier shares: the suspect's ``Analysis`` (its canonical frame), each key's units
from the carrier, then the statistics, the score and the decision that every detector uses
(``score.detection_units``, ``score.decide``). It tests the plain frame only.
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from ..core.analysis import Analysis, analyse
from ..core.carrier import INTERVALS, Carrier
from ..core.mesh import Mesh
from ..core.params import Params
from ..core.score import DetectionArrays, detection_units
from ..core.statistics import Samples, Thresholds
from .detect import Detection, DetectionBatch, check_axis, finish_batch, finish_detection

__all__ = ["detect_units", "detect_units_many", "units_arrays"]


@partial(jax.jit, static_argnames=("carrier", "thresholds", "chunk"))
def _units_batch(carrier: Carrier, samples: Samples, plans, thresholds: Thresholds, chunk: int):
    def one(plan):
        return detection_units(samples.d, carrier.units(samples, plan), thresholds)

    return jax.lax.map(one, plans, batch_size=chunk)


def units_arrays(an: Analysis, keys, carrier: Carrier, params: Params) -> DetectionArrays:
    """``DetectionArrays`` ``(K,)`` (NumPy) of ``keys`` under ``carrier`` in ``an``'s frame."""
    keys = list(keys)
    plans = carrier.plan(keys, params)
    out = _units_batch(carrier, an.samples, plans, Thresholds.of(params), min(128, len(keys)))
    return jax.tree_util.tree_map(np.asarray, out)


def _analysed(mesh: Mesh | Analysis, params: Params) -> Analysis:
    return mesh if isinstance(mesh, Analysis) else analyse(mesh, params, pad=True)


def detect_units_many(
    mesh: Mesh | Analysis, keys, carrier: Carrier = INTERVALS, params: Params | None = None
) -> DetectionBatch:
    """Detect each of ``keys`` laid down by ``carrier`` in the suspect's plain frame.

    Args:
        mesh: the suspect (or its ``Analysis`` under ``params``).
        keys: ``Key`` objects or secrets.
        carrier: the carrier the marks were made with (default the paper's intervals).
        params: the scheme's settings (``Params()`` if omitted).
    """
    params = params or Params()
    an = _analysed(mesh, params)
    check_axis(an)
    return finish_batch(units_arrays(an, keys, carrier, params), params)


def detect_units(
    mesh: Mesh | Analysis, key, carrier: Carrier = INTERVALS, params: Params | None = None
) -> Detection:
    """``detect_units_many`` of one key, as a ``Detection``."""
    params = params or Params()
    an = _analysed(mesh, params)
    arrays = units_arrays(an, [key], carrier, params)
    one = jax.tree_util.tree_map(lambda a: a[0], arrays)
    return finish_detection(one, params, check_axis(an))
