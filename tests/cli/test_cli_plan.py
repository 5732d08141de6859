"""``imfo plan``: the paper's example end to end, human output, impossible deadlines, bad input."""

from __future__ import annotations

import json
import re

import pytest

from imfo_runtime.cli import main

PAPER = ["plan", "--durations", "3,4,7,9", "3,6,9,10", "5,6,9,11", "--deadline", "20",
         "--elapsed", "7"]


def _json(capsys, argv):
    status = main(argv)
    out = capsys.readouterr().out
    assert status == 0
    return json.loads(out)


def test_paper_example_json(capsys):
    report = _json(capsys, [*PAPER, "--json"])
    assert report["requested_time"] == pytest.approx(37 / 6, abs=1e-12)
    assert round(report["requested_time"], 4) == 6.1667
    assert report["intersection"] == [3, 6, 7, 8]
    assert report["available"] == [-11, -9, 7, 8]
    assert report["prior_total"] == [11, 16, 25, 30]
    assert report["feasible"] is True
    assert report["speed"] == "normal"
    assert report["action_index"] == 1 and report["done"] == 1 and report["actions"] == 3


def test_done_selects_which_action_is_planned(capsys):
    # Nothing done yet: A is planned against B + C with the whole 20 s.
    report = _json(capsys, [*PAPER[:-2], "--done", "0", "--json"])
    assert report["action_index"] == 0 and report["elapsed"] == 0
    assert report["available"] == [-21, -18, 8, 12]


def test_human_table(capsys):
    assert main(PAPER) == 0
    out = capsys.readouterr().out
    assert "requested time     6.1667 s" in out
    assert "(3, 6, 7, 8)" in out and "(11, 16, 25, 30)" in out
    assert "feasible           yes" in out


def test_impossible_deadline_is_infeasible_with_exit_zero(capsys):
    report = _json(capsys, ["plan", "--durations", "3,4,7,9", "3,6,9,10", "--deadline", "5",
                            "--elapsed", "4", "--json"])
    assert report["feasible"] is False
    assert report["intersection"] is None
    assert report["duration"] == 3 and report["expected_lateness"] == pytest.approx(2)


def test_per_speed_forms(capsys):
    action = "low=12,14,16,18;normal=8,9,11,12;high=4,5,6,7"
    generous = _json(capsys, ["plan", "--durations", action, action, action, "--deadline",
                              "100", "--done", "0", "--json"])
    tight = _json(capsys, ["plan", "--durations", action, action, action, "--deadline", "20",
                           "--done", "0", "--json"])
    assert generous["speed"] == "low" and generous["duration"] == 15
    assert tight["speed"] == "high"
    # A plain item in a per-speed task is used for every class.
    mixed = _json(capsys, ["plan", "--durations", action, "3,6,9,10", "--deadline", "100",
                           "--done", "0", "--json"])
    assert mixed["prior_total"] == [15, 20, 25, 28]


@pytest.mark.parametrize("argv, match", [
    (["--durations", "3,4,7,9", "3,9,6,10", "--deadline", "20"],
     r"--durations action 2: trapezoid \(3, 9, 6, 10\): need p <= m <= n <= q"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "-1"],
     r"--deadline '-1': need a number >= 0"),
    (["--durations", "3,4,7,9", "3,6,x,10", "--deadline", "20"],
     r"--durations action 2 '3,6,x,10': 'x' is not a finite number"),
    (["--durations", "3,4,7,9", "3,6,9", "--deadline", "20"],
     r"--durations action 2 '3,6,9': need four numbers"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "soon"],
     r"--deadline 'soon': not a number"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "nan"],
     r"--deadline 'nan': need a finite number"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "20", "--elapsed", "-3"],
     r"--elapsed '-3': need a number >= 0"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "20", "--done", "2"],
     r"--done 2: need 0 <= K < 2"),
    (["--durations", "3,4,7,9", "3,6,9,10", "--deadline", "20", "--done", "one"],
     r"--done 'one': not an integer"),
    (["--durations", "low=3,4,7,9", "normal=3,6,9,10", "--deadline", "20"],
     r"--durations action 2 speeds \['normal'\]: need the same speed classes as action 1 "
     r"\['low'\]"),
])
def test_bad_arguments_give_one_line_and_exit_two(capsys, argv, match):
    assert main(["plan", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("imfo: error: ")
    assert re.search(match, lines[0]), lines[0]


def test_figure_option_writes_a_png(capsys, tmp_path):
    target = tmp_path / "figs" / "fig3.png"
    report = _json(capsys, [*PAPER, "--json", "--figure", str(target)])
    assert report["figure"] == str(target)
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
