"""The default reproduction ("warp"): chord frames, the speed shape in log-duration, the human's
path re-shaped and solved by IK, following a moved target, refusing what the JACO cannot do."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.demos.synth import synthesize_action
from imfo_runtime.errors import InputError
from imfo_runtime.learning.reproduction import (
    EXTRAPOLATION_GAIN,
    chord_frame,
    from_chord,
    reproduce,
    shape_at_duration,
    to_chord,
    warp_human_path,
)
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.kinematics import grip_path

_POINT = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(start=st.tuples(_POINT, _POINT, _POINT), end=st.tuples(_POINT, _POINT, _POINT),
       bump=st.floats(-0.3, 0.3))
def test_chord_coordinates_round_trip_and_normalise(start, end, bump):
    start, end = np.asarray(start), np.asarray(end)
    if np.linalg.norm(end - start) < 1e-2:
        return
    s = np.linspace(0.0, 1.0, 20)[:, None]
    path = start + s * (end - start) + bump * np.sin(np.pi * s) * np.array([0.3, -0.2, 0.9])
    shape = to_chord(path)
    np.testing.assert_allclose(shape[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(shape[-1], [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(from_chord(shape, path) + path[0], path, atol=1e-9)
    _, axes, _ = chord_frame(path)
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)


def test_a_chord_of_zero_length_is_refused():
    with pytest.raises(InputError, match="start and end are .* apart"):
        chord_frame(np.zeros((5, 3)))


def test_speed_shape_interpolates_at_nodes_and_continues_half_the_trend_beyond():
    durations = np.array([5.0, 10.0, 16.0])
    base, slope = np.ones((4, 3)), np.arange(12.0).reshape(4, 3)
    shapes = base[None] + np.log(durations)[:, None, None] * slope[None]
    np.testing.assert_allclose(shape_at_duration(shapes, durations, 10.0), shapes[1])
    inside = shape_at_duration(shapes, durations, 7.0)
    np.testing.assert_allclose(inside, base + np.log(7.0) * slope, atol=1e-9)
    beyond = shape_at_duration(shapes, durations, 24.0)
    expected = shapes[2] + EXTRAPOLATION_GAIN * np.log(24.0 / 16.0) * slope
    np.testing.assert_allclose(beyond, expected, atol=1e-9)
    frozen = shape_at_duration(shapes, durations, 3.0, gain=0.0)
    np.testing.assert_allclose(frozen, shapes[0])


def test_at_the_humans_own_duration_the_jaco_follows_the_humans_path(small_imfo_model,
                                                                     learning_demos):
    human = learning_demos.actions[13]
    warp = warp_human_path(small_imfo_model, human.has, duration=human.duration)
    np.testing.assert_allclose(warp.shift, 0.0, atol=1e-12)
    result = reproduce(small_imfo_model, human, shaping="warp")
    assert result.shaping == "warp" and result.path_shift_mm == pytest.approx(0.0, abs=1e-9)
    assert len(result.blend_actions) == 3
    gap = np.linalg.norm(grip_path(result.joints) - hand_to_grip(human.has[:, 6:9]), axis=1)
    assert gap.max() < 1.5e-3


def test_a_moved_target_is_followed_and_blend_does_not(small_imfo_model):
    offset = np.array([0.0, 0.1, 0.0])
    human = synthesize_action(kind="grasp", target="cup_1", duration=10.0, seed=2**31 + 5,
                              target_offset=offset)
    warp = reproduce(small_imfo_model, human)
    blend = reproduce(small_imfo_model, human, shaping="blend")
    truth_end = grip_path(human.joints[-1:])[0]
    warp_end = np.linalg.norm(grip_path(warp.joints[-1:])[0] - truth_end)
    blend_end = np.linalg.norm(grip_path(blend.joints[-1:])[0] - truth_end)
    assert warp_end < 0.002
    assert blend_end > 0.05


def test_a_new_speed_reshapes_the_path_toward_the_truth(small_imfo_model):
    seed = 2**31 + 11
    human = synthesize_action(kind="reach", target="bowl", duration=10.0, seed=seed)
    truth = synthesize_action(kind="reach", target="bowl", duration=16.0, seed=seed)
    result = reproduce(small_imfo_model, human, duration=16.0)
    assert result.times[-1] == pytest.approx(16.0) and result.path_shift_mm > 5.0
    assert result.shape_used  # one movement at three speeds: their spread is small
    ours = np.linalg.norm(grip_path(result.joints) - grip_path(truth.joints), axis=1)
    scaled = np.linalg.norm(hand_to_grip(human.has[:, 6:9]) - grip_path(truth.joints), axis=1)
    assert np.sqrt(np.mean(ours**2)) < 0.7 * np.sqrt(np.mean(scaled**2))


def test_too_fast_is_refused_with_the_fastest_feasible_duration(small_imfo_model,
                                                                learning_demos):
    human = learning_demos.actions[0]
    with pytest.raises(InputError, match=r"duration: 1\.50 s is too fast .*fastest feasible "
                                         r"duration is \d+\.\d\d s"):
        reproduce(small_imfo_model, human, duration=1.5)
    loose = reproduce(small_imfo_model, human, duration=1.5, check_speed=False)
    assert max(loose.peak_speed_ratio, loose.peak_accel_ratio) > 1.0


def test_a_path_out_of_reach_is_refused(small_imfo_model, learning_demos):
    has = np.array(learning_demos.actions[3].has)
    has[:, [0, 3, 6]] += 1.5  # the whole arm 1.5 m along x: beyond the JACO's reach
    with pytest.raises(InputError, match="out of the JACO's reach"):
        reproduce(small_imfo_model, has)
