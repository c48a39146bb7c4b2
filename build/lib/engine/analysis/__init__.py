"""Analyses of deployed Hebbian networks: weight dynamics, attractor criteria, spectra, experiments, reports.

Pure functions on arrays (tested on synthetic signals):

- `dynamics`: total plasticity dW_t, the fixed-point criterion and convergence ratio, PCA (one or a
  shared basis), the self-distance matrix, distances to a reference snapshot;
- `spectra`: amplitude spectra and dominant non-zero frequencies;
- `experiments`: freeze effect, collision / recovery / weight return, per-phase means, 95 % CIs;
- `figures` (matplotlib, Agg canvas) and `report` (`Report`: figures, summary JSON, index.html);

The commands of `engine.cli.analysis` as functions (deploy, compute, draw, write a report): one
module each in `commands/`, with their shared run-folder inputs in `inputs` (`workflows` re-exports
both).
"""

from .dynamics import (
    DEFAULT_RHO,
    convergence_ratio,
    convergence_verdict,
    distance_to,
    layer_slices,
    pca_embedding,
    pick_weights,
    self_distance,
    shared_pca,
    snapshot_indices,
    total_plasticity,
)
from .experiments import collision_analysis, freeze_effect, mean_ci, moving_average, phase_summary
from .report import write_index, write_json
from .spectra import dominant_frequencies, dominant_frequency, spectrum

__all__ = [
    "DEFAULT_RHO",
    "convergence_ratio",
    "convergence_verdict",
    "distance_to",
    "layer_slices",
    "pca_embedding",
    "pick_weights",
    "self_distance",
    "shared_pca",
    "snapshot_indices",
    "total_plasticity",
    "collision_analysis",
    "freeze_effect",
    "mean_ci",
    "moving_average",
    "phase_summary",
    "write_index",
    "write_json",
    "dominant_frequencies",
    "dominant_frequency",
    "spectrum",
]
