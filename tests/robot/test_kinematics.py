"""FK against known poses and Kinova's published DH kinematics, IK round trips inside the limits, grasp poses."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import (
    ARM_LOWER,
    ARM_UPPER,
    GRIP_SITE_IN_KINOVA_EE,
    HOME_Q,
    KINOVA_HOME_Q,
    within_limits,
)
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


# --- Kinova's published j2n6s300 kinematics ---------------------------------------------------
# Kinova's classic DH table for the JACO2 6-DOF arm with the curved (non-spherical, 60 deg) wrist,
# the one the robot's DSP computes its end-effector pose with: kinova-ros (Kinovarobotics),
# kinova_driver/src/kinova_arm_kinematics.cpp, branch "j2n6" (also wpi_jaco_wrapper's J2D1..J2E2).
# Lengths (m): D1 base to shoulder, D2 upper arm, D3 forearm, e2 elbow offset, D4 = D5 wrist
# segments, D6 wrist to end effector; aa = wrist_deg / 2 = 30 deg.
_D1, _D2, _D3, _E2, _D4, _D5, _D6 = 0.2755, 0.4100, 0.2073, 0.0098, 0.0741, 0.0741, 0.1600
_AA = np.deg2rad(60.0) / 2.0
_SA_S2A = np.sin(_AA) / np.sin(2.0 * _AA)
_DH_D = np.array([_D1, 0.0, -_E2, -(_D3 + _SA_S2A * _D4), -(_SA_S2A * (_D4 + _D5)),
                  -(_SA_S2A * _D5 + _D6)])
_DH_A = np.array([0.0, _D2, 0.0, 0.0, 0.0, 0.0])
_DH_ALPHA = np.array([np.pi / 2, np.pi, np.pi / 2, 2 * _AA, 2 * _AA, np.pi])
# Kinova's angle convention: DH theta_i = sign_i * q_i + offset_i with q the API's joint angles.
_DH_THETA_SIGN = np.array([-1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
_DH_THETA_OFFSET = np.array([0.0, -np.pi / 2, np.pi / 2, 0.0, -np.pi, np.pi / 2])


def _kinova_dh_pose(q: np.ndarray) -> np.ndarray:
    """Kinova's end-effector frame (4 x 4, base frame) for joint angles ``q``: classic DH."""
    pose = np.eye(4)  # the j2n6 base frame of the DH table is Kinova's root frame itself
    for d, a, alpha, theta in zip(_DH_D, _DH_A, _DH_ALPHA, _DH_THETA_SIGN * q + _DH_THETA_OFFSET,
                                  strict=True):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        pose = pose @ np.array([[ct, -st * ca, st * sa, a * ct],
                                [st, ct * ca, -ct * sa, a * st],
                                [0.0, sa, ca, d],
                                [0.0, 0.0, 0.0, 1.0]])
    return pose


def _dh_check_poses(count: int, seed: int) -> np.ndarray:
    # Kinova's named poses plus random ones over one turn of every joint inside the limits.
    vertical = np.full(6, 3.1415)  # Kinova's SRDF "Vertical"
    rng = np.random.default_rng(seed)
    low = np.maximum(ARM_LOWER, HOME_Q - np.pi)
    high = np.minimum(ARM_UPPER, HOME_Q + np.pi)
    return np.vstack([KINOVA_HOME_Q, vertical, rng.uniform(low, high, size=(count, 6))])


def _rotation_angle(rot_a: np.ndarray, rot_b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(rot_a.T @ rot_b) - 1.0) / 2.0, -1.0, 1.0)))


def test_model_matches_kinovas_published_dh_kinematics():
    poses = _dh_check_poses(200, seed=11)
    ee_err, grip_err, rot_err = [], [], []
    for q in poses:
        kinova = _kinova_dh_pose(q)
        ee_pos, ee_rot = forward_kinematics(q, site="kinova_ee")
        grip_pos, grip_rot = forward_kinematics(q)
        ee_err.append(np.linalg.norm(ee_pos - kinova[:3, 3]))
        # The documented fixed tool offset: the grip site in Kinova's end-effector frame.
        grip_err.append(np.linalg.norm(grip_pos - (kinova[:3, 3] + kinova[:3, :3] @ GRIP_SITE_IN_KINOVA_EE)))
        rot_err.append(max(_rotation_angle(ee_rot, kinova[:3, :3]),
                           _rotation_angle(grip_rot, kinova[:3, :3])))
    print(f"\nKinova j2n6s300 DH vs MuJoCo, {len(poses)} poses: kinova_ee max "
          f"{1e3 * max(ee_err):.4f} mm, gripsite (+ offset) max {1e3 * max(grip_err):.4f} mm, "
          f"orientation max {1e3 * max(rot_err):.5f} mrad")
    assert max(ee_err) < 1e-4
    assert max(grip_err) < 1e-4
    assert max(rot_err) < 1e-5


def test_grip_site_sits_1mm_short_of_kinovas_end_effector():
    for q in _dh_check_poses(5, seed=12):
        ee_pos, ee_rot = forward_kinematics(q, site="kinova_ee")
        grip_pos, _ = forward_kinematics(q)
        local = ee_rot.T @ (grip_pos - ee_pos)
        np.testing.assert_allclose(local, GRIP_SITE_IN_KINOVA_EE, atol=1e-9)
        # Kinova's z axis points out of the hand: the wrist lies about 160 mm back along -z.
        wrist_local = ee_rot.T @ (forward_kinematics(q, site="wristsite")[0] - ee_pos)
        assert wrist_local[2] == pytest.approx(-0.160, abs=1e-4)
    assert GRIP_SITE_IN_KINOVA_EE[2] == pytest.approx(-0.00105)


def test_ik_can_target_kinovas_end_effector_frame():
    q_goal = HOME_Q + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.2])
    kinova = _kinova_dh_pose(q_goal)
    result = solve_ik(kinova[:3, 3], target_rot=kinova[:3, :3], site="kinova_ee", q_init=HOME_Q)
    assert result.converged
    got = _kinova_dh_pose(result.q)
    assert np.linalg.norm(got[:3, 3] - kinova[:3, 3]) < 3e-4
    assert _rotation_angle(got[:3, :3], kinova[:3, :3]) < 2e-3


def test_kinova_dh_check_would_catch_a_flipped_joint_sign():
    # The comparison above is only worth something if a convention error shows: flip joint 1.
    q = HOME_Q + 0.5
    flipped = q.copy()
    flipped[0] = -flipped[0]
    pos, _ = forward_kinematics(flipped, site="kinova_ee")
    assert np.linalg.norm(pos - _kinova_dh_pose(q)[:3, 3]) > 0.05
