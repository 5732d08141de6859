"""Pure motion logic of the robot node: sampling commanded motions and limiting joint targets.

Whatever arrives on the bus, the target handed to the servo passes :func:`limit_target`: it is
clipped into the position limits and moves at most ``speed_limit * dt`` per control period, so
commanded joint positions and speeds never leave the JACO's limits.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.formulas import minimum_jerk_phase

__all__ = [
    "LimitedTarget",
    "Motion",
    "MotionSample",
    "goto_motion",
    "limit_target",
    "sample_motion",
]


class LimitedTarget(NamedTuple):
    """A limited servo target and the reference velocity that reaches it in one period."""

    q: Float[np.ndarray, "6"]
    qd: Float[np.ndarray, "6"]


def limit_target(
    previous: Float[np.ndarray, "6"],
    desired: Float[np.ndarray, "6"],
    *,
    dt: float,
    lower: Float[np.ndarray, "6"],
    upper: Float[np.ndarray, "6"],
    speed_limit: Float[np.ndarray, "6"],
) -> LimitedTarget:
    """Move from ``previous`` toward ``desired`` within position and speed limits.

    Args:
        previous: the last target (inside the limits).
        desired: where the motion wants to be now (anything finite; NaN holds ``previous``).
        dt: control period (s).
        lower, upper: position limits (rad).
        speed_limit: largest speed per joint (rad/s), already scaled by any speed command.

    Returns:
        The new target (inside ``[lower, upper]``, at most ``speed_limit * dt`` from ``previous``)
        and the reference velocity ``(q - previous) / dt``.
    """
    # minimum/maximum rather than np.clip: the same result, several times cheaper on (6,) arrays
    # (this runs every control step).
    previous = np.minimum(np.maximum(np.asarray(previous, dtype=np.float64), lower), upper)
    wanted = np.asarray(desired, dtype=np.float64)
    wanted = np.where(np.isfinite(wanted), wanted, previous)
    wanted = np.minimum(np.maximum(wanted, lower), upper)
    max_step = np.asarray(speed_limit, dtype=np.float64) * dt
    step = np.minimum(np.maximum(wanted - previous, -max_step), max_step)
    target = np.minimum(np.maximum(previous + step, lower), upper)
    return LimitedTarget(target, (target - previous) / dt)


class Motion(NamedTuple):
    """A commanded joint trajectory, started at simulated time ``start``."""

    track_id: str
    start: float
    times: Float[np.ndarray, " T"]
    q: Float[np.ndarray, "T 6"]
    fingers: Float[np.ndarray, " T"] | None
    stream: bool = False
    """A streamed motion never finishes by itself (it holds its last frame)."""

    @property
    def duration(self) -> float:
        """Seconds from the motion's start to its last frame."""
        return float(self.times[-1])


class MotionSample(NamedTuple):
    """Where a motion wants the arm (and fingers) at one instant."""

    q: Float[np.ndarray, "6"]
    fingers: float | None
    finished: bool


def sample_motion(motion: Motion, sim_time: float) -> MotionSample:
    """Linear interpolation of the motion at ``sim_time`` (held at its ends)."""
    t = sim_time - motion.start
    times = motion.times
    q = np.array([np.interp(t, times, motion.q[:, j]) for j in range(6)])
    fingers = None if motion.fingers is None else float(np.interp(t, times, motion.fingers))
    return MotionSample(q, fingers, finished=t >= motion.duration and not motion.stream)


def goto_motion(
    *,
    track_id: str,
    start: float,
    q_from: Float[np.ndarray, "6"],
    q_to: Float[np.ndarray, "6"],
    duration: float,
    speed_limit: Float[np.ndarray, "6"],
    fingers: float | None = None,
    frames: int = 50,
) -> Motion:
    """A minimum-jerk move from ``q_from`` to ``q_to`` lasting at least ``duration`` s.

    The duration is stretched so the peak speed (1.875 x the mean for minimum jerk) stays within
    ``speed_limit``.
    """
    delta = np.abs(np.asarray(q_to, dtype=np.float64) - q_from)
    slowest = float(np.max(1.875 * delta / np.asarray(speed_limit, dtype=np.float64)))
    total = max(float(duration), slowest, 1e-3)
    s = np.linspace(0.0, 1.0, frames)
    phase = minimum_jerk_phase(s)[:, None]
    q = np.asarray(q_from)[None, :] + phase * (np.asarray(q_to) - np.asarray(q_from))[None, :]
    finger_path = None if fingers is None else np.full(frames, float(fingers))
    return Motion(track_id=track_id, start=start, times=s * total, q=q, fingers=finger_path)
