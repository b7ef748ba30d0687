"""Studies of the scheme: attack presets, ROC and EER figures, the experiment runner, result
files and plots. The detection path never imports this package; it sits above the embedder,
the detector, the attacks and the distortion metrics, and uses them all.

- ``presets``: the paper's and the benchmark's attacks;
- ``roc``: EER, AUC and TPR at a FAR, empirical and from Gaussian fits;
- ``runner``: ``run_experiment`` (many keys, attacks, correct and wrong keys, in processes);
- ``results``: ``ExperimentResult`` (summaries, table, ``write`` / ``load``);
- ``plots``: ``roc_figure`` (matplotlib, the ``plots`` extra).
"""

from .presets import PAPER_LEVELS, PRESETS, benchmark_attacks, paper_attacks
from .results import ExperimentResult
from .roc import auc, empirical_eer, gaussian_fit_metrics, summarise_scores, tpr_at_far
from .runner import axis_angle_deg, experiment_keys, run_experiment

__all__ = [
    "PAPER_LEVELS",
    "PRESETS",
    "ExperimentResult",
    "auc",
    "axis_angle_deg",
    "benchmark_attacks",
    "empirical_eer",
    "experiment_keys",
    "gaussian_fit_metrics",
    "paper_attacks",
    "run_experiment",
    "summarise_scores",
    "tpr_at_far",
]
