"""`imfo run`: the main job is the other subcommands, in order."""

from __future__ import annotations

import re
from pathlib import Path

from imfo_runtime.cli import main
from imfo_runtime.cli.pipeline import pipeline_stages


def test_stages_chain_outputs_into_inputs(tmp_path):
    stages = pipeline_stages(out=tmp_path, seed=3, eval_seed=4, reps=20, steps=None)
    names = [name for name, _ in stages]
    assert names == ["demos", "demos", "train", "evaluate", "scenario"]
    argv = dict((name, a) for name, a in stages if name != "demos")
    demos = str(tmp_path / "demos.npz")
    model = str(tmp_path / "model.npz")
    assert stages[0][1][:2] == ["demos", "generate"] and demos in stages[0][1]
    assert argv["train"][argv["train"].index("--demos") + 1] == demos
    assert argv["train"][argv["train"].index("--out") + 1] == model
    assert argv["evaluate"][argv["evaluate"].index("--model") + 1] == model
    assert argv["evaluate"][argv["evaluate"].index("--seed") + 1] == "4"
    assert argv["evaluate"][argv["evaluate"].index("--train-demos") + 1] == demos
    assert "combined" in argv["evaluate"] and "--displacements" in argv["evaluate"]
    assert argv["scenario"][argv["scenario"].index("--model") + 1] == model
    assert argv["scenario"][argv["scenario"].index("--reps") + 1] == "20"


def test_every_stage_argv_parses_with_the_real_parser(tmp_path):
    from imfo_runtime.cli import build_parser

    parser = build_parser()
    for _, argv in pipeline_stages(out=tmp_path, seed=0, eval_seed=1, reps=2, steps=5):
        assert callable(parser.parse_args(argv).handler)


def test_unknown_stage_is_one_line_exit_2(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--stages", "demos,fly"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "imfo: error: --stages: value 'fly': allowed demos, train, evaluate, scenario"


def test_demos_stage_writes_demos_summary_and_figure(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--stages", "demos"]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "demos.npz").stat().st_size > 10_000
    assert Path(tmp_path / "hand_paths.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "30" in out and "imfo run: done" in out
    assert re.search(r"^== demos: done in \d+\.\d s \(\d+\.\d s so far\)$", out, re.M), out


def test_default_reps_are_quick_and_full_keeps_twenty(tmp_path, monkeypatch, capsys):
    import imfo_runtime.cli.pipeline as pipeline
    from imfo_runtime.cli.pipeline import FULL_REPS, QUICK_REPS

    seen: list[list[str]] = []
    real_main = pipeline.main  # the stages run through the module's bound imfo_runtime.cli.main

    def record(argv=None):
        if argv and argv[0] == "scenario":
            seen.append(list(argv))
            return 0
        return real_main(argv)

    monkeypatch.setattr(pipeline, "main", record)
    for extra, reps in (([], QUICK_REPS), (["--full"], FULL_REPS), (["--reps", "3"], 3),
                        (["--full", "--reps", "2"], 2)):
        assert real_main(["run", "--out", str(tmp_path), "--stages", "scenario", *extra]) == 0
        assert seen[-1][seen[-1].index("--reps") + 1] == str(reps)
    assert QUICK_REPS < FULL_REPS == 20
    assert f"{QUICK_REPS} tray fillings" in capsys.readouterr().out
    assert real_main(["run", "--out", str(tmp_path), "--reps", "0"]) == 2
    assert "--reps: value 0: need at least 1" in capsys.readouterr().err


def test_a_stage_beside_runs_in_a_child_and_its_output_follows(tmp_path, capsys):
    import time

    from imfo_runtime.cli.pipeline import _Beside

    demos = tmp_path / "demos.npz"
    assert main(["demos", "generate", "--seed", "0", "--out", str(demos)]) == 0
    capsys.readouterr()
    started = time.perf_counter()
    beside = _Beside("scenario", ["demos", "info", str(demos)])
    assert beside.finish(started) == 0
    out = capsys.readouterr().out
    assert "== scenario: imfo demos info" in out and "30" in out
    assert re.search(r"^== scenario: done in \d+\.\d s, beside evaluate", out, re.M), out
    failing = _Beside("scenario", ["demos", "info", str(tmp_path / "missing.npz")])
    assert failing.finish(started) == 2
    out = capsys.readouterr().out
    assert "imfo run: stage 'scenario' failed with status 2" in out and "missing.npz" in out


def test_scenario_runs_beside_evaluate_unless_sequential(tmp_path, monkeypatch, capsys):
    import imfo_runtime.cli as cli
    import imfo_runtime.cli.pipeline as pipeline

    called: list[str] = []
    started: list[list[str]] = []

    class Recorder:
        def __init__(self, name, argv):
            started.append(argv)

        def finish(self, pipeline_started):
            called.append("finish")
            return 0

        def stop(self):
            called.append("stop")

    def fake_main(argv=None):
        called.append(argv[0])
        return 3 if argv[0] == "evaluate" and "/fail/" in " ".join(argv) else 0

    monkeypatch.setattr(pipeline, "_Beside", Recorder)
    monkeypatch.setattr(pipeline, "main", fake_main)
    assert pipeline._run(cli.build_parser().parse_args(
        ["run", "--out", str(tmp_path), "--stages", "evaluate,scenario"])) == 0
    assert called == ["evaluate", "finish"] and started[0][0] == "scenario"
    called.clear()
    started.clear()
    assert pipeline._run(cli.build_parser().parse_args(
        ["run", "--out", str(tmp_path), "--stages", "evaluate,scenario", "--sequential"])) == 0
    assert called == ["evaluate", "scenario"] and not started
    fail = tmp_path / "fail"
    called.clear()
    assert pipeline._run(cli.build_parser().parse_args(
        ["run", "--out", str(fail), "--stages", "evaluate,scenario"])) == 3
    assert called == ["evaluate", "stop"]
