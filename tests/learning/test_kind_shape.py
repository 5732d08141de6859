"""The kinds' speed shape beyond the demonstrated durations and each action's own part (issue 23).

How far the ln-D trend is trusted (validated on the training shapes, faded beyond) and the share of
an action's own deviation from its kind that it keeps at another speed."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.reproduction.speed_warp import (
    deviation_scale,
    kind_shape_at_duration,
    trusted_distance,
    validate_trend,
)

FAST, NORMAL, SLOW = 5.0, 10.0, 16.0
GROWING = {FAST: 0.01, NORMAL: float(np.sqrt(1e-4 + 3e-4 * np.log(2.0) / np.log(3.2))),
           SLOW: 0.02}
"""Deviation sizes whose variance is linear in ln D, 1e-4 at 5 s to 4e-4 at 16 s."""


def _kind(amplitude: dict[float, float], *, per_class: int = 80, seed: int = 0
          ) -> tuple[np.ndarray, np.ndarray]:
    """A kind's chord shapes: a shape quadratic in ln D plus each member's own deviation, whose
    size is ``amplitude[class centre]``; phase 0 is pinned (no deviation, as a chord shape's)."""
    rng = np.random.default_rng(seed)
    centres = np.repeat(list(amplitude), per_class)
    durations = centres * np.exp(0.03 * rng.standard_normal(centres.size))
    x = np.log(durations)[:, None, None]
    phases = np.linspace(0.0, 1.0, 5)[None, :, None]
    base = np.sin(np.pi * phases) * (0.1 + 0.05 * x + 0.02 * x ** 2) * np.array([1.0, 0.5, -0.3])
    own = rng.standard_normal((centres.size, 5, 3)) * np.array(
        [amplitude[c] for c in centres])[:, None, None]
    own[:, 0] = 0.0
    return base + own, durations


def test_a_deviation_that_grows_with_the_duration_is_kept_grown():
    """The members' own deviations double in size from 5 s to 16 s (their variance linear in
    ln D): a 5 s action's deviation is kept about doubled at 16 s, a 16 s action's about halved
    at 5 s, and whole at its own."""
    shapes, durations = _kind(GROWING)
    assert 1.7 < deviation_scale(shapes, durations, SLOW, FAST) < 2.3
    assert 1 / 2.3 < deviation_scale(shapes, durations, FAST, SLOW) < 1 / 1.7
    assert deviation_scale(shapes, durations, NORMAL, NORMAL) == pytest.approx(1.0)


def test_an_even_spread_keeps_the_deviation_as_it_is():
    shapes, durations = _kind({FAST: 0.015, NORMAL: 0.015, SLOW: 0.015}, seed=1)
    assert abs(deviation_scale(shapes, durations, SLOW, FAST) - 1.0) < 0.15


def test_beyond_the_demonstrated_durations_the_spread_is_not_extrapolated():
    shapes, durations = _kind(GROWING)
    longest, shortest = float(durations.max()), float(durations.min())
    assert deviation_scale(shapes, durations, 40.0, NORMAL) == pytest.approx(
        deviation_scale(shapes, durations, longest, NORMAL))
    assert deviation_scale(shapes, durations, 2.0, NORMAL) == pytest.approx(
        deviation_scale(shapes, durations, shortest, NORMAL))


def test_a_kind_with_no_spread_at_one_end_gets_a_bounded_scale():
    """No member deviates at 5 s: the spread's line reaches about zero there, and the floor (a
    tenth of the mean spread) keeps the factor finite: at most sqrt(10 x 2) for a spread that
    ends at about twice its mean."""
    shapes, durations = _kind({FAST: 0.0, NORMAL: 0.014, SLOW: 0.02})
    scale = deviation_scale(shapes, durations, SLOW, FAST)
    assert 2.0 < scale < np.sqrt(10.0 * 2.2)


@pytest.mark.parametrize("centres", [(FAST,), (FAST, SLOW)])
def test_fewer_than_three_durations_give_no_spread_trend(centres):
    shapes, durations = _kind(dict.fromkeys(centres, 0.01), per_class=3)
    durations = np.repeat(centres, 3).astype(np.float64)
    assert deviation_scale(shapes, durations, SLOW, FAST) == 1.0
    # the kind's own shape is then of lower degree; the scale does not depend on it
    assert kind_shape_at_duration(shapes, durations, SLOW).shape == (5, 3)


def test_the_trend_is_carried_in_full_up_to_its_reach_and_frozen_past_twice_it():
    reach = 0.3
    assert trusted_distance(0.1, reach) == pytest.approx(0.1)
    assert trusted_distance(reach, reach) == pytest.approx(reach)
    assert trusted_distance(1.5 * reach, reach) == pytest.approx(
        reach + 0.25 * reach + reach / (2 * np.pi))
    assert trusted_distance(2 * reach, reach) == pytest.approx(1.5 * reach)
    assert trusted_distance(5 * reach, reach) == pytest.approx(1.5 * reach)
    steps = [trusted_distance(d, reach) for d in np.linspace(0, 3 * reach, 61)]
    assert np.all(np.diff(steps) >= -1e-12) and np.all(np.diff(steps) <= 3 * reach / 60 + 1e-12)
    assert trusted_distance(-0.2, reach) == pytest.approx(0.2)  # faster side: a distance
    assert trusted_distance(2.0, float("inf")) == 2.0


def _trend_kind(after_edge: float, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Twelve shapes linear in ln D up to 11 s; past it (the slowest four) their ln-D slope is
    ``after_edge`` times the line's (1: the line holds, 0: the shape holds, -1: it turns back)."""
    durations = np.array([5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 10.5, 11.0, 13.0, 15.0, 17.0, 18.0])
    x = np.log(durations)
    edge = np.log(11.0)
    along = np.where(x <= edge, x - edge, after_edge * (x - edge))
    direction = np.random.default_rng(seed).standard_normal((4, 3))
    return along[:, None, None] * direction[None], durations


@pytest.mark.parametrize(("after_edge", "gain"), [(1.0, 1.0), (0.0, 0.0), (-1.0, 0.0), (0.5, 0.5)])
def test_the_validated_gain_is_how_far_the_trend_held_on_the_held_out_end(after_edge, gain):
    """The slowest third held out, the line through the rest continued to them: a trend that
    holds gets 1, one that stops 0, one that turns back 0 (clipped), half of it 0.5."""
    shapes, durations = _trend_kind(after_edge, seed=2)
    trust = validate_trend(shapes, durations, [np.arange(durations.size)], side=1)
    assert trust.gain == pytest.approx(gain, abs=1e-9)
    assert trust.held_out == 4
    assert trust.reach == pytest.approx(np.mean(np.log(np.array([13.0, 15.0, 17.0, 18.0]) / 11.0)))
    if after_edge == 1.0:
        np.testing.assert_allclose(trust.error, 0.0, atol=1e-20)
    else:
        assert trust.error.max() > 0.0


def test_the_gain_is_pooled_over_the_kinds():
    """One kind whose trend holds, one whose shape stops, equally strong: half the trend."""
    held, stopped = _trend_kind(1.0, seed=3), _trend_kind(0.0, seed=3)
    shapes = np.concatenate([held[0], stopped[0]])
    durations = np.concatenate([held[1], stopped[1]])
    groups = [np.arange(12), np.arange(12, 24)]  # the same durations and directions
    assert validate_trend(shapes, durations, groups, side=1).gain == pytest.approx(0.5)
    assert validate_trend(shapes, durations, groups[:1], side=1).gain == pytest.approx(1.0)


def test_the_faster_side_holds_out_the_fastest_third():
    shapes, durations = _trend_kind(1.0, seed=4)
    trust = validate_trend(shapes, durations, [np.arange(durations.size)], side=-1)
    # linear below 11 s: the fastest third is predicted by the line through the rest
    assert trust.gain == pytest.approx(1.0) and trust.held_out == 4


def test_no_trend_is_trusted_that_nothing_validated():
    shapes, durations = _trend_kind(1.0, seed=5)
    shapes, durations = shapes[:6], np.repeat([5.0, 16.0], 3)
    trust = validate_trend(shapes, durations, [np.arange(6)], side=1)
    assert (trust.gain, trust.reach, trust.held_out) == (0.0, 0.0, 0)


def test_past_twice_the_reach_the_kind_shape_is_frozen():
    shapes, durations = _kind(GROWING)
    longest = float(durations.max())
    reach = 0.2
    frozen = kind_shape_at_duration(shapes, durations, longest * np.exp(2 * reach) * 1.01,
                                    gain=0.5, reach=reach)
    np.testing.assert_allclose(kind_shape_at_duration(shapes, durations, 60.0, gain=0.5,
                                                      reach=reach), frozen)
    within = kind_shape_at_duration(shapes, durations, longest * np.exp(0.1), gain=0.5, reach=reach)
    unfaded = kind_shape_at_duration(shapes, durations, longest * np.exp(0.1), gain=0.5)
    np.testing.assert_allclose(within, unfaded)
    assert not np.allclose(frozen, kind_shape_at_duration(shapes, durations, longest, gain=0.5))


def _objects_kind(seed: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two objects with their own constant shapes and one shared line in ln D, the second object
    demonstrated mostly at the slow end (as the shipped set's bowl places)."""
    rng = np.random.default_rng(seed)
    durations = np.array([5.0, 5.5, 10.0, 11.0, 15.0, 16.0, 17.0, 5.2, 10.5, 15.5, 16.5, 17.5])
    labels = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    direction = rng.standard_normal((4, 3))
    own = np.where(labels == 1, 0.3, 0.0)[:, None, None] * np.ones((1, 4, 3))
    shapes = (0.05 * np.log(durations))[:, None, None] * direction[None] + own
    return shapes, durations, labels, direction


def test_an_intercept_per_object_keeps_an_objects_own_shape_out_of_the_trend():
    """Pooled, the slow-heavy object's own shape reads as a trend; with its own intercept the
    change from 5 s to 16 s is the shared line's alone (and the gain validated on it 1)."""
    shapes, durations, labels, direction = _objects_kind()
    expected = 0.05 * np.log(16.0 / 5.0) * direction
    change = (kind_shape_at_duration(shapes, durations, 16.0, labels=labels)
              - kind_shape_at_duration(shapes, durations, 5.0, labels=labels))
    np.testing.assert_allclose(change, expected, atol=1e-9)
    pooled = (kind_shape_at_duration(shapes, durations, 16.0)
              - kind_shape_at_duration(shapes, durations, 5.0))
    assert np.max(np.abs(pooled - expected)) > 0.03  # the 0.3 offset, seen as a trend
    assert validate_trend(shapes, durations, [np.arange(12)], side=1,
                          labels=labels).gain == pytest.approx(1.0)
    # one label is no intercept to tell apart: the pooled fit
    np.testing.assert_allclose(kind_shape_at_duration(shapes, durations, 16.0,
                                                      labels=np.zeros(12)),
                               kind_shape_at_duration(shapes, durations, 16.0))
    with pytest.raises(InputError, match=r"labels: shape \(3,\) is not \(12,\)"):
        kind_shape_at_duration(shapes, durations, 16.0, labels=np.zeros(3))


def test_the_end_line_continues_the_slope_of_the_demonstrations_nearest_that_end():
    """A trend that bends at 11 s: beyond the slowest demonstration the end line carries the
    slope of the slow two thirds (``validate_trend``'s estimator), the quadratic its own."""
    shapes, durations = _trend_kind(0.5, seed=7)
    longest = float(durations.max())
    beyond = longest * np.exp(0.2)
    at_end = kind_shape_at_duration(shapes, durations, longest, gain=1.0)
    lined = kind_shape_at_duration(shapes, durations, beyond, gain=1.0, end_line=True)
    x = np.log(durations)
    near = np.argsort(x)[4:]  # all but the fastest third
    slope = np.polyfit(x[near] - x[near].mean(), shapes[near].reshape(near.size, -1), 1)[0]
    np.testing.assert_allclose(lined - at_end, 0.2 * slope.reshape(shapes.shape[1:]), atol=1e-12)
    quadratic = kind_shape_at_duration(shapes, durations, beyond, gain=1.0)
    assert np.max(np.abs(quadratic - lined)) > 1e-3
    # inside the durations the option changes nothing
    np.testing.assert_allclose(kind_shape_at_duration(shapes, durations, 12.0, end_line=True),
                               kind_shape_at_duration(shapes, durations, 12.0))
