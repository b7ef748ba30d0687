"""Distortion metrics: how far a marked mesh is from its original.

``distortion`` holds Metro's MRMS and Hausdorff distances, the vertex SNR and the
``distortion_report`` of the command line; ``proximity`` the exact point-to-surface distance
they use; ``heatmap`` the displacement figure. The names of ``distortion`` are re-exported here,
so ``meshmark_jax.metrics.mrms`` works as it did when the metrics were one module.
"""

from .distortion import *  # noqa: F403  (the one-module API of 0.2.0)
from .distortion import __all__  # noqa: F401
