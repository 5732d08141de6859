"""The simulated JACO the robot node steps: MuJoCo model + data behind a small stateful shell.

One :meth:`JacoPlant.step` is one control period: the (already limited) servo target is applied
and MuJoCo advances ``substeps`` physics steps. MuJoCo is imported here only, when a plant is
built, so that processes without a robot node (``imfo listen``) never load it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

__all__ = ["JacoPlant", "PlantReading"]


class PlantReading(NamedTuple):
    """What the robot node publishes about the arm at one instant."""

    q: Float[np.ndarray, "6"]
    qd: Float[np.ndarray, "6"]
    fingers: Float[np.ndarray, "3"]
    grip_pos: Float[np.ndarray, "3"]


class JacoPlant:
    """The MuJoCo JACO with its scene, stepped one control period at a time.

    Args:
        rate_hz: control rate; the physics step is the model's (2 ms) or shorter so that a
            control period is a whole number of physics steps.
    """

    def __init__(self, *, rate_hz: float) -> None:
        import mujoco

        # late import: keeps mujoco, scipy off this module's import path
        from imfo_runtime.robot import control, jaco

        self._mujoco = mujoco
        self._jaco = jaco
        self.model = jaco.build_jaco_model(scene=True)
        period = 1.0 / rate_hz
        self.substeps = max(1, math.ceil(period / self.model.opt.timestep - 1e-9))
        self.model.opt.timestep = period / self.substeps
        # Objects at rest sleep (no contact solving for a cup standing on the table) and wake
        # when the hand touches them: ~5x cheaper idle steps, the same motion when touched.
        self.model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self.period = period
        self.data = mujoco.MjData(self.model)
        jaco.reset_to_home(self.model, self.data)
        self.indices = jaco.jaco_indices(self.model)
        self.lower = np.asarray(jaco.ARM_LOWER, dtype=np.float64)
        self.upper = np.asarray(jaco.ARM_UPPER, dtype=np.float64)
        self.speed_limit = np.asarray(jaco.ARM_SPEED_LIMIT, dtype=np.float64)
        self.accel_limit = np.asarray(jaco.ARM_ACCEL_LIMIT, dtype=np.float64)
        self.finger_lower = float(np.min(jaco.FINGER_LOWER))
        self.finger_upper = float(np.max(jaco.FINGER_UPPER))
        self.finger_speed = float(np.min(jaco.FINGER_SPEED_LIMIT))
        self.servo = control.JacoServo(self.model, self.data)
        self._control = control
        self._command = self.servo.command
        self._offset: np.ndarray | None = None
        self._kp = np.asarray(jaco.ARM_KP, dtype=np.float64)

    def step(self, q_from: Float[np.ndarray, "6"], q_to: Float[np.ndarray, "6"],
             fingers: float) -> None:
        """Move the servo reference from ``q_from`` to ``q_to`` (both inside the limits) over one
        control period and advance MuJoCo that period.

        The robot area's limited command (``control.servo_command``: position, speed and
        acceleration limits) and its inverse-dynamics feed-forward are computed once per control
        period; the actuator input is interpolated across the physics substeps
        (``ctrl = q_cmd + (kv/kp) qd_cmd + tau_ff / kp``, as ``JacoServo.apply`` writes it).
        """
        control, ids = self._control, self.indices
        previous = self._command
        if self._holding(previous, q_from, q_to, fingers):
            # At rest on the same target: the command and its feed-forward are unchanged.
            command, offset = previous, self._offset
        else:
            velocity = (q_to - q_from) / self.period
            command = control.servo_command(previous, q_to, dt=self.period, qd_ref=velocity,
                                            fingers=fingers)
            offset = self.servo.kv_over_kp * command.qd + self.servo.feedforward_torque(command) / self._kp
        step_q = command.q - previous.q
        step_fingers = command.fingers - previous.fingers
        ctrl = self.data.ctrl
        for substep in range(1, self.substeps + 1):
            share = substep / self.substeps
            ctrl[ids.arm_actuators] = previous.q + share * step_q + offset
            ctrl[ids.finger_actuators] = previous.fingers + share * step_fingers
            self._mujoco.mj_step(self.model, self.data)
        self._command = command
        self._offset = offset
        self.servo.command = command

    def _holding(self, previous: Any, q_from: np.ndarray, q_to: np.ndarray, fingers: float) -> bool:
        # ndarray methods, not np.any / np.array_equal: this runs every control step.
        return bool(self._offset is not None and not previous.step_velocity.any()
                    and not previous.qd.any() and not (q_to - q_from).any()
                    and not (q_to - previous.q).any() and not (previous.fingers - fingers).any())

    def reading(self) -> PlantReading:
        """The arm's joint positions, velocities, finger angles and grip-site position."""
        ids = self.indices
        return PlantReading(
            q=self.data.qpos[ids.arm_qpos].copy(),
            qd=self.data.qvel[ids.arm_qvel].copy(),
            fingers=self.data.qpos[ids.finger_qpos].copy(),
            grip_pos=self.data.site_xpos[ids.grip_site].copy(),
        )

    def info(self) -> dict[str, Any]:
        """Model facts for status replies."""
        return {
            "model": self.model.names.split(b"\0", 1)[0].decode() or "jaco",
            "nq": int(self.model.nq),
            "physics_timestep_s": float(self.model.opt.timestep),
            "substeps": self.substeps,
            "sleeping_bodies": True,
            "servo": "robot.control.servo_command + JacoServo feed-forward, once per control step",
        }

