"""`imfo reproduce`: one demonstration's human action at a requested duration, ours and baselines."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from imfo_runtime.cli import main

_KEYS = {"action", "method", "duration_s", "frames", "refused", "fastest_feasible_s",
         "end_error_mm", "path_rms_mm", "peak_speed_ratio"}


def _run(capsys, *args):
    status = main(["reproduce", *map(str, args)])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture(scope="module")
def common(small_imfo_model_path):
    from _fixtures_learning import DEMOS_PATH

    return ["--model", small_imfo_model_path, "--demos", DEMOS_PATH]


def test_the_default_at_the_human_duration_follows_the_human_path(common, learning_demos, tmp_path,
                                                           capsys):
    action = learning_demos.by_id(4)
    out = tmp_path / "rep" / "r.npz"
    status, printed, _ = _run(capsys, *common, "--action", 4, "--duration",
                              round(action.duration, 2), "--out", out, "--json")
    record = json.loads(printed)
    assert status == 0 and _KEYS <= set(record)
    assert record["action"] == 4 and record["method"] == "correspond" and record["refused"] is False
    assert record["frames"] > 10 and record["fastest_feasible_s"] is None
    # README: at the human's own duration the default recovers the `retarget` teacher's (the
    # shipped pairs') path exactly, 0.0 mm; measured 0.098 mm end error, 0.025 mm path RMS
    assert 0.0 <= record["end_error_mm"] < 0.15 and 0.0 <= record["path_rms_mm"] < 0.05
    assert 0.0 < record["peak_speed_ratio"] <= 1.0
    assert record["out"] == str(out)
    with np.load(out, allow_pickle=False) as saved:
        assert set(saved.files) == {"times", "joints", "grasp"}
        assert saved["joints"].shape == (record["frames"], 6)
        assert saved["times"][-1] == pytest.approx(round(action.duration, 2))
        assert set(saved["grasp"].tolist()) == {action.grasp}
    assert [p.name for p in out.parent.iterdir()] == ["r.npz"]


def test_text_output(common, capsys):
    status, printed, _ = _run(capsys, *common, "--action", 0, "--duration", 12)
    assert status == 0
    assert "action 0 (" in printed and "by correspond at 12 s" in printed and "path RMS" in printed
    # the shipped pairs' robot rows are the human's path retargeted: nothing to learn there
    assert "correspondence: none learned" in printed


def test_too_fast_is_refused_with_the_fastest_duration(common, tmp_path, capsys):
    out = tmp_path / "r.npz"
    status, printed, _ = _run(capsys, *common, "--action", 20, "--duration", 1, "--out", out,
                              "--json")
    record = json.loads(printed)
    assert status == 0 and record["refused"] is True and record["frames"] == 0
    assert record["fastest_feasible_s"] > 1.0 and record["peak_speed_ratio"] > 1.0
    assert "too fast for the JACO" in record["reason"] and record["out"] is None
    assert not out.exists()
    status, printed, _ = _run(capsys, *common, "--action", 20, "--duration", 1)
    assert status == 1
    assert "REFUSED" in printed and f"{record['fastest_feasible_s']:.2f} s" in printed


# (end error, path RMS) bounds in mm for action 7 at its own duration; measured: replay and
# retarget 0.032 / 0.033 (the shipped robot rows are the human's path retargeted), dmp
# 0.418 / 0.914, promp 0.032 / 54.8 (its mean over the kind's demonstrations, pinned at the end)
_BASELINE_MM = {"replay": ((0.0, 0.1), (0.0, 0.1)), "retarget": ((0.0, 0.1), (0.0, 0.1)),
                "dmp": ((0.0, 0.6), (0.0, 1.3)), "promp": ((0.0, 0.1), (45.0, 65.0))}


@pytest.mark.parametrize("method", ["replay", "retarget", "dmp", "promp"])
def test_baselines(common, learning_demos, capsys, method):
    action = learning_demos.by_id(7)
    status, printed, _ = _run(capsys, *common, "--action", 7, "--duration",
                              round(action.duration, 1), "--method", method, "--json")
    record = json.loads(printed)
    assert status == 0 and record["method"] == method and _KEYS <= set(record)
    assert record["refused"] is False and record["frames"] == action.frames
    (end_lo, end_hi), (path_lo, path_hi) = _BASELINE_MM[method]
    assert end_lo <= record["end_error_mm"] < end_hi
    assert path_lo <= record["path_rms_mm"] < path_hi


def test_a_baseline_too_fast_is_refused(common, capsys):
    status, printed, _ = _run(capsys, *common, "--action", 20, "--duration", 1, "--method",
                              "replay", "--json")
    record = json.loads(printed)
    assert status == 0 and record["refused"] is True and record["peak_speed_ratio"] > 1.0
    assert record["fastest_feasible_s"] is None or record["fastest_feasible_s"] > 1.0


@pytest.mark.parametrize(("args", "message"), [
    (["--action", "99", "--duration", "5"], "imfo: error: --action: value 99 is not an action id "
                                           "of '{demos}' (ids 0..29)"),
    (["--action", "1", "--duration", "0.5"], "imfo: error: --duration: value 0.5 is not in "
                                            "[1, 60] s"),
    (["--action", "1", "--duration", "61"], "imfo: error: --duration: value 61 is not in [1, 60] s"),
    (["--action", "1", "--duration", "nan"], "imfo: error: --duration: value nan is not in "
                                            "[1, 60] s"),
])
def test_bad_input_exits_2_with_one_line(common, capsys, args, message):
    status, printed, err = _run(capsys, *common, *args, "--json")
    assert status == 2 and printed == ""
    assert err == message.format(demos=common[3]) + "\n"


def test_unknown_method_and_missing_files_exit_2(common, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", *map(str, common), "--action", "1", "--duration", "5",
              "--method", "gmm"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1
    assert "argument --method: invalid choice: 'gmm'" in err and "'promp'" in err
    status, _, err = _run(capsys, "--model", tmp_path / "none.npz", "--demos", common[3],
                          "--action", 1, "--duration", 5)
    assert status == 2 and err == f"imfo: error: model file '{tmp_path / 'none.npz'}' does not " \
                                  "exist\n"


def test_baselines_refuse_demos_that_are_not_the_training_set(common, tmp_path, capsys):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.synth import generate_demos

    other = save_demos(generate_demos(seed=3, per_speed=1), tmp_path / "other.npz")
    status, _, err = _run(capsys, *common, "--action", 1, "--duration", 8, "--method", "replay",
                          "--train-demos", other)
    assert status == 2 and "is not the model's training set" in err and err.count("\n") == 1


def test_parsing_does_not_import_jax():
    code = ("import sys; from imfo_runtime.cli import build_parser; "
            "build_parser().parse_args(['reproduce', '--model', 'm', '--demos', 'd', "
            "'--action', '1', '--duration', '5']); print('jax' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.strip() == "False"


def test_method_names_match_the_protocol():
    from imfo_runtime.cli.reproduce import BASELINES, OURS
    from imfo_runtime.learning.evaluation.methods import METHOD_NAMES
    from imfo_runtime.learning.reproduction import SHAPINGS

    assert (*OURS, *BASELINES) == METHOD_NAMES and set(OURS) == set(SHAPINGS)


# action 12 at its own duration, (end error, path RMS) bounds in mm; measured: blend
# 0.057 / 0.080, decoder (the GP decoder's demonstrated motion) 9.2 / 5.8 on the 1e-9-grid data
# (18.2 / 8.0 before: the decoder's figure moves with the model, the lower bounds keep "not a copy")
# decoder (action 12 at its own 11.3 s), end / path RMS mm: the session model (sector layout)
# 4.2 / 9.5, the joint layout's (150 steps) 8.1 / 5.3: off the demonstration, within bounds
_SHAPING_MM = {"blend": ((0.0, 0.15), (0.0, 0.2)), "decoder": ((3.0, 25.0), (3.0, 11.0))}


@pytest.mark.parametrize("method", ["blend", "decoder"])
def test_our_other_shapings(common, learning_demos, capsys, method):
    action = learning_demos.by_id(12)
    status, printed, _ = _run(capsys, *common, "--action", 12, "--duration",
                              round(action.duration, 1), "--method", method, "--json")
    record = json.loads(printed)
    assert status == 0 and record["method"] == method and _KEYS <= set(record)
    assert record["refused"] is False and record["frames"] > 10
    assert record["peak_speed_ratio"] <= 1.0
    (end_lo, end_hi), (path_lo, path_hi) = _SHAPING_MM[method]
    assert end_lo <= record["end_error_mm"] < end_hi
    assert path_lo <= record["path_rms_mm"] < path_hi


def test_an_imported_movement_toward_no_object(small_imfo_model_path, tmp_path, capsys):
    """A segment labelled ``unknown`` by hand (no grasp) is imported and reproduced: where the
    human went, with grasp id -1 in the written trajectory."""
    from workbench.recording import synthetic_recording_file

    bvh = synthetic_recording_file(tmp_path / "session.bvh", seed=3)
    demos = tmp_path / "imported.npz"
    assert main(["demos", "import", str(bvh), "--label", "1=reach:unknown", "--out",
                 str(demos)]) == 0
    capsys.readouterr()
    from imfo_runtime.demos import load_demos

    action = load_demos(demos).by_id(1)
    assert (action.target, action.grasp) == ("unknown", -1)
    out = tmp_path / "r.npz"
    status, printed, _ = _run(capsys, "--model", small_imfo_model_path, "--demos", demos,
                              "--action", 1, "--duration", round(action.duration, 2), "--out",
                              out, "--json")
    record = json.loads(printed)
    assert status == 0 and record["target"] == "unknown" and record["refused"] is False
    assert record["end_error_mm"] < 5.0 and record["path_rms_mm"] < 5.0
    with np.load(out, allow_pickle=False) as saved:
        assert set(saved["grasp"].tolist()) == {-1}


def test_the_scores_are_measured_up_to_the_last_frame():
    """The human moves until the last frame; the trajectory follows it exactly except there,
    where joint_1 (the base's vertical axis) is turned 0.1 rad further: the grip site is off by
    the chord 2 r sin(0.05) = 44.323 mm at the last frame and nowhere else."""
    from imfo_runtime.cli.reproduce import score_against_human
    from imfo_runtime.robot.human import grip_to_hand
    from imfo_runtime.robot.kinematics import forward_kinematics, grip_path

    start = np.array([0.3, 3.6, 1.2, -1.0, 1.4, 0.5])
    end = np.array([0.9, 3.2, 1.6, -0.6, 1.0, 0.9])
    truth = np.linspace(start, end, 5)
    has = np.zeros((5, 11))
    has[:, 6:9] = grip_to_hand(grip_path(truth))
    has[:, 10] = np.linspace(2.0, 6.0, 5)  # 4 s, starting at t = 2 s
    joints = np.linspace(start, end, 9)  # the same motion at 9 frames over 8 s
    joints[-1, 0] += 0.1
    grip = forward_kinematics(end)[0]
    chord_mm = 2000 * np.hypot(grip[0], grip[1]) * np.sin(0.05)
    assert chord_mm == pytest.approx(44.323, abs=5e-4)
    score = score_against_human(has, np.linspace(0.0, 8.0, 9), joints)
    assert score == {"end_error_mm": round(chord_mm, 3),
                     "path_rms_mm": round(chord_mm / np.sqrt(5), 3)}  # 19.822
    assert score_against_human(has, np.linspace(0.0, 8.0, 9), np.linspace(start, end, 9)) == {
        "end_error_mm": 0.0, "path_rms_mm": 0.0}
