"""Time-informed execution of one task on the simulated JACO (paper Sec. 3.3, steps d-e).

Before each action the planner is asked for its completion time against the task's deadline
(re-read from a :class:`Deadline` the caller may move) and the real elapsed simulation time; the
reproducer gives the learned action at that continuous duration; the trajectory's ends are fitted
onto the scene (start at the arm's actual pose, end at an IK solution at the object's actual
pre-grasp / grasp / tray pose, blended with a minimum-jerk weight); the JACO runs it with the
feed-forward servo; the time it really took feeds the next decision.

What happens inside one action (fitting, finger phases, grasp checks) is in
:mod:`imfo_runtime.execution.actions`. A failed grasp check ends the task with
``success=False`` (the scenario drops and repeats it). Before planning, each remaining action's
fuzzy durations are raised to what the JACO can physically do from where it will be
(:func:`duration_floors`).

Events (:mod:`imfo_runtime.execution.events`) are yielded by :func:`task_events` or handed to
``emit`` by :func:`execute_task`; nothing here publishes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from imfo_runtime.execution.actions import TaskState, disturbance_events, run_action
from imfo_runtime.execution.config import ExecutorConfig, hold_time
from imfo_runtime.execution.disturbances import NO_DISTURBANCE, ActionDisturbance
from imfo_runtime.execution.events import (
    ActionEnded,
    DecisionMade,
    Event,
    LatentTrajectory,
    TaskDone,
)
from imfo_runtime.execution.feasibility import floored_durations, motion_floor
from imfo_runtime.execution.player import play_reference
from imfo_runtime.execution.policy import commanded_duration, matching_speed
from imfo_runtime.execution.reproducer import Reproducer, as_reproduced_action
from imfo_runtime.execution.sim import TraySim
from imfo_runtime.execution.task import ActionStep, Deadline, Task

__all__ = [
    "ActionRecord",
    "ExecutorConfig",
    "TaskResult",
    "duration_floors",
    "execute_task",
    "task_events",
]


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
            "placement_errors": dict(self.placement_errors),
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
) -> Iterator[Event]:
    """Run ``task`` and yield its events; the last one is a :class:`TaskDone`.

    Args:
        task: the steps to run (e.g. ``object_task("cup_1")`` or ``tray_task()``).
        reproducer: (step, duration) -> trajectory (the latent model by default in the scenario).
        durations: a :class:`imfo_runtime.timing.DurationTable` (fuzzy durations per kind/speed).
        sim: the simulated work cell (advanced in place).
        deadline: seconds from the task's start; re-read before every action.
        disturbances: one :class:`ActionDisturbance` per step (missing ones: none).
        config: execution settings.
        pacer: called with the simulation time every state period (real-time pacing).
        planner: the planning function (default :func:`imfo_runtime.timing.plan_next_action`).

    The generator's return value (``StopIteration.value``) is the :class:`TaskResult`; the
    :class:`TaskDone` event carries the same figures.
    """
    if planner is None:
        from imfo_runtime.timing import plan_next_action as planner
    state = TaskState(task, sim, deadline)
    kinds = [s.kind for s in task.steps]
    for index, step in enumerate(task.steps):
        disturbance = disturbances[index] if index < len(disturbances) else NO_DISTURBANCE
        yield from disturbance_events(task, index, sim, disturbance)
        if disturbance.delay_before > 0:
            yield from play_reference(
                sim, np.array([0.0, disturbance.delay_before]),
                np.stack([sim.servo.command.q] * 2), fingers=lambda _t: None,
                state_period=config.state_period, pacer=pacer)
        floors = duration_floors(reproducer, task.steps[index:], sim, config)
        remaining = floored_durations(durations.task(kinds[index:]), floors)
        elapsed = sim.time - state.start
        min_duration = floors[0] or None
        decision = planner(remaining=remaining, deadline=deadline.value, elapsed=elapsed,
                           action_index=index, min_duration=min_duration)
        duration = commanded_duration(decision, remaining[0], policy=config.duration_policy,
                                      min_duration=min_duration)
        speed = matching_speed(duration, remaining[0])
        record = decision.to_dict()
        record.update(commanded_duration=duration, executed_speed=speed,
                      policy=config.duration_policy)
        yield DecisionMade(task.task_id, index, step.kind, step.target, sim.time,
                           deadline.value, elapsed, record)
        rep = as_reproduced_action(reproducer(step, duration), requested=duration)
        yield LatentTrajectory(
            task.task_id, index, step.kind, step.target, rep.times.tolist(), rep.hls.tolist(),
            rep.rls.tolist(), rep.variance.tolist(), rep.requested_duration,
            rep.achieved_duration)
        outcome = yield from run_action(
            task, index, step, rep, duration=duration, speed=speed, disturbance=disturbance,
            sim=sim, state=state, config=config, pacer=pacer, reproducer=reproducer)
        ik_error, actual, run_duration, final_error, fit, settle = outcome
        state.records.append(ActionRecord(
            step=index, kind=step.kind, target=step.target,
            planner_requested=float(decision.requested_time), planner_speed=str(decision.speed),
            feasible=bool(decision.feasible), expected_lateness=float(decision.expected_lateness),
            requested_duration=duration, commanded_duration=run_duration, actual_duration=actual,
            speed=speed, delay_before=disturbance.delay_before,
            rate_factor=disturbance.rate_factor, ik_error=ik_error, final_error=final_error,
            fit=fit, settle_time=settle))
        yield ActionEnded(task.task_id, index, step.kind, step.target, sim.time, duration,
                          actual, final_error)
        if state.failure:
            break
    return (yield from _finish(state, sim, deadline))


def duration_floors(reproducer: Reproducer, steps: Sequence[ActionStep], sim: TraySim,
                    config: ExecutorConfig = ExecutorConfig()) -> list[float]:
    """Physical lower bounds (s) of the durations of ``steps``, run from the arm's pose now.

    Each is the minimum-jerk bound (:func:`motion_floor`) of the larger of the joint motion the
    demonstration makes and the one from where the arm will be (the previous step's
    demonstrated end; the arm's command for the first), plus the action's finger phases; and at
    least the reproducer's ``fastest_duration`` when it has one. Without ``reference_joints``
    only the latter (or 0).
    """
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return [_fastest(reproducer, step) or 0.0 for step in steps]
    q_prev = sim.servo.command.q.copy()
    floors = []
    for step in steps:
        joints = np.asarray(reference(step), dtype=float)
        motion = max(motion_floor(q_prev, joints[-1], speed_limit=sim.speed_limit,
                                  accel_limit=sim.accel_limit, continuous=sim.continuous,
                                  margin=config.speed_margin),
                     motion_floor(joints[0], joints[-1], speed_limit=sim.speed_limit,
                                  accel_limit=sim.accel_limit, continuous=sim.continuous,
                                  margin=config.speed_margin))
        floors.append(max(motion + hold_time(step.kind, config), _fastest(reproducer, step) or 0.0))
        q_prev = joints[-1]
    return floors


def _fastest(reproducer: Reproducer, step: ActionStep) -> float | None:
    fastest = getattr(reproducer, "fastest_duration", None)
    return None if fastest is None else float(fastest(step))


def _finish(state: TaskState, sim: TraySim, deadline: Deadline):
    actual = sim.time - state.start
    result = TaskResult(
        task_id=state.task.task_id, success=not state.failure, failure=state.failure,
        initial_deadline=state.initial_deadline, deadline=deadline.value, actual_time=actual,
        actions=tuple(state.records), grasps=tuple(state.grasps),
        placement_errors=dict(state.placement))
    yield TaskDone(
        task_id=result.task_id, t=sim.time, success=result.success, deadline=result.deadline,
        actual_time=actual, lateness=result.lateness, speeds=[a.speed for a in state.records],
        requested=[a.requested_duration for a in state.records],
        actual=[a.actual_duration for a in state.records], feasible=result.feasible,
        failure=result.failure)
    return result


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
) -> TaskResult:
    """Run ``task`` to its end, handing every event to ``emit``; return the :class:`TaskResult`.

    Same arguments as :func:`task_events`; ``deadline`` may be a plain number of seconds.
    """
    handle = deadline if isinstance(deadline, Deadline) else Deadline(deadline)
    events = task_events(task, reproducer=reproducer, durations=durations, sim=sim,
                         deadline=handle, disturbances=disturbances, config=config, pacer=pacer,
                         planner=planner)
    while True:
        try:
            event = next(events)
        except StopIteration as stop:
            return stop.value
        if emit is not None:
            emit(event)
