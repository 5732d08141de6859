"""Teachers downstream: the model records its training teacher; held-out truths follow it."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.teachers import TRAIL_LAG, measured_departure, teacher_path
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.heldout import build_heldout_sets
from imfo_runtime.robot.human import hand_to_grip

_GRID = {"seed": 0, "sets": ("same", "displaced", "durations"), "displacements": (0.1,),
         "durations": (6.0,), "directions": 2, "pairs": (("reach", "cup_1"), ("place", "bowl"))}


@pytest.fixture(scope="module")
def both_truths():
    return (build_heldout_sets(**_GRID).cases,
            build_heldout_sets(**_GRID, teacher="trailing").cases)


def test_heldout_truth_follows_the_teacher_and_the_human_does_not(both_truths):
    plain, taught = both_truths
    assert len(plain) == len(taught) == 2 * (3 + 2 + 1)
    for base, case in zip(plain, taught, strict=True):
        assert (base.set, base.kind, base.target, base.direction) == \
               (case.set, case.kind, case.target, case.direction)
        assert np.array_equal(base.human.has, case.human.has)
        assert np.array_equal(base.truth.has, case.truth.has)
        human = hand_to_grip(case.truth.has[:, 6:9])
        # retarget: the truth is the human's path; trailing: behind it by T_lag v_h
        assert np.abs(measured_departure(base.truth)).max() < 1e-3
        lag = -TRAIL_LAG * np.gradient(human, case.truth.times, axis=0)
        assert np.abs(measured_departure(case.truth) - lag).max() < 1e-3
        assert np.linalg.norm(lag, axis=1).max() > 5e-3


def test_heldout_truth_at_a_new_duration_and_placement_by_the_same_rule():
    cases = build_heldout_sets(seed=0, sets=("combined",), displacements=(0.2,),
                               durations=(4.0, 24.0), directions=1,
                               pairs=(("grasp", "cup_2"),), teacher="combined").cases
    assert [c.duration_s for c in cases] == [4.0, 24.0]
    for case in cases:
        human = hand_to_grip(case.truth.has[:, 6:9])
        path = teacher_path("combined", kind=case.kind, target=case.target,
                            grasp_id=case.grasp_id, grip=human, times=case.truth.times)
        assert np.abs(measured_departure(case.truth) - (path.grip - human)).max() < 1e-3


def test_unknown_heldout_teacher_is_refused():
    with pytest.raises(InputError, match=r"teacher: value 'nope' is not one of retarget"):
        build_heldout_sets(seed=0, sets=("same",), pairs=(("reach", "cup_1"),), teacher="nope")


def test_novel_actions_take_the_teacher_and_keep_the_human():
    from imfo_runtime.learning.evaluation.table_one import novel_actions

    plain = novel_actions(seed=3, pairs=(("grasp", "bowl"),))[0]
    taught = novel_actions(seed=3, pairs=(("grasp", "bowl"),), teacher="approach_above")[0]
    for speed in ("low", "normal", "high"):
        assert np.array_equal(plain[speed].has, taught[speed].has)
        assert not np.allclose(plain[speed].ras, taught[speed].ras, atol=1e-3)


def test_the_model_records_its_training_teacher(tmp_path, learning_demos):
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import load_model, save_model, train_imfo

    kwargs = {"seed": 1, "num_steps": 5, "num_inducing": 20, "inverse_samples": 60,
              "inverse_heldout": 20}
    meta = {**dict(learning_demos.meta), "teacher": "wrist_tilt",
            "spatial_groups": [[0, 9, 18], [3, 12, 21]]}
    taught = train_imfo(DemoSet(learning_demos.actions[::3], meta), **kwargs)
    assert taught.teacher == "wrist_tilt"
    assert taught.spatial_groups == ((0, 9, 18), (3, 12, 21))
    loaded = load_model(save_model(taught, tmp_path / "taught.npz"))
    assert loaded.teacher == "wrist_tilt" and loaded.spatial_groups == taught.spatial_groups
    # default demonstrations: no key written (today's bytes), read back as retarget
    plain = train_imfo(DemoSet(learning_demos.actions[::3], dict(learning_demos.meta)), **kwargs)
    assert "teacher" not in plain.report and "spatial_groups" not in plain.report
    reloaded = load_model(save_model(plain, tmp_path / "plain.npz"))
    assert reloaded.teacher == "retarget" and reloaded.spatial_groups == ()


def test_evaluate_refuses_an_unknown_teacher_in_one_line(tmp_path, capsys):
    from imfo_runtime.cli import main

    status = main(["evaluate", "--model", str(tmp_path / "absent.npz"), "--seed", "0",
                   "--teacher", "mimic"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "--teacher: value 'mimic' is not one of retarget, approach_above" in err[0]


def test_evaluate_truth_follows_the_teacher_flag(small_imfo_model_path, capsys):
    import json

    from _fixtures_learning import DEMOS_PATH

    from imfo_runtime.cli import main

    rms = {}
    for extra in ([], ["--teacher", "trailing"]):
        status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                       "--train-demos", str(DEMOS_PATH), "--sets", "same", "--methods",
                       "retarget", "--no-table", "--speed-sets", "1", "--json", *extra])
        report = json.loads(capsys.readouterr().out)
        assert status == 0
        teacher = extra[1] if extra else "retarget"  # the shipped model's teacher: retarget
        assert report["grid"]["teacher"] == teacher
        rms[teacher] = max(r["path_rms_mm"] for r in report["generalisation"])
    # plain retargeting is the retarget truth by construction, and misses the trailing one
    assert rms["retarget"] < 1.0 and rms["trailing"] > 10.0
