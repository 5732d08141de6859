"""Joint-trajectory tracking for the simulated JACO: limited commands, servo feed-forward.

Per physics step the controller

1. turns the reference ``(q_ref, qd_ref, qdd_ref)`` into a *command* that the real arm would
   accept: positions clipped to ``[ARM_LOWER, ARM_UPPER]``, each step's change rate-limited to
   ``ARM_SPEED_LIMIT`` (so a too-fast reference lags instead of violating a limit; the result says
   so), and the commanded speed clipped likewise (``servo_command``, pure);
2. adds the inverse-dynamics torque of the commanded motion (``mj_inverse`` on an arm-only copy of
   the model: gravity, Coriolis, inertia, joint friction; a carried object is left to the servo);
3. writes the position actuators' input ``ctrl = q_cmd + (kv / kp) qd_cmd + tau_ff / kp``, so the
   actuator force is ``kp (q_cmd - q) + kv (qd_cmd - qd) + tau_ff``, clamped by the actuators'
   force range to the real torque limits.

``ctrl`` is thus an actuator input, not a commanded position: the commanded positions are
``ServoCommand.q`` (always inside the limits). The plain servo lags 0.05-0.09 rad on a 0.25 Hz
sine; with both feed-forward terms it tracks to ~1e-4 rad (field notes).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float
from scipy.interpolate import make_interp_spline

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import (
    ARM_ACCEL_LIMIT,
    ARM_KP,
    ARM_KV,
    ARM_LOWER,
    ARM_SPEED_LIMIT,
    ARM_UPPER,
    FINGER_LOWER,
    FINGER_SPEED_LIMIT,
    FINGER_UPPER,
    build_jaco_model,
    jaco_indices,
)

__all__ = [
    "JacoServo",
    "ServoCommand",
    "TrackingResult",
    "initial_command",
    "servo_command",
    "track_trajectory",
]

# Rate limiting with a hair of margin: float round-off must never report 36.0000001 deg/s.
_SPEED_MARGIN = 1.0 - 1e-9


class ServoCommand(NamedTuple):
    """What the servo is told at one physics step (all inside the JACO's limits)."""

    q: Float[np.ndarray, "6"]
    """Commanded joint angles (rad), inside ``[ARM_LOWER, ARM_UPPER]``."""
    qd: Float[np.ndarray, "6"]
    """Commanded speed (rad/s) for the servo's damping / feed-forward, ``|qd| <= ARM_SPEED_LIMIT``."""
    qdd: Float[np.ndarray, "6"]
    fingers: Float[np.ndarray, "3"]
    step_velocity: Float[np.ndarray, "6"]
    """(q - previous q) / dt: the speed the command actually moved at (rad/s)."""
    rate_limited: np.ndarray
    """(6,) bool: the reference broke the speed or acceleration limit on this step (command lags)."""
    position_clipped: np.ndarray
    """(6,) bool: the reference lay outside the position limits on this step."""


def initial_command(q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"]) -> ServoCommand:
    """A command at rest at the given (measured) pose, clipped into the limits."""
    return ServoCommand(
        np.clip(np.asarray(q, dtype=np.float64), ARM_LOWER, ARM_UPPER),
        np.zeros(6),
        np.zeros(6),
        np.clip(np.asarray(fingers, dtype=np.float64), FINGER_LOWER, FINGER_UPPER),
        np.zeros(6),
        np.zeros(6, dtype=bool),
        np.zeros(6, dtype=bool),
    )


def servo_command(
    previous: ServoCommand,
    q_ref: Float[np.ndarray, "6"],
    *,
    dt: float,
    qd_ref: Float[np.ndarray, "6"] | None = None,
    qdd_ref: Float[np.ndarray, "6"] | None = None,
    fingers: Float[np.ndarray, "3"] | float | None = None,
) -> ServoCommand:
    """The next limited command from the previous one and the reference (pure).

    A reference that moves within ``ARM_SPEED_LIMIT`` and ``ARM_ACCEL_LIMIT`` is passed through
    exactly. Otherwise the command chases it as fast as the limits allow, braking in time
    (speed toward the target at most ``sqrt(2 a_max |error|)``), and the joint is flagged
    ``rate_limited``. Positions are finally clipped into ``[ARM_LOWER, ARM_UPPER]``.

    Args:
        previous: the command of the step before (``initial_command`` to start).
        q_ref: reference joint angles (rad).
        dt: time since the previous command (s), the physics step.
        qd_ref, qdd_ref: reference speed and acceleration (zeros when omitted).
        fingers: finger closure target (rad), scalar or (3,); None keeps the previous one.

    Returns:
        A ``ServoCommand`` with ``q`` inside the limits, each joint moved at most
        ``ARM_SPEED_LIMIT * dt`` from ``previous.q``, and ``|qd| <= ARM_SPEED_LIMIT``.
    """
    q_ref = np.asarray(q_ref, dtype=np.float64)
    qd_ref = np.zeros(6) if qd_ref is None else np.asarray(qd_ref, dtype=np.float64)
    qdd_ref = np.zeros(6) if qdd_ref is None else np.asarray(qdd_ref, dtype=np.float64)
    if not (np.all(np.isfinite(q_ref)) and np.all(np.isfinite(qd_ref))):
        raise InputError(f"q_ref: {q_ref.tolist()} (or qd_ref) has NaN or inf")
    if not dt > 0:
        raise InputError(f"dt: {dt} is not > 0")
    v_max = ARM_SPEED_LIMIT * _SPEED_MARGIN
    dv_max = ARM_ACCEL_LIMIT * dt
    target = np.clip(q_ref, ARM_LOWER, ARM_UPPER)
    clipped = target != q_ref
    error = target - previous.q
    v_exact = error / dt
    follows = (np.abs(v_exact) <= v_max) & (np.abs(v_exact - previous.step_velocity) <= dv_max)
    qd_ref_limited = np.clip(np.where(clipped, 0.0, qd_ref), -v_max, v_max)
    # Chase: reference speed plus a braking-curve approach, then speed and acceleration limits.
    v_chase = qd_ref_limited + np.sign(error) * np.sqrt(2.0 * ARM_ACCEL_LIMIT * np.abs(error))
    v_chase = np.clip(v_chase, -v_max, v_max)
    v_chase = previous.step_velocity + np.clip(v_chase - previous.step_velocity, -dv_max, dv_max)
    velocity = np.where(follows, v_exact, v_chase)
    q = np.clip(previous.q + velocity * dt, ARM_LOWER, ARM_UPPER)
    velocity = (q - previous.q) / dt
    qd = np.where(follows, qd_ref_limited, velocity)
    qdd = np.where(follows & ~clipped, qdd_ref, 0.0)
    at_limit = ((q <= ARM_LOWER) & (qd < 0)) | ((q >= ARM_UPPER) & (qd > 0))
    qd = np.where(at_limit, 0.0, qd)
    if fingers is None:
        finger_cmd = previous.fingers
    else:
        finger_target = np.clip(
            np.broadcast_to(np.asarray(fingers, dtype=np.float64), (3,)), FINGER_LOWER, FINGER_UPPER
        )
        step = FINGER_SPEED_LIMIT * dt
        finger_cmd = previous.fingers + np.clip(finger_target - previous.fingers, -step, step)
    return ServoCommand(q, qd, qdd, finger_cmd, velocity, ~follows, clipped)


class JacoServo:
    """Per-step tracking servo over a model/data pair from ``build_jaco_model`` (thin shell).

    ``apply`` writes the actuator inputs for one physics step (the caller steps MuJoCo), ``step``
    does both. The servo keeps the last command, so that rate limiting is continuous across calls;
    it starts from the arm's measured pose. Usable from an asyncio node: no threads, no blocking.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, feedforward: bool = True):
        self.model = model
        self.data = data
        self.indices = jaco_indices(model)
        self.feedforward = feedforward
        self._inverse_model = build_jaco_model(scene=False)
        self._inverse_model.opt.timestep = model.opt.timestep
        self._inverse_data = mujoco.MjData(self._inverse_model)
        self._kv_over_kp = ARM_KV / ARM_KP
        self.command = initial_command(
            data.qpos[self.indices.arm_qpos], data.qpos[self.indices.finger_qpos]
        )

    def reset(self) -> None:
        """Forget the last command: the next one starts at the measured pose, at rest."""
        self.command = initial_command(
            self.data.qpos[self.indices.arm_qpos], self.data.qpos[self.indices.finger_qpos]
        )

    def feedforward_torque(self, command: ServoCommand) -> Float[np.ndarray, "6"]:
        """Inverse-dynamics torque (N m) of the commanded motion on the arm-only model."""
        inverse = self._inverse_data
        inverse.qpos[:6] = command.q
        inverse.qpos[6:9] = self.data.qpos[self.indices.finger_qpos]
        inverse.qvel[:6] = command.qd
        inverse.qvel[6:9] = 0.0
        inverse.qacc[:6] = command.qdd
        inverse.qacc[6:9] = 0.0
        mujoco.mj_inverse(self._inverse_model, inverse)
        return inverse.qfrc_inverse[:6].copy()

    def apply(
        self,
        q_ref: Float[np.ndarray, "6"],
        qd_ref: Float[np.ndarray, "6"] | None = None,
        qdd_ref: Float[np.ndarray, "6"] | None = None,
        *,
        fingers: Float[np.ndarray, "3"] | float | None = None,
    ) -> ServoCommand:
        """Set ``data.ctrl`` for the next physics step toward the reference; return the command."""
        command = servo_command(
            self.command,
            q_ref,
            dt=float(self.model.opt.timestep),
            qd_ref=qd_ref,
            qdd_ref=qdd_ref,
            fingers=fingers,
        )
        offset = self._kv_over_kp * command.qd
        if self.feedforward:
            offset = offset + self.feedforward_torque(command) / ARM_KP
        self.data.ctrl[self.indices.arm_actuators] = command.q + offset
        self.data.ctrl[self.indices.finger_actuators] = command.fingers
        self.command = command
        return command

    def step(
        self,
        q_ref: Float[np.ndarray, "6"],
        qd_ref: Float[np.ndarray, "6"] | None = None,
        qdd_ref: Float[np.ndarray, "6"] | None = None,
        *,
        fingers: Float[np.ndarray, "3"] | float | None = None,
    ) -> ServoCommand:
        """``apply`` then one ``mj_step``."""
        command = self.apply(q_ref, qd_ref, qdd_ref, fingers=fingers)
        mujoco.mj_step(self.model, self.data)
        return command

    def run_period(
        self,
        q_ref: Float[np.ndarray, "6"],
        qd_ref: Float[np.ndarray, "6"] | None = None,
        qdd_ref: Float[np.ndarray, "6"] | None = None,
        *,
        period: float,
        fingers: Float[np.ndarray, "3"] | float | None = None,
    ) -> ServoCommand:
        """Advance one control period (a whole number of physics steps) toward a reference.

        The reference given for the period's start is extrapolated inside it
        (``q + qd tau + qdd tau^2 / 2``), so the servo sees a smooth target on every physics step
        instead of a staircase (a held target would be chased, rate-limited, on most steps).
        Pass ``qdd_ref`` where known: without it the inertial feed-forward is missing (about
        4e-3 rad of lag on a 0.1 rad, 0.25 Hz motion instead of ~1e-4).
        """
        dt = float(self.model.opt.timestep)
        substeps = max(1, round(period / dt))
        q_ref = np.asarray(q_ref, dtype=np.float64)
        qd = np.zeros(6) if qd_ref is None else np.asarray(qd_ref, dtype=np.float64)
        qdd = np.zeros(6) if qdd_ref is None else np.asarray(qdd_ref, dtype=np.float64)
        command = self.command
        for k in range(substeps):
            tau = k * dt
            command = self.step(
                q_ref + qd * tau + 0.5 * qdd * tau**2, qd + qdd * tau, qdd, fingers=fingers
            )
        return command


class TrackingResult(NamedTuple):
    """A tracked trajectory, sampled at the reference times (plus maxima over every physics step)."""

    times: Float[np.ndarray, " T"]
    q_reference: Float[np.ndarray, "T 6"]
    q_commanded: Float[np.ndarray, "T 6"]
    q_actual: Float[np.ndarray, "T 6"]
    fingers_actual: Float[np.ndarray, "T 3"]
    max_error: float
    """Largest |q_actual - q_commanded| (rad) over all physics steps: the servo's tracking error."""
    max_reference_deviation: float
    """Largest |q_commanded - q_reference| (rad): nonzero when the reference broke a limit."""
    rate_limited: bool
    """The reference was faster than ``ARM_SPEED_LIMIT`` somewhere (commands lagged)."""
    rate_limited_fraction: float
    """Share of physics steps on which some joint was rate-limited."""
    position_clipped: bool
    """The reference left ``[ARM_LOWER, ARM_UPPER]`` somewhere (commands clipped)."""
    max_commanded_speed: Float[np.ndarray, "6"]
    """Per joint, the largest commanded speed (rad/s), never above ``ARM_SPEED_LIMIT``."""
    torque_saturated: bool
    """Some arm actuator hit its torque limit."""


def _finger_schedule(fingers, times: np.ndarray) -> np.ndarray | None:
    if fingers is None:
        return None
    values = np.asarray(fingers, dtype=np.float64)
    if values.ndim == 0:
        return np.full((len(times), 3), float(values))
    if values.shape == (3,):
        return np.broadcast_to(values, (len(times), 3)).copy()
    if values.shape == (len(times),):
        return np.repeat(values[:, None], 3, axis=1)
    if values.shape == (len(times), 3):
        return values
    raise InputError(f"fingers: shape {values.shape} is not scalar, (3,), (T,) or (T, 3)")


def track_trajectory(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    times: Float[np.ndarray, " T"],
    q_ref: Float[np.ndarray, "T 6"],
    *,
    fingers: Float[np.ndarray, "T 3"] | Float[np.ndarray, " T"] | float | None = None,
    feedforward: bool = True,
    hold: float = 0.0,
    servo: JacoServo | None = None,
) -> TrackingResult:
    """Execute a joint trajectory in MuJoCo from the current state of ``data``.

    The reference samples are joined by a cubic spline (which also gives ``qd_ref``, ``qdd_ref``)
    and the servo runs every physics step from ``times[0]`` to ``times[-1] + hold``. Commands start
    at the measured pose and are limited as in ``servo_command``; a reference that would exceed a
    limit is followed as closely as the limits allow and reported, never violated.

    Args:
        model, data: from ``build_jaco_model``; ``data`` is advanced in place.
        times: (T,) strictly increasing sample times (s), T >= 2.
        q_ref: (T, 6) joint angles (rad).
        fingers: finger closure per sample ((T,) or (T, 3)), or one value for all; None keeps
            the current finger command (stepwise: a sample's value holds until the next one).
        feedforward: add the ``mj_inverse`` torque (off: the plain ``kv/kp`` servo, for contrast).
        hold: seconds to keep commanding the last sample after ``times[-1]``.
        servo: an existing servo to continue from (keeps its command; default a fresh one).

    Returns:
        ``TrackingResult`` sampled at ``times``.
    """
    times = np.asarray(times, dtype=np.float64)
    q_ref = np.asarray(q_ref, dtype=np.float64)
    if times.ndim != 1 or len(times) < 2:
        raise InputError(f"times: shape {times.shape} is not (T,) with T >= 2")
    if q_ref.shape != (len(times), 6):
        raise InputError(f"q_ref: shape {q_ref.shape} is not ({len(times)}, 6)")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q_ref))):
        raise InputError("times/q_ref: has NaN or inf")
    if np.any(np.diff(times) <= 0):
        bad = int(np.argmax(np.diff(times) <= 0)) + 1
        raise InputError(
            f"times: value {times[bad]:.6g} at index {bad} is not > {times[bad - 1]:.6g}"
        )
    if hold < 0:
        raise InputError(f"hold: {hold} is not >= 0")
    finger_plan = _finger_schedule(fingers, times)
    spline = make_interp_spline(times, q_ref, k=3 if len(times) >= 4 else 1)
    velocity = spline.derivative(1)
    acceleration = spline.derivative(2) if len(times) >= 4 else None
    dt = float(model.opt.timestep)
    servo = JacoServo(model, data, feedforward=feedforward) if servo is None else servo
    indices = servo.indices
    steps = int(np.ceil((times[-1] - times[0] + hold) / dt - 1e-9))
    sample_steps = np.clip(np.round((times - times[0]) / dt).astype(int), 0, steps)
    record_q, record_cmd, record_fingers = [], [], []
    max_error = max_dev = 0.0
    limited_steps = 0
    clipped_any = saturated = False
    max_speed = np.zeros(6)
    torque_limit = model.actuator_forcerange[indices.arm_actuators, 1]
    sample = 0
    # Step k commands the reference at the state's own time t_k: the servo force is evaluated at
    # the current state, so a command for t_k+1 would lead by one step (an error of qd * dt).
    step_times = np.minimum(times[0] + np.arange(steps + 1) * dt, times[-1])
    moving = (step_times < times[-1])[:, None]
    q_targets = spline(step_times)
    qd_targets = np.where(moving, velocity(step_times), 0.0)
    qdd_targets = (
        np.where(moving, acceleration(step_times), 0.0)
        if acceleration is not None
        else np.zeros_like(q_targets)
    )
    finger_index = np.searchsorted(times, step_times, side="right") - 1
    for k in range(steps + 1):
        q_target = q_targets[k]
        finger = None if finger_plan is None else finger_plan[finger_index[k]]
        command = servo.apply(q_target, qd_targets[k], qdd_targets[k], fingers=finger)
        q_now = data.qpos[indices.arm_qpos]
        if k > 0:
            max_error = max(max_error, float(np.abs(q_now - command.q).max()))
        max_dev = max(max_dev, float(np.abs(command.q - q_target).max()))
        limited_steps += bool(command.rate_limited.any())
        clipped_any |= bool(command.position_clipped.any())
        max_speed = np.maximum(
            max_speed, np.maximum(np.abs(command.qd), np.abs(command.step_velocity))
        )
        while sample < len(times) and sample_steps[sample] == k:
            record_q.append(q_now.copy())
            record_cmd.append(command.q.copy())
            record_fingers.append(data.qpos[indices.finger_qpos].copy())
            sample += 1
        if k == steps:
            break
        mujoco.mj_step(model, data)
        force = np.abs(data.actuator_force[indices.arm_actuators])
        saturated |= bool(np.any(force >= torque_limit - 1e-9))
    return TrackingResult(
        times=times.copy(),
        q_reference=q_ref.copy(),
        q_commanded=np.array(record_cmd),
        q_actual=np.array(record_q),
        fingers_actual=np.array(record_fingers),
        max_error=max_error,
        max_reference_deviation=max_dev,
        rate_limited=limited_steps > 0,
        rate_limited_fraction=limited_steps / max(steps, 1),
        position_clipped=clipped_any,
        max_commanded_speed=max_speed,
        torque_saturated=saturated,
    )
