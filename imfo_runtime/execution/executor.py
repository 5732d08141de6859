"""Time-informed execution of one task on the simulated JACO (paper Sec. 3.3, steps d-e).

Before each action the planner is asked for its completion time against the task's deadline
(re-read from a :class:`Deadline` the caller may move) and the real elapsed simulation time; the
reproducer gives the learned action at that continuous duration; the trajectory's ends are fitted
onto the scene (start at the arm's actual pose, end at an IK solution at the object's actual
pre-grasp / grasp / tray pose, blended with a minimum-jerk weight); the JACO runs it with the
feed-forward servo; the time it really took feeds the next decision.

Within an action's duration:
- reach: the arm moves to the pre-grasp pose, fingers open;
- grasp: the arm moves onto the handle (its motion ends ``grasp_hold`` s before the action does);
  the fingers start closing ``close_time`` s before the end; at the end the contacts are checked;
- place: the object is lifted and carried to its tray slot (motion ends ``release_time`` s early);
  once the hand has risen ``lift_check`` m the simulated observer checks the object rose with it;
  before release it checks again; then the fingers open.
A failed check ends the task with ``success=False`` (the scenario drops and repeats it).

Events (:mod:`imfo_runtime.execution.events`) are yielded by :func:`task_events` or handed to
``emit`` by :func:`execute_task`; nothing here publishes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.disturbances import NO_DISTURBANCE, ActionDisturbance
from imfo_runtime.execution.events import (
    ActionEnded,
    ActionStarted,
    DecisionMade,
    DisturbanceApplied,
    Event,
    GraspChecked,
    LatentTrajectory,
    TaskDone,
)
from imfo_runtime.execution.feasibility import floored_durations, motion_floor
from imfo_runtime.execution.grasp import GraspCheck, GraspCriteria, GraspObserver
from imfo_runtime.execution.player import play_reference
from imfo_runtime.execution.policy import commanded_duration, matching_speed
from imfo_runtime.execution.reproducer import ReproducedAction, Reproducer, as_reproduced_action
from imfo_runtime.execution.retarget import (
    blend_endpoints,
    blend_hand_path,
    dynamic_ratio,
    scale_to_duration,
    wrap_offset,
)
from imfo_runtime.execution.sim import GraspPlan, TraySim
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
class ExecutorConfig:
    """How actions are executed (seconds, metres)."""

    duration_policy: str = "fill"
    """"fill" (scale the planner's plan onto the deadline) or "planner" (its duration as is)."""
    close_time: float = 1.6
    """The fingers start closing this long before a grasp action ends."""
    grasp_hold: float = 0.5
    """A grasp's arm motion ends this long before the action (the fingers finish closing)."""
    contact_window: float = 0.3
    """Finger contacts during this last part of a grasp count for the closing verdict."""
    release_time: float = 0.6
    """After a place's arm motion the fingers open for this long (arm still)."""
    retreat_time: float = 0.8
    """Then the open hand rises straight up for this long, clear of what is on the tray."""
    retreat_height: float = 0.10
    """How far the hand rises after a release (m)."""
    lift_check: float = 0.03
    """The lift verdict is taken once the hand has risen this much above the grasp."""
    place_clearance: float = 0.005
    """The object is released this far above its tray slot."""
    state_period: float = 0.1
    """Simulated seconds between JACO state events."""
    speed_margin: float = 0.95
    """A reference faster than this share of the speed limit is slowed to it (reported)."""
    settle_tolerance: float = 0.02
    """After an action, the arm is let catch up until within this of its command (rad)."""
    settle_max: float = 1.0
    """... for at most this long (s); the time counts in the action's real duration."""
    criteria: GraspCriteria = field(default_factory=GraspCriteria)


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


class _TaskState:
    """Mutable bookkeeping of one running task (private to the generator)."""

    def __init__(self, task: Task, sim: TraySim, deadline: Deadline) -> None:
        self.task = task
        self.start = sim.time
        self.initial_deadline = deadline.value
        self.records: list[ActionRecord] = []
        self.grasps: list[dict[str, Any]] = []
        self.placement: dict[str, float] = {}
        self.plans: dict[str, GraspPlan] = {}
        self.observer: GraspObserver | None = None
        self.failure = ""


def _fit_reference(
    sim: TraySim, step: ActionStep, rep: ReproducedAction, goal: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, float, str]:
    """The reproduced action fitted to the scene: start on the arm, end at ``goal`` (pos, rot).

    Two fits, the first that works is used:

    1. hand path: the reproduced joints give the learned hand path (FK); its ends are blended
       onto the hand's actual pose and the goal (:func:`blend_hand_path`), and IK along it,
       warm-started frame to frame from the arm's actual configuration, follows it. Used when
       that IK converges without jumps and ends on the demonstration's IK branch (the same
       configuration as IK at the goal warm-started from the learned end);
    2. joint blend: the reproduced joints, start moved onto the arm and end onto that IK
       solution (:func:`blend_endpoints`). This is what changes branch when the previous object
       left the arm on another one (the demonstrations grasp each object on its own branch).

    Returns:
        (T, 6) joint reference inside the limits, the IK position error at the goal (m), and
        which fit was used ("hand_path" or "joint_blend").
    """
    from imfo_runtime.robot import clip_to_limits, site_poses, solve_ik, solve_ik_path

    q_start = sim.servo.command.q.copy()
    joints = clip_to_limits(rep.joints)
    branch_goal = solve_ik(goal[0], target_rot=goal[1], q_init=joints[-1])
    positions, rotations = site_poses(joints)
    path_pos, path_rot = blend_hand_path(rep.times, positions, rotations,
                                         start=(sim.grip_position, sim.grip_rotation), goal=goal)
    solved = solve_ik_path(path_pos, target_rot=path_rot, q_init=q_start, tol=5e-4, rot_tol=5e-3)
    jumps = np.abs(np.diff(np.vstack([q_start, solved.q]), axis=0)).max()
    off_branch = np.abs(wrap_offset(solved.q[-1] - branch_goal.q, continuous=sim.continuous)).max()
    if (bool(solved.converged[-1]) and float(solved.position_error.max()) < 0.005
            and jumps < 0.15 and off_branch < 0.3):
        return solved.q, float(solved.position_error[-1]), "hand_path"
    fitted = blend_endpoints(rep.times, joints, q_start=q_start, q_goal=branch_goal.q,
                             continuous=sim.continuous)
    return clip_to_limits(fitted), float(branch_goal.position_error), "joint_blend"


def _grasp_id(rep: ReproducedAction, default: int) -> int:
    """The grasp id the reproduction carries (median of its grasp column), else ``default``."""
    if rep.grasp.size:
        value = int(np.rint(np.median(rep.grasp)))
        if value in (0, 1, 2):
            return value
    return int(default)


def _goal(sim: TraySim, state: _TaskState, step: ActionStep, rep: ReproducedAction,
          config: ExecutorConfig):
    if step.kind in ("reach", "grasp"):
        # The object may have moved since the last look: plan from where it stands now. The
        # grasp id is the one the reproduced action carries (the paper's RAS grasp column).
        known = state.plans.get(step.target)
        default = known.grasp_id if known is not None else sim.grasp_of_object[step.target]
        plan = sim.grasp_plan(step.target, grasp_id=_grasp_id(rep, default))
        state.plans[step.target] = plan
        point = plan.pregrasp_point if step.kind == "reach" else plan.grasp_point
        return point, plan.rotation
    return sim.place_point(step.target, clearance=config.place_clearance)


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
    state = _TaskState(task, sim, deadline)
    kinds = [s.kind for s in task.steps]
    for index, step in enumerate(task.steps):
        disturbance = disturbances[index] if index < len(disturbances) else NO_DISTURBANCE
        yield from _disturbance_events(task, index, sim, disturbance)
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
        outcome = yield from _run_action(task, index, step, rep, duration, speed, disturbance,
                                         sim, state, config, pacer)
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


def _hold_time(kind: str, config: ExecutorConfig) -> float:
    return {"reach": 0.0, "grasp": config.grasp_hold,
            "place": config.release_time + config.retreat_time}[kind]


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
        floors.append(max(motion + _hold_time(step.kind, config), _fastest(reproducer, step) or 0.0))
        q_prev = joints[-1]
    return floors


def _fastest(reproducer: Reproducer, step: ActionStep) -> float | None:
    fastest = getattr(reproducer, "fastest_duration", None)
    return None if fastest is None else float(fastest(step))


def _disturbance_events(task: Task, index: int, sim: TraySim, disturbance: ActionDisturbance):
    for name, amount in disturbance.labels:
        yield DisturbanceApplied(task.task_id, index, sim.time, name, float(amount))


def _run_action(task, index, step, rep, duration, speed, disturbance, sim, state, config, pacer):
    """Fit, then run one action; returns (ik_error, actual, run_duration, final_error)."""
    from imfo_runtime.robot import FINGER_OPEN

    started = sim.time
    goal = _goal(sim, state, step, rep, config)
    fitted, ik_error, fit = _fit_reference(sim, step, rep, goal)
    hold = _hold_time(step.kind, config)
    motion = max(duration - hold, 0.25 * duration)
    times = scale_to_duration(rep.times, motion)
    ratio = dynamic_ratio(times, fitted, speed_limit=sim.speed_limit,
                          accel_limit=sim.accel_limit) / config.speed_margin
    if ratio > 1.0:
        # Too fast for the JACO after fitting to the scene: run it as fast as allowed, report it.
        motion *= ratio
        times = scale_to_duration(rep.times, motion)
    run_duration = motion + hold
    yield ActionStarted(task.task_id, index, step.kind, step.target, sim.time, duration,
                        run_duration, speed)
    closure = state.plans[step.target].finger_closure if step.target in state.plans else 1.35
    rate = disturbance.rate_factor
    if step.kind == "reach":
        yield from play_reference(sim, times, fitted, fingers=lambda _t: FINGER_OPEN,
                                  rate_factor=rate, state_period=config.state_period, pacer=pacer)
    elif step.kind == "grasp":
        yield from _grasp_action(task, index, step, times, fitted, hold, closure, disturbance,
                                 sim, state, config, pacer)
    else:
        yield from _place_action(task, index, step, times, fitted, closure, rate, sim, state,
                                 config, pacer)
    settle = 0.0
    if not state.failure and sim.tracking_error() > config.settle_tolerance:
        before = sim.time
        yield from _settle(sim, config, pacer)
        settle = sim.time - before
    return ik_error, sim.time - started, run_duration, sim.tracking_error(), fit, settle


def _settle(sim: TraySim, config: ExecutorConfig, pacer):
    """Hold the last command until the arm is within ``settle_tolerance`` (at most settle_max)."""
    q = sim.servo.command.q.copy()
    steps = max(int(round(0.05 / sim.dt)), 1)
    waited = 0.0
    while sim.tracking_error() > config.settle_tolerance and waited < config.settle_max:
        yield from play_reference(sim, np.array([0.0, steps * sim.dt]), np.stack([q, q]),
                                  fingers=lambda _t: None, state_period=config.state_period,
                                  pacer=pacer)
        waited += steps * sim.dt


def _grasp_action(task, index, step, times, fitted, hold, closure, disturbance, sim, state,
                  config, pacer):
    from imfo_runtime.robot import FINGER_OPEN

    motion = float(times[-1])
    close_from = motion + hold - config.close_time
    window_from = motion + hold - config.contact_window
    rate = disturbance.rate_factor
    bumped = [disturbance.bump is None]
    observer = GraspObserver(sim.model, body_id=sim.object_body(step.target),
                             grip_site=sim.indices.grip_site, criteria=config.criteria)

    def fingers(t_ref: float):
        return closure if t_ref >= close_from else FINGER_OPEN

    def watch(t_ref: float) -> bool:
        if not bumped[0] and t_ref >= close_from:
            sim.displace_object(step.target, np.asarray(disturbance.bump))
            bumped[0] = True
        if t_ref >= window_from:
            observer.watch(sim.data)
        return False

    yield from play_reference(sim, times, fitted, fingers=fingers, rate_factor=rate,
                              state_period=config.state_period, pacer=pacer, watch=watch)
    if hold > 0:
        yield from play_reference(sim, np.array([motion, motion + hold]),
                                  np.stack([fitted[-1]] * 2), fingers=fingers, rate_factor=rate,
                                  state_period=config.state_period, pacer=pacer, watch=watch)
    verdict = observer.closed(sim.data)
    state.observer = observer
    if not verdict.success:
        yield _grasp_event(task, index, step, sim, verdict, state)


def _grasp_event(task, index, step, sim, verdict: GraspCheck, state: _TaskState) -> GraspChecked:
    state.grasps.append({"step": index, "target": step.target, **verdict.to_dict()})
    if not verdict.success and not state.failure:
        state.failure = f"grasp of {step.target} failed: {verdict.reason}"
    return GraspChecked(task.task_id, index, step.target, sim.time, verdict.success,
                        verdict.fingers_in_contact, verdict.lifted_by, verdict.hand_distance,
                        verdict.reason)


def _place_action(task, index, step, times, fitted, closure, rate, sim, state, config, pacer):
    from imfo_runtime.robot import FINGER_OPEN

    observer = state.observer
    if observer is None or state.failure:
        raise InputError(f"place of {step.target}: no grasp of it came before in this task")
    start_z = sim.grip_position[2]
    motion = float(times[-1])
    checked = [False]

    def watch(t_ref: float) -> bool:
        if checked[0]:
            return False
        if sim.data.site_xpos[sim.indices.grip_site][2] - start_z >= config.lift_check or \
                t_ref >= 0.5 * motion:
            checked[0] = True
            verdict = observer.check(sim.data)
            pending.append(verdict)
            return not verdict.success
        return False

    pending: list[GraspCheck] = []
    for event in play_reference(sim, times, fitted, fingers=lambda _t: closure, rate_factor=rate,
                                state_period=config.state_period, pacer=pacer, watch=watch):
        yield event
        while pending:
            yield _grasp_event(task, index, step, sim, pending.pop(0), state)
    while pending:
        yield _grasp_event(task, index, step, sim, pending.pop(0), state)
    if state.failure:
        return
    final = observer.check(sim.data)
    if final.fingers_in_contact < config.criteria.min_fingers or final.slip > 2 * config.criteria.max_slip:
        yield _grasp_event(task, index, step, sim, GraspCheck(
            False, final.fingers_in_contact, final.lifted_by, final.slip, final.hand_distance,
            f"object lost before release: {final.reason}"), state)
        return
    release = config.release_time
    yield from play_reference(sim, np.array([motion, motion + release]),
                              np.stack([fitted[-1]] * 2), fingers=lambda _t: FINGER_OPEN,
                              rate_factor=rate, state_period=config.state_period, pacer=pacer)
    yield from _retreat(sim, config, pacer, rate)
    from imfo_runtime.robot import TRAY_SLOTS

    state.placement[step.target] = float(np.linalg.norm(
        sim.object_position(step.target)[:2] - np.asarray(TRAY_SLOTS[step.target])[:2]))
    state.observer = None


def _retreat(sim: TraySim, config: ExecutorConfig, pacer, rate: float):
    """Lift the open hand straight up (min-jerk in joint space between IK end points)."""
    from imfo_runtime.execution.retarget import minimum_jerk
    from imfo_runtime.robot import FINGER_OPEN, solve_ik

    if config.retreat_time <= 0.0:
        return
    q_now = sim.servo.command.q.copy()
    above = sim.grip_position + np.array([0.0, 0.0, config.retreat_height])
    q_up = solve_ik(above, target_rot=sim.grip_rotation, q_init=q_now, restarts=0).q
    times = np.linspace(0.0, config.retreat_time, 20)
    weights = minimum_jerk(times / config.retreat_time)[:, None]
    yield from play_reference(sim, times, q_now + weights * (q_up - q_now),
                              fingers=lambda _t: FINGER_OPEN, rate_factor=rate,
                              state_period=config.state_period, pacer=pacer)


def _finish(state: _TaskState, sim: TraySim, deadline: Deadline):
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
