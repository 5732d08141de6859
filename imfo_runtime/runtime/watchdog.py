"""The executor's watchdog: a task that makes no progress for longer than its plan allows is
stuck (issue 26: a task could hang until a 30 s margin ran out, or for ever in a runner).

The executor's session states what it waits for next as an :class:`Expectation` — a planner
answer, the robot finishing a track of planned duration ``D`` (allowed ``D / speed_scale``
plus a grace: the robot's speed limit was scaled), or the runner's own work between two
session calls (reproducing the next action) — and :func:`overdue` says when it is late. The
executor node then publishes ``executor_stuck``, fails the task (the robot is halted) and is
ready for the next one.
"""

from __future__ import annotations

from typing import NamedTuple

from imfo_runtime.errors import InputError

__all__ = [
    "RUNNER_ALLOWANCE_S",
    "WATCHDOG_GRACE_S",
    "Expectation",
    "overdue",
    "track_allowance",
]

WATCHDOG_GRACE_S = 2.0
"""Slack (s) over a track's planned duration before the watchdog calls the task stuck."""
RUNNER_ALLOWANCE_S = 60.0
"""Longest the runner may work between two session calls (a first JAX reproduction compiles)."""


class Expectation(NamedTuple):
    """What a running task waits for, since when (monotonic s) and for how long at most."""

    what: str
    since: float
    allowance: float


def track_allowance(duration: float, *, speed_scale: float, grace: float) -> float:
    """How long a track of planned ``duration`` s may take on a robot whose speed limits are
    scaled by ``speed_scale`` (in (0, 1]), plus ``grace`` s.

    Raises:
        InputError: a speed scale outside (0, 1] or a negative duration or grace.
    """
    if not 0.0 < speed_scale <= 1.0:
        raise InputError(f"speed_scale {speed_scale!r} must be in (0, 1]")
    if duration < 0.0 or grace < 0.0:
        raise InputError(f"duration {duration!r} and grace {grace!r} must be >= 0")
    return duration / speed_scale + grace


def overdue(expectation: Expectation | None, *, now: float) -> float | None:
    """Seconds the task has waited beyond its allowance, or None while it is on time (or
    waits for nothing)."""
    if expectation is None:
        return None
    waited = now - expectation.since
    return waited - expectation.allowance if waited > expectation.allowance else None
