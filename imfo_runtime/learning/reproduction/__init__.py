"""Reproduction of a human action on the JACO at a requested duration (paper Section 3.3).

Modules, in dependency order (each imports only those before it, and the trained
:class:`~imfo_runtime.learning.model.IMFOModel` only for type checking):

- :mod:`~imfo_runtime.learning.reproduction.timing`: time modulation, smoothing along a
  trajectory, timing rectification, joint speeds against the JACO's limits;
- :mod:`~imfo_runtime.learning.reproduction.speed_blend`: the demonstrations the latent space
  recognises, blended in log-duration (shaping "blend");
- :mod:`~imfo_runtime.learning.reproduction.speed_warp`: the human's retargeted path re-shaped
  for the requested speed by the recognised demonstrations, then IK (the default, "warp");
- :mod:`~imfo_runtime.learning.reproduction.reproduce`: :func:`reproduce` and
  :func:`fastest_feasible_duration`;
- :mod:`~imfo_runtime.learning.reproduction.clearance`: a fitted path raised clear of the
  scene's other objects (the executor measures the distances).

:mod:`imfo_runtime.learning.model` never imports this package.
"""

from imfo_runtime.learning.reproduction.timing import (  # noqa: I001  (dependency order)
    MAX_DURATION,
    MIN_DURATION,
    MIN_STEP_FRACTION,
    peak_accel_ratio,
    peak_speed_ratio,
    rectify_timing,
    duration_scale,
    smooth_along,
    time_modulate,
    within_limits,
)
from imfo_runtime.learning.reproduction.speed_blend import (
    DemonstrationBank,
    SpeedBlend,
    blend_demonstrations,
    bracketing_weights,
    PathGeometry,
    Recognition,
    demonstration_bank,
    geometry_distance,
    log_duration_weights,
    path_geometry,
    recognise,
    recognise_demonstrations,
    recognised_kind,
)
from imfo_runtime.learning.reproduction.reproduce import (
    SHAPINGS,
    Reproduction,
    fastest_feasible_duration,
    reproduce,
    shape_duration,
)
from imfo_runtime.learning.reproduction.clearance import (
    Clearance,
    ClearedPath,
    allowed_distance,
    clearance_raise,
    raise_envelope,
)
from imfo_runtime.learning.reproduction.chord import chord_frame, from_chord, to_chord
from imfo_runtime.learning.reproduction.speed_warp import (
    EXTRAPOLATION_GAIN,
    SHAPE_AGREEMENT,
    SpeedWarp,
    shape_at_duration,
    warp_human_path,
    warp_joints,
)

__all__ = [
    "Clearance",
    "ClearedPath",
    "allowed_distance",
    "clearance_raise",
    "raise_envelope",
    "EXTRAPOLATION_GAIN",
    "MAX_DURATION",
    "MIN_DURATION",
    "MIN_STEP_FRACTION",
    "SHAPE_AGREEMENT",
    "SHAPINGS",
    "DemonstrationBank",
    "Reproduction",
    "SpeedBlend",
    "SpeedWarp",
    "chord_frame",
    "from_chord",
    "shape_at_duration",
    "to_chord",
    "warp_human_path",
    "warp_joints",
    "blend_demonstrations",
    "bracketing_weights",
    "demonstration_bank",
    "fastest_feasible_duration",
    "log_duration_weights",
    "peak_accel_ratio",
    "peak_speed_ratio",
    "PathGeometry",
    "Recognition",
    "geometry_distance",
    "path_geometry",
    "recognise",
    "recognise_demonstrations",
    "recognised_kind",
    "rectify_timing",
    "reproduce",
    "shape_duration",
    "smooth_along",
    "time_modulate",
    "duration_scale",
    "within_limits",
]
