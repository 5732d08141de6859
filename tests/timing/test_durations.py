"""Fuzzy durations from demonstrated durations, and the (kind, speed) table with overrides."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from imfo_runtime.timing import DurationTable, TimingError, Trapezoid, fuzzy_duration


@dataclass(frozen=True)
class _Demo:
    """Stands in for a demonstrated action: only kind, speed and duration are read."""

    kind: str
    speed: str
    duration: float


def test_fuzzy_duration_spans_min_max_with_quartile_core():
    assert fuzzy_duration([1, 2, 3, 4, 5, 6, 7, 8, 9]) == Trapezoid(1, 3, 7, 9)
    assert fuzzy_duration(np.array([9.0, 1.0, 5.0])) == Trapezoid(1, 3, 7, 9)


def test_fuzzy_duration_quantile_options():
    samples = np.arange(1.0, 102.0)  # 1 .. 101
    trap = fuzzy_duration(samples, core_quantiles=(0.4, 0.6), support_quantiles=(0.1, 0.9))
    assert trap.as_tuple() == pytest.approx((11, 41, 61, 91))


def test_one_sample_is_crisp():
    assert fuzzy_duration([4.2]) == Trapezoid(4.2, 4.2, 4.2, 4.2)


@pytest.mark.parametrize("samples, match", [
    ([], r"samples: empty"),
    ([1.0, -2.0], r"samples\[1\] = -2: need a finite duration > 0"),
    ([1.0, float("nan")], r"samples\[1\] = nan"),
    ([0.0], r"samples\[0\] = 0"),
    (["a"], r"need numbers"),
])
def test_bad_samples_are_refused(samples, match):
    with pytest.raises(TimingError, match=match):
        fuzzy_duration(samples)


def test_bad_quantiles_are_refused():
    with pytest.raises(TimingError, match=r"core_quantiles \(0.8, 0.2\): need 0 <= lo <= hi <= 1"):
        fuzzy_duration([1, 2], core_quantiles=(0.8, 0.2))
    with pytest.raises(TimingError, match="must enclose"):
        fuzzy_duration([1, 2], core_quantiles=(0.1, 0.9), support_quantiles=(0.2, 1.0))


def _demos() -> list[_Demo]:
    rng = np.random.default_rng(0)
    demos = []
    for kind, base in (("reach", 6.0), ("grasp", 3.0), ("place", 6.0)):
        for speed, factor in (("high", 0.6), ("low", 2.0), ("normal", 1.0)):
            for duration in base * factor * (1 + 0.1 * rng.standard_normal(10)):
                demos.append(_Demo(kind, speed, float(duration)))
    return demos


def test_table_from_actions_is_learned_per_kind_and_speed():
    demos = _demos()
    table = DurationTable.from_actions(demos)
    assert len(table) == 9 and table.kinds == ("grasp", "place", "reach")
    reach_low = [d.duration for d in demos if (d.kind, d.speed) == ("reach", "low")]
    assert table.get("reach", "low") == fuzzy_duration(reach_low)
    assert table[("reach", "low")] == table.get("reach", "low")
    # Classes come slowest first, and the learned durations order the same way.
    speeds = table.speeds("reach")
    assert list(speeds) == ["low", "normal", "high"]
    assert speeds["low"].gmir() > speeds["normal"].gmir() > speeds["high"].gmir()


def test_table_accepts_a_demo_set_with_actions():
    class DemoSet:
        actions = tuple(_demos())

    assert DurationTable.from_actions(DemoSet()) == DurationTable.from_actions(_demos())


def test_task_gives_the_planner_remaining_form():
    table = DurationTable.from_actions(_demos())
    remaining = table.task(["reach", "grasp", "place"])
    assert len(remaining) == 3
    assert remaining[1] == table.speeds("grasp")
    with pytest.raises(TimingError, match=r"task action 1 kind 'pour': unknown; known kinds: "
                                          r"grasp, place, reach"):
        table.task(["reach", "pour"])


def test_overrides_replace_and_add_entries_without_changing_the_original():
    table = DurationTable.from_records([("reach", "normal", 5.0), ("reach", "normal", 7.0)])
    assert table.get("reach", "normal") == Trapezoid(5, 5.5, 6.5, 7)
    changed = table.with_overrides({("reach", "normal"): (4, 5, 6, 7),
                                    ("reach", "high"): Trapezoid(2, 3, 3, 4)})
    assert changed.get("reach", "normal") == Trapezoid(4, 5, 6, 7)
    assert changed.get("reach", "high") == Trapezoid(2, 3, 3, 4)
    assert table.get("reach", "normal") == Trapezoid(5, 5.5, 6.5, 7)
    also = DurationTable.from_records([("reach", "normal", 5.0)],
                                      overrides={("reach", "normal"): (1, 2, 3, 4)})
    assert also.get("reach", "normal") == Trapezoid(1, 2, 3, 4)


def test_bad_overrides_and_keys():
    table = DurationTable.from_records([("reach", "normal", 5.0)])
    with pytest.raises(TimingError, match=r"override \('reach', 'low'\): 3 numbers: need four"):
        table.with_overrides({("reach", "low"): (1, 2, 3)})
    with pytest.raises(TimingError, match=r"trapezoid \(4, 3, 2, 1\)"):
        table.with_overrides({("reach", "low"): (4, 3, 2, 1)})
    with pytest.raises(TimingError, match="key 'reach': need \\(kind, speed\\)"):
        table.with_overrides({"reach": (1, 2, 3, 4)})
    with pytest.raises(TimingError, match="record 0"):
        DurationTable.from_records([("reach", 5.0)])
    with pytest.raises(TimingError, match=r"duration table \('reach', 'low'\): fuzzy_duration: "
                                          r"samples\[0\] = -1"):
        DurationTable.from_records([("reach", "low", -1.0)])


def test_missing_entry_names_what_exists():
    table = DurationTable.from_records([("reach", "normal", 5.0), ("reach", "high", 3.0)])
    with pytest.raises(TimingError, match=r"no entry for \('reach', 'low'\); speeds for 'reach': "
                                          r"normal, high"):
        table.get("reach", "low")
    assert ("reach", "high") in table and ("reach", "low") not in table


def test_plain_data_round_trip():
    table = DurationTable.from_actions(_demos())
    data = table.to_dict()
    assert set(data) == {"reach", "grasp", "place"}
    assert data["grasp"]["high"] == list(table.get("grasp", "high").as_tuple())
    assert DurationTable.from_dict(data) == table
