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

Step 1 lives in :mod:`imfo_runtime.robot.commands` (re-exported here); steps 2-3 write through
views of the MuJoCo arrays looked up once (``JacoServo.write_ctrl``, ``ctrl_writer``): they run
~500 times per simulated second.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float
from scipy.interpolate import make_interp_spline

from imfo_runtime.errors import InputError
from imfo_runtime.robot.commands import (
    ServoCommand,
    finger_command,
    initial_command,
    servo_command,
)
from imfo_runtime.robot.jaco import (
    ARM_KP,
    ARM_KV,
    JacoIndices,
    build_jaco_model,
    jaco_indices,
)

__all__ = [
    "JacoServo",
    "ServoCommand",
    "TrackingResult",
    "finger_command",
    "initial_command",
    "servo_command",
    "track_trajectory",
]

def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as the equal slice when it is a contiguous ascending run (a view, no copy)."""
    index = np.asarray(index)
    if index.ndim == 1 and index.size and np.array_equal(
            index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


class _ServoBuffers:
    """Views of the servo's MuJoCo arrays, looked up once (each ``data.qpos`` access makes a new
    array object, and fancy indexing copies): the arm-only model's inputs and output, the
    scene's finger angles and actuator inputs."""

    def __init__(self, data: mujoco.MjData, inverse: mujoco.MjData,
                 indices: JacoIndices) -> None:
        self.data = data
        self.inverse = inverse
        self.qpos = data.qpos
        self.finger_qpos = _as_slice(indices.finger_qpos)
        self.ctrl = data.ctrl
        self.arm_actuators = _as_slice(indices.arm_actuators)
        self.finger_actuators = _as_slice(indices.finger_actuators)
        self.arm_ctrl = (self.ctrl[self.arm_actuators]
                         if isinstance(self.arm_actuators, slice) else None)
        self.inverse_q = inverse.qpos[:6]
        self.inverse_fingers = inverse.qpos[6:9]
        self.inverse_qd = inverse.qvel[:6]
        self.inverse_qdd = inverse.qacc[:6]
        # The fingers are at rest in the inverse model: mj_inverse reads qvel / qacc and never
        # writes them, so these zeros stay.
        inverse.qvel[6:9] = 0.0
        inverse.qacc[6:9] = 0.0
        self.torque = inverse.qfrc_inverse[:6]
        self.offset = np.empty(6)

    def load_inverse(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """The arm-only model's state: the commanded arm motion, the scene's measured fingers."""
        self.inverse_q[:] = q
        self.inverse_fingers[:] = self.qpos[self.finger_qpos]
        self.inverse_qd[:] = qd
        self.inverse_qdd[:] = qdd


class JacoServo:
    """Per-step tracking servo over a model/data pair from ``build_jaco_model`` (thin shell).

    ``apply`` writes the actuator inputs for one physics step (the caller steps MuJoCo), ``step``
    does both. The servo keeps the last command, so that rate limiting is continuous across calls;
    it starts from the arm's measured pose. Usable from an asyncio node: no threads, no blocking.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, feedforward: bool = True,
                 indices: JacoIndices | None = None):
        """Args:
            model, data: the simulation the servo drives.
            feedforward: add the inverse-dynamics torque of the commanded motion.
            indices: the arm's addresses in ``model``; None: ``jaco_indices(model)`` (a one-arm
                model; a fleet model passes each arm's prefixed ones).
        """
        self.model = model
        self.data = data
        self.indices = jaco_indices(model) if indices is None else indices
        self.feedforward = feedforward
        self._inverse_model = build_jaco_model(scene=False)
        self._inverse_model.opt.timestep = model.opt.timestep
        self._inverse_data = mujoco.MjData(self._inverse_model)
        self.kv_over_kp = ARM_KV / ARM_KP
        """(6,) velocity gain over position gain: ``q_ref = q + kv_over_kp * qd + tau / kp``."""
        self.command = initial_command(
            data.qpos[self.indices.arm_qpos], data.qpos[self.indices.finger_qpos]
        )

    def reset(self) -> None:
        """Forget the last command: the next one starts at the measured pose, at rest."""
        self.command = initial_command(
            self.data.qpos[self.indices.arm_qpos], self.data.qpos[self.indices.finger_qpos]
        )

    def _buffers(self) -> _ServoBuffers:
        """The views the per-step path writes through, made on first use (and again when
        ``data`` or the inverse model's data was replaced); a servo built field by field (the
        fleet's) gets them too."""
        buffers = self.__dict__.get("_servo_buffers")
        if (buffers is None or buffers.data is not self.data
                or buffers.inverse is not self._inverse_data):
            buffers = _ServoBuffers(self.data, self._inverse_data, self.indices)
            self._servo_buffers = buffers
        return buffers

    def feedforward_torque(self, command: ServoCommand) -> Float[np.ndarray, "6"]:
        """Inverse-dynamics torque (N m) of the commanded motion on the arm-only model."""
        buffers = self._buffers()
        buffers.load_inverse(command.q, command.qd, command.qdd)
        mujoco.mj_inverse(self._inverse_model, self._inverse_data)
        return buffers.torque.copy()

    def write_ctrl(
        self,
        q: Float[np.ndarray, "6"],
        qd: Float[np.ndarray, "6"],
        qdd: Float[np.ndarray, "6"],
        fingers: Float[np.ndarray, "3"],
        *,
        kv_qd: Float[np.ndarray, "6"] | None = None,
    ) -> None:
        """Write ``data.ctrl`` for a (limited) command: ``q + ((kv / kp) qd + tau_ff / kp)``, fingers.

        The per-step core of ``apply`` (callers holding commands that the limits pass, like
        ``TraySim.step_planned``, use it directly); no arrays are allocated.

        Args:
            q, qd, qdd: the commanded position (rad), speed (rad/s), acceleration (rad/s^2).
            fingers: the (3,) finger command (rad).
            kv_qd: ``(kv / kp) * qd`` when the caller has it already (e.g. for a whole plan).
        """
        buffers = self._buffers()
        if kv_qd is None:
            kv_qd = self.kv_over_kp * qd
        if self.feedforward:
            buffers.load_inverse(q, qd, qdd)
            mujoco.mj_inverse(self._inverse_model, self._inverse_data)
            offset = buffers.offset
            np.divide(buffers.torque, ARM_KP, out=offset)
            np.add(kv_qd, offset, out=offset)
        else:
            offset = kv_qd
        if buffers.arm_ctrl is not None:
            np.add(q, offset, out=buffers.arm_ctrl)
        else:
            buffers.ctrl[buffers.arm_actuators] = q + offset
        buffers.ctrl[buffers.finger_actuators] = fingers

    def ctrl_writer(self) -> Callable[..., None]:
        """``write_ctrl`` with every view bound once, for a caller writing many steps in a row.

        Returns:
            ``write(q, qd, qdd, kv_qd, fingers)``: the same actuator inputs as
            ``write_ctrl(q, qd, qdd, fingers, kv_qd=kv_qd)``, for this servo's current ``data``
            and ``feedforward`` (ask again after changing either).
        """
        b = self._buffers()
        if b.arm_ctrl is None:  # arm actuators not one contiguous run: the general path
            return lambda q, qd, qdd, kv_qd, fingers: self.write_ctrl(q, qd, qdd, fingers,
                                                                      kv_qd=kv_qd)
        inverse_q, inverse_fingers = b.inverse_q, b.inverse_fingers
        inverse_qd, inverse_qdd = b.inverse_qd, b.inverse_qdd
        qpos, finger_qpos, torque, offset = b.qpos, b.finger_qpos, b.torque, b.offset
        arm_ctrl, ctrl, finger_actuators = b.arm_ctrl, b.ctrl, b.finger_actuators
        model, data, inverse, kp = self._inverse_model, self._inverse_data, mujoco.mj_inverse, ARM_KP
        divide, add = np.divide, np.add
        if not self.feedforward:
            def write_plain(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, kv_qd: np.ndarray,
                            fingers: np.ndarray) -> None:
                add(q, kv_qd, out=arm_ctrl)
                ctrl[finger_actuators] = fingers
            return write_plain

        def write(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, kv_qd: np.ndarray,
                  fingers: np.ndarray) -> None:
            inverse_q[:] = q
            inverse_fingers[:] = qpos[finger_qpos]
            inverse_qd[:] = qd
            inverse_qdd[:] = qdd
            inverse(model, data)
            divide(torque, kp, out=offset)
            add(kv_qd, offset, out=offset)
            add(q, offset, out=arm_ctrl)
            ctrl[finger_actuators] = fingers
        return write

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
        self.write_ctrl(command.q, command.qd, command.qdd, command.fingers)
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


def _finger_schedule(fingers: np.ndarray | float | None, times: np.ndarray) -> np.ndarray | None:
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
    fingers: Float[np.ndarray, "T 3"] | Float[np.ndarray, " T"] | Float[np.ndarray, "3"] | float
    | None = None,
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
        fingers: finger closure per sample ((T,) or (T, 3)), or one (3,) or scalar value for
            all; None keeps the current finger command (stepwise: a sample's value holds until the next one).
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
