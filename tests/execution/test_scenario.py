"""The tray-filling scenario: short queues with injected disturbances.

To keep the suite fast these trays hold two cups (six actions) and customers come every 75 s;
the 20-repetition run with the bowl too is the CLI's (`imfo scenario tray --reps 20`).
"""

from __future__ import annotations

import json

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.execution import (
    ActionDisturbance,
    DisturbanceConfig,
    ScenarioConfig,
    format_report,
    run_tray_scenario,
)
from imfo_runtime.figures_scenario import scenario_figure_bytes

QUIET = DisturbanceConfig.none()
CUPS = ("cup_1", "cup_2")


def _run(reproducer, table, *, reps, seed, config, emit=None):
    return run_tray_scenario(reps=reps, seed=seed, reproducer=reproducer, durations=table,
                             config=config, emit=emit)


def test_delay_is_absorbed_and_a_failed_grasp_is_repeated(generated_demos, duration_table):
    from _fixtures_execution import ScaledDemoReproducer

    base = ScenarioConfig(period=75.0, objects=CUPS, early_customer=False, disturbances=QUIET)
    late_cup = ActionDisturbance(delay_before=5.0)  # cup_2 handed 5 s late (tray 0, step 3)
    bump = ActionDisturbance(bump=(0.0, -0.09, 0.0))  # cup_2 knocked away in tray 1's grasp
    injected = ScenarioConfig(period=75.0, objects=CUPS, early_customer=False,
                              disturbances=QUIET, injected=((0, 0, 3, late_cup), (1, 0, 4, bump)))
    plain = _run(ScaledDemoReproducer(generated_demos), duration_table, reps=1, seed=3,
                 config=base)
    events = []
    disturbed = _run(ScaledDemoReproducer(generated_demos), duration_table, reps=2, seed=3,
                     config=injected, emit=events.append)

    first, first_plain = disturbed.trays[0], plain.trays[0]
    assert first.commanded == pytest.approx(first_plain.commanded)
    # after the late cup, every later action of the tray was asked faster than without it ...
    for step in range(3, 6):
        assert first.action_requested[step] < first_plain.action_requested[step]
    # ... and the tray was still filled on time
    assert abs(first.relative_difference) < 0.02
    assert any("object_handed_late 5.00" in d for d in first.disturbances)

    second = disturbed.trays[1]
    assert second.grasp_retries == 1 and disturbed.grasp_retries == 1
    assert "grasp of cup_2 failed" in second.failures[0]
    dropped = [e for e in events if e.kind == "tray_done" and not e.kept]
    assert len(dropped) == 1 and dropped[0].rep == 1
    # the dropped repetition's time is the failed attempt's, as its event reported it
    assert second.dropped_time == pytest.approx(dropped[0].actual_time) and second.dropped_time > 0
    assert disturbed.reps == 2 and disturbed.within_5pct == 2


def test_seeded_queue_with_an_early_customer_is_reproducible(scaled_reproducer, duration_table):
    config = ScenarioConfig(period=75.0, objects=CUPS, disturbances=DisturbanceConfig(
        early_customer_advance=(5.0, 8.0)))
    one = _run(scaled_reproducer, duration_table, reps=2, seed=11, config=config)
    two = _run(scaled_reproducer, duration_table, reps=2, seed=11, config=config)
    a, b = one.to_dict(), two.to_dict()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert scenario_figure_bytes(one) == scenario_figure_bytes(two)  # same seed, same PNG bytes
    early = one.trays[1]  # with two customers, the early one is the second
    assert 5.0 <= early.early_by <= 8.0  # drawn from early_customer_advance
    assert early.commanded == pytest.approx(early.initial_deadline - early.early_by)
    assert any(d.startswith("early customer") for d in early.disturbances)
    # the report carries the counts the CLI prints, recomputed from its trays
    assert {"commanded", "actual", "relative_difference", "speeds", "grasp_retries"} <= set(a["trays"][0])
    diffs = [abs(t["actual"] - t["commanded"]) / t["commanded"] for t in a["trays"]]
    assert [t["relative_difference"] for t in a["trays"]] == pytest.approx(
        [(t["actual"] - t["commanded"]) / t["commanded"] for t in a["trays"]])
    assert a["reps"] == 2
    assert a["time_within_5pct"] == sum(d <= 0.05 for d in diffs)
    assert a["within_5pct"] == sum(d <= 0.05 and t["on_slot"] and not t["knocked"]
                                   for d, t in zip(diffs, a["trays"], strict=True))
    assert a["within_10pct"] == sum(d <= 0.10 for d in diffs)
    lines = format_report(one).splitlines()
    assert f"within 10%: {a['within_10pct']} / 2   (paper: 17 / 20)" in lines
    assert any(line.startswith(f"within  5%: {a['within_5pct']} / 2   (goal: all; on time and ")
               for line in lines)
    assert a["within_5pct"] == sum(t["within_5pct"] for t in a["trays"])


def test_bad_reps_are_refused(scaled_reproducer, duration_table):
    with pytest.raises(InputError, match="reps 0 is not a whole number >= 1"):
        _run(scaled_reproducer, duration_table, reps=0, seed=0, config=ScenarioConfig())


def test_a_tray_that_never_grasps_gives_up_with_a_clear_error(scaled_reproducer, duration_table):
    bump = ActionDisturbance(bump=(0.0, -0.09, 0.0))
    config = ScenarioConfig(period=60.0, early_customer=False, disturbances=QUIET, max_retries=1,
                            injected=((0, 0, 1, bump), (0, 1, 1, bump)))
    with pytest.raises(InputError, match=r"tray 0: grasp failed 2 times \(grasp_missed: grasp of cup_2 failed"):
        _run(scaled_reproducer, duration_table, reps=1, seed=0, config=config)
