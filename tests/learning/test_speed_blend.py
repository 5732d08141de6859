"""Speed shaping from recognised demonstrations: Lagrange weights in log-duration, the bank,
recognition of a training action's own demonstration, the blend inside reproduce()."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.learning.reproduction import (
    blend_demonstrations,
    bracketing_weights,
    demonstration_bank,
    log_duration_weights,
    reproduce,
)


@settings(max_examples=200, deadline=None)
@given(nodes=st.lists(st.floats(3.0, 25.0), min_size=1, max_size=4,
                      unique_by=lambda x: round(x, 2)),
       query=st.floats(2.0, 30.0), coefficients=st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
def test_weights_stay_in_the_unit_interval_and_are_exact_for_lines_in_log_duration(
        nodes, query, coefficients):
    a, b = coefficients
    nodes = np.asarray(nodes)
    weights = bracketing_weights(nodes, query)
    assert np.all(weights >= 0.0) and np.all(weights <= 1.0)
    assert np.sum(weights) == pytest.approx(1.0, abs=1e-12) and np.count_nonzero(weights) <= 2
    inside = float(np.clip(query, nodes.min(), nodes.max()))
    assert weights @ (a + b * np.log(nodes)) == pytest.approx(a + b * np.log(inside), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(nodes=st.lists(st.floats(3.0, 25.0), min_size=3, max_size=3,
                      unique_by=lambda x: round(x, 2)),
       query=st.floats(3.0, 25.0), coefficients=st.tuples(*[st.floats(-2, 2)] * 3))
def test_warps_lagrange_weights_are_exact_for_quadratics_in_log_duration(nodes, query,
                                                                         coefficients):
    a, b, c = coefficients
    nodes = np.asarray(nodes)
    weights = log_duration_weights(nodes, query)
    shape = a + b * np.log(nodes) + c * np.log(nodes) ** 2
    expected = a + b * np.log(query) + c * np.log(query) ** 2
    assert np.sum(weights) == pytest.approx(1.0, abs=1e-8)
    assert weights @ shape == pytest.approx(expected, abs=1e-6 * (1 + np.abs(weights).sum()))


def test_weights_are_one_hot_at_a_node_and_beyond_and_linear_between_two():
    np.testing.assert_array_equal(bracketing_weights(np.array([5.0, 10.0, 16.0]), 10.0),
                                  [0.0, 1.0, 0.0])
    share = np.log(7.0 / 5.0) / np.log(10.0 / 5.0)
    np.testing.assert_allclose(bracketing_weights(np.array([16.0, 5.0, 10.0]), 7.0),
                               [0.0, 1 - share, share])
    np.testing.assert_array_equal(bracketing_weights(np.array([9.0]), 3.0), [1.0])
    np.testing.assert_array_equal(bracketing_weights(np.array([5.0, 10.0, 16.0]), 30.0),
                                  [0.0, 0.0, 1.0])


@pytest.mark.parametrize(("nodes", "message"), [
    ([5.0, 5.0, 16.0], "not distinct"),
    ([5.0, -1.0], "not positive finite seconds"),
    ([], "not positive finite seconds"),
])
def test_bad_node_durations_are_refused(nodes, message):
    with pytest.raises(InputError, match=message):
        bracketing_weights(np.asarray(nodes), 7.0)


def test_the_bank_holds_every_demonstration_as_recorded(small_imfo_model, learning_demos):
    bank = demonstration_bank(small_imfo_model, frames=100)
    assert demonstration_bank(small_imfo_model, frames=100) is bank  # cached
    by_id = {a.action_id: a for a in learning_demos.actions}
    ids = np.asarray(small_imfo_model.train_action_ids)
    assert bank.ras.shape == (len(by_id), 100, 8) and bank.latent.shape == (len(by_id), 100, 2)
    for row, action_id in enumerate(bank.action_ids):
        action = by_id[int(action_id)]
        np.testing.assert_allclose(bank.ras[row], action.ras, atol=1e-9)
        assert bank.durations[row] == pytest.approx(action.duration, abs=1e-9)
        assert bank.speeds[row] == action.speed
        np.testing.assert_allclose(bank.latent[row], small_imfo_model.rls[ids == action_id],
                                   atol=1e-12)


def test_a_demonstrated_action_at_its_own_duration_is_its_demonstration(small_imfo_model,
                                                                         learning_demos):
    own = 0
    for action in learning_demos.actions:
        rep = reproduce(small_imfo_model, action, check_speed=False, shaping="blend")
        assert rep.shaping == "blend" and len(rep.blend_actions) == 3
        speeds = [learning_demos.actions[i].speed for i in rep.blend_actions]
        assert speeds == ["high", "normal", "low"]
        if action.action_id in rep.blend_actions:
            own += 1
            np.testing.assert_allclose(rep.joints, action.ras[:, :6], atol=1e-9)
            np.testing.assert_allclose(rep.times, action.times, atol=1e-9)
    # the misses measured on data/demos.npz: the two demonstrations of a pair repeated in a class
    assert own >= 27


def test_between_speeds_the_joints_are_the_weighted_demonstrations(small_imfo_model,
                                                                   learning_demos):
    action = learning_demos.actions[12]
    blend = blend_demonstrations(small_imfo_model, action.has, duration=7.5)
    assert blend.shape_duration == 7.5 and np.all(blend.distances >= 0)
    by_id = {a.action_id: a for a in learning_demos.actions}
    durations = [by_id[int(i)].duration for i in blend.action_ids]
    np.testing.assert_allclose(blend.weights, bracketing_weights(np.array(durations), 7.5))
    expected = sum(w * by_id[int(i)].ras for w, i in zip(blend.weights, blend.action_ids,
                                                         strict=True))
    np.testing.assert_allclose(blend.ras, expected, atol=1e-9)
    rep = reproduce(small_imfo_model, action, duration=7.5, shaping="blend")
    np.testing.assert_allclose(rep.joints, expected[:, :6], atol=1e-9)
    assert rep.blend_actions == tuple(int(i) for i in blend.action_ids)
    beyond = blend_demonstrations(small_imfo_model, action.has, duration=40.0)
    assert beyond.shape_duration == pytest.approx(max(durations))


def test_the_decoder_shaping_is_the_papers_path(small_imfo_model, learning_demos):
    action = learning_demos.actions[12]
    blended = reproduce(small_imfo_model, action, duration=7.5, shaping="blend")
    decoded = reproduce(small_imfo_model, action, duration=7.5, shaping="decoder")
    assert decoded.shaping == "decoder" and decoded.blend_actions == ()
    np.testing.assert_array_equal(decoded.hls, blended.hls)  # same latent trajectory
    assert decoded.decoded_duration == blended.decoded_duration
    assert np.max(np.abs(decoded.joints - blended.joints)) > 1e-3
    with pytest.raises(InputError, match="shaping: 'dmp' is not one of correspond, warp, blend, decoder"):
        reproduce(small_imfo_model, action, shaping="dmp")


def test_recognition_keeps_to_one_kind(small_imfo_model, learning_demos):
    import dataclasses

    from imfo_runtime.learning.reproduction import recognise_demonstrations

    model = small_imfo_model
    kinds = {a.action_id: a.kind for a in learning_demos.actions}
    assert [str(k) for k in model.train_kinds] == [kinds[int(i)] for i in model.train_action_ids]
    human = next(a for a in learning_demos.actions if a.kind == "reach" and a.speed == "normal")
    bank = demonstration_bank(model, frames=human.frames)
    rows, _ = recognise_demonstrations(model, human.has)
    assert {str(bank.kinds[r]) for r in rows} == {"reach"}
    # call the high-speed reaches "place": the high pick must then come from elsewhere
    picked_high = int(bank.action_ids[rows[0]])
    relabelled = np.where((model.train_speeds == "high") & (model.train_kinds == "reach"),
                          "place", model.train_kinds)
    other = dataclasses.replace(model, train_kinds=relabelled)
    other_rows, _ = recognise_demonstrations(other, human.has)
    other_bank = demonstration_bank(other, frames=human.frames)
    assert {str(other_bank.kinds[r]) for r in other_rows} == {"reach"}
    assert picked_high not in {int(other_bank.action_ids[r]) for r in other_rows}
    assert len(other_rows) == 2  # no high-speed reach is left to pick
    untyped = dataclasses.replace(model, train_kinds=None)
    assert recognise_demonstrations(untyped, human.has)[0].tolist() == rows.tolist()
