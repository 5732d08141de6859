"""The demonstrator's arm model: segments, minimum-jerk paths, trunk lean, elbow swivel, retargeting."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import (
    FOREARM_RATIO,
    HAND_TO_GRIP_OFFSET,
    UPPER_ARM_RATIO,
    anthropometric_arm,
    arm_joint_centres,
    elbow_positions,
    grip_to_hand,
    hand_to_grip,
    minimum_jerk,
    minimum_jerk_phase,
    shoulder_path,
    swivel_angles,
)

ARM = anthropometric_arm()


def _reach(start, end, frames=100):
    return minimum_jerk(np.asarray(start), np.asarray(end), times=np.linspace(0, 1, frames),
                        duration=1.0)


def test_winter_segment_lengths():
    arm = anthropometric_arm(height=1.75)
    assert arm.upper_arm == pytest.approx(0.186 * 1.75) == pytest.approx(UPPER_ARM_RATIO * 1.75)
    assert arm.forearm == pytest.approx(FOREARM_RATIO * 1.75)
    assert 0.30 < arm.upper_arm < 0.34 and 0.24 < arm.forearm < 0.28
    assert anthropometric_arm(height=1.60).reach < arm.reach
    np.testing.assert_allclose(arm.right, [1.0, 0.0, 0.0])  # facing +y, the right hand is +x
    with pytest.raises(InputError, match=r"field 'height' value 3.0 is not a body height"):
        anthropometric_arm(height=3.0)
    with pytest.raises(InputError, match=r"field 'forward' has no horizontal direction"):
        anthropometric_arm(forward=np.array([0.0, 0.0, 1.0]))


def test_minimum_jerk_profile():
    tau = np.linspace(0.0, 1.0, 1001)
    s = minimum_jerk_phase(tau)
    assert s[0] == 0.0 and s[-1] == 1.0
    assert s[500] == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0.0)
    speed = np.gradient(s, tau)
    assert abs(speed[0]) < 1e-5 and abs(speed[-1]) < 1e-5
    assert speed.max() == pytest.approx(1.875, rel=1e-3)  # Flash & Hogan peak speed
    np.testing.assert_allclose(minimum_jerk_phase(np.array([-1.0, 2.0])), [0.0, 1.0])


def test_minimum_jerk_path_and_superposition():
    times = np.linspace(0.0, 4.0, 81)
    path = minimum_jerk(np.zeros(3), np.array([0.3, 0.0, -0.1]), times=times, t_start=1.0,
                        duration=2.0)
    np.testing.assert_allclose(path[times <= 1.0], 0.0)
    np.testing.assert_allclose(path[times >= 3.0], [[0.3, 0.0, -0.1]] * int((times >= 3.0).sum()))
    chord = path / np.linalg.norm([0.3, 0.0, -0.1])
    assert np.allclose(np.cross(chord, [0.3, 0.0, -0.1]), 0.0)  # a straight line
    with pytest.raises(InputError, match=r"field 'duration' value 0 is not > 0 s"):
        minimum_jerk(np.zeros(3), np.ones(3), times=times, duration=0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6))
def test_joint_centres_keep_segment_lengths(offsets):
    start = np.array([-0.05, -0.50, 0.30]) + np.array(offsets[:3])
    end = np.array([0.05, -0.45, 0.20]) + np.array(offsets[3:])
    hand = _reach(start, end, frames=30)
    centres = arm_joint_centres(hand, arm=ARM)
    shoulder, elbow, wrist = centres[:, :3], centres[:, 3:6], centres[:, 6:]
    np.testing.assert_array_equal(wrist, hand)
    np.testing.assert_allclose(np.linalg.norm(elbow - shoulder, axis=1), ARM.upper_arm, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(wrist - elbow, axis=1), ARM.forearm, atol=1e-9)
    assert np.all(np.linalg.norm(wrist - shoulder, axis=1) <= ARM.comfort * ARM.reach + 1e-9)


def test_trunk_leans_only_for_far_targets():
    near = _reach([-0.1, -0.55, 0.30], [0.0, -0.55, 0.25])
    far = _reach([-0.1, -0.55, 0.30], [0.30, -0.35, 0.12])
    near_shoulder = shoulder_path(near, arm=ARM)
    far_shoulder = shoulder_path(far, arm=ARM)
    assert np.linalg.norm(near_shoulder - ARM.shoulder, axis=1).max() < 0.03
    lean = np.linalg.norm(far_shoulder[-1] - ARM.shoulder)
    assert 0.03 < lean < 0.2
    assert np.linalg.norm(far[-1] - far_shoulder[-1]) <= ARM.comfort * ARM.reach + 1e-9
    assert np.abs(np.diff(far_shoulder, axis=0)).max() < 0.01  # smooth, no jumps


def test_elbow_is_low_and_out_and_swivel_is_smooth():
    hand = _reach([-0.3, -0.45, 0.25], [0.25, -0.50, 0.15])
    centres = arm_joint_centres(hand, arm=ARM)
    shoulder, elbow, wrist = centres[:, :3], centres[:, 3:6], centres[:, 6:]
    midpoint = 0.5 * (shoulder + wrist)
    assert np.all(elbow[:, 2] < midpoint[:, 2])  # the elbow hangs below the shoulder-wrist line
    swivel = swivel_angles(wrist, shoulder, arm=ARM)
    assert np.all((swivel > 0.05) & (swivel < 1.25))
    assert np.abs(np.diff(swivel)).max() < 0.05
    assert swivel[0] > swivel[-1]  # hand across the body (left, -x) lifts the elbow more
    # outward = to the right (+x) of the shoulder-wrist line's lowest elbow position
    low = elbow_positions(wrist, shoulder, np.zeros(len(hand)), arm=ARM)
    assert np.all((elbow - low) @ ARM.right > 0.0)


def test_unreachable_wrist_is_refused():
    shoulder = np.tile(ARM.shoulder, (2, 1))
    wrist = shoulder + np.array([[0.0, 0.7, 0.0], [0.0, 0.01, 0.0]])
    with pytest.raises(InputError, match=r"frame 0: shoulder-wrist distance 0.7000 m is outside"):
        elbow_positions(wrist, shoulder, np.zeros(2), arm=ARM)
    with pytest.raises(InputError, match=r"field 'hand_path' shape \(3,\) is not \(T, 3\)"):
        arm_joint_centres(np.zeros(3))
    with pytest.raises(InputError, match=r"field 'hand_path' has NaN or inf"):
        arm_joint_centres(np.full((2, 3), np.nan))


def test_retargeting_is_a_constant_offset():
    grip = _reach([0.1, -0.45, 0.3], [0.2, -0.5, 0.1], frames=10)
    hand = grip_to_hand(grip)
    np.testing.assert_allclose(hand - grip, np.tile(HAND_TO_GRIP_OFFSET, (10, 1)))
    np.testing.assert_allclose(hand_to_grip(hand), grip)
    assert HAND_TO_GRIP_OFFSET[2] > 0.0  # the hand holds the JACO's hand from above
