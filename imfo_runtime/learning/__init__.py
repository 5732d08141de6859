"""Learning: GPLVMs (HAS -> HLS, RAS -> RLS), G_T, INV_Tr, the IMFO model, reproduction, Table I.

The GPLVMs need JAX in float64: entry points call ``imfo_runtime.enable_float64()`` first
(importing this package switches nothing).

The names from :mod:`imfo_runtime.learning.reproduction` and :mod:`imfo_runtime.learning.evaluation`
(which imports reproduction) are re-exported lazily, on first access: every import of
``imfo_runtime.learning.model`` runs this package first, and the model must not load
reproduction (reproduction depends on the model, never the other way round).
"""

import importlib
from typing import TYPE_CHECKING, Any

from imfo_runtime.learning.association import (
    Association,
    apply_association,
    fit_association,
    fit_association_icp,
    invert_association,
)
from imfo_runtime.learning.gplvm import (
    GPLVM,
    GPLVMFit,
    decode_latent,
    fit_gplvm,
    project_to_latent,
)
from imfo_runtime.learning.inverse import InverseMap, fit_inverse_map, inverse_map
from imfo_runtime.learning.metrics import (
    PAPER_TABLE_I,
    end_effector_error,
    latent_consistency_error,
    timing_error,
)
from imfo_runtime.learning.model import (
    DURATION_COLUMNS,
    IMFOModel,
    ProjectionConfig,
    human_features,
    load_model,
    save_model,
    train_imfo,
)
from imfo_runtime.learning.training_set import TrainingSet, check_training_set, training_set_of

if TYPE_CHECKING:
    from imfo_runtime.learning.evaluation import evaluate_model, format_table, novel_actions
    from imfo_runtime.learning.reproduction import (
        Reproduction,
        SpeedBlend,
        blend_demonstrations,
        fastest_feasible_duration,
        reproduce,
        time_modulate,
    )

_LAZY = {
    **dict.fromkeys(("evaluate_model", "format_table", "novel_actions"),
                    "imfo_runtime.learning.evaluation"),
    **dict.fromkeys(("Reproduction", "SpeedBlend", "blend_demonstrations",
                     "fastest_feasible_duration", "reproduce", "time_modulate"),
                    "imfo_runtime.learning.reproduction"),
}

__all__ = [
    "DURATION_COLUMNS",
    "GPLVM",
    "GPLVMFit",
    "PAPER_TABLE_I",
    "Association",
    "IMFOModel",
    "InverseMap",
    "ProjectionConfig",
    "TrainingSet",
    "Reproduction",
    "SpeedBlend",
    "apply_association",
    "check_training_set",
    "blend_demonstrations",
    "decode_latent",
    "end_effector_error",
    "evaluate_model",
    "fastest_feasible_duration",
    "fit_association",
    "fit_association_icp",
    "fit_gplvm",
    "fit_inverse_map",
    "format_table",
    "human_features",
    "invert_association",
    "inverse_map",
    "latent_consistency_error",
    "load_model",
    "novel_actions",
    "project_to_latent",
    "reproduce",
    "save_model",
    "time_modulate",
    "timing_error",
    "train_imfo",
    "training_set_of",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in ("evaluation", "reproduction"):
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
