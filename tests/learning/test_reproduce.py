"""Speed-adapted reproduction: time modulation, timing rectification, limits, refusals."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError, TooFastError
from imfo_runtime.learning import trajectory_projection
from imfo_runtime.learning.reproduction import (
    peak_speed_ratio,
    rectify_timing,
    reproduce,
    shape_duration,
    smooth_along,
    time_modulate,
)
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_SPEED_LIMIT, ARM_UPPER


def test_time_modulation_rescales_only_the_timestamp(learning_demos):
    has = learning_demos.actions[0].has
    modulated = time_modulate(has, 12.5)
    np.testing.assert_array_equal(modulated[:, :10], has[:, :10])
    assert modulated[0, 10] == 0.0 and modulated[-1, 10] == pytest.approx(12.5)
    np.testing.assert_allclose(np.diff(modulated[:, 10]) / np.diff(has[:, 10]),
                               12.5 / learning_demos.actions[0].duration)


@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.floats(-5.0, 20.0), min_size=3, max_size=60),
       duration=st.floats(1.0, 60.0))
def test_rectified_timing_is_strictly_increasing_and_spans_the_duration(values, duration):
    times, _, _ = rectify_timing(np.asarray(values), duration)
    assert np.all(np.diff(times) > 0)
    assert times[0] == 0.0 and times[-1] == pytest.approx(duration, rel=1e-12)


def test_rectification_keeps_a_clean_timeline_and_reports_raised_steps():
    clean = np.linspace(0.3, 9.7, 50)
    times, span, raised = rectify_timing(clean, 10.0)
    np.testing.assert_allclose(times, np.linspace(0.0, 10.0, 50))
    assert span == pytest.approx(9.4) and raised == 0
    folded = clean.copy()
    folded[20:23] = folded[19]  # a plateau the decoder can produce
    _, _, raised = rectify_timing(folded, 10.0)
    assert raised == 3


@settings(max_examples=30, deadline=None)
@given(a=st.floats(-3, 3), b=st.floats(-3, 3), frames=st.integers(3, 150))
def test_smoothing_keeps_straight_lines(a, b, frames):
    line = a + b * np.linspace(0.0, 1.0, frames)
    np.testing.assert_allclose(smooth_along(line, 300.0), line, atol=1e-8)


def test_reproduction_at_a_novel_duration(small_imfo_model, learning_demos):
    action = learning_demos.actions[12]
    for duration in (7.3, 12.5):
        rep = reproduce(small_imfo_model, action, duration=duration)
        assert rep.times.shape == (action.frames,) and rep.joints.shape == (action.frames, 6)
        assert np.all(np.diff(rep.times) > 0)
        assert rep.times[0] == 0.0
        assert rep.achieved_duration == pytest.approx(duration, rel=1e-12)
        assert rep.requested_duration == duration
        assert np.all(rep.joints >= ARM_LOWER) and np.all(rep.joints <= ARM_UPPER)
        speeds = np.abs(np.diff(rep.joints, axis=0)) / np.diff(rep.times)[:, None]
        assert np.all(speeds <= ARM_SPEED_LIMIT * (1 + 1e-9))
        assert rep.peak_speed_ratio == pytest.approx(peak_speed_ratio(rep.times, rep.joints)[0])
        assert set(np.unique(rep.grasp)) == {action.grasp}
        assert rep.hls.shape == rep.rls.shape == (action.frames, 2)
        assert np.all(rep.variance > 0)


def test_reproduction_follows_the_demonstrated_joints(small_imfo_model, learning_demos):
    action = learning_demos.actions[15]
    rep = reproduce(small_imfo_model, action)
    error = np.sqrt(np.mean((rep.joints - action.ras[:, :6]) ** 2))
    assert error < 0.1  # rad; the shuffled-latent model misses by ~1 rad (test_metrics)
    assert abs(rep.decoded_duration - action.duration) < 0.1 * action.duration


@pytest.mark.parametrize("shaping", ("blend", "decoder"))
def test_beyond_the_demonstrated_durations_only_time_stretches(small_imfo_model,
                                                               learning_demos, shaping):
    longest = max(a.duration for a in learning_demos.actions)
    shortest = min(a.duration for a in learning_demos.actions)
    assert shape_duration(small_imfo_model, 30.0) == pytest.approx(longest)
    assert shape_duration(small_imfo_model, 2.0) == pytest.approx(shortest)
    assert shape_duration(small_imfo_model, 9.0) == 9.0
    action = learning_demos.actions[20]
    beyond = reproduce(small_imfo_model, action, duration=30.0, shaping=shaping)
    edge = beyond.shape_duration
    if shaping == "decoder":
        assert edge == pytest.approx(longest)
    else:  # the longest of the blended demonstrations
        assert edge == pytest.approx(max(learning_demos.actions[i].duration
                                         for i in beyond.blend_actions))
    at_edge = reproduce(small_imfo_model, action, duration=edge, shaping=shaping)
    assert at_edge.shape_duration == pytest.approx(edge)
    np.testing.assert_allclose(beyond.joints, at_edge.joints, atol=1e-9)
    np.testing.assert_allclose(beyond.times, at_edge.times * 30.0 / edge, rtol=1e-12)
    assert beyond.achieved_duration == pytest.approx(30.0)
    if shaping == "decoder":
        assert beyond.decoded_duration == pytest.approx(at_edge.decoded_duration * 30.0 / edge)


def test_too_fast_is_refused_with_the_fastest_feasible_duration(small_imfo_model,
                                                                learning_demos):
    action = learning_demos.actions[2]
    with pytest.raises(InputError, match="fastest feasible duration is") as info:
        reproduce(small_imfo_model, action, duration=1.0)
    message = str(info.value)
    assert "\n" not in message and "duration: 1.00 s is too fast" in message
    fastest = float(re.search(r"fastest feasible duration is ([0-9.]+) s", message).group(1))
    # the typed refusal carries the same figures as fields (callers act on these, not the text)
    assert isinstance(info.value, TooFastError)
    assert info.value.fastest_s == fastest and info.value.duration_s == 1.0
    rep = reproduce(small_imfo_model, action, duration=fastest)
    assert rep.peak_speed_ratio <= 1.0
    unchecked = reproduce(small_imfo_model, action, duration=1.0, check_speed=False)
    assert unchecked.peak_speed_ratio > 1.0


@pytest.mark.parametrize("duration", [0.0, -3.0, float("nan"), float("inf"), 100.0, True])
def test_bad_durations_are_refused(small_imfo_model, learning_demos, duration):
    with pytest.raises(InputError, match="duration: value"):
        reproduce(small_imfo_model, learning_demos.actions[0], duration=duration)


def test_bad_human_actions_are_refused(small_imfo_model, learning_demos):
    has = learning_demos.actions[0].has
    with pytest.raises(InputError, match=r"HAS shape \(100, 10\)"):
        reproduce(small_imfo_model, has[:, :10])
    backwards = has.copy()
    backwards[5, 10] = backwards[4, 10]
    with pytest.raises(InputError, match="timestamp at frame 5"):
        reproduce(small_imfo_model, backwards)
    broken = has.copy()
    broken[3, 2] = np.nan
    with pytest.raises(InputError, match="NaN"):
        reproduce(small_imfo_model, broken)


def test_second_call_reuses_the_compiled_projection(small_imfo_model, learning_demos):
    reproduce(small_imfo_model, learning_demos.actions[1], duration=9.0)
    traces = trajectory_projection.PROJECTION_TRACES["count"]
    reproduce(small_imfo_model, learning_demos.actions[20], duration=6.5)
    assert trajectory_projection.PROJECTION_TRACES["count"] == traces


def test_same_input_same_reproduction(small_imfo_model, learning_demos):
    a = reproduce(small_imfo_model, learning_demos.actions[9].has, duration=11.0)
    b = reproduce(small_imfo_model, learning_demos.actions[9].has, duration=11.0)
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.times, b.times)
