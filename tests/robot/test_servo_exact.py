"""The servo's fast per-step paths give the same numbers, bit for bit, as its array definition.

``servo_command`` runs per joint on Python floats and ``JacoServo.write_ctrl`` /
``TraySim.step_planned`` write through cached views; the tray scenario's results must not move
by one bit for that (issue 17), so each is checked here against the plain array formulation.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.robot.control import (
    JacoServo,
    ServoCommand,
    finger_command,
    initial_command,
    servo_command,
)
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
    HOME_Q,
    build_jaco_model,
    reset_to_home,
)


def _array_servo_command(previous: ServoCommand, q_ref, *, dt, qd_ref, qdd_ref, fingers):
    """``servo_command`` as numpy array operations (its definition before issue 17)."""
    v_max = ARM_SPEED_LIMIT * (1.0 - 1e-9)
    dv_max = ARM_ACCEL_LIMIT * dt
    target = np.clip(q_ref, ARM_LOWER, ARM_UPPER)
    clipped = target != q_ref
    error = target - previous.q
    v_exact = error / dt
    follows = (np.abs(v_exact) <= v_max) & (np.abs(v_exact - previous.step_velocity) <= dv_max)
    qd_ref_limited = np.clip(np.where(clipped, 0.0, qd_ref), -v_max, v_max)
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
        finger_target = np.clip(np.broadcast_to(np.asarray(fingers, dtype=np.float64), (3,)),
                                FINGER_LOWER, FINGER_UPPER)
        step = FINGER_SPEED_LIMIT * dt
        finger_cmd = previous.fingers + np.clip(finger_target - previous.fingers, -step, step)
    return ServoCommand(q, qd, qdd, finger_cmd, velocity, ~follows, clipped)


def _same_bits(a: ServoCommand, b: ServoCommand) -> None:
    for name, x, y in zip(ServoCommand._fields, a, b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name}: {x} != {y}"


_floats = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-5, 1e-3, 0.02, 0.5, 8.0]),
       dt=st.sampled_from([0.002, 0.001, 0.01]),
       fingers=st.one_of(st.none(), st.floats(-0.5, 2.0), st.just("array")),
       at_limit=st.booleans(), braking=st.booleans())
def test_servo_command_equals_its_array_definition_bit_for_bit(seed, scale, dt, fingers,
                                                               at_limit, braking):
    rng = np.random.default_rng(seed)
    q_prev = rng.uniform(ARM_LOWER, ARM_UPPER)
    if at_limit:  # commands sitting on a limit (the at-limit speed zeroing)
        q_prev = np.where(rng.random(6) < 0.5, ARM_LOWER, ARM_UPPER)
    previous = ServoCommand(q_prev, rng.normal(0, 0.3, 6), rng.normal(0, 1, 6),
                            rng.uniform(FINGER_LOWER, FINGER_UPPER),
                            rng.normal(0, 0.5, 6) * rng.integers(0, 2, 6), np.zeros(6, bool),
                            np.zeros(6, bool))
    q_ref = q_prev + scale * rng.normal(size=6)
    if rng.random() < 0.3:
        q_ref[rng.integers(0, 6)] = q_prev[0]  # an exact pass-through value somewhere
    qd_ref = rng.normal(0, 1, 6) * rng.integers(0, 2, 6)
    qdd_ref = rng.normal(0, 3, 6)
    if braking:  # moving at about the braking-curve speed: the chase is not accel-clipped
        error = np.clip(q_ref, ARM_LOWER, ARM_UPPER) - q_prev
        chase = np.clip(qd_ref, -ARM_SPEED_LIMIT, ARM_SPEED_LIMIT) + np.sign(error) * np.sqrt(
            2.0 * ARM_ACCEL_LIMIT * np.abs(error))
        previous = previous._replace(step_velocity=chase + 1e-3 * rng.normal(size=6) * dt / 0.002)
    target = rng.uniform(-0.5, 2.0, 3) if fingers == "array" else fingers
    got = servo_command(previous, q_ref, dt=dt, qd_ref=qd_ref, qdd_ref=qdd_ref, fingers=target)
    want = _array_servo_command(previous, q_ref, dt=dt, qd_ref=qd_ref, qdd_ref=qdd_ref,
                                fingers=target)
    _same_bits(got, want)


def test_servo_command_defaults_and_a_chase_to_rest_match_the_array_definition():
    command = initial_command(HOME_Q, FINGER_LOWER)
    q_ref = HOME_Q + np.array([0.3, -0.2, 0.1, 0.0, 1.0, -1.0])
    reference, lagged = command, 0
    for _ in range(1500):  # chase a far target until it settles on it
        command = servo_command(command, q_ref, dt=0.002, fingers=1.0)
        reference = _array_servo_command(reference, q_ref, dt=0.002, qd_ref=np.zeros(6),
                                         qdd_ref=np.zeros(6), fingers=1.0)
        _same_bits(command, reference)
        lagged += bool(command.rate_limited.any())
    assert lagged > 100 and not command.rate_limited.any()
    np.testing.assert_allclose(command.q, q_ref, atol=1e-12)


def test_finger_command_holds_none_and_refuses_a_bad_shape():
    previous = np.array([0.2, 0.3, 0.4])
    assert finger_command(previous, None, dt=0.002) is previous
    with pytest.raises(ValueError):
        finger_command(previous, np.ones(2), dt=0.002)


@pytest.fixture()
def scene():
    model = build_jaco_model(scene=True)
    data = mujoco.MjData(model)
    reset_to_home(model, data)
    mujoco.mj_forward(model, data)
    return model, data


def _reference_ctrl(servo: JacoServo, command: ServoCommand) -> np.ndarray:
    """The actuator inputs as ``apply`` formed them before issue 17 (fresh inverse state)."""
    inverse = servo._inverse_data
    inverse.qpos[:6] = command.q
    inverse.qpos[6:9] = servo.data.qpos[servo.indices.finger_qpos]
    inverse.qvel[:6] = command.qd
    inverse.qvel[6:9] = 0.0
    inverse.qacc[:6] = command.qdd
    inverse.qacc[6:9] = 0.0
    mujoco.mj_inverse(servo._inverse_model, inverse)
    offset = (ARM_KV / ARM_KP) * command.qd + inverse.qfrc_inverse[:6].copy() / ARM_KP
    ctrl = servo.data.ctrl.copy()
    ctrl[servo.indices.arm_actuators] = command.q + offset
    ctrl[servo.indices.finger_actuators] = command.fingers
    return ctrl


def test_apply_writes_the_same_actuator_inputs_as_the_array_formula(scene):
    model, data = scene
    servo = JacoServo(model, data)
    rng = np.random.default_rng(3)
    for k in range(300):
        q_ref = HOME_Q + 0.05 * np.sin(0.02 * k + np.arange(6)) + 1e-3 * rng.normal(size=6)
        command = servo.apply(q_ref, 0.1 * np.cos(0.02 * k + np.arange(6)), rng.normal(0, 1, 6),
                              fingers=1.35 if k > 150 else 0.15)
        got = data.ctrl.copy()
        assert got.tobytes() == _reference_ctrl(servo, command).tobytes(), k
        # the reference set every inverse input itself; the next write_ctrl must not care
        mujoco.mj_step(model, data)


def test_step_planned_equals_the_servo_formula_while_fingers_close_and_hold():
    from imfo_runtime.execution.sim import TraySim

    sim = TraySim()
    q0 = sim.servo.command.q.copy()
    steps = 900
    t = np.arange(1, steps + 1) * sim.dt
    q_ref = q0 + 0.05 * (1 - np.cos(2 * np.pi * 0.4 * t))[:, None] * np.array([1, -1, 1, 1, -1, 1])
    qd_ref = np.gradient(q_ref, sim.dt, axis=0)
    qdd_ref = np.gradient(qd_ref, sim.dt, axis=0)
    planned = sim.plan_steps(q_ref, qd_ref, qdd_ref)
    assert planned.count == steps
    closure = np.full(3, 0.45)
    held = 0
    for k in range(steps):
        # open (float) -> closing (array; the same object or an equal copy) -> reached and held
        # -> a new float target, reached and held
        fingers = (0.15 if k < 100 else (closure if k % 2 else closure.copy()) if k < 500
                   else 0.6)
        previous = sim.servo.command
        expected_fingers = finger_command(previous.fingers, fingers, dt=sim.dt)
        expected = ServoCommand(planned.q[k], planned.qd[k], planned.qdd[k], expected_fingers,
                                planned.step_velocity[k], np.zeros(6, bool), np.zeros(6, bool))
        want = _reference_ctrl(sim.servo, expected)
        sim.step_planned(planned, k, fingers=fingers)
        command = sim.servo.command
        held += command.fingers is previous.fingers
        assert command.fingers.tobytes() == expected_fingers.tobytes(), k
        assert command.q.tobytes() == planned.q[k].tobytes()
        # step_planned already stepped; the inputs it wrote are still in ctrl
        assert sim.data.ctrl.tobytes() == want.tobytes(), k
    # the finger command was reused once the fingers had reached each target
    assert held > 100 + 200 + 300
