"""`imfo scenario tray`: argument errors, JSON/table/plot output, and (slow) the latent model."""

from __future__ import annotations

import json

import pytest

from imfo_runtime.cli import main


def test_bad_reps_exit_2_with_one_line(capsys):
    assert main(["scenario", "tray", "--reps", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["imfo: error: --reps 0: need a whole number >= 1"]


@pytest.mark.parametrize("value", ["-1", "0.6"])
def test_bad_displace_exit_2_with_one_line(capsys, value):
    assert main(["scenario", "tray", "--displace", value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"imfo: error: --displace {float(value)}: need a distance in [0, 0.5] m"]


def test_bad_period_and_missing_files_exit_2(capsys, tmp_path):
    assert main(["scenario", "tray", "--period", "-5"]) == 2
    assert "--period -5.0: need a number of seconds > 0" in capsys.readouterr().err
    missing = tmp_path / "nope.npz"
    assert main(["scenario", "tray", "--demos", str(missing), "--reps", "1"]) == 2
    assert capsys.readouterr().err.startswith("imfo: error: ")


def test_bad_model_file_exit_2(capsys, tmp_path):
    broken = tmp_path / "model.npz"
    broken.write_bytes(b"not a model")
    assert main(["scenario", "tray", "--model", str(broken), "--reps", "1"]) == 2
    assert capsys.readouterr().err.startswith("imfo: error: ")


@pytest.fixture
def stand_in_model(monkeypatch, generated_demos):
    """The CLI with the stand-in reproducer instead of a trained model (plumbing only)."""
    from _fixtures_execution import ScaledDemoReproducer

    import imfo_runtime.execution as execution
    import imfo_runtime.learning as learning
    from imfo_runtime.timing import DurationTable

    def fake_setup(model, demos):
        assert model == "stand-in"
        return ScaledDemoReproducer(demos), DurationTable.from_actions(demos)

    monkeypatch.setattr(execution, "latent_setup", fake_setup)
    monkeypatch.setattr(learning, "load_model", lambda path: "stand-in", raising=False)


def test_json_and_plot(stand_in_model, capsys, tmp_path):
    plot = tmp_path / "figs" / "tray.png"
    status = main(["scenario", "tray", "--reps", "1", "--seed", "2", "--period", "100",
                   "--model", "stand-in.npz", "--json", "--plot", str(plot)])
    assert status == 0
    data = json.loads(capsys.readouterr().out)
    assert data["reps"] == 1 and len(data["trays"]) == 1
    assert {"within_10pct", "within_5pct", "grasp_retries", "summary", "seed"} <= set(data)
    tray = data["trays"][0]
    assert tray["actual"] > 0 and tray["commanded"] > 0 and len(tray["speeds"]) == 9
    assert tray["relative_difference"] == pytest.approx(
        (tray["actual"] - tray["commanded"]) / tray["commanded"])
    # the counts are the trays' own criteria, recomputed from their relative differences
    diffs = [abs(t["relative_difference"]) for t in data["trays"]]
    assert tray["within_5pct"] is (diffs[0] <= 0.05)
    assert tray["within_10pct"] is (diffs[0] <= 0.10)
    assert data["within_5pct"] == sum(d <= 0.05 for d in diffs)
    assert data["within_10pct"] == sum(d <= 0.10 for d in diffs)
    assert data["summary"]["max_abs_relative_difference"] == pytest.approx(max(diffs))
    assert plot.read_bytes()[:4] == b"\x89PNG"
    assert not list(plot.parent.glob(".tray.png.*"))  # written atomically, no leftovers


def test_table_without_json(stand_in_model, capsys):
    status = main(["scenario", "tray", "--reps", "1", "--seed", "2", "--period", "100",
                   "--model", "stand-in.npz", "--no-disturbances"])
    assert status == 0
    out = capsys.readouterr().out
    assert "rep requested commanded" in out
    lines = out.splitlines()
    row = lines[lines.index(next(line for line in lines if "rep requested commanded" in line)) + 1]
    diff = abs(float(row.split()[4])) / 100  # the tray's "diff %" column, rounded to 0.01 %
    assert f"within 10%: {int(diff <= 0.10)} / 1   (paper: 17 / 20)" in lines
    on_slot = row.split()[7] == "yes"  # the tray's "ok" column: on time, every object on its slot
    assert f"within  5%: {int(diff <= 0.05 and on_slot)} / 1   (goal: all; on time and every " \
        f"object on its slot, upright, none knocked; on time alone: {int(diff <= 0.05)})" in lines
    assert on_slot  # this ideal tray (no disturbances) ends with every object on its slot


def test_latent_model_end_to_end(small_imfo_model_path, capsys):
    """The real pipeline: the (small) trained IMFO model reproduces every action of a tray."""
    from _fixtures_learning import DEMOS_PATH

    status = main(["scenario", "tray", "--reps", "1", "--seed", "0", "--period", "100",
                   "--demos", str(DEMOS_PATH), "--model", str(small_imfo_model_path), "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    data = json.loads(captured.out)
    assert data["reps"] == 1
    tray = data["trays"][0]
    assert abs(tray["relative_difference"]) < 0.10
    assert len(tray["action_requested"]) == 9


@pytest.mark.slow
def test_latent_model_three_seeds_within_ten_percent(small_imfo_model_path, capsys):
    """Five trays per seed with the latent model: every one within the paper's 10 %."""
    from _fixtures_learning import DEMOS_PATH

    for seed in (0, 1, 2):
        status = main(["scenario", "tray", "--reps", "5", "--seed", str(seed), "--demos",
                       str(DEMOS_PATH), "--model", str(small_imfo_model_path), "--json"])
        assert status == 0
        data = json.loads(capsys.readouterr().out)
        assert data["reps"] == 5 and data["within_10pct"] == 5


@pytest.mark.parametrize(("args", "message"), [
    (["--robots", "4"], "--robots 4: need a whole number in [1, 3]"),
    (["--robots", "2", "--drop", "r7:1"], "--drop 'r7:1': need ROBOT:K with ROBOT one of"),
    (["--drop", "r0:1"], "--drop 'r0:1': need ROBOT:K with ROBOT one of"),
    (["--robots", "2", "--displace", "0.1"], "--robots 2: --displace and --realtime are"),
    (["--robots", "2", "--layout", "line"], "--layout 'line': need one of ring, sides, across"),
])
def test_bad_fleet_arguments_exit_2_with_one_line(capsys, args, message):
    assert main(["scenario", "tray", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"imfo: error: {message}")


@pytest.mark.slow
def test_two_robots_json_has_the_fleet_keys(stand_in_model, capsys):
    status = main(["scenario", "tray", "--robots", "2", "--reps", "1", "--seed", "2",
                   "--layout", "sides", "--model", "stand-in.npz", "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    data = json.loads(captured.out)
    assert {"reps", "within_10pct", "within_5pct", "grasp_retries", "summary", "trays"} <= set(data)
    assert data["robots"] == 2 and data["arm_contacts"] == 0 and data["reassigned"] == 0
    tray = data["trays"][0]
    assert {"assignment", "arm_contacts", "reassigned", "zone"} <= set(tray)
    assert sorted(o for objs in tray["assignment"].values() for o in objs) == [
        "bowl", "cup_1", "cup_2"]
    assert set(tray["assignment"].get("r1", [])) <= {"cup_2"}  # sides: r1 sees only cup_2's slot


@pytest.mark.parametrize("robots, layout", [(2, "across"), (3, "ring")])
def test_the_default_layout_is_the_faster_split(stand_in_model, monkeypatch, capsys, robots,
                                               layout):
    """The planner picks: two arms ``across`` on the 3-object tray (``r0`` keeps ``cup_2`` and
    the bowl, 7 s apart; ``sides`` leaves it ``cup_1`` and the bowl, 13.6 s apart; ``ring``
    split two arms no faster than one); three arms, which neither seats, ``ring``; the choice
    is said with why it is no faster."""
    import imfo_runtime.fleet.scenario as fleet_scenario

    seen = {}

    class Stop(Exception):
        pass

    def capture(**kwargs):
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr(fleet_scenario, "run_fleet_scenario", capture)
    with pytest.raises(Stop):
        main(["scenario", "tray", "--robots", str(robots), "--reps", "1",
              "--model", "stand-in.npz"])
    assert seen["layout"] == layout and seen["robots"] == robots
    said = [line for line in capsys.readouterr().err.splitlines()
            if line.startswith(f"imfo: --robots {robots}: layout {layout} (")]
    assert len(said) == 1 and "x one robot's" in said[0]
    if robots == 2:
        assert "ring" in said[0] and "sides" in said[0] and "busier robot" in said[0]
