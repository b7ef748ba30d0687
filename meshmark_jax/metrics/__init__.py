"""Distortion metrics: how far a marked mesh is from its original.

``distortion`` holds Metro's MRMS and Hausdorff distances and the vertex SNR; ``report`` the
``distortion_report`` of the command line (within a time budget); ``proximity`` the exact
point-to-surface distance they use; ``heatmap`` the displacement figure. The names of
``distortion`` and ``report`` are re-exported here, so ``meshmark_jax.metrics.mrms`` works as
it did when the metrics were one module.
"""

from . import distortion as _distortion
from . import report as _report
from .distortion import *  # noqa: F403  (the one-module API of 0.2.0)
from .report import *  # noqa: F403

__all__ = [*_distortion.__all__, *_report.__all__]
