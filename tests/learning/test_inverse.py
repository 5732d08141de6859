"""INV_Tr (RLS -> RAS): configuration sampling, the RBF and decoder candidates, the choice."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import decode_latent, project_to_latent
from imfo_runtime.learning.inverse import (
    fit_inverse_map,
    inverse_map,
    joint_error_percent,
    sample_configurations,
)
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER


def test_sampled_configurations_stay_inside_limits_and_envelope(learning_demos):
    ras = learning_demos.ras_matrix()
    samples = sample_configurations(ras, count=500, seed=3, spread=0.5)
    assert samples.shape == (500, 8)
    assert np.all(samples[:, :6] >= np.maximum(ras[:, :6].min(0), ARM_LOWER) - 1e-12)
    assert np.all(samples[:, :6] <= np.minimum(ras[:, :6].max(0), ARM_UPPER) + 1e-12)
    assert set(np.unique(samples[:, 6])) <= {0.0, 1.0, 2.0}
    assert samples[:, 7].min() >= 0.0 and samples[:, 7].max() <= ras[:, 7].max()
    np.testing.assert_array_equal(samples, sample_configurations(ras, count=500, seed=3,
                                                                 spread=0.5))
    assert not np.array_equal(samples, sample_configurations(ras, count=500, seed=4, spread=0.5))


def test_joint_error_percent():
    truth = np.zeros((4, 6))
    predicted = truth + np.array([0.1, 0, 0, 0, 0, 0])
    # joint 1 off by 10 % of its range on every frame, the others exact: RMS over joints
    assert joint_error_percent(predicted, truth, np.full(6, 1.0)) == pytest.approx(
        100 * np.sqrt(0.01 / 6))


def test_decoder_method_is_the_gp_mean(small_imfo_model):
    model = small_imfo_model
    points = model.rls[::300]
    ras = inverse_map(model.inverse, model.rls_model, points, method="decoder")
    np.testing.assert_array_equal(ras, decode_latent(model.rls_model, points)[0])


def test_rbf_interpolates_its_nodes(small_imfo_model):
    inverse = small_imfo_model.inverse
    ras = inverse_map(inverse, small_imfo_model.rls_model, inverse.centres[:50], method="rbf")
    error = joint_error_percent(ras, inverse.values[:50], inverse.joint_range)
    # Smoothing lets it miss its own nodes a little, never by more than the held-out error.
    assert error <= inverse.sampled_rbf


def test_both_inverses_recover_training_configurations(small_imfo_model, learning_demos):
    model = small_imfo_model
    action = learning_demos.actions[7]
    rls = project_to_latent(model.rls_model, action.ras)
    for method in ("rbf", "decoder"):
        ras = inverse_map(model.inverse, model.rls_model, rls, method=method)
        assert joint_error_percent(ras, action.ras, model.inverse.joint_range) < 10.0


def test_choice_follows_heldout_error(small_imfo_model, learning_demos):
    inverse = small_imfo_model.inverse
    better = "rbf" if inverse.heldout_rbf < inverse.heldout_decoder else "decoder"
    assert inverse.method == better
    forced = fit_inverse_map(small_imfo_model.rls_model, learning_demos.ras_matrix(), seed=0,
                             samples=200, heldout=50, smoothings=(1e-2,), method="rbf")
    assert forced.method == "rbf" and forced.centres.shape == (200, 2)
    with pytest.raises(InputError, match="method"):
        fit_inverse_map(small_imfo_model.rls_model, learning_demos.ras_matrix(), seed=0,
                        method="nearest")
    with pytest.raises(InputError, match="rls: shape"):
        inverse_map(inverse, small_imfo_model.rls_model, np.zeros((3, 3)))


def test_choose_inverse_scores_the_reproduction_path(small_imfo_model, learning_demos):
    from imfo_runtime.learning.inverse import choose_inverse

    model = small_imfo_model
    action = learning_demos.actions[3]
    rls = model.rls[model.train_action_ids == action.action_id]
    chosen = choose_inverse(model.inverse, model.rls_model, rls, action.ras)
    expected = {name: joint_error_percent(inverse_map(model.inverse, model.rls_model, rls,
                                                      method=name), action.ras,
                                          model.inverse.joint_range)
                for name in ("rbf", "decoder")}
    assert chosen.heldout_rbf == pytest.approx(expected["rbf"])
    assert chosen.heldout_decoder == pytest.approx(expected["decoder"])
    assert chosen.method == min(expected, key=expected.__getitem__)
    # on its own training latents the GP decoder is the better inverse
    assert chosen.method == "decoder"
    assert chosen.sampled_rbf == model.inverse.sampled_rbf
    forced = choose_inverse(model.inverse, model.rls_model, rls, action.ras, method="rbf")
    assert forced.method == "rbf"
