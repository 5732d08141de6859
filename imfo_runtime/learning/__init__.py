"""Learning: GPLVMs (HAS -> HLS, RAS -> RLS), G_T, INV_Tr, the IMFO model, reproduction, Table I.

Importing this package switches JAX to float64 (``imfo_runtime.learning.gplvm`` is imported first).
"""

from imfo_runtime.learning.gplvm import (  # noqa: I001  (gplvm first: it enables jax x64)
    GPLVM,
    GPLVMFit,
    decode_latent,
    fit_gplvm,
    project_to_latent,
)
from imfo_runtime.learning.association import (
    Association,
    apply_association,
    fit_association,
    fit_association_icp,
    invert_association,
)
from imfo_runtime.learning.evaluation import evaluate_model, format_table, novel_actions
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
from imfo_runtime.learning.reproduce import (
    Reproduction,
    fastest_feasible_duration,
    reproduce,
    time_modulate,
)
from imfo_runtime.learning.speed_blend import SpeedBlend, blend_demonstrations

__all__ = [
    "DURATION_COLUMNS",
    "GPLVM",
    "GPLVMFit",
    "PAPER_TABLE_I",
    "Association",
    "IMFOModel",
    "InverseMap",
    "ProjectionConfig",
    "Reproduction",
    "SpeedBlend",
    "apply_association",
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
]
