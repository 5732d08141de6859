"""The time-informed planner: requested time and speed of the next action (paper Secs. 3.2-3.3 d).

Decision rule (what :func:`plan_next_action` does)
--------------------------------------------------
Inputs: the remaining actions, next first, each with a fuzzy duration per speed class; the
deadline ``C_max`` and the time ``elapsed`` since the task started.

1. Available time: ``W = (0, 0, C_max - elapsed, C_max - elapsed)`` (the paper's ``(0, 0, 13, 13)``).
2. Speed classes are tried slowest first (ordered by the GMIR of the next action's durations). For
   a class ``c``, the *uniform plan at c* assumes the later actions run at ``c`` too:
   ``A_c = W - sum(T_later[c])`` (L-R subtraction) is the time left for the next action, and
   ``I_c = A_c intersected with T_next[c]`` (exact ``min``) its available temporal flexibility.
   An empty ``I_c`` means the deadline cannot be met at ``c``. Otherwise the class's requested
   time is ``t_c = GMIR(I_c)`` — exactly the paper's computation (``t = 37/6 = 6.17`` in its
   example).
3. The plan class is the slowest ``c`` whose plan is expected on time,
   ``elapsed + t_c + GMIR(sum(T_later[c])) <= C_max``. So a generous deadline picks the slowest
   class (slow-down with slack), a tight one a faster class (speed-up). When no class is expected
   on time but some ``I_c`` is non-empty, the fastest such class is taken: the deadline is still
   possible (``feasible``) and the expected lateness is reported.
4. When every ``I_c`` is empty (or holds only durations below ``min_duration``, the fastest the
   robot can execute) the deadline is impossible: ``feasible`` is False, the fastest class
   is chosen and the fastest duration requested (its support start, or ``min_duration`` if larger),
   and the expected lateness is positive. This is a decision, never an exception.
5. The reported ``speed`` is the class whose fuzzy duration best matches the requested time:
   the highest membership of ``requested_time``, then the nearest GMIR, then the plan class.
   ``duration`` (continuous seconds, for the latent reproduction) is the requested time clipped to
   ``[fastest, slowest]`` learned durations of the next action.
6. ``total`` = ``elapsed + duration + sum(T_later[plan class])``: the predicted fuzzy completion of
   the whole task (the commanded duration counted as crisp); ``expected_lateness`` =
   ``max(0, GMIR(total) - C_max)``, i.e. the lateness if the later actions ran at their typical
   durations before any re-planning (the planner is asked again before each action).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from imfo_runtime.timing.durations import SPEED_ORDER
from imfo_runtime.timing.errors import TimingError, format_number
from imfo_runtime.timing.fuzzy import (
    Trapezoid,
    cuts_gmir,
    intersection_cuts,
    trapezoid_gmir,
    trapezoid_membership,
)

__all__ = ["PlannerDecision", "plan_next_action"]

_Tuple5 = tuple[float, float, float, float, float]
_Quad = tuple[float, float, float, float]
# (speed, load, available, intersection cuts or None when infeasible, requested, duration)
_Candidate = tuple[str, _Tuple5, _Tuple5,
                   tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]] | None,
                   float, float]
# Class name used when an action is given as a single trapezoid (crisp-duration form).
SINGLE_CLASS = "normal"


@dataclass(frozen=True, slots=True)
class PlannerDecision:
    """The planner's answer for the next action: plain data the runtime publishes.

    Fields (times in seconds, fuzzy numbers as ``(p, m, n, q)``):
        action_index: index of the planned action in its task (as given by the caller).
        requested_time: GMIR of the intersection (or the fastest duration when infeasible).
        speed: the speed class that best matches ``requested_time``.
        duration: continuous duration for the reproduction: ``requested_time`` clipped to the
            learned range.
        feasible: False when the deadline cannot be met at any speed.
        expected_lateness: ``max(0, GMIR(total) - deadline)``.
        deadline, elapsed: as given; ``time_left = deadline - elapsed``.
        plan_speed: the class assumed for the later actions (the uniform plan, see module doc).
        available: ``A = W - sum(T_later[plan_speed])``, the time available for this action.
        intersection: corners of ``A`` intersected with ``T_next[plan_speed]``; None when empty.
        intersection_height: its height (1 when the cores overlap; 0 when empty).
        intersection_vertices: the exact membership polygon ``((t, mu), ...)``; None when empty.
        total: predicted fuzzy completion time of the whole task.
        predicted_completion: ``GMIR(total)``.
        remaining_actions: how many actions were left including this one.
    """

    action_index: int
    requested_time: float
    speed: str
    duration: float
    feasible: bool
    expected_lateness: float
    deadline: float
    elapsed: float
    time_left: float
    plan_speed: str
    available: _Quad
    intersection: _Quad | None
    intersection_height: float
    intersection_vertices: tuple[tuple[float, float], ...] | None
    total: _Quad
    predicted_completion: float
    remaining_actions: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plain data (tuples become lists)."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "intersection_vertices" and value is not None:
                value = [list(v) for v in value]
            elif isinstance(value, tuple):
                value = list(value)
            out[name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlannerDecision:
        """Inverse of :meth:`to_dict`."""
        missing = [name for name in cls.__dataclass_fields__ if name not in data]
        if missing:
            raise TimingError(f"planner decision: missing field(s) {', '.join(missing)}")
        values = dict(data)
        for name in ("available", "total", "intersection"):
            if values[name] is not None:
                values[name] = tuple(float(v) for v in values[name])
        if values["intersection_vertices"] is not None:
            values["intersection_vertices"] = tuple(
                (float(t), float(mu)) for t, mu in values["intersection_vertices"])
        return cls(**{name: values[name] for name in cls.__dataclass_fields__})


# -- tuple arithmetic: the hot path builds no objects until the record -----------------------
def _add(a: _Tuple5, b: _Tuple5) -> _Tuple5:
    if a[4] == b[4]:
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4])
    h = min(a[4], b[4])
    left = (a[1] - a[0]) / a[4] + (b[1] - b[0]) / b[4]
    right = (a[3] - a[2]) / a[4] + (b[3] - b[2]) / b[4]
    p, q = a[0] + b[0], a[3] + b[3]
    return (p, p + h * left, q - h * right, q, h)


def _load(later: Sequence[Mapping[str, _Tuple5]], speed: str) -> _Tuple5:
    """``sum(T_later[speed])``; plain sums while every height is 1 (learned durations)."""
    p = m = n = q = 0.0
    for index, action in enumerate(later):
        trap = action[speed]
        if trap[4] != 1.0:
            total: _Tuple5 = (p, m, n, q, 1.0)
            for rest in later[index:]:
                total = _add(total, rest[speed])
            return total
        p += trap[0]
        m += trap[1]
        n += trap[2]
        q += trap[3]
    return (p, m, n, q, 1.0)


def _gmir(a: _Tuple5) -> float:
    return trapezoid_gmir(a[0], a[1], a[2], a[3])


def _membership(a: _Tuple5, t: float) -> float:
    return trapezoid_membership(*a, t)


# -- input checks ------------------------------------------------------------------------------
def _check_time(name: str, value: object) -> float:
    if type(value) is not float and (not isinstance(value, numbers.Real)
                                     or isinstance(value, bool)):
        raise TimingError(f"planner: {name} {value!r}: need a finite number >= 0")
    if not math.isfinite(value) or value < 0:
        raise TimingError(f"planner: {name} {format_number(value)}: need a finite number >= 0")
    return float(value)


def _action_table(i: int, action: object) -> dict[str, _Tuple5]:
    if type(action) is Trapezoid or isinstance(action, Trapezoid):
        return {SINGLE_CLASS: (action.p, action.m, action.n, action.q, action.height)}
    if type(action) is not dict and not isinstance(action, Mapping) or not action:
        raise TimingError(f"planner: remaining[{i}]: {type(action).__name__}: need a "
                          "non-empty {speed: Trapezoid} mapping or a Trapezoid")
    table: dict[str, _Tuple5] = {}
    for speed, trap in action.items():
        if type(trap) is not Trapezoid and not isinstance(trap, Trapezoid) \
                or not isinstance(speed, str):
            raise TimingError(f"planner: remaining[{i}][{speed!r}]: {type(trap).__name__}: "
                              "need str -> Trapezoid")
        table[speed] = (trap.p, trap.m, trap.n, trap.q, trap.height)
    return table


def _normalise(remaining: Sequence[Mapping[str, Trapezoid] | Trapezoid]
               ) -> list[dict[str, _Tuple5]]:
    if (type(remaining) not in (list, tuple) and (isinstance(remaining, Mapping | Trapezoid | str)
                                                  or not isinstance(remaining, Sequence))
            or not len(remaining)):
        raise TimingError("planner: remaining: need a non-empty sequence of actions "
                          "(each {speed: Trapezoid} or a Trapezoid), next action first")
    out: list[dict[str, _Tuple5]] = []
    # A task repeats the same per-kind tables (reach, grasp, place per object): convert once.
    converted: dict[int, dict[str, _Tuple5]] = {}
    names = None
    for i, action in enumerate(remaining):
        table = converted.get(id(action))
        if table is None:
            table = converted[id(action)] = _action_table(i, action)
            if names is None:
                names = table.keys()
            elif table.keys() != names:
                raise TimingError(f"planner: remaining[{i}] speeds {sorted(table)}: need the "
                                  f"same speed classes as the next action {sorted(names)}")
        out.append(table)
    return out


def _slow_to_fast(table: Mapping[str, _Tuple5]) -> list[str]:
    if len(table) == 1:
        return list(table)

    def rank(name: str) -> tuple[float, int, str]:
        order = SPEED_ORDER.index(name) if name in SPEED_ORDER else len(SPEED_ORDER)
        return (-_gmir(table[name]), order, name)

    return sorted(table, key=rank)


def _best_matching_class(t: float, table: Mapping[str, _Tuple5], classes: Sequence[str],
                         prefer: str) -> str:
    if len(classes) == 1:
        return classes[0]
    best, best_score = prefer, None
    for name in classes:
        trap = table[name]
        # Rounded so that equal memberships / distances up to rounding tie.
        score = (-round(_membership(trap, t), 12), round(abs(_gmir(trap) - t), 12),
                 0 if name == prefer else 1)
        if best_score is None or score < best_score:
            best, best_score = name, score
    return best


# -- the decision ------------------------------------------------------------------------------
def plan_next_action(*, remaining: Sequence[Mapping[str, Trapezoid] | Trapezoid],
                     deadline: float, elapsed: float, action_index: int = 0,
                     min_duration: float | None = None) -> PlannerDecision:
    """Plan the next action of a task against its deadline (rule in the module docstring).

    Args:
        remaining: the actions not yet done, next first; each ``{speed: Trapezoid}`` (all with
            the same speed classes) or one Trapezoid (a single class, named ``"normal"``).
        deadline: ``C_max``, seconds from the task's start (>= 0).
        elapsed: real time spent on the task so far (>= 0; past the deadline is allowed).
        action_index: recorded in the decision (the planned action's index in the task).
        min_duration: the fastest duration the robot can execute, if it is above the fastest
            learned one.

    Returns:
        A :class:`PlannerDecision`; an impossible deadline gives ``feasible=False``.

    Raises:
        TimingError: malformed ``remaining``, a negative or non-finite time.
    """
    deadline = _check_time("deadline", deadline)
    elapsed = _check_time("elapsed", elapsed)
    if min_duration is not None:
        min_duration = _check_time("min_duration", min_duration)
    if (type(action_index) is not int and (not isinstance(action_index, numbers.Integral)
                                           or isinstance(action_index, bool))) \
            or action_index < 0:
        raise TimingError(f"planner: action_index {action_index!r}: need an integer >= 0")
    actions = _normalise(remaining)
    upcoming, later = actions[0], actions[1:]
    classes = _slow_to_fast(upcoming)
    time_left = deadline - elapsed
    window: _Tuple5 = ((0.0, 0.0, time_left, time_left, 1.0) if time_left >= 0.0
                       else (time_left, time_left, time_left, time_left, 1.0))
    fastest = min(trap[0] for trap in upcoming.values())
    if min_duration is not None and min_duration > fastest:
        fastest = min_duration
    slowest = max(max(trap[3] for trap in upcoming.values()), fastest)
    tolerance = 1e-9 * max(1.0, deadline)

    chosen: _Candidate | None = None
    fallback: _Candidate | None = None
    for speed in classes:
        load = _load(later, speed)
        available = _add(window, (-load[3], -load[2], -load[1], -load[0], load[4]))
        cuts = intersection_cuts(available, upcoming[speed])
        if cuts is None:
            continue
        requested = cuts_gmir(*cuts)
        duration = min(max(requested, fastest), slowest)
        if duration > cuts[1][0][1] + tolerance:
            continue  # only durations faster than the robot's fastest would fit
        candidate = (speed, load, available, cuts, requested, duration)
        if elapsed + duration + _gmir(load) <= deadline + tolerance:
            chosen = candidate
            break
        fallback = candidate
    feasible = True
    if chosen is None:
        chosen = fallback
    if chosen is None:
        feasible = False
        speed = classes[-1]
        load = _load(later, speed)
        available = _add(window, (-load[3], -load[2], -load[1], -load[0], load[4]))
        chosen = (speed, load, available, None, fastest, fastest)

    plan_speed, load, available, cuts, requested, duration = chosen
    if feasible:
        speed = _best_matching_class(requested, upcoming, classes, plan_speed)
    else:
        speed = plan_speed
    base = elapsed + duration
    total = (base + load[0], base + load[1], base + load[2], base + load[3])
    completion = base + _gmir(load)
    if cuts is None:
        corners, height, vertices = None, 0.0, None
    else:
        left, right = cuts
        corners = (left[0][1], left[-1][1], right[-1][1], right[0][1])
        height = left[-1][0]
        path = [(t, a) for a, t in left] + [(t, a) for a, t in reversed(right)]
        vertices = tuple(v for i, v in enumerate(path) if i == 0 or v != path[i - 1])
    return PlannerDecision(
        action_index=int(action_index), requested_time=requested, speed=speed,
        duration=duration, feasible=feasible,
        expected_lateness=max(0.0, completion - deadline), deadline=deadline, elapsed=elapsed,
        time_left=time_left, plan_speed=plan_speed, available=available[:4],
        intersection=corners, intersection_height=height, intersection_vertices=vertices,
        total=total, predicted_completion=completion, remaining_actions=len(actions))
