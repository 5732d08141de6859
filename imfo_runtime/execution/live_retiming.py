"""The running action's side of live re-timing: play the motion, poll, re-plan, splice.

While an action's arm motion plays, the executor's live timing (``poll(sim_time) -> bool``,
``replan(sim, task, step) -> Replanned``) is asked whether the deadline or the speed moved; when
it did, the decision is re-made and the rest of the motion is replaced
(:func:`imfo_runtime.execution.retiming.retime_remainder`): with ``ExecutorConfig.retime``
"latent" the reproducer gives the action at its new total duration, refitted to the scene from
the action's start pose (``refit``), and the remainder enters it at the progress made so far;
"stretch" time-stretches the old rest. Events: the re-made ``DecisionMade``, the new
``LatentReproduced`` (latent only) and a ``Retimed``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.execution.config import ExecutorConfig
from imfo_runtime.execution.events import LatentReproduced, Retimed
from imfo_runtime.execution.player import play_reference
from imfo_runtime.execution.reproducer import ReproducedAction, as_reproduced_action
from imfo_runtime.execution.retarget import scale_to_duration
from imfo_runtime.execution.retiming import (
    MIN_REMAINING_S,
    JunctionState,
    Remainder,
    RetimeLimits,
    progress_at,
    retime_remainder,
    time_at_progress,
)
from imfo_runtime.execution.sim import TraySim
from imfo_runtime.execution.task import ActionStep, Task
from imfo_runtime.robot import clip_to_limits

__all__ = ["Motion", "Replanned", "RetimingContext", "junction_state", "play_motion"]

GOAL_GAP_RAD = 0.05
"""A refitted shape ending further than this (rad, any joint) from the running motion's goal is
on another IK branch or turn and is not joined (the re-timing falls back to "stretch")."""


class Replanned(NamedTuple):
    """A decision re-made during an action (what the executor's live timing answers)."""

    duration: float
    """The action's new total duration (s from its start) under the new deadline / speed."""
    speed: str
    speed_scale: float
    reason: str
    """What moved: "deadline", "speed", "speed_scale" (joined with "+")."""
    previous_deadline: float
    deadline: float
    forced_speed: str | None
    action_elapsed: float
    """Task time (s) at the action's start."""
    event: Any
    """The :class:`~imfo_runtime.execution.events.DecisionMade` of the re-made decision."""


class Motion:
    """The arm motion of a running action: the segment being played and where it sits.

    Args:
        times: (K,) segment times (s) from 0 (the action's start, or the last switch).
        q: (K, 6) joint reference.
    """

    def __init__(self, times: Float[np.ndarray, " K"], q: Float[np.ndarray, "K 6"]) -> None:
        self.times = times
        self.q = q
        self.offset = 0.0
        """Action reference time (s) of the segment's start."""
        self.progress = 0.0
        """Share of the whole motion's arc length done at the segment's start."""
        self.close_at: float | None = None
        """A grasp's: action reference time at which its fingers start to close (None: the
        plan's, ``close_time`` before the action's end)."""
        self.extra_hold = 0.0
        """Seconds the hold at the motion's end is lengthened so that fingers that started
        closing late still get their ``close_time``."""

    @property
    def end(self) -> float:
        """Action reference time (s) at which the motion ends."""
        return self.offset + float(self.times[-1])


class RetimingContext:
    """What re-timing a running action needs, and what it did (mutable, one per action).

    Args:
        task, index, step: the action.
        hold: seconds the arm stands at the motion's end (not re-timed).
        started: simulation time at the action's start.
        reproducer: (step, duration) -> reproduction (the shape at the new speed).
        refit: reproduction -> (T, 6) joints fitted to the scene from the action's start pose.
        live: the executor's live timing, or None (the action runs as planned).
        config: execution settings.
        requested: the planned total duration (s); speed: its speed class.
    """

    def __init__(self, *, task: Task, index: int, step: ActionStep, hold: float, started: float,
                 reproducer: Any, refit: Callable[[ReproducedAction], np.ndarray], live: Any,
                 config: ExecutorConfig, requested: float, speed: str) -> None:
        self.task, self.index, self.step = task, index, step
        self.hold, self.started = hold, started
        self.reproducer, self.refit, self.live, self.config = reproducer, refit, live, config
        self.requested, self.speed = float(requested), speed
        self.retimed = 0
        self.feasible = True
        self.close_progress: float | None = None
        """A grasp's progress where its fingers start to close in the first plan: a re-timed
        grasp closes them no earlier than the hand gets there."""


def junction_state(sim: TraySim, *, rate_factor: float = 1.0) -> JunctionState:
    """The servo's last command as a re-timing start, in reference units.

    Args:
        sim: the simulated JACO.
        rate_factor: simulated seconds per reference second.

    Returns:
        Position, velocity and acceleration; a lagging command (rate-limited) gives its real
        step velocity and no acceleration.
    """
    command = sim.servo.command
    lagging = bool(np.any(command.rate_limited))
    velocity = command.step_velocity if lagging else command.qd
    acceleration = np.zeros(6) if lagging else command.qdd
    return JunctionState(np.array(command.q, dtype=float), np.asarray(velocity) * rate_factor,
                         np.asarray(acceleration) * rate_factor**2)


def play_motion(ctx: RetimingContext, path: Motion, sim: TraySim, *, fingers, watch,
                rate: float, pacer):
    """Play the action's motion, re-timing its rest whenever the live timing moved (events).

    Args:
        ctx, path: the action's re-timing context and motion (``path`` is replaced in place).
        sim: the simulated JACO.
        fingers, watch: as for :func:`play_reference`, taking the action's reference time.
        rate: the disturbance's rate factor; pacer: real-time pacing or None.

    Returns:
        True when ``watch`` stopped the motion.
    """
    config = ctx.config
    while True:
        offset, span, stop = path.offset, float(path.times[-1]), []

        def check(tau: float, offset=offset, span=span, stop=stop) -> bool:
            if watch is not None and watch(offset + tau):
                stop.append(None)
                return True
            if (ctx.live is not None and span - tau > config.retime_min_left
                    and ctx.live.poll(sim.time)):
                stop.append(tau)
                return True
            return False

        yield from play_reference(sim, path.times, path.q,
                                  fingers=lambda tau, offset=offset: fingers(offset + tau),
                                  rate_factor=rate, state_period=config.state_period, pacer=pacer,
                                  watch=check)
        if not stop:
            return False
        if stop[0] is None:
            return True
        yield from _retime(ctx, path, stop[0], sim, rate)


def _retime(ctx: RetimingContext, path: Motion, tau: float, sim: TraySim, rate: float):
    """Re-make the decision and replace the rest of ``path`` from ``tau`` (events)."""

    config = ctx.config
    replanned = ctx.live.replan(sim, ctx.task, ctx.step)
    yield replanned.event
    switch = path.offset + tau
    in_action = sim.time - ctx.started
    old_left = float(path.times[-1]) - tau
    requested_left = replanned.duration - in_action - ctx.hold
    limits = RetimeLimits(sim.speed_limit * replanned.speed_scale, sim.accel_limit,
                          config.speed_margin)
    state = junction_state(sim, rate_factor=rate)
    shape, remainder, rep_new = config.retime, None, None
    gate = _finger_gate(ctx, path, switch, limits)
    if shape == "latent":
        try:
            remainder, rep_new = _latent_remainder(ctx, path, tau, state, requested_left,
                                                   limits, switch, gate)
        except InputError:
            shape = "stretch"  # the reproducer could not make it: keep the old shape
    if remainder is None:
        remainder = _fitted_to_fingers(
            lambda left: retime_remainder(path.times, path.q, switch_time=tau, state=state,
                                          remaining=left, limits=limits,
                                          start_progress=path.progress,
                                          sample_period=config.retime_sample_period),
            requested_left, gate)
    report = remainder.report
    close_at, extra = gate(remainder) if gate is not None else (None, 0.0)
    now = replanned.action_elapsed + in_action
    new_finish = now + report.remaining + ctx.hold + extra
    if rep_new is not None:
        yield LatentReproduced(
            ctx.task.task_id, ctx.index, ctx.step.kind, ctx.step.target, rep_new.times.tolist(),
            rep_new.hls.tolist(), rep_new.rls.tolist(), rep_new.variance.tolist(),
            rep_new.requested_duration, rep_new.achieved_duration)
    yield Retimed(
        ctx.task.task_id, ctx.index, ctx.step.kind, ctx.step.target, sim.time, switch_time=now,
        old_finish=now + old_left + ctx.hold,
        requested_finish=replanned.action_elapsed + replanned.duration, new_finish=new_finish,
        feasible=report.feasible, fastest_feasible_s=None if report.feasible else new_finish,
        reason=replanned.reason, previous_deadline=replanned.previous_deadline,
        deadline=replanned.deadline, speed=replanned.forced_speed,
        speed_scale=replanned.speed_scale, shape=shape, report=report.to_dict())
    path.offset, path.times, path.progress = switch, remainder.times, report.progress
    path.q = clip_to_limits(remainder.q)
    if gate is not None:
        path.close_at, path.extra_hold = switch + close_at, extra
    ctx.requested, ctx.speed = float(replanned.duration), replanned.speed
    ctx.retimed += 1
    ctx.feasible = ctx.feasible and report.feasible


def _finger_gate(ctx: RetimingContext, path: Motion, switch: float, limits: RetimeLimits):
    """For a grasp whose fingers have not begun to close: ``remainder -> (closing start from
    the switch, extra hold)``. The fingers start ``close_time - hold`` before the motion's end
    as planned, but not before the hand has made the first plan's progress at that point
    (a late cut would otherwise close them before the hand is round the object); starting
    later, the hold is lengthened so that they still get ``close_time``. None otherwise."""
    if ctx.step.kind != "grasp":
        return None
    window = ctx.config.close_time - ctx.hold  # seconds of motion the fingers close in
    if ctx.close_progress is None:  # the first re-timing: the plan as it was made
        t_close = min(max(path.end - window, 0.0), path.end)
        ctx.close_progress = progress_at(path.times, path.q, t_close - path.offset,
                                         speed_limit=limits.speed_limit)
    planned = path.close_at if path.close_at is not None else path.end - window
    if switch >= planned:
        return None  # already closing: the fingers go on, the hold is physical
    needed = float(ctx.close_progress)

    def gate(remainder: Remainder) -> tuple[float, float]:
        times, q, start = remainder.times, remainder.q, remainder.report.progress
        span = float(times[-1])
        local = (needed - start) / (1.0 - start) if start < 1.0 else 0.0
        reached = 0.0 if local <= 0.0 else time_at_progress(
            times, q, min(local, 1.0), speed_limit=limits.speed_limit)
        close_at = max(span - window, reached)
        return close_at, max(0.0, close_at + ctx.config.close_time - (span + ctx.hold))

    return gate


def _fitted_to_fingers(make: Callable[[float], Remainder], requested_left: float, gate,
                       *, iterations: int = 16) -> Remainder:
    """``make(requested_left)``, or for a grasp whose hold a late finger start lengthens, the
    remainder whose motion plus lengthened hold lasts ``requested_left`` + nothing more
    (bisection on the motion's duration; the fastest such when even the shortest is late)."""
    remainder = make(requested_left)
    if gate is None or gate(remainder)[1] <= 0.0 or not remainder.report.feasible:
        return remainder

    def finish(candidate: Remainder) -> float:
        return candidate.report.remaining + gate(candidate)[1]

    low, high, best = MIN_REMAINING_S, requested_left, remainder
    shortest = make(low)
    if finish(shortest) >= requested_left:
        best = shortest  # even the shortest motion ends late with its fingers: the fastest
    else:
        for _ in range(iterations):
            middle = 0.5 * (low + high)
            candidate = make(middle)
            if finish(candidate) > requested_left:
                high = middle
            else:
                low, best = middle, candidate
    feasible = finish(best) <= requested_left * 1.01 + 1e-6
    report = best.report._replace(
        feasible=feasible, requested_remaining=float(requested_left),
        fastest_feasible_remaining=None if feasible else best.report.remaining)
    return Remainder(best.times, best.q, report)


def _latent_remainder(ctx: RetimingContext, path: Motion, tau: float, state: JunctionState,
                      requested_left: float, limits: RetimeLimits, switch: float, gate
                      ) -> tuple[Remainder, ReproducedAction]:
    """The rest of ``path`` shaped by the reproducer's action at the new total duration.

    Raises:
        InputError: the reproducer cannot make it, or its fit ends on another configuration
            than the running motion (another IK branch or turn): its shape cannot be joined.
    """

    def shape_at(left: float) -> tuple[tuple[np.ndarray, np.ndarray], ReproducedAction]:
        total = switch + left + ctx.hold  # the whole action at the new speed
        rep = as_reproduced_action(ctx.reproducer(ctx.step, total), requested=total)
        shape_q = ctx.refit(rep)
        gap = float(np.abs(shape_q[-1] - path.q[-1]).max())
        if gap > GOAL_GAP_RAD:
            raise InputError(f"re-timing {ctx.step.kind} of {ctx.step.target}: the new fit "
                             f"ends {gap:.3f} rad from the running motion's goal")
        return (scale_to_duration(rep.times, max(total - ctx.hold, 0.25 * total)), shape_q), rep

    def maker(shape):
        return lambda requested: retime_remainder(
            path.times, path.q, switch_time=tau, state=state, remaining=requested,
            limits=limits, shape=shape, start_progress=path.progress,
            sample_period=ctx.config.retime_sample_period)

    left = max(requested_left, MIN_REMAINING_S)
    shape, rep = shape_at(left)
    remainder = _fitted_to_fingers(maker(shape), requested_left, gate)
    if not remainder.report.feasible and remainder.report.remaining > 1.1 * left:
        # Far slower than asked: take the shape at the speed that will really run.
        slower = remainder.report.remaining
        shape, rep = shape_at(slower)
        again = maker(shape)(slower)
        report = again.report._replace(feasible=False, requested_remaining=float(requested_left),
                                       fastest_feasible_remaining=again.report.remaining)
        remainder = Remainder(again.times, again.q, report)
    return remainder, rep
