"""The share of an action's own deviation from its kind that it keeps at another speed (issue 23)."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.learning.reproduction.speed_warp import deviation_scale, kind_shape_at_duration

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
    slower = deviation_scale(shapes, durations, SLOW, FAST)[1:, 0]
    faster = deviation_scale(shapes, durations, FAST, SLOW)[1:, 0]
    assert np.all((slower > 1.6) & (slower < 2.4)), slower
    assert np.all((faster > 1 / 2.4) & (faster < 1 / 1.6)), faster
    np.testing.assert_allclose(deviation_scale(shapes, durations, NORMAL, NORMAL), 1.0)


def test_an_even_spread_keeps_the_deviation_as_it_is():
    shapes, durations = _kind({FAST: 0.015, NORMAL: 0.015, SLOW: 0.015}, seed=1)
    scale = deviation_scale(shapes, durations, SLOW, FAST)[1:, 0]
    assert np.all(np.abs(scale - 1.0) < 0.3), scale


def test_beyond_the_demonstrated_durations_the_spread_is_not_extrapolated():
    shapes, durations = _kind(GROWING)
    longest, shortest = float(durations.max()), float(durations.min())
    np.testing.assert_allclose(deviation_scale(shapes, durations, 40.0, NORMAL),
                               deviation_scale(shapes, durations, longest, NORMAL))
    np.testing.assert_allclose(deviation_scale(shapes, durations, 2.0, NORMAL),
                               deviation_scale(shapes, durations, shortest, NORMAL))


def test_a_pinned_phase_gets_a_finite_scale():
    """Phase 0 deviates in no member (a chord shape starts at 0): its ratio stays finite."""
    shapes, durations = _kind(GROWING)
    scale = deviation_scale(shapes, durations, SLOW, FAST)
    assert scale.shape == (5, 1) and np.all(np.isfinite(scale))


@pytest.mark.parametrize("centres", [(FAST,), (FAST, SLOW)])
def test_fewer_than_three_durations_give_no_spread_trend(centres):
    shapes, durations = _kind(dict.fromkeys(centres, 0.01), per_class=3)
    durations = np.repeat(centres, 3).astype(np.float64)
    np.testing.assert_array_equal(deviation_scale(shapes, durations, SLOW, FAST),
                                  np.ones((5, 1)))
    # the kind's own shape is then of lower degree; the scale does not depend on it
    assert kind_shape_at_duration(shapes, durations, SLOW).shape == (5, 3)
