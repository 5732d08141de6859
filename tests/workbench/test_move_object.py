""""Move the cup": the human action toward the moved object, the default method and a
baseline scored against the JACO's ground truth, both replayed side by side."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.move_object import (
    MoveObjectView,
    MoveRequest,
    carried_track,
    ground_truth,
    human_action_toward,
    moved_pose,
)


def test_the_moved_pose_is_the_table_spot_plus_the_shift():
    from imfo_runtime.robot import SCENE_OBJECTS

    pose = moved_pose("cup_1", 0.05, -0.02)
    np.testing.assert_allclose(pose[:3], SCENE_OBJECTS["cup_1"].position + [0.05, -0.02, 0.0])
    np.testing.assert_allclose(np.linalg.norm(pose[3:]), 1.0)


def test_a_carried_object_keeps_its_pose_in_the_grip_frame():
    from imfo_runtime.robot import HOME_Q
    from imfo_runtime.robot.kinematics import site_poses

    joints = HOME_Q + np.linspace(0.0, 0.3, 20)[:, None] * np.array([1, -0.5, 0.4, 0.2, 0.3, 0.1])
    start = moved_pose("cup_2", 0.0, 0.0)
    track = carried_track(joints, start)
    np.testing.assert_allclose(track[0], start, atol=1e-9)
    positions, rotations = site_poses(joints)
    offsets = np.einsum("tji,tj->ti", rotations, track[:, :3] - positions)
    np.testing.assert_allclose(offsets, np.repeat(offsets[:1], 20, axis=0), atol=1e-9)


def test_the_human_goes_to_the_moved_object_and_the_truth_takes_the_requested_time(
        learning_demos):
    from imfo_runtime.robot.human import hand_to_grip
    from imfo_runtime.robot.kinematics import grip_path

    still = MoveRequest("reach", "cup_1", 0.0, 0.0, 8.0)
    moved = still._replace(dx=0.1)
    human_still = human_action_toward(still, demos=learning_demos)
    human_moved = human_action_toward(moved, demos=learning_demos)
    shift = hand_to_grip(human_moved.has[-1:, 6:9]) - hand_to_grip(human_still.has[-1:, 6:9])
    np.testing.assert_allclose(shift[0], [0.1, 0.0, 0.0], atol=0.01)
    truth = ground_truth(moved)
    assert truth.duration == pytest.approx(8.0)
    assert human_moved.duration != pytest.approx(8.0)  # the human at its demonstrated pace
    np.testing.assert_allclose(grip_path(truth.joints)[-1], grip_path(human_moved.joints)[-1],
                               atol=2e-3)


def test_bad_requests_name_the_control(learning_demos):
    with pytest.raises(ValueError, match=r"dx: 0.35 m is not within \+-0.2 m"):
        human_action_toward(MoveRequest("grasp", "cup_1", 0.35, 0.0, 8.0), demos=learning_demos)
    with pytest.raises(ValueError, match=r"duration: 0.5 s is not in \[1, 60\] s"):
        ground_truth(MoveRequest("grasp", "cup_1", 0.0, 0.0, 0.5))


def test_the_default_method_follows_the_move_and_the_replay_baseline_does_not(
        small_imfo_model, learning_demos, recording_visualizer):
    from _fixtures_workbench import RecordingVisualizer

    view = MoveObjectView(small_imfo_model, learning_demos, kind="grasp", target="cup_1",
                          dx=0.08, dy=0.04, duration=8.0, baseline="replay",
                          visualizers=(recording_visualizer, RecordingVisualizer()))
    # the object follows the numbers in both 3-D views at once
    view.dx.value = 0.1
    cup = [m for p, m in recording_visualizer.calls("set_transform") if p.endswith("/cup_1")][-1]
    np.testing.assert_allclose(cup[:3, 3], moved_pose("cup_1", 0.1, 0.04)[:3], atol=1e-9)
    assert view.reproduce()
    assert view.state == "done", view.message.text
    warp, replay = view.outcomes
    assert (warp.name, replay.name) == ("correspond", "replay")
    assert not warp.result.refused and warp.figures["end_error_mm"] < 10.0
    assert warp.figures["follow"] > 0.9
    assert replay.figures["end_error_mm"] > 50.0 and replay.figures["follow"] < 0.3
    assert "correspond (default)" in view.figures.value and "replay (baseline)" in view.figures.value
    assert "end error [mm]" in view.figures.value and "refused" in view.figures.value
    # the human's path, the method's and the truth's are drawn in the 3-D view
    assert {"human", "truth", "method"} <= view.viewers[0].scene.overlays
    assert view.viewers[0].times[-1] == pytest.approx(8.0)
    # the moved cup stays at its moved spot after reproduce and through the replay
    recording_visualizer.log.clear()
    view.viewers[0].frame.value = len(view.viewers[0].times) - 1
    cup = [m for p, m in recording_visualizer.calls("set_transform") if p.endswith("/cup_1")][-1]
    np.testing.assert_allclose(cup[:3, 3], moved_pose("cup_1", 0.1, 0.04)[:3], atol=1e-9)
    # a change after reproduce marks the results stale; the same request again clears it
    assert not view.stale.stale
    view.dy.value = 0.0
    assert view.stale.stale and "moved (+0.10, +0.04) m" in view.stale.reason
    view.dy.value = 0.04
    assert not view.stale.stale
    view.baseline.value = [b for b in view.baseline.options if b != "replay"][0]
    assert view.stale.stale and "baseline replay" in view.stale.reason
    view.baseline.value = "replay"
    # a place carries the cup in the hand from its moved spot to the tray
    view.kind.value = "place"
    assert view.reproduce() and view.state == "done", view.message.text
    track = view.viewers[0].objects["cup_1"]
    from imfo_runtime.robot import TRAY_SLOTS

    np.testing.assert_allclose(track[0, :2], moved_pose("cup_1", 0.1, 0.04)[:2], atol=1e-9)
    assert np.linalg.norm(track[-1, :2] - TRAY_SLOTS["cup_1"][:2]) < 0.03
    assert view.outcomes[0].figures["follow"] is None  # the tray did not move
