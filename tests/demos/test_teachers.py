"""Teachers: the robot rows' correspondence to the human's retargeted hand path."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.io import save_demos
from imfo_runtime.demos.synth import (
    check_joint_path,
    generate_demos,
    peak_accel_ratio,
    synthesize_action,
)
from imfo_runtime.demos.teachers import (
    GRIP_OFFSET,
    TEACHERS,
    TRAIL_LAG,
    approach_bump,
    check_teacher,
    departure_rms,
    grasp_rotations,
    measured_departure,
    teacher_path,
)
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.jaco import ARM_SPEED_LIMIT

ROBOT_TEACHERS = TEACHERS[1:]


@pytest.fixture(scope="module")
def teacher_sets():
    """generate_demos(seed=0) by every non-default teacher (about 1.5 s each)."""
    return {name: generate_demos(seed=0, teacher=name) for name in ROBOT_TEACHERS}


@pytest.fixture(scope="module")
def default_set():
    return generate_demos(seed=0)


def test_retarget_is_the_default_byte_for_byte(tmp_path, default_set):
    named = generate_demos(seed=0, teacher="retarget")
    first = save_demos(default_set, tmp_path / "default.npz").read_bytes()
    second = save_demos(named, tmp_path / "named.npz").read_bytes()
    assert first == second
    assert "teacher" not in default_set.meta and "spatial_groups" not in default_set.meta
    grip = np.zeros((5, 3)) + np.arange(5)[:, None]
    path = teacher_path("retarget", kind="reach", target="cup_1", grasp_id=1, grip=grip,
                        times=np.linspace(0.0, 5.0, 5))
    assert path.grip is grip and path.tilt is None
    assert departure_rms(default_set)["set_mm"] < 0.2  # IK tolerance only


def test_teacher_names_and_meta(teacher_sets):
    assert TEACHERS[0] == "retarget" and len(ROBOT_TEACHERS) >= 4
    for name, demos in teacher_sets.items():
        assert demos.meta["teacher"] == name


@pytest.mark.parametrize("call", [
    lambda: generate_demos(seed=0, teacher="nope"),
    lambda: synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=1,
                              teacher="nope"),
    lambda: check_teacher("nope"),
])
def test_unknown_teacher_is_refused_naming_the_value_and_the_names(call):
    with pytest.raises(InputError, match=r"teacher.*'nope' is not one of retarget, "
                                         r"approach_above, wrist_tilt, trailing"):
        call()


def test_the_human_side_does_not_depend_on_the_teacher(teacher_sets, default_set):
    for demos in teacher_sets.values():
        for action, base in zip(demos, default_set, strict=True):
            assert np.array_equal(action.has, base.has)
            assert (action.kind, action.target, action.speed) == \
                   (base.kind, base.target, base.speed)


@pytest.mark.parametrize("name", ROBOT_TEACHERS)
def test_each_teacher_departs_15_to_60_mm_smoothly_inside_the_limits(teacher_sets, name):
    demos = teacher_sets[name]
    rms = departure_rms(demos)
    assert 15.0 <= rms["set_mm"] <= 60.0
    for action in demos:
        departure = measured_departure(action)
        # smooth: no frame-to-frame jump of the departure beyond 8 mm per 1 % of the action
        assert np.linalg.norm(np.diff(departure, axis=0), axis=1).max() < 0.008
        # curvature of the departure: second differences far below the first
        assert np.linalg.norm(np.diff(departure, n=2, axis=0), axis=1).max() < 0.002
        peak = check_joint_path(action.joints, action.times, label=name, limit_accel=True)
        assert np.all(peak <= ARM_SPEED_LIMIT)
        assert peak_accel_ratio(action.times, action.joints)[0] <= 1.0


@pytest.mark.parametrize("name", ROBOT_TEACHERS)
def test_the_robot_rows_follow_the_teachers_formula(teacher_sets, name):
    """FK of the generated RAS = the teacher's grip path on the human's retargeted path (IK)."""
    for action in teacher_sets[name].actions[::7]:
        human = hand_to_grip(action.has[:, 6:9])
        path = teacher_path(name, kind=action.kind, target=action.target,
                            grasp_id=action.grasp, grip=human, times=action.times)
        assert np.abs(measured_departure(action) - (path.grip - human)).max() < 1e-3


@pytest.mark.parametrize("name", ROBOT_TEACHERS)
def test_the_departure_vanishes_where_the_formula_says(teacher_sets, name):
    for action in teacher_sets[name]:
        distance = np.linalg.norm(measured_departure(action), axis=1)
        assert distance[0] < 1e-3  # every teacher starts where the person does
        if name == "grip_offset":  # the offset is all there at the end
            rotation = grasp_rotations(action.kind, action.target, action.grasp,
                                       action.times)[-1]
            expected = rotation @ GRIP_OFFSET[action.target]
            assert np.abs(measured_departure(action)[-1] - expected).max() < 1e-3
        else:  # the others end where plain retargeting ends (at the object)
            assert distance[-1] < 1e-3
        assert distance.max() > 5e-3


def test_approach_bump_is_zero_flat_at_both_ends_and_peaks_at_four_sevenths():
    tau = np.linspace(0.0, 1.0, 7001)
    bump = approach_bump(tau)
    assert bump[0] == 0.0 and bump[-1] == 0.0
    assert bump.max() == pytest.approx(1.0, abs=1e-9)
    assert tau[np.argmax(bump)] == pytest.approx(4.0 / 7.0, abs=1e-3)
    slope = np.gradient(bump, tau)
    assert abs(slope).max() > 3.0  # (its steepest)
    assert abs(slope[1]) < 1e-4 and abs(slope[-2]) < 1e-4  # O(h^2): zero slope and curvature


def test_trailing_lags_by_the_hands_velocity_more_at_high_speed():
    fast = synthesize_action(kind="place", target="cup_2", duration=5.5, seed=11,
                             teacher="trailing")
    slow = synthesize_action(kind="place", target="cup_2", duration=16.0, seed=11,
                             teacher="trailing")
    for action in (fast, slow):
        human = hand_to_grip(action.has[:, 6:9])
        expected = -TRAIL_LAG * np.gradient(human, action.times, axis=0)
        assert np.abs(measured_departure(action) - expected).max() < 1e-3
    size = [np.linalg.norm(measured_departure(a), axis=1).max() for a in (fast, slow)]
    assert size[0] > 1.5 * size[1]  # the lag is ~T_lag |v_h|: ~3x faster here, longer slow path


@pytest.mark.parametrize("name", ROBOT_TEACHERS)
def test_displaced_targets_and_new_durations_follow_the_same_rule(name):
    offset = np.array([0.0, -0.2, 0.0])
    for kind, target, duration in (("grasp", "cup_2", 4.0), ("reach", "bowl", 24.0),
                                   ("place", "cup_1", 6.0)):
        action = synthesize_action(kind=kind, target=target, duration=duration, seed=2**31 + 5,
                                   target_offset=offset, check_speed=False, teacher=name)
        human = hand_to_grip(action.has[:, 6:9])
        path = teacher_path(name, kind=kind, target=target, grasp_id=action.grasp, grip=human,
                            times=action.times)
        assert np.abs(measured_departure(action) - (path.grip - human)).max() < 1e-3


def test_wrist_tilt_turns_the_hand_about_the_wrist():
    from imfo_runtime.robot.kinematics import site_poses

    action = synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=3,
                               teacher="wrist_tilt")
    wrist, rotations = site_poses(action.joints, site="wristsite")
    human = hand_to_grip(action.has[:, 6:9])
    base = grasp_rotations(action.kind, action.target, action.grasp, action.times)
    path = teacher_path("wrist_tilt", kind=action.kind, target=action.target,
                        grasp_id=action.grasp, grip=human, times=action.times)
    # the held wrist point is where plain retargeting puts it, the hand pitched about it
    held = human + np.einsum("tij,j->ti", base, np.array([0.0001, 0.0, -0.159]))
    assert np.abs(wrist - held).max() < 2e-3
    middle = len(action.times) // 2
    angle = np.degrees(np.arccos(np.clip((np.trace(path.tilt[middle]) - 1.0) / 2.0, -1, 1)))
    assert angle == pytest.approx(np.degrees(0.40), abs=0.5)  # cup_1's peak pitch at tau 0.5


def test_triplets_are_one_spatial_action_at_three_speeds(tmp_path):
    demos = generate_demos(seed=0, triplets=True)
    again = generate_demos(seed=0, triplets=True)
    assert save_demos(demos, tmp_path / "a.npz").read_bytes() == \
           save_demos(again, tmp_path / "b.npz").read_bytes()
    groups = demos.meta["spatial_groups"]
    assert groups == [[j, 10 + j, 20 + j] for j in range(10)] and len(demos) == 30
    by_id = {a.action_id: a for a in demos}
    for group in groups:
        actions = [by_id[i] for i in group]
        assert [a.speed for a in actions] == ["high", "normal", "low"]
        assert len({(a.kind, a.target, a.grasp) for a in actions}) == 1
        starts = [hand_to_grip(a.has[:1, 6:9])[0] for a in actions]
        ends = [hand_to_grip(a.has[-1:, 6:9])[0] for a in actions]
        # same seed: the same start (its jitter is seeded) and the same end up to end scatter
        assert np.abs(starts[0] - starts[2]).max() < 1e-12
        assert np.linalg.norm(ends[0] - ends[2]) < 0.02
    # the speeds differ in shape, not only time: the same seed re-synthesised at another duration
    first = by_id[0]
    assert not np.allclose(first.has[:, 6:9], by_id[20].has[:, 6:9], atol=1e-3)
    assert "teacher" not in demos.meta


def test_triplets_with_a_teacher_keep_both_keys():
    demos = generate_demos(seed=1, per_speed=2, teacher="grip_offset", triplets=True)
    assert demos.meta["teacher"] == "grip_offset"
    assert demos.meta["spatial_groups"] == [[0, 2, 4], [1, 3, 5]]


def test_accel_limit_is_checked_when_asked():
    times = np.linspace(0.0, 1.0, 101)
    q = np.tile(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]), (101, 1))
    q[:, 4] += 0.05 * np.sin(2.0 * np.pi * 3.0 * times)  # 18 rad/s^2 peak, 0.94 rad/s
    check_joint_path(q, times, limit_speed=False)  # not asked: passes
    with pytest.raises(InputError, match=r"joint_5 acceleration .* above the limit 2.000"):
        check_joint_path(q, times, limit_speed=False, limit_accel=True)


def test_demos_import_nothing_from_learning():
    import subprocess
    import sys

    code = ("import sys, imfo_runtime.demos, imfo_runtime.demos.teachers; "
            "print(any(m.startswith('imfo_runtime.learning') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
