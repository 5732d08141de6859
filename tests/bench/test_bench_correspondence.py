"""The verdicts of ``bench/correspondence.py`` (issue 23's rules) at their boundaries, and its
refusal of an unknown teacher. The full run trains a model per teacher: it lives in `make bench`."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_bench_correspondence", BENCH / "correspondence.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(method: str, path: float | None, end: float | None = 1.0, *, set_name: str = "same",
         displacement: float = 0.0, duration: float | None = None) -> dict:
    return {"method": method, "set": set_name, "displacement_m": displacement,
            "duration_s": duration, "path_rms_mm": path, "end_error_mm": end}


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return _load()


def test_the_default_passes_within_one_mm_of_the_best_and_fails_beyond(bench) -> None:
    near = bench.verdicts([_row("correspond", 5.0), _row("dmp", 4.0)], teacher="wrist_tilt",
                          default="correspond")
    assert near[0]["passed"] and near[0]["best_other"] == "dmp"
    far = bench.verdicts([_row("correspond", 5.0), _row("dmp", 3.99)], teacher="wrist_tilt",
                         default="correspond")
    assert not far[0]["passed"] and not far[0]["lowest_or_within_1mm"]


@pytest.mark.parametrize(("set_name", "limit"), [("same", 10.0), ("displaced", 10.0),
                                                 ("durations", 15.0), ("combined", 15.0),
                                                 ("folds", 10.0), ("cross_speed", 15.0)])
def test_path_limit_per_set_and_the_end_error_limit(bench, set_name: str, limit: float) -> None:
    at = bench.verdicts([_row("correspond", limit, 10.0, set_name=set_name)],
                        teacher="trailing", default="correspond")
    assert at[0]["passed"]
    over = bench.verdicts([_row("correspond", limit + 0.01, set_name=set_name)],
                          teacher="trailing", default="correspond")
    assert not over[0]["passed"] and not over[0]["path_within_limit"]
    end = bench.verdicts([_row("correspond", 1.0, 10.01, set_name=set_name)],
                         teacher="trailing", default="correspond")
    assert not end[0]["passed"] and not end[0]["end_within_limit"]


def test_retarget_teacher_is_judged_by_the_gap_to_warp(bench) -> None:
    rows = [_row("correspond", 7.0), _row("warp", 6.0), _row("retarget", 0.0)]
    assert bench.verdicts(rows, teacher="retarget", default="correspond")[0]["passed"]
    rows[1] = _row("warp", 5.99)
    verdict = bench.verdicts(rows, teacher="retarget", default="correspond")[0]
    assert not verdict["passed"] and verdict["gap_to_warp_mm"] == pytest.approx(1.01)
    assert not verdict["no_worse_than_warp"]


def test_a_default_lower_than_warp_by_more_than_one_mm_fails_the_letter_but_is_no_worse(
        bench) -> None:
    rows = [_row("correspond", 4.0), _row("warp", 5.01), _row("retarget", 0.0)]
    verdict = bench.verdicts(rows, teacher="retarget", default="correspond")[0]
    assert not verdict["passed"] and verdict["no_worse_than_warp"]
    record = {"teacher": "retarget", "verdicts": [verdict], "shuffled": []}
    assert bench.summarise(record)["cells_no_worse_than_warp"] == 1
    assert "cells_no_worse_than_warp" not in bench.summarise(
        {"teacher": "trailing", "verdicts": [{"passed": True}], "shuffled": []})


def test_a_refused_default_fails_its_cell(bench) -> None:
    verdict = bench.verdicts([_row("correspond", None), _row("dmp", 3.0)], teacher="trailing",
                             default="correspond")[0]
    assert not verdict["passed"] and verdict["detail"] == "default refused or absent"


def _speed_rows(set_name: str, speeds: list[tuple[str, str | None, float]]) -> list[dict]:
    """The default's and dmp's rows of a folds / cross-speed set, one per (speed, twin, path)."""
    rows = []
    for speed, twin, path in speeds:
        for method, value in (("correspond", path), ("dmp", 20.0)):
            rows.append(dict(_row(method, value, set_name=set_name), speed=speed,
                             twin_speed=twin))
    return rows


@pytest.mark.parametrize(("set_name", "speeds"), [
    ("folds", [("all", None, 6.0), ("high", None, 5.0), ("low", None, 11.0)]),
    ("cross_speed", [("all", "all", 9.0), ("high", "low", 16.0), ("low", "normal", 4.0)])])
def test_folds_and_cross_speed_are_judged_by_their_all_speeds_row(bench, set_name: str,
                                                                 speeds: list) -> None:
    """The per-speed rows share ``(set, displacement, duration)`` with the all-speeds row: the
    cell's figure is the all-speeds row's, wherever it stands among them (the old key let the
    last speed's row stand for the cell)."""
    rows = _speed_rows(set_name, speeds)
    for order in (rows, rows[::-1]):
        verdict = bench.verdicts(order, teacher="trailing", default="correspond")
        assert len(verdict) == 1
        assert verdict[0]["default_path_mm"] == speeds[0][2] and verdict[0]["passed"]
    # the all-speeds row over its limit fails the cell even when every per-speed row is within
    over = _speed_rows(set_name, [("all", speeds[0][1], 15.5), ("high", speeds[1][1], 1.0)])
    verdict = bench.verdicts(over, teacher="trailing", default="correspond")
    assert not verdict[0]["passed"] and not verdict[0]["path_within_limit"]


def test_tables_judge_a_runs_rows_afresh_and_name_the_changed_cells(bench, tmp_path,
                                                                     capsys) -> None:
    """``--tables`` of a file whose stored verdict a fixed rule overturns prints the fresh tally
    and one stderr line for the cell."""
    folds = _speed_rows("folds", [("all", None, 12.0), ("low", None, 3.0)])
    stale = [{"cell": ["folds", 0.0, None], "passed": True, "default_path_mm": 3.0}]
    payload = {"default": "correspond",
               "teachers": [{"teacher": "trailing", "rows": [], "fold_rows": folds,
                             "verdicts": stale, "shuffled": []}],
               "summary": [{"teacher": "trailing", "cells_passed": 1, "cells": 1,
                            "largest_shuffle_loss": None}]}
    path = tmp_path / "run.json"
    path.write_text(json.dumps(payload))
    assert bench.main(["--tables", str(path)]) == 0
    captured = capsys.readouterr()
    assert "| trailing | 0/1 | - | folds 0 cm own: 12.0/1.0 (dmp 20.0) |" in captured.out
    assert captured.err.strip() == ("re-judged: trailing ['folds', 0.0, None]: pass -> FAIL "
                                    "(correspond 3.0 -> 12.0 mm)")


def test_an_unknown_teacher_is_refused_with_one_line(bench, capsys) -> None:
    assert bench.main(["--teachers", "nobody"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bench/correspondence.py: --teachers value 'nobody' is not one of ")
    assert "\n" not in err and "retarget" in err


def test_the_tables_average_a_sets_cells_and_name_the_best_other_method(bench) -> None:
    """``--tables``: per set the mean over its cells (folds: the all-speeds row only), the other
    method with the lowest mean (not the lowest cell), the worst cell in brackets."""
    rows = [_row("correspond", 4.0, set_name="durations", duration=6.0),
            _row("correspond", 8.0, set_name="durations", duration=24.0),
            _row("dmp", 1.0, set_name="durations", duration=6.0),
            _row("dmp", 20.0, set_name="durations", duration=24.0),
            _row("warp", 9.0, set_name="durations", duration=6.0),
            _row("warp", 9.0, set_name="durations", duration=24.0),
            _row("retarget", 30.0, set_name="durations", duration=6.0),
            _row("retarget", 40.0, set_name="durations", duration=24.0)]
    folds = [dict(_row("correspond", 2.0, set_name="folds"), speed="all"),
             dict(_row("correspond", 50.0, set_name="folds"), speed="low"),
             dict(_row("retarget", 3.0, set_name="folds"), speed="all")]
    record = {"teacher": "trailing", "rows": rows, "fold_rows": folds,
              "shuffled": [{"loss": 0.04}]}
    record["verdicts"] = bench.verdicts(rows + folds[:1], teacher="trailing",
                                        default="correspond")
    payload = {"default": "correspond", "teachers": [record],
               "summary": [{"teacher": "trailing", "cells_passed": 2, "cells": 3,
                            "largest_shuffle_loss": 0.04}]}
    text = bench.markdown_tables(bench.rejudge(payload)[0])
    assert "| trailing | - | - | 6.0 · warp 9.0 · 35.0 | - | 2.0 · retarget 3.0 · 3.0 | - | 2/3 |" \
        in text
    assert "| trailing | durations | 2 | 6.0 (8.0) | 9.0 (9.0) | - | - | 10.5 (20.0) |" in text
    assert "| trailing | folds | 1 | 2.0 | - |" in text
    # 8.0 at 24 s is within 1 mm of no other method's 9.0 / 20.0 / 40.0: lowest, so it passes;
    # 4.0 at 6 s loses to dmp's 1.0 by more than 1 mm
    assert "| trailing | 2/3 | +4 % | durations 0 cm 6 s: 4.0/1.0 (dmp 1.0) |" in text


def test_tables_of_a_file_that_is_not_a_runs_json_exit_2(bench, tmp_path, capsys) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{\"teachers\": []}")
    assert bench.main(["--tables", str(bad)]) == 2
    assert "--tables value" in capsys.readouterr().err
