"""FK against known poses, IK round trips inside the limits, grasp poses."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER, HOME_Q, within_limits
from imfo_runtime.robot.kinematics import (
    GRASP_POSES,
    approach_yaw_to,
    forward_kinematics,
    grasp_fingers,
    grasp_orientation,
    grip_path,
    orientation_error,
    solve_ik,
    solve_ik_path,
)


def test_fk_known_poses_from_field_notes():
    pos, rot = forward_kinematics(np.array([0.0, np.pi, np.pi, 0.0, 0.0, 0.0]), site="pinchsite")
    np.testing.assert_allclose(pos, [0.015, 0.062, 1.214], atol=1e-3)
    pos, rot = forward_kinematics(HOME_Q)
    np.testing.assert_allclose(pos, [0.212, -0.256, 0.507], atol=1e-3)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)


def test_grip_path_matches_pointwise_fk():
    q = HOME_Q + np.linspace(0, 0.3, 5)[:, None] * np.ones(6)
    path = grip_path(q)
    assert path.shape == (5, 3)
    for t in range(5):
        np.testing.assert_allclose(path[t], forward_kinematics(q[t])[0])


def _workspace_targets(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(-0.4, 0.4, count),
            rng.uniform(-0.65, -0.3, count),
            rng.uniform(0.05, 0.5, count),
        ]
    )


def test_ik_round_trip_position_within_1mm_and_inside_limits():
    for target in _workspace_targets(20, seed=3):
        result = solve_ik(target)
        assert result.converged, target
        assert within_limits(result.q)
        assert np.linalg.norm(forward_kinematics(result.q)[0] - target) < 1e-3


def test_ik_round_trip_with_grasp_orientation():
    for i, xy in enumerate([(0.3, -0.42), (0.1, -0.5), (-0.12, -0.48), (-0.42, -0.34)]):
        target = np.array([*xy, 0.08])
        rot = grasp_orientation(i % 3, approach_yaw=approach_yaw_to(target))
        result = solve_ik(target, target_rot=rot)
        assert result.converged, target
        pos, got = forward_kinematics(result.q)
        assert np.linalg.norm(pos - target) < 1e-3
        assert np.linalg.norm(orientation_error(rot, got)) < 2e-3
        assert within_limits(result.q)


def test_unreachable_target_reports_not_converged_inside_limits():
    result = solve_ik(np.array([1.5, 0.0, 0.3]))
    assert not result.converged
    assert result.position_error > 0.3
    assert within_limits(result.q)


def test_ik_path_is_continuous_and_accurate():
    start = forward_kinematics(HOME_Q)[0]
    path = start + np.linspace(0, 1, 60)[:, None] * (np.array([0.25, -0.45, 0.12]) - start)
    result = solve_ik_path(path, q_init=HOME_Q)
    assert result.converged.all()
    assert np.max(np.abs(np.diff(result.q, axis=0))) < 0.1
    np.testing.assert_allclose(grip_path(result.q), path, atol=1e-3)


def test_grasp_poses_three_ids_distinct_orientations():
    assert [g.grasp_id for g in GRASP_POSES] == [0, 1, 2]
    rots = [grasp_orientation(i) for i in range(3)]
    for rot in rots:
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        assert rot[2, 1] > 0.9  # site y axis (finger 2-3 line) near vertical for a handle
    assert np.linalg.norm(orientation_error(rots[0], rots[2])) == pytest.approx(np.deg2rad(70))
    assert grasp_fingers(1).shape == (3,)


def test_bad_inputs_raise_one_line_errors():
    with pytest.raises(InputError, match="grasp_id: 3 is not one of 0, 1, 2"):
        grasp_orientation(3)
    with pytest.raises(InputError, match="site: 'elbow'"):
        forward_kinematics(HOME_Q, site="elbow")
    with pytest.raises(InputError, match="target_pos"):
        solve_ik(np.array([np.nan, 0, 0]))
    with pytest.raises(InputError, match="q6: shape"):
        forward_kinematics(np.zeros(5))


def test_ik_recovers_poses_made_by_fk_from_random_configurations():
    rng = np.random.default_rng(7)
    low = np.maximum(ARM_LOWER, HOME_Q - 1.5)
    high = np.minimum(ARM_UPPER, HOME_Q + 1.5)
    for _ in range(25):
        q = rng.uniform(low, high)
        pos, rot = forward_kinematics(q)
        result = solve_ik(pos, target_rot=rot)
        assert result.converged, q
        got_pos, got_rot = forward_kinematics(result.q)
        assert np.linalg.norm(got_pos - pos) < 1e-3
        assert np.linalg.norm(orientation_error(rot, got_rot)) < 2e-3
        assert within_limits(result.q)


def test_ik_pins_a_joint_at_its_limit_instead_of_crossing_it():
    # A target tucked in by the base needs joint 3 folded past its lower limit: the active set
    # holds it exactly at the limit and the other joints still reach the target.
    result = solve_ik(np.array([0.0, 0.0, 0.1]))
    assert within_limits(result.q)
    assert result.q[2] == pytest.approx(ARM_LOWER[2], abs=1e-9)
    assert result.converged
