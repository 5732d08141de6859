"""The fastest-feasible search: the fastest grid duration, from any guess, at its boundaries."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.duration_search import fastest_feasible


def _threshold(t: float):
    calls: list[float] = []

    def feasible(duration: float) -> bool:
        calls.append(duration)
        return duration >= t

    return feasible, calls


@settings(max_examples=300, deadline=None)
@given(threshold=st.floats(0.5, 70.0), guess=st.floats(0.0, 100.0),
       resolution=st.sampled_from([0.01, 0.05, 0.1]))
def test_finds_the_first_feasible_grid_duration_from_any_guess(threshold: float, guess: float,
                                                               resolution: float) -> None:
    feasible, calls = _threshold(threshold)
    found = fastest_feasible(feasible, guess=guess, lower=1.0, upper=60.0, resolution=resolution)
    if threshold > 60.0 + 1e-9:
        assert found is None
        return
    asked = list(calls)
    expected = max(math.ceil(threshold / resolution - 1e-9), round(1.0 / resolution)) * resolution
    assert found == pytest.approx(expected, abs=1e-9)
    assert feasible(found)
    if found > 1.0 + 1e-9:  # the grid point below was tried and refused
        assert not feasible(found - resolution)
        assert any(abs(c - (found - resolution)) < 1e-9 for c in asked)
    assert all(1.0 - 1e-9 <= c <= 60.0 + 1e-9 for c in asked)
    assert len(asked) == len(set(asked))  # each duration asked once


def test_a_guess_above_the_fastest_walks_down() -> None:
    """The reported fault: a search that only walks upward from 4.0 s answers 4.0 s for a motion
    feasible from 3.4 s; the bracket from below finds 3.40."""
    feasible, _ = _threshold(3.395)
    assert fastest_feasible(feasible, guess=4.0, lower=1.0, upper=60.0) == pytest.approx(3.40)
    assert fastest_feasible(feasible, guess=4.0, lower=1.0, upper=60.0, resolution=0.1) \
        == pytest.approx(3.4)


def test_bounds() -> None:
    always, _ = _threshold(0.0)
    assert fastest_feasible(always, guess=10.0, lower=2.5, upper=60.0) == pytest.approx(2.5)
    never, _ = _threshold(math.inf)
    assert fastest_feasible(never, guess=1.0, lower=1.0, upper=60.0) is None
    at_upper, _ = _threshold(60.0)
    assert fastest_feasible(at_upper, guess=1.0, lower=1.0, upper=60.0) == pytest.approx(60.0)
    just_above, _ = _threshold(60.001)
    assert fastest_feasible(just_above, guess=1.0, lower=1.0, upper=60.0) is None


def test_cost_is_logarithmic() -> None:
    feasible, calls = _threshold(37.123)
    fastest_feasible(feasible, guess=1.0, lower=1.0, upper=60.0)
    assert len(calls) <= 30


@pytest.mark.parametrize("kwargs", [{"resolution": 0.0}, {"growth": 1.0},
                                    {"lower": 5.0, "upper": 4.0}])
def test_bad_settings_are_refused(kwargs: dict[str, float]) -> None:
    options = {"guess": 1.0, "lower": 1.0, "upper": 60.0} | kwargs
    with pytest.raises(ValueError, match="fastest_feasible: resolution"):
        fastest_feasible(lambda d: True, **options)
