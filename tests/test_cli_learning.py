"""`imfo train` and `imfo evaluate` from the command line."""

from __future__ import annotations

import json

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
    assert report["model"] == str(out) and report["rls_latent"] == "joint"
    from imfo_runtime.demos import load_demos
    from imfo_runtime.learning.gplvm import planned_steps

    frames = len(load_demos(DEMOS_PATH).has_matrix())
    bar_total = planned_steps(frames, trainer="sparse", num_steps=60)  # warm-up stages included
    assert "GPLVM joint" in captured.err and f"{bar_total}/{bar_total}" in captured.err  # tqdm
    assert load_model(out).report["num_steps"] == 60


@pytest.fixture(scope="module")
def evaluate_json(small_imfo_model_path, tmp_path_factory):
    figures = tmp_path_factory.mktemp("figures")
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
                       "--M", "2", "--json", "--figures", str(figures)])
    return status, json.loads(buffer.getvalue()), figures


def test_evaluate_json_is_table_one(evaluate_json):
    status, record, figures = evaluate_json
    assert status == 0
    for metric in ("E_HLS", "E_RLS", "E_EF", "E_t"):
        assert set(record[metric]) == {"L", "N", "H"}
        for cell in record[metric].values():
            assert set(cell) == {"mean", "std"}
    assert 0.0 <= record["speed_accuracy"] <= 1.0
    assert record["details"]["seed"] == 5 and record["details"]["actions"] == 9
    png = figures / "latent_spaces.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_table_shows_the_paper_side_by_side(small_imfo_model_path, capsys):
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5", "--M", "2"])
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
                   "--shaping", "decoder", "--json"])
    record = json.loads(capsys.readouterr().out)
    assert status == 0 and record["details"]["shaping"] == "decoder"
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "5",
              "--shaping", "dmp"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1
    assert err.startswith("imfo evaluate: error: argument --shaping: invalid choice")
    assert "--shaping" in err and "'dmp'" in err and "'blend'" in err
