"""Retargeting a human action: IK rows, the position-only fallback, one time scale, relative speeds."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.human_retarget import (
    RetargetResult,
    common_time_scale,
    feasible_time_scale,
    relative_speed_labels,
    retarget_human_action,
    scale_set_durations,
)
from imfo_runtime.demos.labels import SpeedThresholds
from imfo_runtime.demos.synth import check_joint_path, synthesize_action
from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_ACCEL_LIMIT, ARM_LOWER, ARM_SPEED_LIMIT, ARM_UPPER
from imfo_runtime.robot.kinematics import grip_path


@pytest.fixture(scope="module")
def grasp_action():
    return synthesize_action(kind="grasp", target="cup_2", duration=5.5, seed=3)


def human_pace(has: np.ndarray, speedup: float) -> np.ndarray:
    """The same HAS played ``speedup`` times faster (a person's pace)."""
    rows = np.array(has)
    rows[:, 10] /= speedup
    return rows


@pytest.mark.parametrize(("kind", "target"), [("reach", "cup_1"), ("grasp", "cup_2"),
                                              ("reach", "bowl")])
def test_known_labels_reproduce_the_generators_rows(kind, target):
    action = synthesize_action(kind=kind, target=target, duration=5.5, seed=8)
    result = retarget_human_action(np.asarray(action.has), kind=kind, target=target,
                                   grasp_id=action.grasp)
    assert isinstance(result, RetargetResult)
    assert result.retargeted and result.orientation_kept and result.method == "action IK"
    assert result.note == ""
    np.testing.assert_allclose(result.joints, action.joints, atol=1e-9)
    assert result.position_error.max() < 1e-3
    np.testing.assert_allclose(np.linalg.norm(grip_path(result.joints) - (action.hand_path
                               - np.array([0.0, -0.05, 0.07])), axis=1), result.position_error,
                               atol=1e-12)


def test_orientation_fallback_is_position_only_and_said(grasp_action):
    has = np.array(grasp_action.has)
    has[:, 6:9] += np.array([0.2, 0.2, 0.1])  # the grasp's orientation cannot be held there
    result = retarget_human_action(has, kind="grasp", target="cup_2", grasp_id=0)
    assert not result.orientation_kept and result.method == "position-only IK"
    assert result.note.startswith("orientation not kept:")
    assert result.position_error.max() < 1e-3
    assert np.all(result.joints >= ARM_LOWER) and np.all(result.joints <= ARM_UPPER)
    assert np.abs(np.diff(result.joints, axis=0)).max() < 0.5  # no 2 pi flips


def test_unknown_target_and_no_orientation_asked(grasp_action):
    has = np.asarray(grasp_action.has)
    unknown = retarget_human_action(has, kind="reach", target="unknown", grasp_id=0)
    assert not unknown.orientation_kept and "'unknown'" in unknown.note
    assert unknown.position_error.max() < 1e-3
    plain = retarget_human_action(has, kind="grasp", target="cup_2", grasp_id=0, orientation=False)
    assert plain.method == "position-only IK" and plain.note == "orientation not asked for"
    assert plain.position_error.max() < 1e-3


def test_out_of_reach_and_bad_input(grasp_action):
    has = np.array(grasp_action.has)
    has[:, 6:9] += np.array([0.0, 0.0, 1.5])
    with pytest.raises(InputError, match="action 4 frame 0: grip-site IK error .* out of the JACO's reach"):
        retarget_human_action(has, kind="grasp", target="cup_2", grasp_id=0, label="action 4")
    with pytest.raises(InputError, match="field 'kind'"):
        retarget_human_action(has, kind="wave", target="cup_2", grasp_id=0)
    with pytest.raises(InputError, match="field 'grasp_id'"):
        retarget_human_action(has, kind="grasp", target="cup_2", grasp_id=3)
    with pytest.raises(InputError, match="field 'has'"):
        retarget_human_action(has[:, :9], kind="grasp", target="cup_2", grasp_id=0)


def test_feasible_time_scale_matches_the_analytic_factor():
    times = np.linspace(0.0, 2.0, 2001)
    joints = np.zeros((times.size, 6))
    omega, amplitude = np.pi, 0.5  # speed 1.571 rad/s (joint 1 limit 0.628), accel 4.93 (limit 2)
    joints[:, 0] = amplitude * np.sin(omega * times)
    factor = feasible_time_scale(times, joints)
    expected = max(amplitude * omega / ARM_SPEED_LIMIT[0],
                   np.sqrt(amplitude * omega**2 / ARM_ACCEL_LIMIT[0]))
    assert factor == pytest.approx(expected, rel=1e-3)
    assert feasible_time_scale(times * 10.0, joints) == 1.0


def test_scaled_human_pace_is_within_speed_and_acceleration_limits():
    place = synthesize_action(kind="place", target="cup_1", duration=5.5, seed=3)
    has = human_pace(np.asarray(place.has), 4.0)  # a 1.4 s place: too fast for the JACO
    result = retarget_human_action(has, kind="place", target="cup_1", grasp_id=place.grasp)
    times = has[:, 10]
    factor = feasible_time_scale(times, result.joints)
    assert factor > 1.0
    scaled = times * factor
    check_joint_path(result.joints, scaled)  # speed limits included
    accel = np.gradient(np.gradient(result.joints, scaled, axis=0), scaled, axis=0)
    assert np.all(np.abs(accel).max(axis=0) <= ARM_ACCEL_LIMIT)
    assert feasible_time_scale(scaled, result.joints) == 1.0


def test_one_common_factor_keeps_fast_faster_than_slow():
    times = [np.linspace(0.0, d, 101) for d in (1.0, 2.0, 1.5)]
    paths = [(t, np.outer(np.sin(np.pi * t / t[-1]) ** 2, np.ones(6)) * 0.8) for t in times]
    factor = common_time_scale(paths)
    assert factor == pytest.approx(max(feasible_time_scale(t, q) for t, q in paths))
    assert factor >= 1.0
    scaled = scale_set_durations([1.0, 2.0, 1.5], factor=factor)
    assert scaled == pytest.approx((factor, 2 * factor, 1.5 * factor))
    assert scaled[0] < scaled[2] < scaled[1]
    for (t, q) in paths:
        assert feasible_time_scale(t * factor, q) == 1.0
    assert common_time_scale([]) == 1.0
    with pytest.raises(InputError, match="field 'factor' value 0.5"):
        scale_set_durations([1.0], factor=0.5)


def test_relative_speed_labels_tertiles_and_given():
    tertiles = relative_speed_labels([2.0, 1.0, 3.0, 1.2, 2.9, 2.1])
    assert tertiles.method == "tertiles"
    assert tertiles.labels == ("normal", "high", "low", "high", "low", "normal")
    lows = np.percentile([2.0, 1.0, 3.0, 1.2, 2.9, 2.1], [100 / 3, 200 / 3])
    assert tertiles.thresholds == SpeedThresholds(*lows)
    given = relative_speed_labels([2.0, 1.0, 3.0], thresholds={"high_below": 1.5, "low_from": 2.5})
    assert given.labels == ("normal", "high", "low") and given.method == "given"
    assert relative_speed_labels([4.0], thresholds=SpeedThresholds(5.0, 9.0)).labels == ("high",)
    assert relative_speed_labels([3.0, 3.0, 3.0]).labels == ("normal",) * 3
    assert relative_speed_labels([1.0, 2.0, 3.0]).labels == ("high", "normal", "low")
    with pytest.raises(InputError, match="field 'durations'"):
        relative_speed_labels([1.0, -2.0])
    with pytest.raises(InputError, match="high_below"):
        relative_speed_labels([1.0], thresholds={"high_below": 3.0, "low_from": 2.0})
