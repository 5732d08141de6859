"""Timing of a reproduction: time modulation, smoothing along a trajectory, timing rectification,
joint speeds against the JACO's limits (paper Section 3.3, steps 1, 4-6 of
:mod:`imfo_runtime.learning.reproduction.reproduce`).

Shared by :mod:`~imfo_runtime.learning.reproduction.reproduce` and
:mod:`~imfo_runtime.learning.reproduction.speed_blend`; it depends on neither.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from jaxtyping import Float

from imfo_runtime.robot.jaco import (
    peak_accel_ratio,
    peak_speed_ratio,
)

__all__ = [
    "MAX_DURATION",
    "MIN_DURATION",
    "MIN_STEP_FRACTION",
    "peak_accel_ratio",
    "peak_speed_ratio",
    "rectify_timing",
    "smooth_along",
    "duration_scale",
    "ratios_within_limits",
    "time_modulate",
    "within_limits",
]

MIN_DURATION, MAX_DURATION = 1.0, 60.0
"""Durations (s) reproduce() accepts at all; the JACO's speed limits usually bind first."""
MIN_STEP_FRACTION = 0.25
"""Smallest time step of a rectified timeline, as a fraction of its mean step."""
JOINT_SMOOTHING = 300.0
"""Whittaker weight (second differences) for the decoded joints, per 100 frames."""
TIME_SMOOTHING = 1000.0
"""Whittaker weight (second differences) for the decoded timestamps, per 100 frames."""
_HAS_TIME = 10


def within_limits(times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"]) -> bool:
    """Whether a joint trajectory keeps the JACO's speed and acceleration limits: the one rule
    by which :func:`~imfo_runtime.learning.reproduction.reproduce` refuses, the evaluation harness
    judges every method, and the fastest-feasible search tests (ratios <= 1: at the limit is
    allowed, the smallest excess is not)."""
    times = np.asarray(times, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    return ratios_within_limits(peak_speed_ratio(times, joints)[0],
                                peak_accel_ratio(times, joints)[0])


def ratios_within_limits(speed_ratio: float, accel_ratio: float) -> bool:
    """:func:`within_limits` of a trajectory whose peak ratios are already known."""
    return speed_ratio <= 1.0 and accel_ratio <= 1.0


def duration_scale(speed_ratio: float, accel_ratio: float) -> float:
    """How much longer a motion must last to keep the limits: speeds scale as 1 / duration,
    accelerations as 1 / duration^2 (the fastest-feasible searches' first guess)."""
    return max(speed_ratio, math.sqrt(max(accel_ratio, 0.0)))


@lru_cache(maxsize=16)
def _smoother(frames: int, weight: float) -> np.ndarray:
    second = np.diff(np.eye(frames), n=2, axis=0)
    return np.linalg.inv(np.eye(frames) + weight * second.T @ second)


def smooth_along(values: Float[np.ndarray, "T ..."], weight_per_100: float) -> np.ndarray:
    """Whittaker smoothing along axis 0: argmin |z - y|^2 + w |D2 z|^2, w scaled as (T/100)^4
    so that the same weight smooths over the same fraction of the action at any frame count."""
    values = np.asarray(values, dtype=np.float64)
    frames = values.shape[0]
    if frames < 3 or weight_per_100 <= 0:
        return values
    weight = float(weight_per_100) * (frames / 100.0) ** 4
    return _smoother(frames, weight) @ values


def time_modulate(has: Float[np.ndarray, "T 11"], duration: float) -> np.ndarray:
    """The same HAS frames with the timestamp column rescaled to run from 0 to ``duration``."""
    has = np.array(has, dtype=np.float64, copy=True)
    times = has[:, _HAS_TIME] - has[0, _HAS_TIME]
    has[:, _HAS_TIME] = times * (duration / times[-1])
    return has


def rectify_timing(decoded: Float[np.ndarray, " T"], duration: float, *,
                   min_step_fraction: float = MIN_STEP_FRACTION) -> tuple[np.ndarray, float, int]:
    """Strictly increasing times spanning [0, duration] from a decoded timestamp column.

    Every step is raised to at least ``min_step_fraction`` of the mean decoded step (a fold-back
    or plateau becomes a short forward step), then the timeline is rescaled affinely.

    Returns:
        (times, decoded span in s, number of steps raised).
    """
    decoded = np.asarray(decoded, dtype=np.float64)
    span = float(decoded[-1] - decoded[0])
    count = len(decoded) - 1
    steps = np.diff(decoded)
    # The floor scales with the decoded progression (never with a span that round-off or a
    # fold-back has shrunk to ~0), so the rescaled steps stay far above float resolution.
    progression = max(span, float(np.sum(np.maximum(steps, 0.0))))
    floor = min_step_fraction * (progression if progression > 0 else duration) / count
    raised = int(np.sum(steps < floor))
    steps = np.maximum(steps, floor)
    times = np.concatenate([[0.0], np.cumsum(steps)])
    times *= duration / times[-1]
    return times, span, raised


