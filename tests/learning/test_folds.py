"""K-fold / cross-speed evaluation against a file's own robot rows (learning/evaluation/folds.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import (
    FOLD_SETS,
    MethodRequest,
    Trajectory,
    check_fold_demos,
    evaluate_folds,
    format_folds,
    split_folds,
)

# Two spatial actions per (kind, object) class, each at three speeds: 4 groups, 12 actions.
_CLASSES = (("reach", "cup_1", 100), ("reach", "cup_1", 101), ("grasp", "cup_2", 102),
            ("grasp", "cup_2", 103))
_DURATIONS = (5.0, 10.0, 16.0)  # high, normal, low
TINY_TRAIN = {"num_steps": 20, "num_inducing": 16, "inverse_samples": 100, "inverse_heldout": 20,
              "inverse_method": "decoder"}


def _actions():
    from imfo_runtime.demos.synth import synthesize_action

    actions, groups = [], []
    for kind, target, seed in _CLASSES:
        group = []
        for duration in _DURATIONS:
            action_id = len(actions)
            actions.append(synthesize_action(kind=kind, target=target, duration=duration,
                                             seed=seed, frames=30, action_id=action_id))
            group.append(action_id)
        groups.append(group)
    return actions, groups


@pytest.fixture(scope="module")
def grouped():
    from imfo_runtime.demos.schema import DemoSet

    actions, groups = _actions()
    return DemoSet(tuple(actions), {"spatial_groups": groups})


@pytest.fixture(scope="module")
def ungrouped(grouped):
    from imfo_runtime.demos.schema import DemoSet

    return DemoSet(grouped.actions)


def _groups(demos):
    return [set(g) for g in demos.meta["spatial_groups"]]


def test_same_seed_same_split_and_another_seed_another(grouped, ungrouped):
    for demos, folds in ((grouped, 2), (ungrouped, 3)):
        first = split_folds(demos, folds=folds, seed=3)
        assert first == split_folds(demos, folds=folds, seed=3)
        assert any(split_folds(demos, folds=folds, seed=s).folds != first.folds
                   for s in range(4, 10))
        flat = sorted(i for fold in first.folds for i in fold)
        assert flat == list(demos.action_ids)  # every action held out exactly once


def test_twins_are_held_out_together(grouped):
    for seed in range(6):
        for folds in (2, 3, 4):
            plan = split_folds(grouped, folds=folds, seed=seed)
            assert plan.grouped and len(plan.units) == 4
            for fold in plan.folds:
                for group in _groups(grouped):
                    assert group <= set(fold) or not group & set(fold)


def test_ungrouped_folds_are_stratified_by_speed_and_class(ungrouped):
    plan = split_folds(ungrouped, folds=3, seed=0)
    assert not plan.grouped and len(plan.units) == 12
    for fold in plan.folds:
        speeds = [ungrouped.by_id(i).speed for i in fold]
        assert len(fold) == 4 and set(speeds) == {"low", "normal", "high"}
    # grouped, 2 folds: each (kind, object) class's two spatial actions go to different folds
    from imfo_runtime.demos.schema import DemoSet

    actions, groups = _actions()
    demos = DemoSet(tuple(actions), {"spatial_groups": groups})
    for seed in range(5):
        for fold in split_folds(demos, folds=2, seed=seed).folds:
            assert sorted({demos.by_id(i).kind for i in fold}) == ["grasp", "reach"]


def test_fold_count_boundaries(grouped, ungrouped):
    assert len(split_folds(grouped, folds=2, seed=0).folds) == 2
    assert len(split_folds(grouped, folds=4, seed=0).folds) == 4
    assert len(split_folds(ungrouped, folds=12, seed=0).folds) == 12
    for value in (1, 5):
        with pytest.raises(InputError, match=rf"folds: value {value} is not an integer in "
                                             r"\[2, 4\] .*4 spatial groups"):
            split_folds(grouped, folds=value, seed=0)
    with pytest.raises(InputError, match=r"folds: value 13 is not an integer in \[2, 12\] "
                                         r"\(the file's 12 paired actions\)"):
        split_folds(ungrouped, folds=13, seed=0)
    with pytest.raises(InputError, match=r"folds: value True"):
        split_folds(ungrouped, folds=True, seed=0)


def test_bad_spatial_groups_are_refused(ungrouped):
    from imfo_runtime.demos.schema import DemoSet

    for groups, message in (([[0, 1], [1, 2]], r"value 1 is in groups 0 and 1"),
                            ([[0, 99]], r"group 0 value 99 is not an action id"),
                            ([[]], r"group 0 value \[\] is not a non-empty list"),
                            ("0 1", r"'spatial_groups' value '0 1' is not a list")):
        demos = DemoSet(ungrouped.actions, {"spatial_groups": groups})
        with pytest.raises(InputError, match=message):
            split_folds(demos, folds=2, seed=0)
    # ungrouped actions beside groups are units of their own
    demos = DemoSet(ungrouped.actions, {"spatial_groups": [[0, 1, 2]]})
    assert len(split_folds(demos, folds=2, seed=0).units) == 10


def test_a_file_without_recorded_robot_rows_is_refused(ungrouped):
    from imfo_runtime.demos.schema import DemoSet

    imported = DemoSet(ungrouped.actions, {"retargeted": list(ungrouped.action_ids)})
    with pytest.raises(InputError, match=r"imp.npz: the file has no robot rows of its own "
                                         r"\(all 12 actions' robot rows were retargeted"):
        check_fold_demos(imported, source="imp.npz")
    with pytest.raises(InputError, match="no robot rows of its own"):
        evaluate_folds(imported, folds=2, methods=("retarget",), fit=lambda d: None)
    one_recorded = DemoSet(ungrouped.actions, {"retargeted": list(ungrouped.action_ids)[1:]})
    check_fold_demos(one_recorded)  # one recorded action is enough
    with pytest.raises(InputError, match="holds no action"):
        check_fold_demos(DemoSet(()))


def test_training_folds_never_hold_a_held_out_action_or_its_twins(grouped):
    trained: list[set[int]] = []

    def fit(train_demos):
        trained.append(set(train_demos.action_ids))
        return None  # baselines only: no model needed

    report = evaluate_folds(grouped, folds=3, seed=1, methods=("retarget",), fit=fit)
    assert len(trained) == 3
    for fold, seen in zip(report["plan"]["folds"], trained, strict=True):
        held = set(fold)
        assert not held & seen and held | seen == set(grouped.action_ids)
        for group in _groups(grouped):
            if group & held:
                assert not group & seen


def test_rows_carry_truth_teacher_and_split_mixed_truth(ungrouped):
    from imfo_runtime.demos.schema import DemoSet

    groups = [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]]
    demos = DemoSet(ungrouped.actions, {"spatial_groups": groups, "retargeted": [0, 1, 2],
                                        "teacher": "wrist_hold"})
    report = evaluate_folds(demos, folds=2, seed=0, methods=("retarget",),
                            fit=lambda d: None)
    rows = report["rows"]
    assert {r["teacher"] for r in rows} == {"wrist_hold"} and report["teacher"] == "wrist_hold"
    assert report["truth"] == {"recorded": 9, "retargeted": 3}
    overall = {(r["set"], r["truth"]): r for r in rows if r["speed"] == "all"}
    assert overall[("folds", "recorded")]["n"] == 9 and overall[("folds", "retargeted")]["n"] == 3
    assert overall[("cross_speed", "recorded")]["n"] == 18
    assert overall[("cross_speed", "retargeted")]["n"] == 6
    assert {r["folds"] for r in rows} == {2} and {r["set"] for r in rows} == set(FOLD_SETS)
    by_pair = [r for r in rows if r["set"] == "cross_speed" and r["speed"] != "all"]
    assert {(r["speed"], r["twin_speed"]) for r in by_pair} == {
        (a, b) for a in ("low", "normal", "high") for b in ("low", "normal", "high") if a != b}
    # no spatial groups: no cross-speed rows, and the table says why
    plain = evaluate_folds(ungrouped, folds=2, seed=0, methods=("retarget",), fit=lambda d: None)
    assert {r["set"] for r in plain["rows"]} == {"folds"}
    assert {r["teacher"] for r in plain["rows"]} == {"retarget"}
    assert "cross_speed: none" in format_folds(plain)


def _cheat(demos):
    """A stand-in that reads the truth: the held-out action's (or its twin's) own robot rows."""
    groups = [list(g) for g in demos.meta["spatial_groups"]]

    def factory(model, train_demos):
        def method(request: MethodRequest) -> Trajectory:
            human = next(a for a in demos if np.array_equal(a.has, request.has))
            group = next(g for g in groups if human.action_id in g)
            truth = next(demos.by_id(i) for i in group
                         if math.isclose(demos.by_id(i).duration, request.duration))
            return Trajectory(truth.times, truth.joints)

        return method

    return factory


@pytest.fixture(scope="module")
def trained_report(grouped):
    return evaluate_folds(grouped, folds=2, seed=0, methods=("warp", "replay", "retarget", "truth"),
                          train=TINY_TRAIN, method_overrides={"truth": _cheat(grouped)})


def test_real_folds_score_what_was_not_trained_on(trained_report):
    rows = {(r["method"], r["set"]): r for r in trained_report["rows"] if r["speed"] == "all"}
    for set_name, n in (("folds", 12), ("cross_speed", 24)):
        truth = rows[("truth", set_name)]
        assert truth["n"] == n and truth["answered"] == n
        assert truth["path_rms_mm"] < 1e-6 and truth["end_error_mm"] < 1e-6  # reading the truth
        assert truth["joint_rms_pct"] < 1e-6
        for row in (rows[(m, set_name)] for m in ("warp", "replay", "retarget")):
            assert row["truth"] == "recorded" and row["teacher"] == "retarget"
            assert row["duration_s"] is None and row["displacement_m"] == 0.0
    # replay copies the nearest *training* action: the held-out one was not there to copy
    replay = rows[("replay", "folds")]
    assert replay["answered"] == 12 and replay["path_rms_mm"] > 5.0
    assert replay["end_error_mm"] > 1.0
    # the human's own path at another speed is not the twin's: cross-speed truth differs
    assert rows[("retarget", "cross_speed")]["path_rms_mm"] > 5.0
    seconds = trained_report["fold_seconds"]
    assert [s["fold"] for s in seconds] == [0, 1] and all(s["train_s"] > 0 for s in seconds)
    assert [s["cases"] for s in seconds] == [18, 18]  # 6 held out + 12 twin requests each
    assert set(trained_report["seconds"]) == {"warp", "replay", "retarget", "truth"}


def test_the_table_shows_each_set(trained_report):
    text = format_folds(trained_report)
    assert "folds: 2 folds over 12 actions (seed 0), teacher retarget, truth recorded" in text
    assert "cross_speed: 2 folds over 12 actions" in text and "low>high" in text
    truth_line = next(line for line in text.splitlines() if line.startswith("truth "))
    assert "0.0/0.0" in truth_line
    assert "fold 1: 6 held out, 6 trained on, train" in text


def test_bad_method_and_training_settings_are_refused(grouped):
    with pytest.raises(InputError, match=r"methods: value 'magic' is not one of"):
        evaluate_folds(grouped, folds=2, methods=("magic",), fit=lambda d: None)
    with pytest.raises(InputError, match=r"train: key 'steps' is not a train_imfo setting"):
        evaluate_folds(grouped, folds=2, methods=("retarget",), train={"steps": 3})
