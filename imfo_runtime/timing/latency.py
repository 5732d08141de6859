"""Latency carried across a queue of tasks (paper Sec. 4.2, the tray-filling service queue).

Customers arrive about every 2.0 min and trays are filled one after another. Task ``k`` has a
requested duration ``D_k`` (centred at 120 s); the schedule is the running sum of the requests, and
the tasks run back to back. The latency carried into task ``k`` is how far the queue is behind
that schedule when the task starts:

    ``carried_{k+1} = carried_k + actual_k - D_k``, bounded below by ``-max_credit``.

The next task's deadline (its ``C_max``, from its own start) is ``D_k - carried_k``, floored at
``min_deadline``: a late queue asks the next task to be faster; an early one gives it slack to
move slower, but at most ``max_credit`` seconds of earliness are banked (finishing long before the
next customer is not worth slowing the robot down to a crawl).

Functional core: :func:`init_queue` / :func:`task_deadline` / :func:`update_queue`, and
:func:`carry_latency` scanning a whole queue.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

from imfo_runtime.timing.errors import TimingError, format_number

__all__ = ["CUSTOMER_PERIOD", "QueueState", "carry_latency", "init_queue", "task_deadline",
           "update_queue"]

# The paper's average period of customer arrival (2.0 min).
CUSTOMER_PERIOD = 120.0


def _check(name: str, value: object, *, minimum: float | None = 0.0) -> float:
    if (not isinstance(value, numbers.Real) or isinstance(value, bool)
            or not math.isfinite(value) or (minimum is not None and value < minimum)):
        allowed = "a finite number" + (f" >= {format_number(minimum)}" if minimum is not None
                                       else "")
        raise TimingError(f"queue: {name} {format_number(value)}: need {allowed}")
    return float(value)


@dataclass(frozen=True, slots=True)
class QueueState:
    """Where the queue stands against its schedule.

    Fields:
        carried_latency: seconds behind schedule (> 0 late, < 0 early, >= -max_credit).
        tasks_done: tasks completed so far.
        late_tasks: tasks that finished after the deadline they were given.
        worst_lateness: the largest ``actual - deadline`` seen (0 if none late).
    """

    carried_latency: float = 0.0
    tasks_done: int = 0
    late_tasks: int = 0
    worst_lateness: float = 0.0


def init_queue() -> QueueState:
    """An empty queue, on schedule."""
    return QueueState()


def task_deadline(state: QueueState, *, requested: float = CUSTOMER_PERIOD,
                  min_deadline: float = 0.0) -> float:
    """The next task's deadline ``C_max``: ``requested - carried_latency``, floored.

    Args:
        state: the queue so far.
        requested: the next task's requested duration ``D_k`` in seconds (> 0).
        min_deadline: the smallest deadline ever asked (e.g. the fastest the task can go); a
            queue too far behind gets this, and the planner then reports the lateness.
    """
    requested = _check("requested", requested)
    min_deadline = _check("min_deadline", min_deadline)
    return max(requested - state.carried_latency, min_deadline)


def update_queue(state: QueueState, *, requested: float, actual: float,
                 max_credit: float = 30.0, min_deadline: float = 0.0) -> QueueState:
    """The queue after a task requested for ``requested`` s took ``actual`` s.

    Args:
        state: the queue before the task.
        requested: the task's requested duration ``D_k`` (not the adjusted deadline).
        actual: how long the task really took.
        max_credit: the most earliness (seconds) carried forward as slack.
        min_deadline: as in :func:`task_deadline` (to count late tasks against the deadline
            they were really given).
    """
    requested = _check("requested", requested)
    actual = _check("actual", actual)
    max_credit = _check("max_credit", max_credit)
    given = task_deadline(state, requested=requested, min_deadline=min_deadline)
    lateness = actual - given
    carried = max(state.carried_latency + actual - requested, -max_credit)
    return QueueState(carried_latency=carried, tasks_done=state.tasks_done + 1,
                      late_tasks=state.late_tasks + (1 if lateness > 0 else 0),
                      worst_lateness=max(state.worst_lateness, lateness, 0.0))


def carry_latency(requested: Sequence[float], actual: Sequence[float], *,
                  max_credit: float = 30.0, min_deadline: float = 0.0
                  ) -> tuple[tuple[float, ...], QueueState]:
    """Scan a queue: the deadline each task was given, and the final state.

    Args:
        requested: per-task requested durations ``D_k`` (s).
        actual: per-task real durations (s), same length.
        max_credit, min_deadline: as in :func:`update_queue`.

    Returns:
        ``(deadlines, state)``: ``deadlines[k]`` is task ``k``'s ``C_max`` given what came before.
    """
    if len(requested) != len(actual):
        raise TimingError(f"queue: requested has {len(requested)} tasks, actual "
                          f"{len(actual)}: need the same number")
    state = init_queue()
    deadlines = []
    for want, took in zip(requested, actual, strict=True):
        deadlines.append(task_deadline(state, requested=want, min_deadline=min_deadline))
        state = update_queue(state, requested=want, actual=took, max_credit=max_credit,
                             min_deadline=min_deadline)
    return tuple(deadlines), state
