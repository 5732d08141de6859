"""Play a joint reference on the simulated JACO, one physics step at a time, with watch points.

A reference (times, q) is joined by a cubic spline (which also gives the speed and acceleration
the servo's feed-forward needs), evaluated at every physics step at once (vectorised), then fed
to the servo step by step. ``rate_factor`` stretches the reference in time (an action that runs
long: the arm is slower than commanded). Every ``state_period`` of simulated time a
:class:`JacoSampled` (arm, fingers and every movable object's pose) is yielded (and the pacer,
if any, sleeps to the wall clock); ``watch`` is called every step and may stop the playback
early (e.g. a grasp check that failed).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
from jaxtyping import Float
from scipy.interpolate import make_interp_spline

from imfo_runtime.execution.events import JacoSampled

__all__ = ["RealtimePacer", "object_poses", "play_reference", "state_event"]


class RealtimePacer:
    """Sleeps so that simulated time runs at ``speed`` x the wall clock (for watching)."""

    def __init__(self, *, speed: float = 1.0) -> None:
        self.speed = float(speed)
        self._start: tuple[float, float] | None = None

    def __call__(self, sim_time: float) -> None:
        """Block until the wall clock has caught up with ``sim_time``."""
        now = time.monotonic()
        if self._start is None:
            self._start = (sim_time, now)
            return
        sim0, wall0 = self._start
        wait = wall0 + (sim_time - sim0) / self.speed - now
        if wait > 0:
            time.sleep(wait)


def object_poses(sim) -> dict[str, list[float]]:
    """Each movable object's free-joint pose in ``sim`` now.

    Args:
        sim: a simulation with ``indices.object_qpos`` (name -> qpos address) and ``data.qpos``
            (a :class:`imfo_runtime.execution.sim.TraySim`); one without them has no objects.

    Returns:
        name -> ``[x, y, z, qw, qx, qy, qz]`` (world frame, m and unit quaternion); empty
        when the simulation has no movable objects.
    """
    addresses = getattr(getattr(sim, "indices", None), "object_qpos", None) or {}
    if not addresses:
        return {}
    qpos = sim.data.qpos
    return {name: qpos[adr:adr + 7].tolist() for name, adr in addresses.items()}


def state_event(sim) -> JacoSampled:
    """A :class:`JacoSampled` of the simulation now (arm, fingers and the objects' poses)."""
    return JacoSampled(
        t=sim.time,
        q=sim.arm_q.tolist(),
        qd=sim.arm_qd.tolist(),
        q_ref=sim.servo.command.q.tolist(),
        fingers=sim.fingers.tolist(),
        grip_pos=sim.grip_position.tolist(),
        objects=object_poses(sim),
    )


def play_reference(
    sim,
    times: Float[np.ndarray, " K"],
    q: Float[np.ndarray, "K 6"],
    *,
    fingers: Callable[[float], np.ndarray | float | None],
    rate_factor: float = 1.0,
    state_period: float = 0.1,
    pacer: Callable[[float], None] | None = None,
    watch: Callable[[float], bool] | None = None,
) -> Iterator[JacoSampled]:
    """Run the reference from ``times[0]`` to ``times[-1]``; yield periodic JACO states.

    Args:
        sim: a :class:`imfo_runtime.execution.sim.TraySim`.
        times: (K,) strictly increasing reference times (s), starting at 0.
        q: (K, 6) joint reference.
        fingers: finger target as a function of the reference time.
        rate_factor: simulated seconds per reference second (> 1: slower than commanded).
        state_period: seconds of simulated time between yielded states.
        pacer: called with the simulation time at each state (real-time pacing).
        watch: called with the reference time after every step; True stops the playback.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    span = float(times[-1] - times[0])
    steps = int(np.ceil(span * rate_factor / sim.dt - 1e-9))
    ref_t = np.minimum(times[0] + np.arange(1, steps + 1) * sim.dt / rate_factor, times[-1])
    spline = make_interp_spline(times, q, k=3 if len(times) >= 4 else 1)
    moving = (ref_t < times[-1])[:, None]
    q_all = spline(ref_t)
    qd_all = np.where(moving, spline.derivative(1)(ref_t) / rate_factor, 0.0)
    if len(times) >= 4:
        qdd_all = np.where(moving, spline.derivative(2)(ref_t) / rate_factor**2, 0.0)
    else:
        qdd_all = np.zeros_like(q_all)
    next_state = sim.time + state_period
    due = next_state - 1e-9
    planned, offset = sim.plan_steps(q_all, qd_all, qdd_all), 0
    # The per-step loop runs ~500 times per simulated second: bound methods and plain floats
    # are looked up once here (the same values and calls, in the same order, as per step).
    step_planned, count = sim.step_planned, planned.count
    for k, t_ref in enumerate(ref_t.tolist()):
        if k - offset < count:
            step_planned(planned, k - offset, fingers=fingers(t_ref))
        else:
            command = sim.step(q_all[k], qd_all[k], qdd_all[k], fingers=fingers(t_ref))
            if not command.rate_limited.any() and k + 1 < steps:
                # The servo has caught up with the reference: pass-through again from here.
                planned, offset = sim.plan_steps(q_all[k + 1:], qd_all[k + 1:], qdd_all[k + 1:]), k + 1
                count = planned.count
        if sim.time >= due:
            next_state += state_period
            due = next_state - 1e-9
            if pacer is not None:
                pacer(sim.time)
            yield state_event(sim)
        if watch is not None and watch(t_ref):
            return
