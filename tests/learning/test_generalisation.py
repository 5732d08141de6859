"""The generalisation protocol: figures in physical units, rows, every method given the same data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import (
    build_heldout_sets,
    check_training_demos,
    evaluate_generalisation,
    format_generalisation,
    score_trajectory,
)
from imfo_runtime.learning.evaluation.generalisation import joint_ranges
from imfo_runtime.learning.evaluation.methods import (
    MethodRequest,
    Trajectory,
    check_method_names,
    run_method,
)
from imfo_runtime.robot import ARM_SPEED_LIMIT


@pytest.fixture(scope="module")
def small_report(small_imfo_model, learning_demos):
    sets = build_heldout_sets(seed=5, pairs=(("reach", "cup_1"), ("grasp", "cup_2")),
                              displacements=(0.1,), durations=(4.0, 16.0), directions=2)
    report = evaluate_generalisation(small_imfo_model, list(sets.cases),
                                     train_demos=learning_demos,
                                     methods=("correspond", "blend", "replay", "retarget"))
    return sets, report


def test_a_trajectory_scores_zero_against_itself_and_millimetres_when_moved(learning_demos):
    from imfo_runtime.robot.kinematics import grip_path

    action = learning_demos[4]
    ranges = joint_ranges(learning_demos)
    same = score_trajectory(action.times, action.joints, truth_joints=action.joints,
                            requested=action.duration, displacement_m=0.0, ranges=ranges)
    assert same["end_error_mm"] == pytest.approx(0.0, abs=1e-9)
    # the stored times sit on the 1e-9 s grid, so they are even only to 5e-10 s (femtometres)
    assert same["path_rms_mm"] == pytest.approx(0.0, abs=1e-6)
    assert same["follow"] is None and same["duration_error_pct"] == pytest.approx(0.0)
    turned = action.joints + np.array([0.02, 0, 0, 0, 0, 0])  # joint_1 turns the whole arm
    moved = score_trajectory(2 * action.times, turned, truth_joints=action.joints,
                             requested=action.duration, displacement_m=0.1, ranges=ranges)
    distance = 1000 * np.linalg.norm(grip_path(turned) - grip_path(action.joints), axis=1)
    assert moved["path_rms_mm"] == pytest.approx(np.sqrt(np.mean(distance**2)))
    assert moved["end_error_mm"] == pytest.approx(distance[-1])
    assert moved["follow"] == pytest.approx(1 - distance[-1] / 100.0)
    assert moved["joint_rms_pct"] == pytest.approx(100 * 0.02 / ranges[0] / np.sqrt(6))
    assert moved["duration_error_pct"] == pytest.approx(100.0)


def test_continuous_joints_are_compared_the_short_way_round(learning_demos):
    action = learning_demos[0]
    wrapped = action.joints + np.array([0, 0, 0, 2 * np.pi, 0, 0])
    score = score_trajectory(action.times, wrapped, truth_joints=action.joints,
                             requested=action.duration, displacement_m=0.0,
                             ranges=joint_ranges(learning_demos))
    assert score["joint_rms_pct"] == pytest.approx(0.0, abs=1e-9)


def test_rows_cover_every_method_set_and_cell(small_report):
    sets, report = small_report
    rows = report["rows"]
    keys = {(r["method"], r["set"], r["displacement_m"], r["duration_s"]) for r in rows}
    assert ("correspond", "same", 0.0, None) in keys and ("replay", "combined", 0.1, 16.0) in keys
    assert len(keys) == len(rows) == 4 * (1 + 1 + 2 + 2)
    for row in rows:
        assert row["default"] == (row["method"] == "correspond")
        assert row["answered"] + row["refused_n"] == row["n"]
        assert (row["follow"] is None) == (row["displacement_m"] == 0.0 or row["answered"] == 0)
        if row["answered"]:
            assert row["end_error_mm_max"] >= row["end_error_mm"] >= 0.0
            assert row["peak_speed_ratio"] <= 1.0  # answered = within the JACO's limits


def test_retarget_is_the_truth_at_the_own_duration_and_replay_does_not_follow(small_report):
    rows = {(r["method"], r["set"]): r for r in small_report[1]["rows"]
            if r["duration_s"] is None}
    assert rows[("retarget", "same")]["path_rms_mm"] < 1.0
    assert rows[("retarget", "displaced")]["follow"] > 0.99
    assert rows[("replay", "displaced")]["follow"] < 0.2
    assert rows[("replay", "displaced")]["end_error_mm"] > 80.0


def test_latent_rows_compare_the_projection_with_a_copy(small_report):
    latent = {r["set"]: r for r in small_report[1]["latent"]}
    assert set(latent) == {"same", "displaced"}
    for row in latent.values():
        assert row["hls_reconstruction_mm"] > 0 and row["nearest_training_mm"] > 0
    assert latent["displaced"]["nearest_training_mm"] > 4 * latent["same"]["nearest_training_mm"]


def test_the_table_names_every_method(small_report):
    text = format_generalisation(small_report[1]["rows"])
    assert "correspond *" in text and "blend" in text and "retarget" in text and "combined" in text
    assert "path RMS / end error (mm)" in text


def test_training_demos_must_be_the_models(small_imfo_model, learning_demos):
    check_training_demos(small_imfo_model, learning_demos, source="data/demos.npz")
    subset = learning_demos.replace_actions(list(learning_demos)[:29])
    with pytest.raises(InputError, match="train-demos: x.npz is not the model's training set"):
        check_training_demos(small_imfo_model, subset, source="x.npz")


def test_methods_are_checked_by_name():
    assert check_method_names(["warp", "dmp"]) == ("warp", "dmp")
    with pytest.raises(InputError, match="methods: value 'gmm' is not one of correspond, warp, blend"):
        check_method_names(["gmm"])


def test_the_harness_refuses_a_too_fast_answer_and_names_the_fastest():
    def stretched(request: MethodRequest) -> Trajectory:
        times = np.linspace(0.0, request.duration, 50)
        return Trajectory(times, np.outer(np.linspace(0, 1, 50), np.full(6, 3.0)))

    request = MethodRequest(np.zeros((50, 11)), "reach", "cup_1", 1, 2.0)
    result = run_method(stretched, request)
    assert result.refused and result.peak_speed_ratio > 1.0
    # 3 rad at a constant speed within the slowest joint's limit: 3 / limit s, on the 0.01 grid
    slowest = float(np.min(ARM_SPEED_LIMIT))
    assert result.fastest_feasible_s == pytest.approx(math.ceil(3.0 / slowest / 0.01) * 0.01)
    assert not run_method(stretched, request._replace(duration=6.0)).refused


@pytest.mark.parametrize("frames", [5, 9])
def test_figures_of_a_trajectory_that_moves_until_its_last_frame(frames):
    """Truth and candidate move until the last frame; the candidate differs only there: joint_1
    (the base's vertical axis) turned 0.1 rad further, so the grip site is off by the chord
    2 r sin(0.05), r its distance from the axis, at the last frame and nowhere else."""
    from imfo_runtime.robot.kinematics import forward_kinematics

    start = np.array([0.3, 3.6, 1.2, -1.0, 1.4, 0.5])
    end = np.array([0.9, 3.2, 1.6, -0.6, 1.0, 0.9])
    truth = np.linspace(start, end, 5)  # 5 frames, moving all the way
    candidate = np.linspace(start, end, frames)  # the same motion, 5 or 9 frames
    candidate[-1, 0] += 0.1
    ranges = np.array([2.0, 1.0, 1.0, 1.0, 1.0, 1.0])

    grip = forward_kinematics(end)[0]
    chord = 2 * np.hypot(grip[0], grip[1]) * np.sin(0.05)  # m
    assert np.linalg.norm(forward_kinematics(candidate[-1])[0] - grip) == pytest.approx(chord)
    assert 1000 * chord == pytest.approx(44.32, abs=0.01)  # r = 0.443 m
    # the frame before the last is where both are: an end error taken there would be 0
    assert np.linalg.norm(forward_kinematics(truth[-2])[0] - forward_kinematics(end)[0]) > 0.02

    score = score_trajectory(np.linspace(0.0, 6.0, frames), candidate, truth_joints=truth,
                             requested=5.0, displacement_m=0.05, ranges=ranges)
    assert score["end_error_mm"] == pytest.approx(1000 * chord, rel=1e-9)
    assert score["path_rms_mm"] == pytest.approx(1000 * chord / np.sqrt(5), rel=1e-9)
    # one of 5 x 6 joint errors is 0.1 rad, 5 % of joint_1's 2 rad range
    assert score["joint_rms_pct"] == pytest.approx(5.0 / np.sqrt(30), rel=1e-9)
    assert score["follow"] == pytest.approx(1 - 1000 * chord / 50.0, rel=1e-9)
    assert score["duration_error_pct"] == pytest.approx(20.0, rel=1e-12)  # 6 s for 5 s
    # without a displacement there is nothing to follow
    plain = score_trajectory(np.linspace(0.0, 6.0, frames), candidate, truth_joints=truth,
                             requested=6.0, displacement_m=0.0, ranges=ranges)
    assert plain["follow"] is None and plain["duration_error_pct"] == 0.0
