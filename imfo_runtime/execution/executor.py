"""Time-informed execution of one task on the simulated JACO (paper Sec. 3.3, steps d-e).

Before each action the planner is asked for its completion time against the task's deadline
(re-read from a :class:`Deadline` the caller may move; a forced speed class from a
:class:`SpeedOverride` restricts it to that class) and the real elapsed simulation time; the
reproducer gives the learned action at that continuous duration; the trajectory's ends are fitted
onto the scene (start at the arm's actual pose, end at an IK solution at the object's actual
pre-grasp / grasp / tray pose, blended with a minimum-jerk weight); the JACO runs it with the
feed-forward servo; the time it really took feeds the next decision.

What happens inside one action (fitting, finger phases, grasp checks) is in
:mod:`imfo_runtime.execution.actions`. A failed grasp check ends the task with
``success=False`` (the scenario drops and repeats it). Before planning, each remaining action's
fuzzy durations are raised to what the JACO can physically do from where it will be
(:func:`duration_floors`).

Live re-timing: while an action's arm motion runs, the deadline and the speed view are polled
every ``ExecutorConfig.retime_check_period`` s; when either moved, the planner's decision for
*this* action is re-made as if the new values had been known at its start, and the rest of the
motion is re-timed to the new finish (:mod:`imfo_runtime.execution.retiming`: the shape from the
latent model at the new speed, position, velocity and acceleration continuous, inside the
limits; a finish too early for the limits gets the fastest feasible one, flagged). A
:class:`~imfo_runtime.execution.events.Retimed` event reports it.

Events (:mod:`imfo_runtime.execution.events`) are yielded by :func:`task_events` or handed to
``emit`` by :func:`execute_task`; nothing here publishes.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclasses_field
from typing import Any, NamedTuple, Protocol

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.actions import TaskState, disturbance_events, run_action
from imfo_runtime.execution.config import ExecutorConfig, hold_time
from imfo_runtime.execution.disturbances import NO_DISTURBANCE, ActionDisturbance
from imfo_runtime.execution.events import (
    ActionEnded,
    DecisionMade,
    Event,
    LatentReproduced,
    TaskDone,
)
from imfo_runtime.execution.feasibility import floored_durations, motion_floor
from imfo_runtime.execution.live_retiming import Replanned
from imfo_runtime.execution.outcome import (
    REPEATABLE_REASONS,
    object_outcomes,
    object_poses,
    reason_of,
)
from imfo_runtime.execution.player import play_reference
from imfo_runtime.execution.policy import commanded_duration, matching_speed
from imfo_runtime.execution.reproducer import Reproducer, as_reproduced_action
from imfo_runtime.execution.sim import TraySim
from imfo_runtime.execution.task import ActionStep, Deadline, Task
from imfo_runtime.robot import TRAY_SLOTS
from imfo_runtime.timing.planner import plan_next_action

__all__ = [
    "SPEED_CLASSES",
    "ActionRecord",
    "ExecutorConfig",
    "SpeedOverride",
    "SpeedView",
    "TaskResult",
    "duration_floors",
    "execute_task",
    "task_events",
]

SPEED_CLASSES = ("low", "normal", "high")


class SpeedView(Protocol):
    """What the executor reads of a forced speed: a class (None: the planner picks) and a scale
    of the joint speed limits (``cmd/speed``'s ``speed`` and ``speed_scale``)."""

    @property
    def speed(self) -> str | None:  # pragma: no cover - protocol
        ...

    @property
    def speed_scale(self) -> float:  # pragma: no cover - protocol
        ...


class SpeedOverride:
    """A forced speed class and joint-speed scale the caller may change mid-task (thread-safe).

    Args:
        speed: "low", "normal", "high" or None (the planner picks).
        speed_scale: share of the JACO's joint speed limits the executor may use, in (0, 1].
    """

    def __init__(self, speed: str | None = None, *, speed_scale: float = 1.0) -> None:
        self._lock = threading.Lock()
        self._value = self._checked(speed, speed_scale)

    @staticmethod
    def _checked(speed: str | None, speed_scale: float) -> tuple[str | None, float]:
        if speed is not None and speed not in SPEED_CLASSES:
            raise InputError(f"speed {speed!r} is not one of {', '.join(SPEED_CLASSES)} or None")
        scale = float(speed_scale)
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            raise InputError(f"speed_scale {speed_scale!r} is not in (0, 1]")
        return speed, scale

    @property
    def speed(self) -> str | None:
        """The forced class (None: the planner picks)."""
        with self._lock:
            return self._value[0]

    @property
    def speed_scale(self) -> float:
        """The share of the joint speed limits to use."""
        with self._lock:
            return self._value[1]

    def set(self, speed: str | None, *, speed_scale: float = 1.0) -> None:
        """Force ``speed`` (None: free again) and the limit scale; a running action re-times."""
        value = self._checked(speed, speed_scale)
        with self._lock:
            self._value = value

    def __repr__(self) -> str:
        speed, scale = self._value
        return f"SpeedOverride({speed!r}, speed_scale={scale:g})"


@dataclass(frozen=True)
class ActionRecord:
    """What happened to one action: planned, commanded and real durations, speed, errors."""

    step: int
    kind: str
    target: str
    planner_requested: float
    planner_speed: str
    feasible: bool
    expected_lateness: float
    requested_duration: float
    commanded_duration: float
    actual_duration: float
    speed: str
    delay_before: float
    rate_factor: float
    ik_error: float
    final_error: float
    fit: str
    """How the reproduction was fitted to the scene: "hand_path" or "joint_blend"."""
    settle_time: float
    """Seconds spent after the commanded duration waiting for the arm to catch up."""
    retimed: int = 0
    """How many times the action was re-timed mid-motion (deadline or speed moved)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class TaskResult:
    """The outcome of one task: deadline vs real time, per-action records, grasp verdicts."""

    task_id: str
    success: bool
    failure: str
    initial_deadline: float
    deadline: float
    actual_time: float
    actions: tuple[ActionRecord, ...]
    grasps: tuple[dict[str, Any], ...]
    placement_errors: dict[str, float]
    reasons: tuple[str, ...] = ()
    """Every failure of the task in order (the first is ``failure``)."""
    knocked: tuple[str, ...] = ()
    """Objects an action knocked (moved or tipped while it acted on another)."""
    objects: dict[str, dict[str, Any]] = dataclasses_field(default_factory=dict)
    """Object -> its pose, distance to its tray slot, tilt, on_slot at the task's end."""

    @property
    def reason(self) -> str:
        """The first failure's code ("" on success)."""
        return reason_of(self.failure)

    @property
    def repeatable(self) -> bool:
        """Failed with a grasp missed or an object dropped (the paper repeats such a tray)."""
        return self.reason in REPEATABLE_REASONS

    @property
    def lateness(self) -> float:
        """actual - deadline (s; negative: early)."""
        return self.actual_time - self.deadline

    @property
    def feasible(self) -> bool:
        """Every decision of the task was feasible."""
        return all(a.feasible for a in self.actions)

    def to_dict(self) -> dict[str, Any]:
        """Plain data."""
        return {
            "task_id": self.task_id, "success": self.success, "failure": self.failure,
            "initial_deadline": self.initial_deadline, "deadline": self.deadline,
            "actual_time": self.actual_time, "lateness": self.lateness, "feasible": self.feasible,
            "actions": [a.to_dict() for a in self.actions], "grasps": list(self.grasps),
            "placement_errors": dict(self.placement_errors), "reason": self.reason,
            "reasons": list(self.reasons), "knocked": list(self.knocked),
            "objects": dict(self.objects),
        }


def task_events(
    task: Task,
    *,
    reproducer: Reproducer,
    durations: Any,
    sim: TraySim,
    deadline: Deadline,
    disturbances: Sequence[ActionDisturbance] = (),
    config: ExecutorConfig = ExecutorConfig(),
    pacer: Callable[[float], None] | None = None,
    planner: Callable[..., Any] | None = None,
    speed: SpeedView | None = None,
) -> Iterator[Event]:
    """Run ``task`` and yield its events; the last one is a :class:`TaskDone`.

    Args:
        task: the steps to run (e.g. ``object_task("cup_1")`` or ``tray_task()``).
        reproducer: (step, duration) -> trajectory (the latent model by default in the scenario).
        durations: a :class:`imfo_runtime.timing.DurationTable` (fuzzy durations per kind/speed).
        sim: the simulated work cell (advanced in place).
        deadline: seconds from the task's start; read before every action and polled during
            its motion (a change re-times the rest of that action, ``config.retime``).
        disturbances: one :class:`ActionDisturbance` per step (missing ones: none).
        config: execution settings.
        pacer: called with the simulation time every state period (real-time pacing).
        planner: the planning function (default :func:`imfo_runtime.timing.plan_next_action`).
        speed: a forced speed class and joint-speed scale (:class:`SpeedOverride`, or any
            object with ``speed`` and ``speed_scale``), read and polled like ``deadline``;
            None: the planner picks, full limits.

    The generator's return value (``StopIteration.value``) is the :class:`TaskResult`; the
    :class:`TaskDone` event carries the same figures.
    """
    if planner is None:
        planner = plan_next_action
    state = TaskState(task, sim, deadline)
    for index, step in enumerate(task.steps):
        disturbance = disturbances[index] if index < len(disturbances) else NO_DISTURBANCE
        yield from disturbance_events(task, index, sim, disturbance)
        if disturbance.delay_before > 0:
            yield from play_reference(
                sim, np.array([0.0, disturbance.delay_before]),
                np.stack([sim.servo.command.q] * 2), fingers=lambda _t: None,
                state_period=config.state_period, pacer=pacer)
        planning = _ActionPlanning(task=task, index=index, reproducer=reproducer,
                                   durations=durations, sim=sim, config=config, planner=planner,
                                   elapsed=sim.time - state.start)
        seen = _read_live(deadline, speed)
        plan = planning.decide(*seen)
        yield DecisionMade(task.task_id, index, step.kind, step.target, sim.time, seen[0],
                           planning.elapsed, plan.record)
        duration = plan.duration
        rep = as_reproduced_action(reproducer(step, duration), requested=duration)
        yield LatentReproduced(
            task.task_id, index, step.kind, step.target, rep.times.tolist(), rep.hls.tolist(),
            rep.rls.tolist(), rep.variance.tolist(), rep.requested_duration,
            rep.achieved_duration)
        live = None if config.retime == "off" else _LiveTiming(
            planning, deadline, speed, seen=seen, period=config.retime_check_period)
        outcome = yield from run_action(
            task, index, step, rep, duration=duration, speed=plan.speed, disturbance=disturbance,
            sim=sim, state=state, config=config, pacer=pacer, reproducer=reproducer, live=live,
            speed_scale=seen[2])
        final = plan if live is None or live.last is None else live.last
        decision = final.decision
        state.records.append(ActionRecord(
            step=index, kind=step.kind, target=step.target,
            planner_requested=float(decision.requested_time), planner_speed=str(decision.speed),
            feasible=bool(decision.feasible) and outcome.retime_feasible,
            expected_lateness=float(decision.expected_lateness),
            requested_duration=outcome.requested_duration,
            commanded_duration=outcome.run_duration, actual_duration=outcome.actual_duration,
            speed=outcome.speed, delay_before=disturbance.delay_before,
            rate_factor=disturbance.rate_factor, ik_error=outcome.ik_error,
            final_error=outcome.final_error, fit=outcome.fit, settle_time=outcome.settle_time,
            retimed=outcome.retimed))
        yield ActionEnded(task.task_id, index, step.kind, step.target, sim.time,
                          outcome.requested_duration, outcome.actual_duration, outcome.final_error,
                          success=not outcome.reason, reason=outcome.reason)
        if state.failure:
            break
    return (yield from _finish(state, sim, deadline))


class _Plan(NamedTuple):
    decision: Any
    duration: float
    speed: str
    record: dict[str, Any]


def _read_live(deadline: Deadline, speed: SpeedView | None) -> tuple[float, str | None, float]:
    """(deadline, forced class, speed scale) as they stand now."""
    if speed is None:
        return float(deadline.value), None, 1.0
    return float(deadline.value), speed.speed, float(getattr(speed, "speed_scale", 1.0))


class _ActionPlanning:
    """The planner's inputs for one action, kept so that its decision can be re-made mid-action
    (as if the new deadline or speed had been known at the action's start)."""

    def __init__(self, *, task: Task, index: int, reproducer: Reproducer, durations: Any,
                 sim: TraySim, config: ExecutorConfig, planner: Callable[..., Any],
                 elapsed: float) -> None:
        self.index = index
        self.steps = task.steps[index:]
        self.reproducer = reproducer
        self.durations = durations
        self.sim = sim
        self.config = config
        self.planner = planner
        self.elapsed = elapsed
        self.q_from = sim.servo.command.q.copy()
        self._floors: dict[float, list[float]] = {}

    def floors(self, speed_scale: float) -> list[float]:
        if speed_scale not in self._floors:
            self._floors[speed_scale] = duration_floors(
                self.reproducer, self.steps, self.sim, self.config, speed_scale=speed_scale,
                q_from=self.q_from)
        return self._floors[speed_scale]

    def decide(self, deadline: float, speed: str | None, speed_scale: float) -> _Plan:
        """The planner's decision and the commanded duration under these live values."""
        floors = self.floors(speed_scale)
        remaining = floored_durations(self.durations.task([s.kind for s in self.steps]), floors)
        forced = speed if speed is not None and all(speed in r for r in remaining) else None
        if forced is not None:
            # A forced class holds for the rest of the task (as the planner node does it).
            remaining = tuple({forced: r[forced]} for r in remaining)
        min_duration = floors[0] or None
        decision = self.planner(remaining=remaining, deadline=deadline, elapsed=self.elapsed,
                                action_index=self.index, min_duration=min_duration)
        duration = commanded_duration(decision, remaining[0], policy=self.config.duration_policy,
                                      min_duration=min_duration)
        executed = matching_speed(duration, remaining[0])
        record = decision.to_dict()
        record.update(commanded_duration=duration, executed_speed=executed,
                      policy=self.config.duration_policy, forced_speed=forced,
                      speed_scale=speed_scale)
        return _Plan(decision, duration, executed, record)


class _LiveTiming:
    """What a running action polls: have the deadline or the speed view moved since its plan?"""

    def __init__(self, planning: _ActionPlanning, deadline: Deadline, speed: SpeedView | None, *,
                 seen: tuple[float, str | None, float], period: float) -> None:
        self.planning = planning
        self.deadline = deadline
        self.speed = speed
        self.seen = seen
        self.period = float(period)
        self.last: _Plan | None = None
        self._next = -math.inf

    def poll(self, sim_time: float) -> bool:
        """True when a value moved (checked at most every ``period`` simulated seconds)."""
        if sim_time < self._next - 1e-12:
            return False
        self._next = sim_time + self.period
        return _read_live(self.deadline, self.speed) != self.seen

    def replan(self, sim: TraySim, task: Task, step: ActionStep) -> Replanned:
        """Re-make the action's decision with the values now (they count as seen from here)."""
        previous, now = self.seen, _read_live(self.deadline, self.speed)
        self.seen = now
        plan = self.planning.decide(*now)
        reason = "+".join(name for name, old, new in zip(("deadline", "speed", "speed_scale"),
                                                         previous, now, strict=True) if old != new)
        plan.record.update(replan=True, reason=reason)
        self.last = plan
        event = DecisionMade(task.task_id, self.planning.index, step.kind, step.target, sim.time,
                             now[0], self.planning.elapsed, plan.record)
        return Replanned(duration=plan.duration, speed=plan.speed, speed_scale=now[2],
                         reason=reason, previous_deadline=previous[0], deadline=now[0],
                         forced_speed=now[1], action_elapsed=self.planning.elapsed, event=event)


def duration_floors(reproducer: Reproducer, steps: Sequence[ActionStep], sim: TraySim,
                    config: ExecutorConfig = ExecutorConfig(), *, speed_scale: float = 1.0,
                    q_from: np.ndarray | None = None) -> list[float]:
    """Physical lower bounds (s) of the durations of ``steps``, run from the arm's pose now.

    Each is the minimum-jerk bound (:func:`motion_floor`) of the larger of the joint motion the
    demonstration makes and the one from where the arm will be (the previous step's
    demonstrated end; the arm's command, or ``q_from``, for the first), plus the action's
    finger phases; and at least the reproducer's ``fastest_duration`` when it has one (divided
    by ``speed_scale``: the share of the speed limits that may be used). Without
    ``reference_joints`` only the latter (or 0).
    """
    scale = float(speed_scale)
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return [(_fastest(reproducer, step) or 0.0) / scale for step in steps]
    q_prev = sim.servo.command.q.copy() if q_from is None else np.asarray(q_from, dtype=float)
    speed_limit = sim.speed_limit * scale
    floors = []
    for step in steps:
        joints = np.asarray(reference(step), dtype=float)
        motion = max(motion_floor(q_prev, joints[-1], speed_limit=speed_limit,
                                  accel_limit=sim.accel_limit, continuous=sim.continuous,
                                  margin=config.speed_margin),
                     motion_floor(joints[0], joints[-1], speed_limit=speed_limit,
                                  accel_limit=sim.accel_limit, continuous=sim.continuous,
                                  margin=config.speed_margin))
        floors.append(max(motion + hold_time(step.kind, config),
                          (_fastest(reproducer, step) or 0.0) / scale))
        q_prev = joints[-1]
    return floors


def _fastest(reproducer: Reproducer, step: ActionStep) -> float | None:
    fastest = getattr(reproducer, "fastest_duration", None)
    return None if fastest is None else float(fastest(step))


def _finish(state: TaskState, sim: TraySim, deadline: Deadline):
    actual = sim.time - state.start
    reasons = tuple([state.failure] if state.failure else []) + tuple(state.judged)
    objects = {name: outcome.to_dict() for name, outcome in object_outcomes(
        object_poses(sim), _slots_of(sim)).items()}
    result = TaskResult(
        task_id=state.task.task_id, success=not reasons, failure=reasons[0] if reasons else "",
        initial_deadline=state.initial_deadline, deadline=deadline.value, actual_time=actual,
        actions=tuple(state.records), grasps=tuple(state.grasps),
        placement_errors=dict(state.placement), reasons=reasons, knocked=tuple(state.knocked),
        objects=objects)
    yield TaskDone(
        task_id=result.task_id, t=sim.time, success=result.success, deadline=result.deadline,
        actual_time=actual, lateness=result.lateness, speeds=[a.speed for a in state.records],
        requested=[a.requested_duration for a in state.records],
        actual=[a.actual_duration for a in state.records], feasible=result.feasible,
        failure=result.failure, reason=result.reason, reasons=list(reasons), objects=objects)
    return result


def _slots_of(sim: Any) -> dict[str, np.ndarray]:
    """The tray slots of ``sim``'s world (a fleet arm's are its cell's, extra objects too)."""
    return dict(getattr(getattr(sim, "fleet", sim), "slots", TRAY_SLOTS))


def execute_task(
    task: Task,
    *,
    reproducer: Reproducer,
    durations: Any,
    sim: TraySim,
    deadline: Deadline | float,
    emit: Callable[[Event], None] | None = None,
    disturbances: Sequence[ActionDisturbance] = (),
    config: ExecutorConfig = ExecutorConfig(),
    pacer: Callable[[float], None] | None = None,
    planner: Callable[..., Any] | None = None,
    speed: SpeedView | None = None,
) -> TaskResult:
    """Run ``task`` to its end, handing every event to ``emit``; return the :class:`TaskResult`.

    Same arguments as :func:`task_events`; ``deadline`` may be a plain number of seconds.
    """
    handle = deadline if isinstance(deadline, Deadline) else Deadline(deadline)
    events = task_events(task, reproducer=reproducer, durations=durations, sim=sim,
                         deadline=handle, disturbances=disturbances, config=config, pacer=pacer,
                         planner=planner, speed=speed)
    while True:
        try:
            event = next(events)
        except StopIteration as stop:
            return stop.value
        if emit is not None:
            emit(event)
