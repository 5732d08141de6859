"""One action on the simulated JACO: fit the reproduction to the scene, run it, watch the grasp.

Within an action's duration:
- reach: the arm moves to the pre-grasp pose, fingers open;
- grasp: the arm moves onto the handle (its motion ends ``grasp_hold`` s before the action does);
  the fingers start closing ``close_time`` s before the end; contacts during the last
  ``contact_window`` s give the closing verdict;
- place: the object is lifted straight up (``place_lift``), then carried along the learned path
  to its tray slot; once the hand has risen ``lift_check`` m the simulated observer checks the
  grasped point rose with it; before release it checks again; then the fingers open
  (``release_time``) and the open hand rises clear (``retreat_time``).
A failed check sets the task's failure (the executor ends the task).

While the arm motion runs, a live timing handed in by the executor is polled; when the deadline
or the speed moved, the decision is re-made and the rest of the motion re-timed
(:func:`imfo_runtime.execution.retiming.retime_remainder`): the reproducer gives the action at
its new total duration, fitted to the scene from the action's start pose, and the remainder
enters it at the progress made so far. The finger phases keep their timing relative to the
motion's (new) end; the hold phases themselves are physical and are not re-timed.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.config import ExecutorConfig, hold_time
from imfo_runtime.execution.disturbances import ActionDisturbance
from imfo_runtime.execution.events import ActionStarted, DisturbanceApplied, GraspChecked
from imfo_runtime.execution.grasp import GraspCheck, GraspObserver
from imfo_runtime.execution.live_retiming import Motion, RetimingContext, play_motion
from imfo_runtime.execution.outcome import (
    GRASP_MISSED,
    NOT_ON_TRAY,
    OBJECT_DROPPED,
    knocked_objects,
    object_outcomes,
    object_poses,
)
from imfo_runtime.execution.place_goal import PlaceGoal, place_goals
from imfo_runtime.execution.player import play_reference
from imfo_runtime.execution.reproducer import ReproducedAction
from imfo_runtime.execution.retarget import (
    blend_endpoints,
    blend_hand_path,
    dynamic_ratio,
    lift_off,
    scale_to_duration,
    smooth_joints,
    wrap_offset,
)
from imfo_runtime.execution.scene_clearance import SceneClearance
from imfo_runtime.execution.sim import GraspPlan, TraySim
from imfo_runtime.execution.task import ActionStep, Deadline, Task
from imfo_runtime.formulas import minimum_jerk_phase
from imfo_runtime.learning.reproduction.clearance import (
    Clearance,
    ClearedPath,
    allowed_distance,
    clearance_raise,
)
from imfo_runtime.robot import (
    ARM_LOWER,
    ARM_UPPER,
    FINGER_OPEN,
    TRAY_SLOTS,
    clip_to_limits,
    site_poses,
    solve_ik,
    solve_ik_path,
)

__all__ = [
    "ActionOutcome",
    "TaskState",
    "disturbance_events",
    "fit_reference",
    "keep_clear",
    "run_action",
]


class ActionOutcome(NamedTuple):
    """What one action did (the executor turns it into an ``ActionRecord``)."""

    ik_error: float
    actual_duration: float
    run_duration: float
    final_error: float
    fit: str
    settle_time: float
    requested_duration: float
    speed: str
    retimed: int
    retime_feasible: bool
    reason: str = ""
    """Why the action did not succeed, as the world shows it ("": it did; outcome module)."""


class TaskState:
    """Mutable bookkeeping of one running task (the executor's generator owns it)."""

    def __init__(self, task: Task, sim: TraySim, deadline: Deadline) -> None:
        self.task = task
        self.start = sim.time
        self.initial_deadline = deadline.value
        self.records: list[Any] = []  # the executor's ActionRecords
        self.grasps: list[dict[str, Any]] = []
        self.placement: dict[str, float] = {}
        self.plans: dict[str, GraspPlan] = {}
        self.observer: GraspObserver | None = None
        self.failure = ""
        """A failure that ends the task (grasp_missed, object_dropped)."""
        self.judged: list[str] = []
        """Failures the task goes on after (knocked:<name>, not_on_tray), in order."""
        self.knocked: list[str] = []


_PLACE_FITS = 4
"""Most place goals fitted before the first is taken as it fits (each fit costs an IK path)."""


def fit_reference(
    sim: TraySim, step: ActionStep, rep: ReproducedAction, goal: tuple[np.ndarray, np.ndarray],
    *, lift: float | None = None, smoothing: float = 0.0,
    reference_end: np.ndarray | None = None,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    clearance: SceneClearance | None = None,
    keep: Clearance = Clearance(),
) -> tuple[np.ndarray, float, str]:
    """The reproduced action fitted to the scene: start on the arm, end at ``goal`` (pos, rot).

    Two fits, the first that works is used:

    1. hand path: the reproduced joints give the learned hand path (FK); its ends are blended
       onto the hand's actual pose and the goal (:func:`blend_hand_path`), and IK along it,
       warm-started frame to frame from the arm's actual configuration, follows it. Used when
       that IK converges without jumps and, for a reach, ends on the demonstration's IK branch
       (the same configuration as IK at the goal warm-started from the learned end);
    2. joint blend: the reproduced joints, start moved onto the arm and end onto that IK
       solution (:func:`blend_endpoints`). This is what changes branch when the previous object
       left the arm on another one (the demonstrations grasp each object on its own branch).

    ``lift`` (m; places) shapes the hand path so the object rises that much before it moves
    sideways (:func:`lift_off`); ``smoothing`` (frames) low-passes the joints, ends kept
    (:func:`smooth_joints`). The goal's IK starts from the reproduction's last frame, and when
    that does not converge, from ``reference_end`` (the demonstration's last frame).
    ``start`` (joints, grip position, grip rotation) replaces the arm's pose now as the start
    (a re-timed action is refitted from where it began).

    Returns:
        (T, 6) joint reference inside the limits, the IK position error at the goal (m), and
        which fit was used ("hand_path" or "joint_blend").
    """

    if start is None:
        start = (sim.servo.command.q.copy(), sim.grip_position, sim.grip_rotation)
    q_start = np.asarray(start[0], dtype=float)
    joints = clip_to_limits(rep.joints)
    branch_goal = solve_ik(goal[0], target_rot=goal[1], q_init=joints[-1])
    if not branch_goal.converged and reference_end is not None:
        retry = solve_ik(goal[0], target_rot=goal[1], q_init=clip_to_limits(reference_end))
        if retry.converged or retry.position_error < branch_goal.position_error:
            branch_goal = retry
    positions, rotations = site_poses(joints)
    path_pos, path_rot = blend_hand_path(rep.times, positions, rotations,
                                         start=(start[1], start[2]), goal=goal)
    if lift is not None:
        path_pos = lift_off(rep.times, path_pos, height=lift)
    solved = solve_ik_path(path_pos, target_rot=path_rot, q_init=q_start, tol=5e-4, rot_tol=5e-3)
    jumps = np.abs(np.diff(np.vstack([q_start, solved.q]), axis=0)).max()
    off_branch = np.abs(wrap_offset(solved.q[-1] - branch_goal.q, continuous=sim.continuous)).max()
    # Only a reach must land on the demonstration's branch (the grasp that follows was
    # demonstrated there); grasps and places follow the hand path from wherever the arm is.
    on_branch = off_branch < 0.3 or step.kind != "reach"
    if (bool(solved.converged[-1]) and float(solved.position_error.max()) < 0.005
            and jumps < 0.15 and on_branch):
        fitted = clip_to_limits(smooth_joints(solved.q, sigma=smoothing))
        error, fit = float(solved.position_error[-1]), "hand_path"
    else:
        fitted = blend_endpoints(rep.times, joints, q_start=q_start, q_goal=branch_goal.q,
                                 continuous=sim.continuous, lower=ARM_LOWER, upper=ARM_UPPER)
        fitted = clip_to_limits(smooth_joints(fitted, sigma=smoothing))
        error, fit = float(branch_goal.position_error), "joint_blend"
    if clearance is not None:
        cleared, done = keep_clear(fitted, clearance, q_start=q_start, smoothing=smoothing,
                                   keep=keep)
        if done is not None and done.rounds > 0:
            return cleared, error, fit + "+clear"
    return fitted, error, fit


def keep_clear(
    fitted: np.ndarray, clearance: SceneClearance, *, q_start: np.ndarray, smoothing: float,
    keep: Clearance = Clearance(),
) -> tuple[np.ndarray, ClearedPath | None]:
    """``fitted`` changed to keep ``keep.margin`` from the scene's other objects, if it must.

    The fitted joints' hand path (FK) is raised where the measured distance falls short
    (:func:`~imfo_runtime.learning.reproduction.clearance.clearance_raise`); each raised frame
    is solved by IK with the same hand orientation, warm-started from the fitted joints of that
    frame plus the previous frame's correction (so the arm stays on the fit's IK branch, also
    for a joint blend that changes branch); a raise the IK cannot follow smoothly (not
    converged, off by more than 5 mm, a step over 0.15 rad between frames) is not taken.

    Returns:
        (the joints to run, what was done; None: the path was clear as fitted).
    """
    distances = clearance.distances(fitted)
    positions, rotations = site_poses(fitted)
    if float(np.max(allowed_distance(positions, distances, config=keep) - distances)) <= 1e-4:
        return fitted, None
    followed: dict[bytes, np.ndarray] = {positions.tobytes(): fitted}

    def distances_of(path: np.ndarray) -> np.ndarray | None:
        if path.tobytes() in followed:
            return clearance.distances(followed[path.tobytes()])
        q = fitted.copy()
        correction = np.zeros(6)
        for t in range(len(path)):
            if abs(path[t, 2] - positions[t, 2]) < 1e-7:
                correction = np.zeros(6)
                continue
            solved = solve_ik(path[t], target_rot=rotations[t], q_init=fitted[t] + correction,
                              restarts=0)
            if not solved.converged or solved.position_error > 0.005:
                return None
            q[t] = solved.q
            correction = q[t] - fitted[t]
        q = clip_to_limits(smooth_joints(q, sigma=smoothing))
        if np.abs(np.diff(np.vstack([q_start, q]), axis=0)).max() > 0.15:
            return None
        followed[path.tobytes()] = q
        return clearance.distances(q)

    done, path = clearance_raise(distances_of, positions, config=keep)
    return followed.get(path.tobytes(), fitted), done


def _reference_end(reproducer: Any, step: ActionStep) -> np.ndarray | None:
    reference = getattr(reproducer, "reference_joints", None)
    return None if reference is None else np.asarray(reference(step), dtype=float)[-1]


def _grasp_id(rep: ReproducedAction, default: int) -> int:
    """The grasp id the reproduction carries (median of its grasp column), else ``default``."""
    if rep.grasp.size:
        value = int(np.rint(np.median(rep.grasp)))
        if value in (0, 1, 2):
            return value
    return int(default)


def _goal(sim: TraySim, state: TaskState, step: ActionStep, rep: ReproducedAction,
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


def _place_goals(clearance: SceneClearance, goal: tuple[np.ndarray, np.ndarray], *,
                 rep: ReproducedAction, reproducer: Any, step: ActionStep,
                 margin: float) -> list[PlaceGoal]:
    """A place's goals to try, turned about the held object's vertical where the demonstrated
    turn puts the hand too close to an object already placed (:func:`place_goals`)."""
    offset = clearance.held_offset
    if offset is None:
        return [PlaceGoal(goal[0], goal[1], 0.0, np.inf)]
    about = goal[0] + goal[1] @ offset
    goals = place_goals(clearance, goal, about=about, q_init=clip_to_limits(rep.joints[-1]),
                        margin=margin)
    reference_end = _reference_end(reproducer, step)
    if not np.isfinite(goals[0].distance) and reference_end is not None:
        goals = place_goals(clearance, goal, about=about, q_init=clip_to_limits(reference_end),
                            margin=margin)
    return goals


def disturbance_events(task: Task, index: int, sim: TraySim, disturbance: ActionDisturbance):
    for name, amount in disturbance.labels:
        yield DisturbanceApplied(task.task_id, index, sim.time, name, float(amount))


def run_action(task: Task, index: int, step: ActionStep, rep: ReproducedAction, *,
               duration: float, speed: str, disturbance: ActionDisturbance, sim: TraySim,
               state: TaskState, config: ExecutorConfig, pacer: Any, reproducer: Any,
               live: Any = None, speed_scale: float = 1.0):
    """Fit, then run one action (a generator of its events).

    Args:
        live: polled during the motion (``poll(sim_time) -> bool``; ``replan(sim, task, step)
            -> Replanned``); None: the action runs as planned.
        speed_scale: share of the joint speed limits the motion may use.

    Returns:
        The :class:`ActionOutcome`.
    """

    started = sim.time
    before = object_poses(sim) if config.watch_others else {}
    failed_before, judged_before = state.failure, len(state.judged)
    start_pose = (sim.servo.command.q.copy(), sim.grip_position, sim.grip_rotation)
    goal = _goal(sim, state, step, rep, config)
    lift = config.place_lift if step.kind == "place" else None
    keep = Clearance() if config.clearance is None else Clearance(margin=config.clearance)
    clearance = None if config.clearance is None else SceneClearance(
        sim, target=step.target, carried=step.kind == "place", reach=keep.margin + 0.05)
    goals = [PlaceGoal(goal[0], goal[1], 0.0, np.inf)]
    if clearance is not None and step.kind == "place":
        goals = _place_goals(clearance, goal, rep=rep, reproducer=reproducer, step=step,
                             margin=keep.margin)
    fits = []
    for candidate in goals[:_PLACE_FITS]:
        # A turned goal is taken only where the learned hand path reaches it (a joint blend
        # onto another wrist turn swings the held cup about); else the first goal as fitted.
        fitted, ik_error, fit = fit_reference(
            sim, step, rep, (candidate.position, candidate.rotation), lift=lift,
            smoothing=config.smoothing, reference_end=_reference_end(reproducer, step),
            clearance=clearance, keep=keep)
        fits.append((candidate, fitted, ik_error, fit))
        if fit.startswith("hand_path"):
            break
    else:
        fits = fits[:1]
    chosen, fitted, ik_error, fit = fits[-1]
    goal = (chosen.position, chosen.rotation)
    if chosen.turn != 0.0:
        fit += f"+turned{np.degrees(chosen.turn):+.0f}"
    hold = hold_time(step.kind, config)
    motion = max(duration - hold, 0.25 * duration)
    times = scale_to_duration(rep.times, motion)
    ratio = dynamic_ratio(times, fitted, speed_limit=sim.speed_limit * speed_scale,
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

    def refit(new: ReproducedAction) -> np.ndarray:
        # A re-timing's shape: the action at its new speed, from where the action began.
        return fit_reference(sim, step, new, goal, lift=lift, smoothing=config.smoothing,
                             reference_end=_reference_end(reproducer, step), start=start_pose,
                             clearance=clearance, keep=keep)[0]

    ctx = RetimingContext(task=task, index=index, step=step, hold=hold, started=started,
                          reproducer=reproducer, refit=refit, live=live, config=config,
                          requested=duration, speed=speed)
    path = Motion(times, fitted)
    if step.kind == "reach":
        yield from play_motion(ctx, path, sim, fingers=lambda _t: FINGER_OPEN, watch=None,
                                rate=rate, pacer=pacer)
    elif step.kind == "grasp":
        yield from _grasp_action(task, index, step, path, hold, closure, disturbance, sim, state,
                                 config, pacer, ctx)
    else:
        yield from _place_action(task, index, step, path, closure, rate, sim, state, config,
                                 pacer, ctx)
    settle = 0.0
    if not state.failure and sim.tracking_error() > config.settle_tolerance:
        waited = sim.time
        yield from _settle(sim, config, pacer)
        settle = sim.time - waited
    if config.watch_others and not state.failure:
        _judge_world(sim, step, before, state)
    reason = state.failure if state.failure != failed_before else (
        state.judged[judged_before] if len(state.judged) > judged_before else "")
    return ActionOutcome(ik_error, sim.time - started, path.end + hold + path.extra_hold,
                         sim.tracking_error(), fit, settle, ctx.requested, ctx.speed, ctx.retimed,
                         ctx.feasible, reason)


def _judge_world(sim: TraySim, step: ActionStep, before: dict[str, np.ndarray],
                 state: TaskState) -> None:
    """The world's verdict on an action: objects it knocked, a placed object off its slot."""
    after = object_poses(sim)
    for name, (moved, tipped) in knocked_objects(before, after, acting_on=step.target).items():
        state.judged.append(f"knocked:{name}: moved {100 * moved:.1f} cm, tipped "
                            f"{np.degrees(max(tipped, 0.0)):.0f} deg during the {step.kind} "
                            f"of {step.target}")
        if name not in state.knocked:
            state.knocked.append(name)
    if step.kind == "place" and step.target in TRAY_SLOTS:
        outcome = object_outcomes({step.target: after[step.target]}, TRAY_SLOTS)[step.target]
        if not outcome.on_slot:
            state.judged.append(f"{NOT_ON_TRAY}: {step.target} {100 * outcome.slot_distance:.1f} "
                                f"cm from its slot, {100 * outcome.rise:+.1f} cm above the tray, "
                                f"tilted {np.degrees(outcome.tilt):.0f} deg (allowed 3 cm, "
                                f"1.5 cm, 11 deg)")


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


def _grasp_action(task, index, step, path, hold, closure, disturbance, sim, state, config, pacer,
                  ctx):

    rate = disturbance.rate_factor
    bumped = [disturbance.bump is None]
    observer = GraspObserver(sim.model, body_id=sim.object_body(step.target),
                             grip_site=sim.indices.grip_site, criteria=config.criteria)

    closing = [False]

    # Finger phases count back from the motion's end, which a re-timing moves (and a re-timing
    # may hold the closing back until the hand is round the handle: ``path.close_at``, with the
    # hold lengthened by ``path.extra_hold``); once the fingers have begun to close they go on
    # closing whatever a later re-timing does.
    def close_from() -> float:
        return path.end + hold - config.close_time if path.close_at is None else path.close_at

    def fingers(t_ref: float):
        closing[0] = closing[0] or t_ref >= close_from()
        return closure if closing[0] else FINGER_OPEN

    def watch(t_ref: float) -> bool:
        if not bumped[0] and t_ref >= close_from():
            sim.displace_object(step.target, np.asarray(disturbance.bump))
            bumped[0] = True
        if t_ref >= path.end + hold + path.extra_hold - config.contact_window:
            observer.watch(sim.data)
        return False

    yield from play_motion(ctx, path, sim, fingers=fingers, watch=watch, rate=rate, pacer=pacer)
    if hold > 0:
        motion, hold = path.end, hold + path.extra_hold
        yield from play_reference(sim, np.array([motion, motion + hold]),
                                  np.stack([path.q[-1]] * 2), fingers=fingers, rate_factor=rate,
                                  state_period=config.state_period, pacer=pacer, watch=watch)
    verdict = observer.closed(sim.data)
    state.observer = observer
    if not verdict.success:
        yield _grasp_event(task, index, step, sim, verdict, state)


def _grasp_event(task, index, step, sim, verdict: GraspCheck, state: TaskState) -> GraspChecked:
    state.grasps.append({"step": index, "target": step.target, **verdict.to_dict()})
    if not verdict.success and not state.failure:
        code = GRASP_MISSED if step.kind == "grasp" else OBJECT_DROPPED
        state.failure = f"{code}: grasp of {step.target} failed: {verdict.reason}"
    return GraspChecked(task.task_id, index, step.target, sim.time, verdict.success,
                        verdict.fingers_in_contact, verdict.lifted_by, verdict.hand_distance,
                        verdict.reason)


def _place_action(task, index, step, path, closure, rate, sim, state, config, pacer, ctx):

    observer = state.observer
    if observer is None or state.failure:
        raise InputError(f"place of {step.target}: no grasp of it came before in this task")
    start_z = sim.grip_position[2]
    checked = [False]

    def watch(t_ref: float) -> bool:
        if checked[0]:
            return False
        if sim.data.site_xpos[sim.indices.grip_site][2] - start_z >= config.lift_check or \
                t_ref >= 0.5 * path.end:
            checked[0] = True
            verdict = observer.check(sim.data)
            pending.append(verdict)
            return not verdict.success
        return False

    pending: list[GraspCheck] = []
    for event in play_motion(ctx, path, sim, fingers=lambda _t: closure, watch=watch, rate=rate,
                              pacer=pacer):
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
    motion = path.end
    yield from play_reference(sim, np.array([motion, motion + release]),
                              np.stack([path.q[-1]] * 2), fingers=lambda _t: FINGER_OPEN,
                              rate_factor=rate, state_period=config.state_period, pacer=pacer)
    yield from _retreat(sim, config, pacer, rate)

    state.placement[step.target] = float(np.linalg.norm(
        sim.object_position(step.target)[:2] - np.asarray(TRAY_SLOTS[step.target])[:2]))
    state.observer = None


def _retreat(sim: TraySim, config: ExecutorConfig, pacer, rate: float):
    """Lift the open hand straight up (min-jerk in joint space between IK end points)."""

    if config.retreat_time <= 0.0:
        return
    q_now = sim.servo.command.q.copy()
    above = sim.grip_position + np.array([0.0, 0.0, config.retreat_height])
    q_up = solve_ik(above, target_rot=sim.grip_rotation, q_init=q_now, restarts=0).q
    times = np.linspace(0.0, config.retreat_time, 20)
    weights = minimum_jerk_phase(times / config.retreat_time)[:, None]
    yield from play_reference(sim, times, q_now + weights * (q_up - q_now),
                              fingers=lambda _t: FINGER_OPEN, rate_factor=rate,
                              state_period=config.state_period, pacer=pacer)
