"""The tray scene: objects where documented, resting stably, graspable and placeable by the JACO."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.robot.control import track_trajectory
from imfo_runtime.robot.grasps import grasp_target, place_target
from imfo_runtime.robot.jaco import (
    FINGER_OPEN,
    HOME_Q,
    build_jaco_model,
    jaco_indices,
    reset_to_home,
)
from imfo_runtime.robot.kinematics import solve_ik, solve_ik_path
from imfo_runtime.robot.scene import (
    MOVABLE_OBJECTS,
    SCENE_OBJECTS,
    TRAY_SLOTS,
    handle_position,
    object_pose,
)


def _fresh():
    model = build_jaco_model(scene=True)
    data = mujoco.MjData(model)
    reset_to_home(model, data)
    return model, data


def _min_jerk(frames: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, frames)
    return (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]


def test_objects_exist_at_their_documented_poses():
    model, data = _fresh()
    indices = jaco_indices(model)
    assert set(indices.object_bodies) == set(SCENE_OBJECTS)
    assert set(indices.object_qpos) == set(MOVABLE_OBJECTS)
    for name in SCENE_OBJECTS:
        np.testing.assert_allclose(data.body(name).xpos, SCENE_OBJECTS[name].position, atol=1e-9)
        start = object_pose(name)
        live = object_pose(name, model=model, data=data)
        np.testing.assert_allclose(live.position, start.position, atol=1e-9)
        np.testing.assert_allclose(live.rotation, start.rotation, atol=1e-9)
    for name in MOVABLE_OBJECTS:
        np.testing.assert_allclose(
            handle_position(name), data.geom(f"{name}_handle").xpos, atol=1e-9
        )
    for name, slot in TRAY_SLOTS.items():
        assert slot[2] > 0 and name in MOVABLE_OBJECTS


def test_start_has_no_overlaps_only_resting_contacts():
    model, data = _fresh()
    table = {model.geom("table_top").id}
    for contact in data.contact[: data.ncon]:
        pair = {contact.geom1, contact.geom2}
        assert pair & table, [model.geom(g).name for g in pair]
        assert contact.dist > -1e-3


def test_objects_rest_stably_on_the_table():
    model, data = _fresh()
    for _ in range(400):
        mujoco.mj_step(model, data)
    for name in MOVABLE_OBJECTS:
        drift = np.linalg.norm(data.body(name).xpos - SCENE_OBJECTS[name].position)
        assert drift < 1e-3, (name, drift)
        assert data.body(name).xmat.reshape(3, 3)[2, 2] > 0.9999
        assert np.linalg.norm(data.qvel[jaco_indices(model).object_qvel[name] :][:6]) < 1e-2


def test_grasp_and_place_targets_are_reachable():
    for name in MOVABLE_OBJECTS:
        for grasp_id in range(3):
            grasp = grasp_target(name, grasp_id)
            place = place_target(name, grasp_id)
            at_grasp = solve_ik(grasp.position, target_rot=grasp.rotation)
            assert at_grasp.converged, (name, grasp_id)
            above = solve_ik(
                place.position + [0, 0, 0.1], target_rot=place.rotation, q_init=at_grasp.q
            )
            assert above.converged, (name, grasp_id)
            assert solve_ik(place.position, target_rot=place.rotation, q_init=above.q).converged


def _pick(model, data, name: str, grasp_id: int, *, lift: float = 0.12):
    grasp = grasp_target(name, grasp_id)
    approach = grasp.rotation[:, 2]
    pregrasp = grasp.position - 0.10 * approach + np.array([0.0, 0.0, 0.06])
    q_pre = solve_ik(pregrasp, target_rot=grasp.rotation).q
    way_in = solve_ik_path(
        pregrasp + (grasp.position - pregrasp) * _min_jerk(30),
        target_rot=grasp.rotation,
        q_init=q_pre,
    )
    way_up = solve_ik_path(
        grasp.position + np.array([0, 0, lift]) * _min_jerk(30),
        target_rot=grasp.rotation,
        q_init=way_in.q[-1],
    )
    assert way_in.converged.all() and way_up.converged.all()
    track_trajectory(
        model,
        data,
        np.linspace(0, 4, 40),
        HOME_Q + (q_pre - HOME_Q) * _min_jerk(40),
        fingers=FINGER_OPEN,
        hold=0.2,
    )
    track_trajectory(model, data, np.linspace(0, 2, 30), way_in.q, hold=0.2)
    track_trajectory(
        model,
        data,
        np.linspace(0, 1.2, 2),
        np.tile(way_in.q[-1], (2, 1)),
        fingers=grasp.fingers,
        hold=0.3,
    )
    track_trajectory(model, data, np.linspace(0, 2, 30), way_up.q, fingers=grasp.fingers, hold=0.5)
    return way_up.q[-1]


@pytest.mark.parametrize(("name", "grasp_id"), [("cup_1", 0), ("cup_2", 1), ("bowl", 2)])
def test_three_finger_grasp_lifts_each_object(name, grasp_id):
    model, data = _fresh()
    _pick(model, data, name, grasp_id)
    rise = data.body(name).xpos[2] - SCENE_OBJECTS[name].position[2]
    assert rise > 0.09, rise  # hand rose 0.12; the held object follows within a centimetre or two
    assert data.body(name).xmat.reshape(3, 3)[2, 2] > 0.97  # still upright
    for other in set(MOVABLE_OBJECTS) - {name}:
        np.testing.assert_allclose(data.body(other).xpos, SCENE_OBJECTS[other].position, atol=2e-3)


def test_place_on_tray_and_release():
    model, data = _fresh()
    name, grasp_id = "cup_2", 1
    q_up = _pick(model, data, name, grasp_id)
    place = place_target(name, grasp_id, clearance=0.01, model=model, data=data)
    above = place.position + np.array([0.0, 0.0, 0.12])
    q_above = solve_ik(above, target_rot=place.rotation, q_init=q_up).q
    down = solve_ik_path(
        above + (place.position - above) * _min_jerk(30), target_rot=place.rotation, q_init=q_above
    )
    assert down.converged.all()
    track_trajectory(
        model,
        data,
        np.linspace(0, 4, 40),
        q_up + (q_above - q_up) * _min_jerk(40),
        fingers=place.fingers,
        hold=0.2,
    )
    track_trajectory(model, data, np.linspace(0, 2, 30), down.q, fingers=place.fingers, hold=0.2)
    track_trajectory(
        model,
        data,
        np.linspace(0, 1.2, 2),
        np.tile(down.q[-1], (2, 1)),
        fingers=FINGER_OPEN,
        hold=0.5,
    )
    back = solve_ik_path(
        place.position - 0.1 * place.rotation[:, 2] * _min_jerk(20),
        target_rot=place.rotation,
        q_init=down.q[-1],
    )
    track_trajectory(model, data, np.linspace(0, 1.5, 20), back.q, fingers=FINGER_OPEN, hold=0.5)
    landed = data.body(name).xpos
    assert np.linalg.norm(landed[:2] - TRAY_SLOTS[name][:2]) < 0.01, landed
    assert abs(landed[2] - TRAY_SLOTS[name][2]) < 3e-3
    assert data.body(name).xmat.reshape(3, 3)[2, 2] > 0.999


def test_object_pose_rejects_unknown_names():
    with pytest.raises(InputError, match="object: 'plate' is not one of"):
        object_pose("plate")
    with pytest.raises(InputError, match="object: 'tray' has no handle"):
        handle_position("tray")
    with pytest.raises(InputError, match="give both model and data"):
        object_pose("cup_1", model=build_jaco_model(scene=True))
