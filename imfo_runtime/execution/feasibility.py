"""What the JACO can physically do: a lower bound on an action's duration from its joint motion.

The fuzzy durations the planner knows are learned from demonstrations in which every reach starts
from the demonstrator's rest pose on the object's own IK branch. In a tray filling the arm starts
each reach where it left the previous object, often on another branch (the demonstrations grasp
each object on its own), and the joint motion is then much larger than demonstrated. That motion
cannot run faster than the joint speed and acceleration limits allow: for a minimum-jerk profile
of amplitude d the peak speed is 1.875 d / T and the peak acceleration 5.774 d / T^2, so

    T >= max_j max(1.875 d_j / v_j, sqrt(5.774 d_j / a_j))

Each remaining action's fuzzy durations are raised to that floor before planning (a duration the
robot cannot do is not "known by experience" for this situation), so the planner sees the slow
reach coming and gives the other actions less time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from jaxtyping import Bool, Float

from imfo_runtime.formulas import wrap_angle
from imfo_runtime.timing.fuzzy import Trapezoid

__all__ = ["floored_durations", "motion_floor", "raise_to_floor"]

_PEAK_SPEED = 1.875
_PEAK_ACCEL = 5.7735


def motion_floor(
    q_from: Float[np.ndarray, "6"],
    q_to: Float[np.ndarray, "6"],
    *,
    speed_limit: Float[np.ndarray, "6"],
    accel_limit: Float[np.ndarray, "6"],
    continuous: Bool[np.ndarray, "6"],
    margin: float = 0.9,
) -> float:
    """Shortest duration (s) of a minimum-jerk joint motion from ``q_from`` to ``q_to``.

    Args:
        q_from, q_to: joint angles (rad); continuous joints take the short way round.
        speed_limit, accel_limit: per joint (rad/s, rad/s^2).
        continuous: which joints are continuous.
        margin: the share of the limits the motion may use.
    """
    delta = np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float)
    wrapped = wrap_angle(delta)
    distance = np.abs(np.where(np.asarray(continuous, dtype=bool), wrapped, delta))
    v = margin * np.asarray(speed_limit, dtype=float)
    a = margin * np.asarray(accel_limit, dtype=float)
    return float(np.max(np.maximum(_PEAK_SPEED * distance / v, np.sqrt(_PEAK_ACCEL * distance / a))))


def raise_to_floor(per_speed: Mapping[str, Any], floor: float) -> dict[str, Any]:
    """Each class's trapezoid with every corner raised to at least ``floor`` seconds."""

    out = {}
    for speed, trap in per_speed.items():
        if trap.p >= floor:
            out[speed] = trap
        else:
            corners = [max(float(v), floor) for v in (trap.p, trap.m, trap.n, trap.q)]
            out[speed] = Trapezoid(*corners)
    return out


def floored_durations(
    remaining: Sequence[Mapping[str, Any]],
    floors: Sequence[float],
) -> tuple[dict[str, Any], ...]:
    """The planner's ``remaining`` with each action raised to its floor (0: unchanged)."""
    return tuple(raise_to_floor(per_speed, floor) if floor > 0 else dict(per_speed)
                 for per_speed, floor in zip(remaining, floors, strict=True))
