"""The demonstration generator: the paper's set, RAS inside the JACO's limits, speed-shaped motion."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.io import save_demos
from imfo_runtime.demos.labels import label_speed
from imfo_runtime.demos.motion import motion_style, speed_coordinate
from imfo_runtime.demos.synth import (
    DURATION_BANDS,
    check_joint_path,
    draw_duration,
    generate_demos,
    synthesize_action,
)
from imfo_runtime.demos.targets import (
    GRASP_OF_OBJECT,
    REST_GRIP,
    action_endpoints,
    grasp_site,
    place_pose,
)
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import HAND_TO_GRIP_OFFSET
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_SPEED_LIMIT, ARM_UPPER
from imfo_runtime.robot.kinematics import grip_path, site_poses


def test_the_papers_set(generated_demos):
    demos = generated_demos
    assert len(demos) == 30
    assert {a.frames for a in demos} == {100}
    assert demos.action_ids == tuple(range(30))
    for speed in ("low", "normal", "high"):
        subset = demos.select(speed=speed)
        assert len(subset) == 10
        assert {a.kind for a in subset} == {"reach", "grasp", "place"}
        assert {a.target for a in subset} == {"cup_1", "cup_2", "bowl"}
    assert [len(demos.select(kind=k)) for k in ("reach", "grasp", "place")] == [10, 10, 10]
    assert [len(demos.select(target=t)) for t in ("cup_1", "cup_2", "bowl")] == [10, 10, 10]
    assert demos.meta["seed"] == 0 and demos.meta["source"] == "synth"


def test_durations_like_the_trained_demonstrator(generated_demos):
    for action in generated_demos:
        centre, low, high = DURATION_BANDS[action.speed]
        assert low <= action.duration <= high
        assert label_speed(action.duration) == action.speed
    paper = {"high": 5.0, "normal": 10.0, "low": 16.0}
    for speed, value in paper.items():
        durations = [a.duration for a in generated_demos.select(speed=speed)]
        assert abs(np.mean(durations) - value) <= 0.2 * value  # the paper's 20% margin
        assert max(durations) - min(durations) > 0.1  # not all the same value


def test_ras_is_inside_the_jaco_limits_continuous_and_slow_enough(generated_demos):
    for action in generated_demos:
        q = action.joints
        assert np.all((q >= ARM_LOWER) & (q <= ARM_UPPER))
        assert np.abs(np.diff(q, axis=0)).max() < 0.2  # no 2 pi wraps, no branch jumps
        speed = np.abs(np.gradient(q, action.times, axis=0))
        assert np.all(speed <= ARM_SPEED_LIMIT)
        np.testing.assert_array_equal(action.ras[:, 7], action.has[:, 10])
        np.testing.assert_array_equal(action.ras[:, 6], action.has[:, 9])
        assert action.grasp == GRASP_OF_OBJECT[action.target]


def test_ras_follows_the_retargeted_hand_path(generated_demos):
    for action in generated_demos.actions[::3]:
        grip = grip_path(action.joints)
        error = np.linalg.norm(grip - (action.hand_path - HAND_TO_GRIP_OFFSET), axis=1)
        assert error.max() < 1e-3
    # the hand keeps the grasp's orientation during a grasp (a constant world offset is valid)
    action = generated_demos.select(kind="grasp").actions[0]
    rotations = site_poses(action.joints)[1]
    np.testing.assert_allclose(rotations, np.broadcast_to(rotations[0], rotations.shape), atol=1e-2)


def test_actions_start_and_end_where_the_scene_says(generated_demos):
    for action in generated_demos:
        start, end = action_endpoints(action.kind, action.target, action.grasp)
        grip = action.hand_path - HAND_TO_GRIP_OFFSET
        assert np.linalg.norm(grip[0] - start) < (0.06 if action.kind == "reach" else 1e-9)
        assert np.linalg.norm(grip[-1] - end) < 0.02  # end-point scatter only
    assert np.allclose(action_endpoints("reach", "bowl", 2)[0], REST_GRIP)
    assert np.allclose(action_endpoints("place", "bowl", 2)[1], place_pose("bowl", 2)[0])


def test_generator_is_deterministic_to_the_byte(tmp_path, generated_demos):
    first = save_demos(generated_demos, tmp_path / "a.npz").read_bytes()
    second = save_demos(generate_demos(seed=0), tmp_path / "b.npz").read_bytes()
    assert first == second
    other = save_demos(generate_demos(seed=1, per_speed=1), tmp_path / "c.npz").read_bytes()
    again = save_demos(generate_demos(seed=0, per_speed=1), tmp_path / "d.npz").read_bytes()
    assert other != again


def _shape(action):
    hand = action.hand_path
    start, end = hand[0], hand[-1]
    chord = end - start
    length = float(np.linalg.norm(chord))
    along = (hand - start) @ (chord / length)
    perpendicular = np.linalg.norm(hand - start - np.outer(along, chord / length), axis=1)
    late = slice(70, None)
    return {"curvature": perpendicular.max() / length, "overshoot": along.max() - length,
            "left_at_70": float(np.linalg.norm(hand[69] - end)),
            # how far off the line the hand lands in the last 30% of the time
            "landing": float(np.linalg.norm(hand[late] - start - np.outer(along[late], chord / length),
                                            axis=1).max())}


@pytest.mark.parametrize(("kind", "target"), [("reach", "cup_1"), ("grasp", "bowl"),
                                              ("place", "cup_2")])
def test_speed_changes_the_shape_not_only_the_time(kind, target):
    versions = {d: synthesize_action(kind=kind, target=target, duration=d, seed=5)
                for d in (5.4, 10.0, 16.0)}
    fast, normal, slow = (_shape(versions[d]) for d in (5.4, 10.0, 16.0))
    assert fast["curvature"] < normal["curvature"] < slow["curvature"]  # faster is straighter
    if kind == "grasp":  # a fast grasp lands beside the handle, not through it, then corrects
        assert fast["landing"] > 2.0 * slow["landing"] and fast["landing"] > 0.005
    else:  # a fast reach / place overshoots along its direction, a slow one does not
        assert fast["overshoot"] > 0.005 and slow["overshoot"] < 0.001
    assert slow["left_at_70"] > normal["left_at_70"]  # a slow, careful final approach
    # same frame index, same spatial action: rescaling time alone would not give the other speed
    for other in (5.4, 16.0):
        gap = np.linalg.norm(versions[10.0].has[:, :9] - versions[other].has[:, :9], axis=1)
        assert gap.max() > 0.01
    # but the shape changes continuously with the duration
    nearby = synthesize_action(kind=kind, target=target, duration=10.05, seed=5)
    assert np.abs(nearby.has[:, :9] - versions[10.0].has[:, :9]).max() < 0.003


def test_same_seed_same_action_other_seed_other_action():
    one = synthesize_action(kind="reach", target="cup_2", duration=9.0, seed=3)
    two = synthesize_action(kind="reach", target="cup_2", duration=9.0, seed=3)
    three = synthesize_action(kind="reach", target="cup_2", duration=9.0, seed=4)
    np.testing.assert_array_equal(one.has, two.has)
    np.testing.assert_array_equal(one.ras, two.ras)
    assert np.abs(one.has - three.has).max() > 1e-3
    assert one.speed == "normal" and one.frames == 100 and one.duration == pytest.approx(9.0)
    short = synthesize_action(kind="grasp", target="bowl", duration=6.0, seed=3, frames=12,
                              action_id=4, speed="normal")
    assert (short.frames, short.action_id, short.speed) == (12, 4, "normal")


def test_motion_style_is_smooth_and_ordered():
    assert speed_coordinate(5.0) == pytest.approx(0.0)
    assert speed_coordinate(16.0) == pytest.approx(1.0)
    durations = np.linspace(4.0, 20.0, 81)
    styles = [motion_style(float(d)) for d in durations]
    curvature = np.array([s.curvature for s in styles])
    hover = np.array([s.hover for s in styles])
    overshoot = np.array([s.overshoot for s in styles])
    assert np.all(np.diff(curvature) >= 0) and np.all(np.diff(hover) >= 0)
    assert np.all(np.diff(overshoot) <= 0)
    assert np.abs(np.diff(curvature)).max() < 0.01  # no jump between neighbouring durations
    assert all(s.correction_start < s.primary_end <= 0.93 for s in styles)


def test_draw_duration_stays_in_its_class():
    rng = np.random.default_rng(0)
    for speed in ("low", "normal", "high"):
        values = [draw_duration(rng, speed) for _ in range(300)]
        _, low, high = DURATION_BANDS[speed]
        assert min(values) >= low and max(values) <= high
        assert {label_speed(v) for v in values} == {speed}
    with pytest.raises(InputError, match=r"field 'speed' value 'fast'"):
        draw_duration(rng, "fast")


def test_bad_arguments_are_refused():
    with pytest.raises(InputError, match=r"field 'kind' value 'move'"):
        synthesize_action(kind="move", target="cup_1", duration=10.0, seed=0)
    with pytest.raises(InputError, match=r"field 'target' value 'tray'"):
        synthesize_action(kind="reach", target="tray", duration=10.0, seed=0)
    with pytest.raises(InputError, match=r"field 'duration' value 0.5 is not in \[1, 60\] s"):
        synthesize_action(kind="reach", target="cup_1", duration=0.5, seed=0)
    with pytest.raises(InputError, match=r"field 'frames' value 1 is not an integer >= 2"):
        synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=0, frames=1)
    with pytest.raises(InputError, match=r"field 'per_speed' value 0"):
        generate_demos(seed=0, per_speed=0)
    with pytest.raises(InputError, match=r"field 'seed' value -1"):
        generate_demos(seed=-1)


def test_too_fast_for_the_jaco_is_refused():
    with pytest.raises(InputError, match=r"speed .* rad/s is above the JACO limit .* too short"):
        synthesize_action(kind="place", target="cup_2", duration=2.0, seed=0)


def test_check_joint_path_catches_wraps_and_limits():
    times = np.linspace(0.0, 10.0, 50)
    q = np.tile(ARM_LOWER + 1.0, (50, 1))
    assert check_joint_path(q, times).max() < 1e-9
    jumped = q.copy()
    jumped[25:, 0] += 2 * np.pi
    with pytest.raises(InputError, match=r"joint_1 jumps 6.283 rad between frames 24 and 25"):
        check_joint_path(jumped, times)
    outside = q.copy()
    outside[3, 1] = ARM_UPPER[1] + 0.1
    with pytest.raises(InputError, match=r"joint_2 value .* is outside"):
        check_joint_path(outside, times)


def test_grasp_site_uses_the_robot_grasp_pose():
    from imfo_runtime.robot.grasps import grasp_target

    for target, grasp_id in GRASP_OF_OBJECT.items():
        position, rotation = grasp_site(target, grasp_id)
        expected = grasp_target(target, grasp_id)
        np.testing.assert_allclose(position, expected.position)
        np.testing.assert_allclose(rotation, expected.rotation)
    assert sorted(GRASP_OF_OBJECT.values()) == [0, 1, 2]


def test_shipped_sample_is_the_generator_output(generated_demos):
    from pathlib import Path

    from imfo_runtime.demos.io import load_demos

    shipped = load_demos(Path(__file__).resolve().parents[2] / "data" / "demos.npz")
    assert dict(shipped.meta) == dict(generated_demos.meta)
    np.testing.assert_allclose(shipped.has_matrix(), generated_demos.has_matrix(), atol=1e-9)
    np.testing.assert_allclose(shipped.ras_matrix(), generated_demos.ras_matrix(), atol=1e-9)
    assert [a.speed for a in shipped] == [a.speed for a in generated_demos]


def test_target_offset_moves_the_target_and_keeps_the_rest():
    from imfo_runtime.robot.kinematics import grip_path

    offset = np.array([0.05, -0.03, 0.0])
    for kind in ("reach", "grasp", "place"):
        base = synthesize_action(kind=kind, target="cup_2", duration=9.0, seed=11)
        moved = synthesize_action(kind=kind, target="cup_2", duration=9.0, seed=11,
                                  target_offset=offset)
        np.testing.assert_allclose(grip_path(moved.joints)[-1] - grip_path(base.joints)[-1],
                                   offset, atol=1e-3)
        start_shift = np.linalg.norm(grip_path(moved.joints)[0] - grip_path(base.joints)[0])
        # a grasp starts at the moved pre-grasp; a reach at rest and a place at the object
        assert start_shift == (pytest.approx(np.linalg.norm(offset), abs=1e-3)
                               if kind == "grasp" else pytest.approx(0.0, abs=1e-3))
        np.testing.assert_array_equal(moved.times, base.times)


def test_no_target_offset_is_the_demonstrated_action_byte_for_byte():
    base = synthesize_action(kind="grasp", target="bowl", duration=6.0, seed=4)
    same = synthesize_action(kind="grasp", target="bowl", duration=6.0, seed=4,
                             target_offset=np.zeros(3))
    assert base.has.tobytes() == same.has.tobytes() and base.ras.tobytes() == same.ras.tobytes()


def test_truth_beyond_the_speed_limits_only_without_the_check():
    from imfo_runtime.robot.jaco import ARM_SPEED_LIMIT

    with pytest.raises(InputError, match="too short"):
        synthesize_action(kind="place", target="cup_1", duration=2.0, seed=3)
    fast = synthesize_action(kind="place", target="cup_1", duration=2.0, seed=3,
                             check_speed=False)
    speed = np.abs(np.gradient(fast.joints, fast.times, axis=0)).max(axis=0)
    assert np.any(speed > ARM_SPEED_LIMIT)


@pytest.mark.parametrize("offset", [[0.1, 0.0], [np.nan, 0.0, 0.0], [0.6, 0.0, 0.0], "far"])
def test_bad_target_offset_is_refused(offset):
    with pytest.raises(InputError, match="field 'target_offset'"):
        synthesize_action(kind="reach", target="cup_1", duration=9.0, seed=1,
                          target_offset=offset)


def test_unreachable_offset_names_the_reach():
    with pytest.raises(InputError, match="out of the JACO's reach"):
        synthesize_action(kind="grasp", target="bowl", duration=9.0, seed=1,
                          target_offset=np.array([0.0, 0.2, 0.0]))


def test_a_place_can_start_where_a_displaced_object_was_picked_up():
    from imfo_runtime.demos.targets import GRASP_OF_OBJECT, action_endpoints
    from imfo_runtime.robot.human import hand_to_grip
    from imfo_runtime.robot.kinematics import grip_path

    offset = np.array([0.05, -0.08, 0.0])
    grasp_id = GRASP_OF_OBJECT["cup_2"]
    start, end = action_endpoints("place", "cup_2", grasp_id)
    moved_start, moved_end = action_endpoints("place", "cup_2", grasp_id, pick_offset=offset)
    np.testing.assert_allclose(moved_start - start, offset)
    np.testing.assert_allclose(moved_end, end)
    with pytest.raises(InputError, match="'pick_offset' is for a place, not a grasp"):
        action_endpoints("grasp", "cup_2", grasp_id, pick_offset=offset)
    action = synthesize_action(kind="place", target="cup_2", duration=10.0, seed=3,
                               pick_offset=offset)
    hand = hand_to_grip(action.has[:, 6:9])
    assert np.linalg.norm(hand[0] - moved_start) < 0.02
    np.testing.assert_allclose(grip_path(action.joints), hand, atol=1e-3)
