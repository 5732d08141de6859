"""Tray accounting: each tray's 5 % / 10 % criterion at its boundaries, and the report's counts,
JSON and printed summary recomputed from its trays (records built by hand, no simulation)."""

from __future__ import annotations

import json

import pytest

from imfo_runtime.execution import format_report
from imfo_runtime.execution.scenario import ScenarioReport, TrayRecord

ON_SLOT = {"cup_1": {"pose": [0.0] * 7, "slot_distance": 0.004, "tilt": 0.01, "rise": 0.0,
                    "on_slot": True}}


def _tray(rep: int, relative: float, *, retries: int = 0, feasible: bool = True,
          objects=None, knocked=()) -> TrayRecord:
    commanded = 100.0
    return TrayRecord(
        rep=rep, requested=100.0, carried_latency=0.0, initial_deadline=commanded,
        commanded=commanded, actual=commanded * (1.0 + relative), relative_difference=relative,
        grasp_retries=retries, speeds=["normal"] * 9, action_requested=[11.0] * 9,
        action_commanded=[11.0] * 9, action_actual=[11.0] * 9, feasible=feasible,
        disturbances=[], early_by=0.0, placement_errors={}, dropped_time=0.0, failures=[],
        knocked=list(knocked), objects=dict(ON_SLOT if objects is None else objects),
        failure="")


# (relative difference, within 5 %, within 10 %); negative: filled early (actual < commanded)
BOUNDARIES = [
    (0.0, True, True),
    (0.049, True, True),
    (0.05, True, True),
    (0.051, False, True),
    (0.07, False, True),
    (0.099, False, True),
    (0.10, False, True),
    (0.101, False, False),
    (0.12, False, False),
    (-0.049, True, True),
    (-0.05, True, True),
    (-0.051, False, True),
    (-0.07, False, True),
    (-0.099, False, True),
    (-0.10, False, True),
    (-0.101, False, False),
    (-0.12, False, False),
]


@pytest.mark.parametrize(("relative", "five", "ten"), BOUNDARIES)
def test_each_tray_is_classified_at_the_boundaries(relative, five, ten):
    tray = _tray(0, relative)
    assert tray.within_5pct is five
    assert tray.within_10pct is ten
    data = tray.to_dict()
    assert data["within_5pct"] is five and data["within_10pct"] is ten
    assert data["relative_difference"] == relative


# Twenty trays: the boundaries above, a late and an early outlier, one small difference.
TWENTY = [r for r, _, _ in BOUNDARIES] + [0.2, -0.3, 0.03]
WITHIN_5 = 6  # 0.0, 0.049, 0.05, -0.049, -0.05, 0.03
WITHIN_10 = 14  # those and 0.051, 0.07, 0.099, 0.10, -0.051, -0.07, -0.099, -0.10


def _report() -> ScenarioReport:
    trays = tuple(_tray(i, r, retries=1 if i in (3, 7) else 0, feasible=i != 8)
                  for i, r in enumerate(TWENTY))
    return ScenarioReport(seed=4, policy="fill", trays=trays, runtime_s=2.0, sim_time_s=2000.0)


def test_the_report_counts_its_trays():
    report = _report()
    assert len(TWENTY) == 20
    assert report.reps == 20
    assert report.within_5pct == WITHIN_5
    assert report.within_10pct == WITHIN_10
    assert report.grasp_retries == 2
    # the counts are those of the trays' own criteria
    assert report.within_5pct == sum(abs(r) <= 0.05 for r in TWENTY)
    assert report.within_10pct == sum(abs(r) <= 0.10 for r in TWENTY)


def test_the_json_carries_the_counts_and_each_trays_criteria():
    data = json.loads(json.dumps(_report().to_dict()))
    assert (data["reps"], data["within_5pct"], data["within_10pct"], data["grasp_retries"]) == (
        20, WITHIN_5, WITHIN_10, 2)
    assert [t["within_5pct"] for t in data["trays"]] == [abs(r) <= 0.05 for r in TWENTY]
    assert [t["within_10pct"] for t in data["trays"]] == [abs(r) <= 0.10 for r in TWENTY]
    assert data["within_5pct"] == sum(t["within_5pct"] for t in data["trays"])
    assert data["within_10pct"] == sum(t["within_10pct"] for t in data["trays"])
    summary = data["summary"]
    # |differences| sum to 0.87 (late) + 0.94 (early) = 1.81 over 20 trays
    assert summary["mean_abs_relative_difference"] == pytest.approx(1.81 / 20, rel=1e-12)
    assert summary["max_abs_relative_difference"] == pytest.approx(0.3, rel=1e-12)
    assert summary["mean_commanded_s"] == pytest.approx(100.0)
    assert summary["mean_actual_s"] == pytest.approx(100.0 * (1 + sum(TWENTY) / 20))
    assert summary["infeasible_trays"] == 1
    assert summary["paper_within_10pct"] == 17 and summary["sim_time_s"] == 2000.0


def test_the_printed_table_shows_the_counts():
    lines = format_report(_report()).splitlines()
    assert lines[0] == "Tray-filling scenario: seed 4, policy 'fill', 20 successful repetitions"
    rows = lines[2:22]
    assert [row.split()[4] for row in rows] == [f"{100 * r:+.2f}" for r in TWENTY]
    assert rows[2].split()[4] == "+5.00" and rows[14].split()[4] == "-10.00"
    assert f"within 10%: {WITHIN_10} / 20   (paper: 17 / 20)" in lines
    assert (f"within  5%: {WITHIN_5} / 20   (goal: all; on time and every object on its slot, "
            f"upright, none knocked; on time alone: {WITHIN_5})") in lines
    assert "knocked objects 0, trays with an object off its slot 0, worst slot distance 4.0 mm" \
        in lines
    assert "mean |diff| 9.05 %, max |diff| 30.00 %, grasp retries 2" in lines
    assert lines[-1] == "simulated 2000 s in 2.0 s wall (1000.0x real time)"


@pytest.mark.parametrize(("objects", "knocked", "five"), [
    (ON_SLOT, (), True),
    ({"cup_1": dict(ON_SLOT["cup_1"], slot_distance=0.031, on_slot=False)}, (), False),
    ({"cup_1": dict(ON_SLOT["cup_1"], tilt=1.5, on_slot=False)}, (), False),
    (ON_SLOT, ("bowl",), False),
])
def test_a_tray_on_time_counts_within_5pct_only_with_every_object_on_its_slot(objects, knocked,
                                                                               five):
    tray = _tray(0, 0.01, objects=objects, knocked=knocked)
    assert tray.time_within_5pct and tray.within_10pct
    assert tray.within_5pct is five
    report = ScenarioReport(seed=0, policy="fill", trays=(tray,), runtime_s=1.0, sim_time_s=1.0)
    data = report.to_dict()
    assert data["within_5pct"] == int(five) and data["time_within_5pct"] == 1
    assert data["knocked"] == len(knocked)
    assert data["off_slot_trays"] == int(not all(o["on_slot"] for o in objects.values()))


def test_an_empty_report_counts_nothing():
    report = ScenarioReport(seed=0, policy="fill", trays=(), runtime_s=1.0, sim_time_s=0.0)
    data = report.to_dict()
    assert (data["reps"], data["within_5pct"], data["within_10pct"]) == (0, 0, 0)
    assert data["summary"]["max_abs_relative_difference"] == 0.0


def _displaced_report() -> ScenarioReport:
    from imfo_runtime.execution.placement import Placements

    first = _tray(0, 0.0125)
    second = _tray(1, -0.0625, retries=1)
    second.speeds[:] = ["low", "normal", "high"] * 3
    second.disturbances[:] = ["customer early 2.0 s", "cup_2 nudged"]
    second.failures[:] = ["grasp of cup_2 missed"]
    placements = Placements(displace=0.1, offsets={"cup_1": (0.1, 0.0), "bowl": (-0.06, 0.08)},
                            draws={"cup_1": 1, "bowl": 3}, human_actions={})
    return ScenarioReport(seed=7, policy="fuzzy", trays=(first, second), runtime_s=4.0,
                          sim_time_s=250.0, placements=placements)


def test_the_json_report_is_exactly_its_fields():
    data = _displaced_report().to_dict()
    trays = data.pop("trays")
    assert data == {
        "reps": 2, "within_10pct": 2, "within_5pct": 1, "grasp_retries": 1, "seed": 7,
        "policy": "fuzzy", "knocked": 0, "off_slot_trays": 0, "time_within_5pct": 1,
        "summary": {"mean_abs_relative_difference": pytest.approx(0.0375),
                    "max_abs_relative_difference": pytest.approx(0.0625),
                    "max_slot_distance_m": 0.004,
                    "mean_commanded_s": 100.0, "mean_actual_s": pytest.approx(97.5),
                    "infeasible_trays": 0, "sim_time_s": 250.0, "paper_within_10pct": 17},
        "displacement": {"displace": 0.1, "object_offsets": {"cup_1": [0.1, 0.0],
                                                             "bowl": [-0.06, 0.08]},
                         "draws": {"cup_1": 1, "bowl": 3}}}
    assert [t["rep"] for t in trays] == [0, 1] and trays[1]["failures"] == ["grasp of cup_2 missed"]


def test_an_empty_report_has_zero_means():
    summary = ScenarioReport(seed=0, policy="fuzzy", trays=(), runtime_s=0.0,
                             sim_time_s=0.0).to_dict()["summary"]
    assert (summary["mean_commanded_s"], summary["mean_actual_s"]) == (0.0, 0.0)
    assert summary["mean_abs_relative_difference"] == summary["max_abs_relative_difference"] == 0.0


def test_the_printed_report_is_exactly_this_table():
    assert format_report(_displaced_report()).splitlines() == [
        "Tray-filling scenario: seed 7, policy 'fuzzy', 2 successful repetitions",
        "rep requested commanded   actual  diff % retries slot mm  ok  speeds (reach/grasp/place "
        "per object)  disturbances",
        "  0     100.0     100.0    101.2   +1.25       0     4.0 yes  N N N N N N N N N         "
        "            -",
        "  1     100.0     100.0     93.8   -6.25       1     4.0  NO  L N H L N H L N H         "
        "            customer early 2.0 s; cup_2 nudged",
        "",
        "within 10%: 2 / 2   (paper: 17 / 20)",
        "within  5%: 1 / 2   (goal: all; on time and every object on its slot, upright, none "
        "knocked; on time alone: 1)",
        "knocked objects 0, trays with an object off its slot 0, worst slot distance 4.0 mm",
        "mean |diff| 3.75 %, max |diff| 6.25 %, grasp retries 1",
        "objects displaced 0.100 m (dx, dy m): cup_1 (+0.100, +0.000), bowl (-0.060, +0.080)",
        "dropped repetition of tray 1: grasp of cup_2 missed",
        "simulated 250 s in 4.0 s wall (62.5x real time)",
    ]


def test_a_report_run_in_no_wall_time_still_prints():
    report = ScenarioReport(seed=0, policy="fuzzy", trays=(), runtime_s=0.0, sim_time_s=0.5)
    assert format_report(report).splitlines()[-1] == \
        "simulated 0 s in 0.0 s wall (500000000.0x real time)"


def test_a_failed_tray_says_so_in_words_on_the_figure():
    import matplotlib.pyplot as plt

    from imfo_runtime.figures_scenario import scenario_figure, tray_failure_words

    off = {"cup_2": dict(ON_SLOT["cup_1"], slot_distance=0.081, on_slot=False)}
    trays = (_tray(0, 0.01), _tray(1, 0.01, knocked=("bowl",)), _tray(2, 0.01, objects=off),
             _tray(3, 0.07))
    report = ScenarioReport(seed=3, policy="fill", trays=trays, runtime_s=1.0, sim_time_s=1.0)
    words = [tray_failure_words(t.to_dict()) for t in trays]
    assert words == ["", "FAILED: bowl knocked", "FAILED: cup_2 8 cm off its slot",
                     "FAILED: late +7.0 %"]
    fig = scenario_figure(report)
    try:
        on_axes = [t.get_text() for t in fig.axes[0].texts]
        assert [w for w in words if w] == [t for t in on_axes if t.startswith("FAILED")]
        assert any(t.get_text().startswith("3 of 4 trays failed: tray 1: bowl knocked")
                   for t in fig.texts)
    finally:
        plt.close(fig)
    clean = scenario_figure(ScenarioReport(seed=3, policy="fill", trays=trays[:1],
                                           runtime_s=1.0, sim_time_s=1.0))
    try:
        assert not [t for t in clean.axes[0].texts if t.get_text().startswith("FAILED")]
        assert not clean.texts
    finally:
        plt.close(clean)
