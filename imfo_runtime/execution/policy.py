"""From the planner's decision to the continuous duration the next action is reproduced at.

The planner (:func:`imfo_runtime.timing.plan_next_action`, paper Sec. 3.2) picks the slowest speed
class whose uniform plan is on time and requests the GMIR of that class's available flexibility.
That lands each action on a *typical* duration of its class, so with a deadline between two
classes' totals the task finishes early by up to the gap (e.g. 9 normal-speed actions take ~90 s
of a 120 s tray). The paper's reproduction is continuous in time ("novel actions in the temporal
domain"), so the executor's default policy, ``"fill"``, scales the planner's uniform plan onto
the deadline:

    duration = d * (C_max - elapsed) / (d + GMIR(sum T_later[plan class]))

clipped to the action's learned range — a late task asks faster than the class's typical
duration, a task with slack slower; for the last action it is exactly the time left. An
infeasible decision keeps the planner's fastest duration. ``"planner"`` uses the planner's own
``duration`` unchanged (to compare with the plain rule).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from imfo_runtime.errors import InputError
from imfo_runtime.timing.fuzzy import trapezoid_gmir

__all__ = ["DURATION_POLICIES", "commanded_duration", "learned_range", "matching_speed"]

DURATION_POLICIES = ("fill", "planner")


def learned_range(per_speed: Mapping[str, Any], *, min_duration: float | None = None) -> tuple[float, float]:
    """Fastest and slowest learned durations of one action (its classes' supports)."""
    fastest = min(float(trap.p) for trap in per_speed.values())
    slowest = max(float(trap.q) for trap in per_speed.values())
    if min_duration is not None:
        fastest = max(fastest, float(min_duration))
    return fastest, max(slowest, fastest)


def commanded_duration(
    decision: Any,
    per_speed: Mapping[str, Any],
    *,
    policy: str = "fill",
    min_duration: float | None = None,
) -> float:
    """The duration the next action is reproduced at, under ``policy`` (module docstring).

    Args:
        decision: a :class:`imfo_runtime.timing.PlannerDecision`.
        per_speed: the next action's ``{speed: Trapezoid}``.
        policy: "fill" (scale the plan onto the deadline) or "planner" (the planner's duration).
        min_duration: the fastest duration the robot can do, if known.

    Returns:
        Seconds, inside the action's learned range.
    """
    if policy not in DURATION_POLICIES:

        raise InputError(f"duration policy {policy!r} is not one of {', '.join(DURATION_POLICIES)}")
    duration = float(decision.duration)
    if policy == "planner" or not decision.feasible:
        return duration
    fastest, slowest = learned_range(per_speed, min_duration=min_duration)
    time_left = float(decision.deadline) - float(decision.elapsed)
    later = float(decision.predicted_completion) - float(decision.elapsed) - duration
    planned = duration + max(later, 0.0)
    if planned <= 0.0 or time_left <= 0.0:
        return min(max(duration, fastest), slowest)
    return min(max(duration * time_left / planned, fastest), slowest)


def matching_speed(duration: float, per_speed: Mapping[str, Any]) -> str:
    """The speed class whose fuzzy duration best matches ``duration`` (membership, then GMIR)."""

    def score(item: tuple[str, Any]) -> tuple[float, float]:
        name, trap = item
        gmir = trapezoid_gmir(trap.p, trap.m, trap.n, trap.q)
        return (-float(trap.membership(duration)), abs(gmir - duration))

    return min(per_speed.items(), key=score)[0]
