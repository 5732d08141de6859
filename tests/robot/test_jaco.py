"""The JACO model: built from dm_control's Kinova files, in-range start, limits and actuators."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.robot import jaco
from imfo_runtime.robot.jaco import (
    ARM_CONTINUOUS_TORQUE,
    ARM_JOINT_NAMES,
    ARM_LOWER,
    ARM_PEAK_TORQUE,
    ARM_SPEED_LIMIT,
    ARM_TORQUE_LIMIT,
    ARM_UPPER,
    FINGER_LOWER,
    FINGER_UPPER,
    GRIP_SITE,
    HOME_Q,
    KINOVA_EE_SITE,
    KINOVA_HOME_Q,
    build_jaco_model,
    build_jaco_spec,
    check_arm_configuration,
    clip_fingers,
    clip_to_limits,
    jaco_indices,
    kinova_asset_dir,
    reset_to_home,
    within_limits,
)


def test_assets_come_from_the_installed_dm_control_wheel():
    folder = kinova_asset_dir()
    assert {"jaco_arm.xml", "jaco_hand.xml", "common.xml"} <= {p.name for p in folder.iterdir()}
    assert "dm_control" in folder.parts


def test_arm_only_model_has_six_joints_three_fingers_nine_actuators():
    model = build_jaco_model(scene=False)
    assert (model.nq, model.nv, model.nu) == (9, 9, 9)
    assert [model.joint(i).name for i in range(6)] == list(ARM_JOINT_NAMES)
    for site in ("wristsite", "hand/gripsite", "hand/pinchsite", "hand/kinova_ee"):
        assert model.site(site).id >= 0


def test_kinova_end_effector_site_is_hidden_and_shares_the_grip_sites_orientation():
    model = build_jaco_model(scene=False)
    ee, grip = model.site(KINOVA_EE_SITE), model.site(GRIP_SITE)
    assert ee.bodyid[0] == grip.bodyid[0]
    np.testing.assert_allclose(ee.quat, grip.quat, atol=1e-9)
    # 160.05 mm past the wrist along the hand axis, 1.05 mm beyond the grip site.
    np.testing.assert_allclose(ee.pos, [0.0, 0.0, -0.16005], atol=1e-12)
    assert grip.pos[2] - ee.pos[2] == pytest.approx(0.00105)
    # Group 4 is off in MuJoCo's default visual options: renders do not change.
    assert ee.group[0] == 4 and not mujoco.MjvOption().sitegroup[4]
    assert jaco_indices(model).kinova_ee_site == ee.id


def test_real_limits_in_the_model_and_constants():
    model = build_jaco_model(scene=False)
    np.testing.assert_allclose(model.jnt_range[1], [0.820305, 5.462881])
    np.testing.assert_allclose(model.jnt_range[2], [0.331613, 5.951573])
    np.testing.assert_allclose(model.jnt_range[6:9], [[0.15, 1.35]] * 3)
    np.testing.assert_allclose(ARM_LOWER[1:3], [0.820305, 0.331613])
    np.testing.assert_allclose(ARM_UPPER[1:3], [5.462881, 5.951573])
    # Continuous joints: one full turn either way from home.
    np.testing.assert_allclose(ARM_UPPER[[0, 3, 4, 5]] - HOME_Q[[0, 3, 4, 5]], 2 * np.pi)
    np.testing.assert_allclose(HOME_Q[[0, 3, 4, 5]] - ARM_LOWER[[0, 3, 4, 5]], 2 * np.pi)
    np.testing.assert_allclose(np.rad2deg(ARM_SPEED_LIMIT), [36, 36, 36, 48, 48, 48])
    np.testing.assert_allclose(model.actuator_forcerange[:6, 1], ARM_TORQUE_LIMIT)
    np.testing.assert_allclose(model.actuator_forcerange[:6, 0], -ARM_TORQUE_LIMIT)
    np.testing.assert_allclose(FINGER_LOWER, 0.15)
    np.testing.assert_allclose(FINGER_UPPER, 1.35)


def test_torques_peak_is_the_force_range_continuous_is_the_datasheet_nominal():
    # KA-75+ (joints 1-3) and KA-58 (joints 4-6): peak 30.5 / 6.8, nominal 12.0 / 3.6 N m.
    np.testing.assert_array_equal(ARM_PEAK_TORQUE, [30.5] * 3 + [6.8] * 3)
    np.testing.assert_array_equal(ARM_CONTINUOUS_TORQUE, [12.0] * 3 + [3.6] * 3)
    np.testing.assert_array_equal(ARM_TORQUE_LIMIT, ARM_PEAK_TORQUE)
    assert np.all(ARM_CONTINUOUS_TORQUE < ARM_PEAK_TORQUE)


def test_home_is_kinova_home_and_in_range_while_zero_pose_is_not():
    # Kinova's SRDF "Home" (j2n6s300_moveit_config), not the rounded 4.2021 for joint 4.
    np.testing.assert_array_equal(KINOVA_HOME_Q, [4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233])
    np.testing.assert_array_equal(HOME_Q, KINOVA_HOME_Q)
    assert within_limits(HOME_Q)
    assert not within_limits(np.zeros(6))


def test_reset_to_home_starts_in_range_and_holds_still():
    model = build_jaco_model(scene=False)
    data = mujoco.MjData(model)
    reset_to_home(model, data)
    idx = jaco_indices(model)
    np.testing.assert_allclose(data.qpos[idx.arm_qpos], HOME_Q)
    assert data.ncon == 0, "home pose must not self-collide"
    for _ in range(250):
        mujoco.mj_step(model, data)
    # Plain position servo, no feed-forward: sags under gravity by about tau/kp, no more.
    assert np.max(np.abs(data.qpos[idx.arm_qpos] - HOME_Q)) < 0.02


def test_spec_is_editable_and_has_home_keyframe():
    spec = build_jaco_spec(scene=False)
    assert spec.key("home") is not None
    model = spec.compile()
    np.testing.assert_allclose(model.key_qpos[0, :6], HOME_Q)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=6, max_size=6))
def test_clip_to_limits_always_lands_inside(values):
    clipped = clip_to_limits(np.array(values))
    assert within_limits(clipped)
    inside = (np.array(values) >= ARM_LOWER) & (np.array(values) <= ARM_UPPER)
    np.testing.assert_array_equal(clipped[inside], np.array(values)[inside])


def test_clip_fingers_scalar_and_vector():
    np.testing.assert_allclose(clip_fingers(5.0), [1.35] * 3)
    np.testing.assert_allclose(clip_fingers([0.0, 1.0, 2.0]), [0.15, 1.0, 1.35])


def test_check_arm_configuration_names_joint_and_value():
    q = HOME_Q.copy()
    q[1] = 0.1
    with pytest.raises(InputError, match=r"ras: joint_2 value 0.1 .*outside \[0.820305"):
        check_arm_configuration(q, field="ras")
    with pytest.raises(InputError, match="not \\(..., 6\\)"):
        check_arm_configuration(np.zeros(5))
    np.testing.assert_allclose(check_arm_configuration(np.stack([HOME_Q, HOME_Q])), [HOME_Q] * 2)


def test_missing_dm_control_is_reported(monkeypatch):
    monkeypatch.setattr(jaco.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(FileNotFoundError, match="dm_control is not installed"):
        kinova_asset_dir()
