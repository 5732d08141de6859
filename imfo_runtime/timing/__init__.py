"""Fuzzy time and the time-informed planner (paper Secs. 3.2-3.3, 4.2). Imports nothing of the project.

- :mod:`.fuzzy`: trapezoidal fuzzy numbers, L-R arithmetic, exact intersection, GMIR.
- :mod:`.durations`: fuzzy action durations learned from demonstrations (``DurationTable``).
- :mod:`.planner`: ``plan_next_action`` -> ``PlannerDecision``.
- :mod:`.latency`: latency carried across a queue of tasks (the tray scenario).
"""

from imfo_runtime.timing.durations import SPEED_ORDER, DurationTable, fuzzy_duration
from imfo_runtime.timing.errors import EmptyFuzzyError, TimingError
from imfo_runtime.timing.fuzzy import (
    EMPTY,
    Empty,
    FuzzyPolygon,
    Trapezoid,
    approximately,
    crisp,
    fuzzy_sum,
    gmir,
    intersect,
    interval,
    trapezoid_gmir,
)
from imfo_runtime.timing.latency import (
    CUSTOMER_PERIOD,
    QueueState,
    carry_latency,
    init_queue,
    task_deadline,
    update_queue,
)
from imfo_runtime.timing.planner import PlannerDecision, plan_next_action

__all__ = [
    "CUSTOMER_PERIOD",
    "EMPTY",
    "SPEED_ORDER",
    "DurationTable",
    "Empty",
    "EmptyFuzzyError",
    "FuzzyPolygon",
    "PlannerDecision",
    "QueueState",
    "TimingError",
    "Trapezoid",
    "approximately",
    "carry_latency",
    "crisp",
    "fuzzy_duration",
    "fuzzy_sum",
    "gmir",
    "trapezoid_gmir",
    "init_queue",
    "intersect",
    "interval",
    "plan_next_action",
    "task_deadline",
    "update_queue",
]
