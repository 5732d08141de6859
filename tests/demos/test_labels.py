"""Speed labels from durations, configurable thresholds, relabelling and hand overrides."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from imfo_runtime.demos.labels import (
    clear_override,
    duration_labels,
    label_speed,
    make_thresholds,
    override_speed,
    relabel,
    thresholds_of,
)
from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.errors import InputError

_RANK = {"high": 0, "normal": 1, "low": 2}


@pytest.mark.parametrize(("duration", "speed"), [
    (0.5, "high"), (5.0, "high"), (6.999, "high"), (7.0, "normal"), (10.0, "normal"),
    (13.999, "normal"), (14.0, "low"), (16.0, "low"), (60.0, "low"),
])
def test_paper_thresholds(duration, speed):
    assert label_speed(duration) == speed


def test_custom_thresholds():
    assert label_speed(7.5, high_below=8.0, low_from=12.0) == "high"
    assert label_speed(12.0, high_below=8.0, low_from=12.0) == "low"
    assert label_speed(11.9, high_below=8.0, low_from=12.0) == "normal"


@pytest.mark.parametrize(("high", "low", "message"), [
    (7.0, 7.0, r"field 'high_below' value 7.0 is not < low_from 7.0"),
    (14.0, 7.0, r"field 'high_below' value 14.0 is not < low_from 7.0"),
    (math.nan, 14.0, r"field 'high_below' value nan is not a finite duration"),
    (7.0, math.inf, r"field 'low_from' value inf is not a finite duration"),
    (-1.0, 14.0, r"field 'high_below' value -1.0"),
])
def test_invalid_thresholds(high, low, message):
    with pytest.raises(InputError, match=message):
        make_thresholds(high_below=high, low_from=low)
    with pytest.raises(InputError, match=message):
        label_speed(10.0, high_below=high, low_from=low)


@pytest.mark.parametrize("duration", [0.0, -3.0, math.nan, math.inf, True, "10"])
def test_invalid_duration(duration):
    with pytest.raises(InputError, match=r"label_speed: field 'duration' value .* is not a finite"):
        label_speed(duration)


@given(st.floats(0.01, 100.0), st.floats(0.01, 100.0), st.floats(0.5, 30.0), st.floats(0.1, 30.0))
def test_labels_are_monotone_in_duration(a, b, high, gap):
    low = high + gap
    first, second = sorted((a, b))
    assert _RANK[label_speed(first, high_below=high, low_from=low)] <= \
        _RANK[label_speed(second, high_below=high, low_from=low)]


@given(st.floats(0.01, 100.0), st.floats(0.5, 30.0), st.floats(0.1, 30.0))
def test_label_matches_its_interval(duration, high, gap):
    low = high + gap
    speed = label_speed(duration, high_below=high, low_from=low)
    assert speed == ("high" if duration < high else "normal" if duration < low else "low")


def _set(action_factory) -> DemoSet:
    durations = (5.0, 8.0, 12.0, 15.0)
    speeds = ("high", "normal", "normal", "low")
    return DemoSet(tuple(action_factory(action_id=i, duration=d, speed=s)
                         for i, (d, s) in enumerate(zip(durations, speeds, strict=True))))


def test_relabel_with_new_thresholds(action_factory):
    demos = _set(action_factory)
    result = relabel(demos, high_below=9.0, low_from=11.0)
    assert [a.speed for a in result] == ["high", "high", "low", "low"]
    assert thresholds_of(result).to_dict() == {"high_below": 9.0, "low_from": 11.0}
    assert duration_labels(result) == {0: "high", 1: "high", 2: "low", 3: "low"}
    # the input is untouched (pure function)
    assert [a.speed for a in demos] == ["high", "normal", "normal", "low"]


def test_overrides_survive_relabel_and_can_be_cleared(action_factory):
    demos = override_speed(_set(action_factory), 1, "low")
    assert demos.by_id(1).speed == "low"
    assert dict(demos.meta["overrides"]) == {"1": "low"}
    moved = relabel(demos, high_below=6.0, low_from=9.0)
    assert moved.by_id(1).speed == "low"  # by hand, not by its 8 s duration
    assert moved.by_id(2).speed == "low"
    cleared = clear_override(moved, 1)
    assert cleared.by_id(1).speed == "normal"
    assert dict(cleared.meta["overrides"]) == {}


def test_relabel_rejects_bad_overrides(action_factory):
    demos = _set(action_factory)
    with pytest.raises(InputError, match=r"overrides: field 'action_id' value 9 is not in this set"):
        relabel(demos, overrides={9: "low"})
    with pytest.raises(InputError, match=r"action 1: field 'speed' value 'fast' is not one of"):
        relabel(demos, overrides={1: "fast"})
    with pytest.raises(InputError, match=r"field 'action_id' value 'x' is not an integer"):
        relabel(demos, overrides={"x": "low"})
    with pytest.raises(InputError, match=r"field 'high_below' value 20.0 is not < low_from 14.0"):
        relabel(demos, high_below=20.0)
