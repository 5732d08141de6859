"""Evaluation: the paper's Table I, held-out sets unlike training, baselines, generalisation rows.

- :mod:`.table_one`: the paper's protocol (Section 4.1, Eqs. 2-5) on novel actions.
- :mod:`.heldout`: held-out sets that differ from training (same targets, displaced targets,
  new durations, both), with the JACO's own ground truth from the generator.
- :mod:`.method_types`: what every method is asked and answers (request, trajectory, result).
- :mod:`.methods`: reproduction methods by name (ours and the no-learning / DMP / ProMP
  baselines), all given the training demonstrations and the test's human action only.
- :mod:`.generalisation`: every method on every held-out case, physical figures per row.
- :mod:`.checks`: the protocol's pass/fail checks (they fail broken models and baselines).
- :mod:`.latent_spaces`: Fig. 5's claims measured (silhouettes, torn curves, prefix speed).
- :mod:`.folds`: k-fold and cross-speed rows against any demonstrations file's own robot rows.
"""

from imfo_runtime.learning.evaluation.checks import (
    LATENT_FREE_METHODS,
    copied_projection,
    latent_use_check,
    protocol_checks,
    rotated_association,
    shuffled_latents,
)
from imfo_runtime.learning.evaluation.folds import (
    FOLD_SETS,
    FoldCase,
    FoldPlan,
    check_fold_demos,
    evaluate_folds,
    format_folds,
    split_folds,
)
from imfo_runtime.learning.evaluation.generalisation import (
    check_training_demos,
    evaluate_generalisation,
    format_generalisation,
    score_trajectory,
    training_demos,
)
from imfo_runtime.learning.evaluation.heldout import (
    SET_NAMES,
    HeldOutCase,
    HeldOutSets,
    build_heldout_sets,
)
from imfo_runtime.learning.evaluation.latent_spaces import (
    format_latent_space_figures,
    latent_space_figures,
)
from imfo_runtime.learning.evaluation.method_types import MethodRequest, MethodResult, Trajectory
from imfo_runtime.learning.evaluation.methods import (
    DEFAULT_METHOD,
    METHOD_NAMES,
    make_method,
    run_method,
)
from imfo_runtime.learning.evaluation.new_durations import (
    evaluate_new_durations,
    format_new_durations,
)
from imfo_runtime.learning.evaluation.speed_recognition import (
    format_speed_recognition,
    speed_recognition,
)
from imfo_runtime.learning.evaluation.table_one import (
    METRIC_NAMES,
    evaluate_model,
    format_table,
    knn_speed_labels,
    novel_actions,
    perturb_has,
    speed_separation,
)

__all__ = [
    "format_latent_space_figures",
    "latent_space_figures",
    "DEFAULT_METHOD",
    "FOLD_SETS",
    "FoldCase",
    "FoldPlan",
    "METHOD_NAMES",
    "METRIC_NAMES",
    "SET_NAMES",
    "HeldOutCase",
    "HeldOutSets",
    "MethodRequest",
    "MethodResult",
    "Trajectory",
    "build_heldout_sets",
    "check_fold_demos",
    "check_training_demos",
    "training_demos",
    "copied_projection",
    "evaluate_folds",
    "evaluate_generalisation",
    "evaluate_new_durations",
    "format_folds",
    "format_generalisation",
    "format_new_durations",
    "format_speed_recognition",
    "make_method",
    "LATENT_FREE_METHODS",
    "latent_use_check",
    "protocol_checks",
    "rotated_association",
    "run_method",
    "score_trajectory",
    "shuffled_latents",
    "speed_recognition",
    "split_folds",
    "evaluate_model",
    "format_table",
    "knn_speed_labels",
    "novel_actions",
    "perturb_has",
    "speed_separation",
]
