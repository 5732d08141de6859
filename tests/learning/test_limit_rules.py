"""The one feasibility rule and the harness's use of it at their edges (mutation survivors,
docs/testing.md): ratios exactly at a limit, per-joint limits, short trajectories, every branch
of run_method, the search's bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imfo_runtime.duration_search import fastest_feasible
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.method_types import MethodRequest, MethodResult, Trajectory
from imfo_runtime.learning.evaluation.methods import run_method
from imfo_runtime.learning.reproduction import peak_accel_ratio, peak_speed_ratio, within_limits
from imfo_runtime.robot import ARM_ACCEL_LIMIT, ARM_SPEED_LIMIT

H = 0.25  # a power of two: every quotient below is exact


def _three_frames(joint: int, *, speed: float = 0.0, accel: float = 0.0):
    """Frames at 0, H, 2H: ``joint`` at constant ``speed``, or still then accelerating."""
    times = np.array([0.0, H, 2 * H])
    joints = np.zeros((3, 6))
    joints[:, joint] = speed * times if speed else [0.0, 0.0, accel * H * H]
    return times, joints


@pytest.mark.parametrize("joint", [1, 4])
def test_exactly_at_either_limit_is_within_and_the_ratio_names_its_joint(joint):
    times, joints = _three_frames(joint, speed=float(ARM_SPEED_LIMIT[joint]))
    assert peak_speed_ratio(times, joints) == (1.0, joint)
    assert within_limits(times, joints)
    assert not within_limits(times, joints * (1 + 1e-12))
    times, joints = _three_frames(joint, accel=float(ARM_ACCEL_LIMIT[joint]))
    assert peak_accel_ratio(times, joints) == (1.0, joint)
    assert peak_speed_ratio(times, joints)[0] < 1.0
    assert within_limits(times, joints)
    assert not within_limits(times, joints * (1 + 1e-12))


def test_each_joint_is_held_to_its_own_speed_limit():
    # a wrist joint at its own (higher) limit is at 1.0, not at 48/36 of a large joint's
    times, joints = _three_frames(5, speed=float(ARM_SPEED_LIMIT[5]))
    assert peak_speed_ratio(times, joints)[0] == 1.0


def test_an_accelerations_ratio_needs_three_frames():
    times, joints = _three_frames(2, accel=1.0)
    assert peak_accel_ratio(times, joints) == (0.5, 2)
    assert peak_accel_ratio(times[:2], joints[:2]) == (0.0, 0)
    four_t = np.array([0.0, H, 2 * H, 3 * H])
    four_q = np.vstack([joints, joints[-1:] + joints[-1:]])
    assert peak_accel_ratio(four_t, four_q)[0] > 0.0


def _request(duration: float) -> MethodRequest:
    return MethodRequest(np.zeros((5, 11)), "reach", "cup_1", 0, duration)


def _sweep(amplitude: float):
    def method(request: MethodRequest) -> Trajectory:
        times = np.linspace(0.0, request.duration, 5)
        return Trajectory(times, np.outer(np.linspace(0, 1, 5), np.full(6, amplitude)))

    return method


def test_an_accepted_answer_keeps_its_trajectory_and_ratio():
    method = _sweep(0.1)
    result = run_method(method, _request(4.0))
    assert result.refused is False and result.fastest_feasible_s is None and result.reason == ""
    assert result.trajectory is not None and result.trajectory.times[-1] == 4.0
    assert result.peak_speed_ratio == pytest.approx(0.1 / 4.0 / float(ARM_SPEED_LIMIT.min()))


def test_a_method_that_raises_is_a_refusal_with_its_reason():
    def refusing(request: MethodRequest) -> Trajectory:
        raise InputError("nothing here")

    result = run_method(refusing, _request(4.0))
    assert result.trajectory is None and result.refused is True
    assert result.fastest_feasible_s is None and math.isnan(result.peak_speed_ratio)
    assert result.reason == "nothing here"
    assert result == MethodResult(None, True, None, result.peak_speed_ratio, "nothing here")


def test_a_refusal_keeps_the_too_fast_trajectory_and_a_method_raising_slower_is_no_answer():
    fast = run_method(_sweep(3.0), _request(1.0))
    assert fast.refused and fast.trajectory is not None and fast.trajectory.times[-1] == 1.0
    expected = math.ceil(3.0 / float(ARM_SPEED_LIMIT.min()) / 0.01 - 1e-9) * 0.01
    assert fast.fastest_feasible_s == pytest.approx(expected)

    def only_fast(request: MethodRequest) -> Trajectory:  # refuses every slower duration
        if request.duration > 1.0:
            raise InputError("out of reach")
        return _sweep(3.0)(request)

    assert run_method(only_fast, _request(1.0)).fastest_feasible_s is None


def test_the_search_starts_from_the_refused_duration_times_its_limit_ratio():
    """A bump of 0.36 rad on joint_1 in 1 s over three frames: speed 1.15x, acceleration 1.44x
    its limit, so the duration must grow by sqrt(1.44) = 1.2 (acceleration binds): the first
    duration asked again is 1.20 s."""
    asked: list[float] = []

    def bump(request: MethodRequest) -> Trajectory:
        asked.append(request.duration)
        joints = np.zeros((3, 6))
        joints[1, 0] = 0.36
        return Trajectory(np.linspace(0.0, request.duration, 3), joints)

    times, joints = np.linspace(0.0, 1.0, 3), bump(_request(1.0)).joints
    assert peak_accel_ratio(times, joints)[0] == pytest.approx(1.44)
    assert 1.0 < peak_speed_ratio(times, joints)[0] < 1.2
    asked.clear()
    run_method(bump, _request(1.0))
    assert asked[:2] == [1.0, pytest.approx(1.2)]


@pytest.mark.parametrize("lower, upper, expected", [(0.0, 5.0, 0.0), (0.5, 5.0, 0.5),
                                                   (2.0, 2.0, 2.0)])
def test_the_search_accepts_any_bounds_from_zero_and_equal_ones(lower, upper, expected):
    assert fastest_feasible(lambda d: True, guess=3.0, lower=lower, upper=upper) == expected


def test_the_search_from_a_guess_on_a_later_feasible_stretch():
    """Feasible on [2, 3] and from 5 s: from a guess of 5.5 s the bracket stays on the later
    stretch (5.00 s); from 1 s it finds the first (2.00 s)."""
    def feasible(d: float) -> bool:
        return 2.0 <= d <= 3.0 or d >= 5.0

    assert fastest_feasible(feasible, guess=5.5, lower=1.0, upper=60.0) == pytest.approx(5.0)
    assert fastest_feasible(feasible, guess=1.0, lower=1.0, upper=60.0) == pytest.approx(2.0)


def _half_precision_sweep() -> tuple[np.ndarray, np.ndarray]:
    """Half-precision frames whose speed ratio is 0.99970 in double precision and 1.00016 when
    computed in half precision: the verdict depends on the precision it is computed in."""
    times = np.array([0.0, 0.3, 0.7], dtype=np.float16)
    joints = np.zeros((3, 6), dtype=np.float16)
    joints[:, 0] = (np.array([0.0, 0.3, 0.7]) * ARM_SPEED_LIMIT[0] * 0.9995).astype(np.float16)
    return times, joints


def test_the_rule_is_computed_in_double_precision_whatever_comes_in():
    times, joints = _half_precision_sweep()
    wide_t, wide_q = times.astype(np.float64), joints.astype(np.float64)
    assert peak_speed_ratio(wide_t, wide_q)[0] == pytest.approx(0.99970, abs=1e-5)
    assert within_limits(times, joints) is within_limits(wide_t, wide_q) is True
    bumped = np.zeros((3, 6), dtype=np.float16)
    bumped[1, 0] = np.float16(0.1234)
    assert peak_accel_ratio(times, bumped) == peak_accel_ratio(wide_t, bumped.astype(np.float64))
    result = run_method(lambda request: Trajectory(times, joints), _request(0.7))
    assert result.peak_speed_ratio == peak_speed_ratio(wide_t, wide_q)[0]


def test_unevenly_spaced_half_precision_frames_are_differenced_in_double():
    """Half-precision values whose differences are not exact in half precision (2.18 - 0.93):
    the ratios are those of the same values in double."""
    times = np.array([0.0, 0.93310546875, 2.17578125], dtype=np.float16)
    joints = np.zeros((3, 6))
    joints[:, 0] = [0.0, 0.1953125, 0.71142578125]
    wide = times.astype(np.float64)
    double, half = peak_speed_ratio(wide, joints)[0], peak_speed_ratio(times, joints)[0]
    assert double != half  # the trap: differenced in half precision the ratio moves
    between = joints * (2.0 / (double + half))  # scaled so that the two readings straddle 1
    assert within_limits(times, between) is within_limits(wide, between)
    result = run_method(lambda request: Trajectory(times, joints), _request(2.17578125))
    assert result.peak_speed_ratio == peak_speed_ratio(wide, joints)[0]
    accel_t = np.array([0.0, 0.8955078125, 2.443359375])
    accel_q = np.zeros((3, 6), dtype=np.float16)
    accel_q[:, 0] = [0.0, 0.1827392578125, 0.82275390625]
    assert peak_accel_ratio(accel_t.astype(np.float16), accel_q.astype(np.float64)) == \
        peak_accel_ratio(accel_t, accel_q.astype(np.float64))
    assert peak_accel_ratio(accel_t, accel_q) == peak_accel_ratio(accel_t, accel_q.astype(np.float64))
    uneven = np.array([0.0, 0.493408203125, 2.4765625], dtype=np.float16)
    moved = np.zeros((3, 6))
    moved[1:, 0] = [0.4376322968469777, 0.8226966467482456]
    assert peak_accel_ratio(uneven, moved) == peak_accel_ratio(uneven.astype(np.float64), moved)
