"""Live re-timing: the rest of a running motion re-made for a new remaining duration (pure numpy).

When the deadline or the forced speed changes while the JACO is in the middle of an action, the
rest of *that* action is re-timed at once instead of at the next action. The new remainder

1. takes its shape from a *shape trajectory*: the latent model's reproduction of the same action
   at the new total duration, fitted to the scene like the original (the executor makes it; a
   plain stretch of the old trajectory is the same code with the old trajectory as the shape);
2. starts where the current motion has got to: the progress at the switch is the share of the
   old trajectory's arc length done (in limit-normalised joint space, ``sum (dq_j / v_j)^2``, so
   a joint counts by how long it takes to move), and the shape is entered at the point of equal
   progress; the shape's rest is time-scaled to the requested remaining duration — the speed
   profile along the path is the shape's, not the old one's;
3. joins the current state: a quintic Hermite offset matches position, velocity and
   acceleration at the switch and fades out (with zero velocity and acceleration) over a blend
   window, so the commanded motion is C2 across the junction;
4. ends on the old goal: the shape's end offset to the old last frame is blended in with a
   minimum-jerk weight (zero at the switch with zero derivatives), so the action still ends
   where the scene needs it;
5. keeps the JACO's limits: peak joint speed and acceleration (finite differences on the
   sampled remainder) within ``margin`` of ``speed_limit`` / ``accel_limit``. A wider blend
   window is tried first; when no window fits, the requested duration is infeasible and the
   shortest feasible remaining duration is searched (the one search every caller uses,
   :func:`~imfo_runtime.duration_search.fastest_feasible`: bracketed, then bisected to
   ``resolution``) and used, reported as ``fastest_feasible_remaining``.

Times here are reference seconds of the motion (the executor's action clock), 0 at the start of
the trajectory handed in.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from jaxtyping import Float
from scipy.interpolate import make_interp_spline

from imfo_runtime.duration_search import fastest_feasible
from imfo_runtime.errors import InputError
from imfo_runtime.formulas import minimum_jerk_phase

__all__ = [
    "JunctionState",
    "Remainder",
    "RetimeLimits",
    "RetimeReport",
    "progress_at",
    "retime_remainder",
    "splice_remainder",
    "stretch_remainder",
    "time_at_progress",
]

_TIME_SHARE = 1e-3
"""Share of the progress measure given to time, so it rises strictly where the arm stands."""
_BLEND_FRACTIONS = (0.3, 0.6, 1.0)
"""Blend windows tried, as shares of the remaining duration (narrow first: closer to the shape)."""
MIN_BLEND_S = 0.3
"""Shortest blend window (s) unless the remainder itself is shorter."""
MIN_REMAINING_S = 0.05
"""Shortest remainder (s) ever planned (a deadline already passed asks for <= 0)."""


class JunctionState(NamedTuple):
    """The commanded motion at the switch (reference units: rad, rad/s, rad/s^2)."""

    q: Float[np.ndarray, "6"]
    velocity: Float[np.ndarray, "6"]
    acceleration: Float[np.ndarray, "6"]


class RetimeLimits(NamedTuple):
    """What the remainder must respect: per-joint speed (rad/s) and acceleration (rad/s^2)
    limits, of which it may use the share ``margin``."""

    speed_limit: Float[np.ndarray, "6"]
    accel_limit: Float[np.ndarray, "6"]
    margin: float = 0.95


class RetimeReport(NamedTuple):
    """How a remainder was made.

    Attributes:
        feasible: the requested remaining duration keeps the limits.
        requested_remaining: seconds asked for (from the switch to the motion's end).
        remaining: seconds the remainder lasts (``requested_remaining`` when feasible, else
            the fastest feasible).
        fastest_feasible_remaining: the shortest feasible remainder found (None when feasible:
            not searched).
        progress: share of the whole motion's arc length done at the switch, in [0, 1].
        shape_phase: time share of the shape trajectory where the remainder enters it.
        blend_time: the junction's blend window (s).
        peak_speed_ratio: largest |qd| / speed_limit over the remainder.
        peak_accel_ratio: largest |qdd| / accel_limit over the remainder.
        position_jump: largest |q(0) - state.q| (rad; 0 up to round-off).
        velocity_jump: largest |qd(0) - state.velocity| (rad/s) of the cubic spline the player
            fits through the sampled remainder (what the servo is really fed).
        start_offset: largest joint offset between the state and the shape's entry point (rad).
        end_offset: largest joint offset moved from the shape's end onto the goal (rad).
    """

    feasible: bool
    requested_remaining: float
    remaining: float
    fastest_feasible_remaining: float | None
    progress: float
    shape_phase: float
    blend_time: float
    peak_speed_ratio: float
    peak_accel_ratio: float
    position_jump: float
    velocity_jump: float
    start_offset: float
    end_offset: float

    def to_dict(self) -> dict[str, float | bool | None]:
        """Plain data."""
        return {k: (v if v is None or isinstance(v, bool) else float(v))
                for k, v in self._asdict().items()}


class Remainder(NamedTuple):
    """The re-timed rest of a motion: ``times`` from 0 (the switch), ``q`` from ``state.q``."""

    times: Float[np.ndarray, " K"]
    q: Float[np.ndarray, "K 6"]
    report: RetimeReport


def _checked_trajectory(name: str, times: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if times.ndim != 1 or q.shape != (times.shape[0], 6) or times.shape[0] < 2:
        raise InputError(f"{name}: q shape {q.shape} does not match times {times.shape} x 6 "
                         "joints (at least 2 frames)")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
        raise InputError(f"{name}: times or q has NaN or inf")
    if not np.all(np.diff(times) > 0):
        raise InputError(f"{name}: times must increase strictly")
    return times, q


def _progress_curve(times: np.ndarray, q: np.ndarray, speed_limit: np.ndarray) -> np.ndarray:
    """Cumulative progress in [0, 1] at each frame (arc length, a hair of time)."""
    steps = np.sqrt(np.sum((np.diff(q, axis=0) / np.asarray(speed_limit, dtype=float)) ** 2, axis=1))
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    clock = (times - times[0]) / (times[-1] - times[0])
    if arc[-1] <= 1e-12:
        return clock
    return (1.0 - _TIME_SHARE) * arc / arc[-1] + _TIME_SHARE * clock


def _spline(times: np.ndarray, q: np.ndarray):
    # The same interpolation as the player's (imfo_runtime.execution.player.play_reference).
    return make_interp_spline(times, q, k=3 if len(times) >= 4 else 1)


def progress_at(
    times: Float[np.ndarray, " T"],
    q: Float[np.ndarray, "T 6"],
    t: float,
    *,
    speed_limit: Float[np.ndarray, "6"],
) -> float:
    """Share of the trajectory's (limit-normalised) arc length done at time ``t``, in [0, 1]."""
    times, q = _checked_trajectory("trajectory", times, q)
    t = float(np.clip(t, times[0], times[-1]))
    # The frames with t among them: the arc is measured on the spline the arm is following.
    grid = np.union1d(times, [t])
    curve = _progress_curve(grid, _spline(times, q)(grid), speed_limit)
    return float(curve[int(np.searchsorted(grid, t))])


def time_at_progress(
    times: Float[np.ndarray, " T"],
    q: Float[np.ndarray, "T 6"],
    progress: float,
    *,
    speed_limit: Float[np.ndarray, "6"],
) -> float:
    """The time at which the trajectory has done ``progress`` of its arc length."""
    times, q = _checked_trajectory("shape", times, q)
    curve = _progress_curve(times, q, speed_limit)
    return float(np.interp(float(np.clip(progress, 0.0, 1.0)), curve, times))


def _hermite_fade(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic Hermite bases on s in [0, 1]: value, slope and curvature at 0, all zero at 1."""
    s = np.clip(s, 0.0, 1.0)
    value = 1.0 - minimum_jerk_phase(s)
    slope = s - 6.0 * s**3 + 8.0 * s**4 - 3.0 * s**5
    curve = 0.5 * (s**2 - 3.0 * s**3 + 3.0 * s**4 - s**5)
    return value, slope, curve


def splice_remainder(
    shape_times: Float[np.ndarray, " S"],
    shape_q: Float[np.ndarray, "S 6"],
    *,
    entry_time: float,
    state: JunctionState,
    goal: Float[np.ndarray, "6"],
    remaining: float,
    blend_time: float,
    sample_period: float = 0.02,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The shape's rest from ``entry_time``, time-scaled to ``remaining`` s, joined to ``state``.

    q(tau) = shape(entry + c tau) + w(tau / R) (goal - shape(end)) + H(tau), with c the time
    scale, w the minimum-jerk weight and H a quintic Hermite offset over ``blend_time`` taking
    value, velocity and acceleration at tau = 0 onto ``state`` and fading to zero.

    Returns:
        (times, q, start offset, end offset): ``times`` from 0 to ``remaining`` about every
        ``sample_period`` s (a quarter of it over the blend window); the largest joint offsets
        moved at the junction and at the end.
    """
    if not remaining > 0.0 or not blend_time > 0.0:
        raise InputError(f"remaining {remaining!r} s and blend_time {blend_time!r} s must be > 0")
    spline = _spline(shape_times, shape_q)
    end_time = float(shape_times[-1])
    scale = (end_time - entry_time) / remaining
    blend = min(float(blend_time), float(remaining))
    # Four times denser over the blend window: the player's spline then meets the junction's
    # velocity and acceleration closely (a not-a-knot end is least accurate at its first knots).
    dense = np.linspace(0.0, blend, max(int(math.ceil(4.0 * blend / sample_period)), 8) + 1)
    rest = np.linspace(blend, remaining, max(int(math.ceil((remaining - blend) / sample_period)), 1) + 1)
    tau = np.concatenate([dense, rest[1:]]) if remaining > blend else dense
    u = np.minimum(entry_time + scale * tau, end_time)
    base = spline(u)
    d_end = np.asarray(goal, dtype=float) - spline(end_time)
    w = tau / remaining
    base = base + minimum_jerk_phase(w)[:, None] * d_end
    # The end weight has zero slope and curvature at tau = 0: only the shape counts there.
    v0 = scale * spline.derivative(1)(entry_time)
    a0 = scale**2 * spline.derivative(2)(entry_time) if spline.k >= 2 else np.zeros(6)
    dq = np.asarray(state.q, dtype=float) - base[0]
    dv = np.asarray(state.velocity, dtype=float) - v0
    da = np.asarray(state.acceleration, dtype=float) - a0
    value, slope, curve = _hermite_fade(tau / blend)
    offset = value[:, None] * dq + (blend * slope)[:, None] * dv + (blend**2 * curve)[:, None] * da
    q = base + offset
    q[0] = np.asarray(state.q, dtype=float)  # exact, not up to round-off
    return tau, q, float(np.abs(dq).max()), float(np.abs(d_end).max())


def _ratios(times: np.ndarray, q: np.ndarray, limits: RetimeLimits) -> tuple[float, float]:
    dt = np.diff(times)[:, None]
    velocity = np.diff(q, axis=0) / dt
    speed = float(np.max(np.abs(velocity) / np.asarray(limits.speed_limit, dtype=float)))
    if len(times) < 3:
        return speed, 0.0
    mid = 0.5 * (dt[1:] + dt[:-1])
    accel = np.abs(np.diff(velocity, axis=0) / mid) / np.asarray(limits.accel_limit, dtype=float)
    return speed, float(np.max(accel))


def _junction_jumps(times: np.ndarray, q: np.ndarray, state: JunctionState) -> tuple[float, float]:
    spline = _spline(times, q)
    position = float(np.abs(spline(0.0) - state.q).max())
    velocity = float(np.abs(spline.derivative(1)(0.0) - state.velocity).max())
    return position, velocity


def retime_remainder(
    times: Float[np.ndarray, " T"],
    q: Float[np.ndarray, "T 6"],
    *,
    switch_time: float,
    state: JunctionState,
    remaining: float,
    limits: RetimeLimits,
    shape: tuple[Float[np.ndarray, " S"], Float[np.ndarray, "S 6"]] | None = None,
    start_progress: float = 0.0,
    sample_period: float = 0.02,
    resolution: float = 0.01,
    max_remaining: float = 120.0,
) -> Remainder:
    """The rest of the motion ``(times, q)`` from ``switch_time``, lasting ``remaining`` seconds.

    Args:
        times, q: (T,) and (T, 6): the trajectory being played (reference seconds, rad).
        switch_time: when the switch happens, inside ``(times[0], times[-1])``.
        state: the commanded position, velocity and acceleration there.
        remaining: seconds the rest should last (<= 0: as fast as the limits allow).
        limits: joint speed and acceleration limits and the share of them to use.
        shape: (S,) times and (S, 6) joints of the trajectory whose shape the rest takes (the
            latent reproduction at the new speed, on the same start and goal); None: the old
            trajectory itself (a plain time stretch of its rest).
        start_progress: progress of the whole motion at ``times[0]`` (a trajectory that is
            itself a remainder starts part-way; the shape is the whole motion).
        sample_period: spacing (s) of the remainder's frames.
        resolution: precision (s) of the fastest-feasible search.
        max_remaining: the slowest remainder (s) the search goes to.

    Returns:
        The :class:`Remainder` (``report.feasible`` False: ``remaining`` could not keep the
        limits and the fastest feasible duration is used).

    Raises:
        InputError: malformed trajectories, a switch outside the trajectory, or no remainder up
            to ``max_remaining`` s keeps the limits.
    """
    times, q = _checked_trajectory("trajectory", times, q)
    if not times[0] <= switch_time < times[-1]:
        raise InputError(f"switch_time {switch_time!r} s is not inside the trajectory "
                         f"[{times[0]:g}, {times[-1]:g}) s")
    if not (math.isfinite(remaining) and 0.0 <= start_progress <= 1.0):
        raise InputError(f"remaining {remaining!r} s must be finite and start_progress "
                         f"{start_progress!r} in [0, 1]")
    shape_times, shape_q = (times, q) if shape is None else _checked_trajectory("shape", *shape)
    local = progress_at(times, q, switch_time, speed_limit=limits.speed_limit)
    progress = start_progress + (1.0 - start_progress) * local
    if shape is None:
        entry = float(switch_time)  # the same trajectory: the same point, exactly
    else:
        entry = time_at_progress(shape_times, shape_q, progress, speed_limit=limits.speed_limit)
        entry = min(entry, float(shape_times[-1]) - 1e-6 * (shape_times[-1] - shape_times[0]))
    goal = q[-1]
    state = JunctionState(*(np.asarray(v, dtype=float) for v in state))

    def attempt(duration: float):
        last = None
        for fraction in _BLEND_FRACTIONS:
            blend = min(duration, max(MIN_BLEND_S, fraction * duration))
            out_t, out_q, d0, d1 = splice_remainder(
                shape_times, shape_q, entry_time=entry, state=state, goal=goal,
                remaining=duration, blend_time=blend, sample_period=sample_period)
            speed, accel = _ratios(out_t, out_q, limits)
            last = (out_t, out_q, d0, d1, blend, speed, accel)
            if speed <= limits.margin and accel <= limits.margin:
                return True, last
            if blend >= duration:
                break
        return False, last

    requested = float(remaining)
    low = max(requested, MIN_REMAINING_S)
    ok, best = attempt(low)
    fastest = None
    if not ok:
        tried: dict[float, tuple] = {}

        def feasible(duration: float) -> bool:
            ok_here, found = attempt(duration)
            tried[duration] = found
            return ok_here

        speed, accel = best[5], best[6]
        factor = max(speed / limits.margin, math.sqrt(max(accel, 0.0) / limits.margin), 1.0)
        fastest = fastest_feasible(feasible, guess=low * factor, lower=low,
                                   upper=max(max_remaining, low), resolution=resolution)
        if fastest is None:
            raise InputError(f"remaining: no remainder up to {max_remaining:g} s keeps the "
                             "JACO's speed and acceleration limits from this state")
        best = tried[fastest] if fastest in tried else attempt(fastest)[1]
    out_t, out_q, d0, d1, blend, speed, accel = best
    position_jump, velocity_jump = _junction_jumps(out_t, out_q, state)
    report = RetimeReport(
        feasible=ok, requested_remaining=requested, remaining=float(out_t[-1]),
        fastest_feasible_remaining=fastest, progress=float(progress),
        shape_phase=float((entry - shape_times[0]) / (shape_times[-1] - shape_times[0])),
        blend_time=float(blend), peak_speed_ratio=speed, peak_accel_ratio=accel,
        position_jump=position_jump, velocity_jump=velocity_jump, start_offset=d0, end_offset=d1)
    return Remainder(out_t, out_q, report)


def stretch_remainder(
    times: Float[np.ndarray, " T"],
    q: Float[np.ndarray, "T 6"],
    *,
    switch_time: float,
    state: JunctionState,
    remaining: float,
    limits: RetimeLimits,
    sample_period: float = 0.02,
    resolution: float = 0.01,
) -> Remainder:
    """The no-learning baseline: the old trajectory's rest time-stretched to ``remaining`` s,
    with the same junction, goal and limit treatment as :func:`retime_remainder`."""
    return retime_remainder(times, q, switch_time=switch_time, state=state, remaining=remaining,
                            limits=limits, shape=None, sample_period=sample_period,
                            resolution=resolution)
