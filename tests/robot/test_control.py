"""Tracking controller: small error on smooth motion, limits never exceeded, rate limiting."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.robot.control import (
    JacoServo,
    initial_command,
    servo_command,
    track_trajectory,
)
from imfo_runtime.robot.jaco import (
    ARM_ACCEL_LIMIT,
    ARM_LOWER,
    ARM_SPEED_LIMIT,
    ARM_UPPER,
    FINGER_LOWER,
    FINGER_UPPER,
    HOME_Q,
    build_jaco_model,
    jaco_indices,
    reset_to_home,
)

DT = 0.002


@pytest.fixture(scope="module")
def arm():
    model = build_jaco_model(scene=False)
    return model, mujoco.MjData(model)


def _smooth(amplitude: float, duration: float = 4.0, frames: int = 101):
    times = np.linspace(0.0, duration, frames)
    profile = 1.0 - np.cos(2 * np.pi * 0.25 * times)  # starts at rest
    return times, HOME_Q + amplitude * profile[:, None] * np.array([1, 1, -1, 1, -1, 1])


def test_feedforward_tracks_smooth_trajectory_to_1e_3_rad(arm):
    model, data = arm
    reset_to_home(model, data)
    times, q_ref = _smooth(0.1)
    result = track_trajectory(model, data, times, q_ref)
    assert not result.rate_limited and not result.position_clipped
    assert result.max_error < 1e-3
    assert np.max(np.abs(result.q_actual - q_ref)) < 1e-3
    assert result.q_actual.shape == (101, 6)
    np.testing.assert_allclose(result.q_commanded, q_ref, atol=1e-9)


def test_feedforward_beats_the_plain_servo(arm):
    model, data = arm
    times, q_ref = _smooth(0.1)
    reset_to_home(model, data)
    plain = track_trajectory(model, data, times, q_ref, feedforward=False)
    reset_to_home(model, data)
    full = track_trajectory(model, data, times, q_ref)
    assert plain.max_error > 10 * full.max_error


def test_too_fast_reference_is_rate_limited_and_reported(arm):
    model, data = arm
    reset_to_home(model, data)
    times = np.linspace(0.0, 1.0, 11)
    q_ref = HOME_Q + np.linspace(0, 1.5, 11)[:, None] * np.ones(6)  # 1.5 rad/s, over every limit
    result = track_trajectory(model, data, times, q_ref, hold=2.0)
    assert result.rate_limited
    assert np.all(result.max_commanded_speed <= ARM_SPEED_LIMIT)
    steps = np.abs(np.diff(result.q_commanded, axis=0)) / np.diff(times)[:, None]
    assert np.all(steps <= ARM_SPEED_LIMIT + 1e-9)
    assert result.max_reference_deviation > 0.5


def test_reference_outside_position_limits_is_clipped_not_followed(arm):
    model, data = arm
    reset_to_home(model, data)
    times = np.linspace(0.0, 6.0, 31)
    q_ref = np.tile(HOME_Q, (31, 1))
    q_ref[:, 1] = np.linspace(HOME_Q[1], ARM_UPPER[1] + 0.5, 31)  # joint_2 past its upper limit
    result = track_trajectory(model, data, times, q_ref, hold=1.0)
    assert result.position_clipped
    assert np.all(result.q_commanded <= ARM_UPPER) and np.all(result.q_commanded >= ARM_LOWER)
    assert np.all(result.q_actual[:, 1] <= ARM_UPPER[1] + 0.01)


def test_fingers_follow_their_schedule_within_limits():
    model = build_jaco_model(scene=False)
    data = mujoco.MjData(model)
    reset_to_home(model, data)
    times = np.linspace(0.0, 2.0, 3)
    result = track_trajectory(model, data, times, np.tile(HOME_Q, (3, 1)), fingers=5.0, hold=1.0)
    fingers = data.qpos[jaco_indices(model).finger_qpos]
    assert np.all(fingers > 1.2) and np.all(fingers <= FINGER_UPPER + 0.02)
    assert result.fingers_actual.shape == (3, 3)


reference = st.lists(st.floats(-20, 20), min_size=6, max_size=6).map(np.array)


@settings(max_examples=60, deadline=None)
@given(st.lists(reference, min_size=1, max_size=8), st.floats(-5, 5))
def test_servo_command_never_breaks_a_limit(refs, finger):
    command = initial_command(HOME_Q, FINGER_LOWER)
    for q_ref in refs:
        for _ in range(5):
            nxt = servo_command(command, q_ref, dt=DT, qd_ref=q_ref - HOME_Q, fingers=finger)
            assert np.all(nxt.q >= ARM_LOWER) and np.all(nxt.q <= ARM_UPPER)
            assert np.all(np.abs(nxt.q - command.q) <= ARM_SPEED_LIMIT * DT + 1e-12)
            assert np.all(np.abs(nxt.qd) <= ARM_SPEED_LIMIT)
            accel = np.abs(nxt.step_velocity - command.step_velocity) / DT
            assert np.all(accel[nxt.rate_limited] <= ARM_ACCEL_LIMIT[nxt.rate_limited] + 1e-6)
            assert np.all(nxt.fingers >= FINGER_LOWER) and np.all(nxt.fingers <= FINGER_UPPER)
            command = nxt


def test_feasible_reference_passes_through_exactly():
    command = initial_command(HOME_Q, FINGER_LOWER)
    for k in range(1, 50):
        q_ref = HOME_Q + 0.5 * (k * DT) ** 2  # 1 rad/s^2, inside every limit
        command = servo_command(command, q_ref, dt=DT, qd_ref=np.full(6, k * DT))
        np.testing.assert_allclose(command.q, q_ref, atol=1e-12)
        assert not command.rate_limited.any()


def test_servo_apply_sets_ctrl_and_step_advances(arm):
    model, data = arm
    reset_to_home(model, data)
    servo = JacoServo(model, data)
    before = data.time
    # 5e-6 rad in one step from rest is inside the acceleration limit: passed through exactly.
    command = servo.step(HOME_Q + 5e-6, np.zeros(6), fingers=1.0)
    assert data.time == pytest.approx(before + model.opt.timestep)
    np.testing.assert_allclose(command.q, HOME_Q + 5e-6)
    assert not command.rate_limited.any()
    jump = servo.step(HOME_Q + 0.1, np.zeros(6))  # a jump is chased at the limits
    assert jump.rate_limited.all()
    assert np.all(np.abs(jump.step_velocity - command.step_velocity) <= ARM_ACCEL_LIMIT * DT + 1e-9)
    assert np.all(np.isfinite(data.ctrl))


def test_bad_trajectory_input(arm):
    model, data = arm
    with pytest.raises(InputError, match="times: value 1 at index 2 is not > 1"):
        track_trajectory(model, data, np.array([0.0, 1.0, 1.0]), np.tile(HOME_Q, (3, 1)))
    with pytest.raises(InputError, match=r"q_ref: shape \(3, 5\)"):
        track_trajectory(model, data, np.arange(3.0), np.zeros((3, 5)))
    with pytest.raises(InputError, match="fingers: shape"):
        track_trajectory(model, data, np.arange(3.0), np.tile(HOME_Q, (3, 1)), fingers=np.ones(4))


def test_run_period_tracks_a_sampled_reference_with_acceleration(arm):
    model, data = arm
    w = 2 * np.pi * 0.25
    lags = {}
    for with_qdd in (False, True):
        reset_to_home(model, data)
        servo = JacoServo(model, data)
        worst = 0.0
        for i in range(150):  # 100 Hz control, 1.5 s
            t = i * 0.01
            q = HOME_Q + 0.1 * (1 - np.cos(w * t))
            qd = np.full(6, 0.1 * w * np.sin(w * t))
            qdd = np.full(6, 0.1 * w * w * np.cos(w * t))
            command = servo.run_period(q, qd, qdd if with_qdd else None, period=0.01)
            assert with_qdd is False or not command.rate_limited.any()
            target = HOME_Q + 0.1 * (1 - np.cos(w * (t + 0.01)))
            worst = max(worst, float(np.abs(data.qpos[:6] - target).max()))
        lags[with_qdd] = worst
    assert lags[True] < 3e-4
    assert lags[False] > 5 * lags[True]
