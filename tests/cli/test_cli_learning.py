"""`imfo train` and `imfo evaluate` from the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from imfo_runtime.cli import main


def test_train_writes_a_loadable_model_with_progress(tmp_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    from imfo_runtime.learning import load_model

    out = tmp_path / "model.npz"
    status = main(["train", "--demos", str(DEMOS_PATH), "--out", str(out), "--steps", "60",
                   "--inducing", "40", "--inverse-samples", "300", "--json"])
    captured = capsys.readouterr()
    assert status == 0
    report = json.loads(captured.out)
    # the default layout, auto, is sector on the shipped set (three speed classes; issue 30)
    assert report["model"] == str(out) and report["rls_latent"] == "sector"
    assert report["rls_latent_auto"] == "3 speed classes, 3000 frames"
    # the sector fit reports every 25 steps: the layout's 60, then the decoder's 100 (tqdm)
    assert "GPLVM joint" in captured.err
    assert "25/160" in captured.err and "60/160" in captured.err and "160/160" in captured.err
    assert load_model(out).report["num_steps"] == 60


def test_train_default_layout_falls_back_to_joint_on_one_speed_and_says_so(tmp_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    from imfo_runtime.demos import load_demos
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.schema import DemoSet

    demos = load_demos(DEMOS_PATH)
    one = save_demos(DemoSet(tuple(a for a in demos.actions if a.speed == "high"),
                             dict(demos.meta)), tmp_path / "high.npz")
    small = ["--steps", "20", "--inducing", "20", "--inverse-samples", "100", "--no-progress"]
    status = main(["train", "--demos", str(one), "--out", str(tmp_path / "m.npz"), *small])
    out = capsys.readouterr().out
    assert status == 0
    assert ("layout joint (auto: speed classes ['high']: sector needs at least 2)" in out), out
    # asked for by name, the sector layout still refuses such a set with one line
    status = main(["train", "--demos", str(one), "--out", str(tmp_path / "s.npz"), *small,
                   "--latent", "sector"])
    err = capsys.readouterr().err
    assert status == 2 and "layout sector needs at least 2" in err
    assert len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def evaluate_json(small_imfo_model_path, tmp_path_factory):
    figures = tmp_path_factory.mktemp("figures")
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                       "--M", "2", "--json", "--figures", str(figures), "--speed-sets", "1",
                       "--sets"])
    return status, json.loads(buffer.getvalue()), figures


def test_evaluate_json_is_table_one(evaluate_json):
    status, report, figures = evaluate_json
    record = report["table"]
    assert status == 0 and "generalisation" not in report
    for metric in ("E_HLS", "E_RLS", "E_EF", "E_t"):
        assert set(record[metric]) == {"L", "N", "H"}
        for cell in record[metric].values():
            assert set(cell) == {"mean", "std"}
    assert 0.0 <= record["speed_accuracy"] <= 1.0
    assert record["details"]["seed"] == 5 and record["details"]["actions"] == 9
    png = figures / "latent_spaces.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Fig. 5 comes with its figures (issue 30): one held-out set of 27 actions
    latent = report["latent_spaces"]
    assert set(latent["silhouette"]) == {"hls", "rls"}
    assert -1.0 <= latent["silhouette"]["hls"]["speed"] <= 1.0
    assert latent["heldout_steps"]["hls"]["count"] == 27
    assert latent["recognition"]["actions"] == 27 and latent["recognition"]["prefix"] == 0.3


def test_evaluate_table_shows_the_paper_side_by_side(small_imfo_model_path, capsys):
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5", "--M", "2",
                   "--sets"])
    out = capsys.readouterr().out
    assert status == 0
    assert "paper mean" in out and "E_RLS  H" in out and "5.1" in out
    assert "speed accuracy" in out


def test_bad_model_file_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a model")
    status = main(["evaluate", "--model", str(bad), "--seed", "1"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("imfo: error: model file") and "not an npz archive" in err
    assert err.count("\n") == 1
    assert main(["train", "--demos", str(tmp_path / "none.npz"), "--out", str(bad)]) == 2


def test_bad_duration_columns_exit_2_and_write_nothing(tmp_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    out = tmp_path / "model.npz"
    status = main(["train", "--demos", str(DEMOS_PATH), "--out", str(out),
                   "--duration-columns", "9", "--no-progress"])
    err = capsys.readouterr().err
    assert status == 2 and not out.exists()
    assert err == "imfo: error: duration_columns: value 9 is not an integer in [0, 8]\n"


def test_evaluate_with_the_decoder_shaping(small_imfo_model_path, capsys):
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5", "--M", "2",
                   "--shaping", "decoder", "--json", "--sets"])
    record = json.loads(capsys.readouterr().out)["table"]
    assert status == 0 and record["details"]["shaping"] == "decoder"
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
              "--shaping", "dmp"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1
    assert err.startswith("imfo evaluate: error: argument --shaping: invalid choice")
    assert "--shaping" in err and "'dmp'" in err and "'blend'" in err


_GRID = ["--sets", "same", "displaced", "durations", "combined", "--displacements", "0.1",
         "--durations", "4", "16", "--directions", "1", "--methods", "correspond", "replay",
         "retarget", "--no-table", "--speed-sets", "1", "--json"]


def test_evaluate_generalisation_rows_follow_the_interface(small_joint_model_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    # the joint layout's model: one of the default (sector) layout fails latent_reconstruction
    # (its 10 cm move decoded 94.6 mm from the wrist path here; README, issue 30)
    status = main(["evaluate", "--model", str(small_joint_model_path), "--seed", "5",
                   "--train-demos", str(DEMOS_PATH), *_GRID])
    report = json.loads(capsys.readouterr().out)
    assert status == 0 and "table" not in report
    rows = report["generalisation"]
    assert {r["method"] for r in rows} == {"correspond", "replay", "retarget"}
    assert {(r["set"], r["displacement_m"], r["duration_s"]) for r in rows} == {
        ("same", 0.0, None), ("displaced", 0.1, None), ("durations", 0.0, 4.0),
        ("durations", 0.0, 16.0), ("combined", 0.1, 4.0), ("combined", 0.1, 16.0)}
    for row in rows:
        for key in ("method", "default", "set", "displacement_m", "duration_s", "n",
                    "end_error_mm", "path_rms_mm", "joint_rms_pct", "follow",
                    "duration_error_pct", "peak_speed_ratio", "refused", "end_error_mm_max",
                    "path_rms_mm_max"):
            assert key in row, key
    assert [r["default"] for r in rows if r["method"] == "correspond"] == [True] * 6
    assert {c["check"] for c in report["checks"]} == {
        "latent_reconstruction", "robot_decoding", "same_path", "displaced_follow", "speed_shape"}
    assert all(c["passed"] for c in report["checks"]), report["checks"]
    assert report["speed_recognition"]["actions"] == 27


def test_evaluate_check_exits_1_when_a_check_fails(small_imfo_model_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    grid = [a for a in _GRID if a != "--json"]
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                   "--train-demos", str(DEMOS_PATH), *grid, "--check", "--check-method",
                   "replay"])
    out = capsys.readouterr().out
    assert status == 1
    assert "check displaced_follow: FAIL" in out and "replay follows" in out
    assert "path RMS / end error (mm)" in out and "correspond *" in out


@pytest.mark.parametrize(("args", "message"), [
    (["--displacements", "0.9"], "imfo: error: displacements: value 0.9 is not in [0.001, 0.5] m"),
    (["--durations", "0"], "imfo: error: durations: value 0 is not in [1, 60] s"),
    (["--directions", "0"], "imfo: error: directions: value 0 is not an integer >= 1"),
])
def test_evaluate_bad_grid_exits_2_with_one_line(small_imfo_model_path, capsys, args, message):
    from _fixtures_learning import DEMOS_PATH

    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                   "--train-demos", str(DEMOS_PATH), "--no-table", *args])
    err = capsys.readouterr().err
    assert status == 2 and err == message + "\n"


def test_evaluate_refuses_demos_that_are_not_the_training_set(small_imfo_model_path, tmp_path,
                                                               capsys):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.synth import generate_demos

    other = save_demos(generate_demos(seed=3, per_speed=2), tmp_path / "other.npz")
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                   "--train-demos", str(other), "--no-table"])
    err = capsys.readouterr().err
    assert status == 2 and "is not the model's training set" in err and err.count("\n") == 1


@pytest.fixture(scope="module")
def one_class_model(tmp_path_factory, learning_demos):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning import save_model, train_imfo

    folder = tmp_path_factory.mktemp("one_class")
    high = DemoSet(tuple(a for a in learning_demos.actions if a.speed == "high")[:4],
                   dict(learning_demos.meta))
    save_demos(high, folder / "high.npz")
    model = train_imfo(high, seed=0, num_steps=60, num_inducing=40, inverse_samples=200)
    return save_model(model, folder / "model.npz"), folder / "high.npz"


def _held_out_file(tmp_path):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.demos.synth import synthesize_action

    actions = (synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=2**31 + 3,
                                 action_id=0),
               synthesize_action(kind="grasp", target="bowl", duration=5.5, seed=2**31 + 4,
                                 action_id=1))
    path = tmp_path / "held_out.npz"
    save_demos(DemoSet(actions, {"schema_version": 1, "source": "test"}), path)
    return path


def test_one_speed_class_says_what_it_cannot_measure(one_class_model, tmp_path, capsys):
    model_path, train_path = one_class_model
    status = main(["evaluate", "--model", str(model_path), "--seed", "2", "--M", "2",
                   "--train-demos", str(train_path), "--demos", str(_held_out_file(tmp_path)),
                   "--methods", "warp", "retarget", "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    report = json.loads(captured.out)
    table = report["table"]
    assert table["speed_accuracy"] is None and "one speed class" in str(table["missing"])
    assert table["E_HLS"]["N"] is None and "no 'normal' training cluster" in \
        table["missing"]["E_HLS"]["N"]
    for key in ("N", "H"):  # a number, and the one its unsquared figure is made from
        cell, spread = table["E_EF"][key], table["normaliser"]["E_EF"]["value"][key]
        assert cell["mean"] > 0 and cell["std"] >= 0
        assert table["physical"]["E_EF"][key]["rms_mm"] == pytest.approx(
            1000 * np.sqrt(cell["mean"] / 100 * spread), rel=1e-9)
    assert table["E_EF"]["L"] is None and "no 'low' action" in table["missing"]["E_EF"]["L"]
    rows = {r["method"]: r for r in report["generalisation"]}
    assert set(rows) == {"warp", "retarget"} and rows["warp"]["set"] == "demos"
    assert rows["warp"]["n"] == 2 and rows["retarget"]["path_rms_mm"] < 1.0


def test_held_out_demos_must_not_be_training_actions(small_imfo_model_path, capsys):
    from _fixtures_learning import DEMOS_PATH

    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "2",
                   "--train-demos", str(DEMOS_PATH), "--demos", str(DEMOS_PATH), "--no-table"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "action 0 is training action 0" in err
