"""GPLVM facade: fitting, determinism, warm starts, projection, decoding, errors."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from _fixtures_gplvm import SMALL_STEPS

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import (
    GPLVM,
    decode_latent,
    fit_gplvm,
    gplvm_from_arrays,
    gplvm_nll,
    gplvm_to_arrays,
    pca_latent,
    planned_steps,
    project_to_latent,
    reconstruction_rmse,
)
from imfo_runtime.learning.gplvm import project as projection


def test_import_switches_on_float64():
    assert jnp.zeros(1).dtype == jnp.float64


def test_sparse_fit_shapes_and_normaliser(gplvm_data, sparse_fit):
    model = sparse_fit.model
    assert isinstance(model, GPLVM) and model.is_sparse
    assert model.latent.shape == (300, 2)
    assert model.inducing.shape == (30, 2)
    assert model.decode_weights.shape == (30, 11)
    assert model.decode_variance.shape == (30, 30)
    assert sparse_fit.loss_history.shape == (SMALL_STEPS,)
    assert sparse_fit.steps == SMALL_STEPS and sparse_fit.evaluations >= SMALL_STEPS
    np.testing.assert_allclose(np.asarray(model.data_mean), gplvm_data.mean(axis=0))
    np.testing.assert_allclose(np.asarray(model.data).std(axis=0), 1.0, atol=1e-9)


def test_loss_decreases_and_final_loss_is_the_models_objective(sparse_fit):
    history = sparse_fit.loss_history
    assert history[-1] < history[0] - 100.0
    assert np.mean(history[-10:]) < np.mean(history[:10])
    # same objective; the in-loop value and a fresh evaluation differ only by round-off
    assert sparse_fit.final_loss == pytest.approx(gplvm_nll(sparse_fit.model), rel=1e-6)


def test_lbfgs_history_is_monotone_and_ends_at_the_final_loss(gplvm_data):
    fit = fit_gplvm(gplvm_data, trainer="sparse", num_steps=50, num_inducing=30, optimiser="lbfgs")
    history = fit.loss_history
    assert np.all(np.diff(history) <= 1e-9 * np.abs(history[:-1]))  # Armijo steps only
    assert fit.final_loss == history[-1]
    assert fit.final_loss == pytest.approx(gplvm_nll(fit.model), rel=1e-6)


def test_same_seed_same_model_other_seed_other_inducing(gplvm_data, sparse_fit):
    again = fit_gplvm(gplvm_data, trainer="sparse", num_steps=SMALL_STEPS, num_inducing=30, seed=0)
    np.testing.assert_array_equal(
        np.asarray(again.model.latent), np.asarray(sparse_fit.model.latent)
    )
    np.testing.assert_array_equal(again.loss_history, sparse_fit.loss_history)
    other = fit_gplvm(gplvm_data, trainer="sparse", num_steps=0, num_inducing=30, seed=1)
    assert not np.array_equal(
        np.asarray(other.model.inducing), np.asarray(sparse_fit.model.inducing)
    )


def test_latents_start_from_pca(gplvm_data):
    start = fit_gplvm(gplvm_data, trainer="sparse", num_steps=0, num_inducing=30)
    standardised = (gplvm_data - gplvm_data.mean(0)) / gplvm_data.std(0)
    np.testing.assert_allclose(np.asarray(start.model.latent), pca_latent(standardised, 2))
    # the PCA scores span the data's top principal plane
    assert np.asarray(start.model.latent).std(axis=0) == pytest.approx([1.0, 1.0])


def test_exact_fit_from_sparse_warm_start_improves_exact_objective(sparse_fit, exact_fit):
    start = gplvm_nll(sparse_fit.model, objective="exact")
    assert not exact_fit.model.is_sparse
    assert exact_fit.final_loss < start - 1.0
    assert exact_fit.final_loss == pytest.approx(gplvm_nll(exact_fit.model), rel=1e-6)
    # the bound is an upper bound of the exact NLL at the same parameters
    assert gplvm_nll(sparse_fit.model) >= start


def test_exact_trainer_without_init_model_runs_a_sparse_warmup(gplvm_data):
    fit = fit_gplvm(gplvm_data, trainer="exact", num_steps=2, num_inducing=30, warmup_steps=25)
    assert fit.warmup is not None and fit.warmup.trainer == "sparse"
    assert fit.warmup.steps == 25 and fit.steps == 2
    assert fit.final_loss < gplvm_nll(fit.warmup.model, objective="exact")
    # the warm-up gets at least EXACT_WARMUP_INDUCING inducing points (here: every frame)
    from imfo_runtime.learning.gplvm.fit import EXACT_WARMUP_INDUCING

    expected = min(EXACT_WARMUP_INDUCING, len(gplvm_data))
    assert np.shape(fit.warmup.model.inducing) == (expected, 2)


def test_sparse_fit_runs_coarse_to_fine_on_large_data(gplvm_data, monkeypatch):
    from imfo_runtime.learning.gplvm import fit as fit_module

    monkeypatch.setattr(fit_module, "COARSE_MIN_FRAMES", 200)
    monkeypatch.setattr(fit_module, "COARSE_FRAMES", 100)
    seen = []
    fit = fit_gplvm(
        gplvm_data,
        trainer="sparse",
        num_steps=25,
        warmup_steps=50,
        num_inducing=30,
        callback=lambda step, loss: seen.append(step),
    )
    coarse = fit.warmup
    assert coarse is not None and coarse.model.latent.shape == (100, 2)
    assert fit.model.latent.shape == (300, 2)
    # every third frame keeps its coarse latent as the start of the full fit
    assert seen == [25, 50, 75] == [25, 50, 50 + fit.steps]
    assert planned_steps(300, trainer="sparse", num_steps=25, warmup_steps=50) == 75
    assert planned_steps(300, trainer="sparse", num_steps=25, warm_start=True) == 25
    pca_start = fit_gplvm(
        gplvm_data, trainer="sparse", num_steps=0, warmup_steps=0, num_inducing=30
    )
    assert fit.loss_history[0] < gplvm_nll(pca_start.model) - 100.0


def test_algorithm1_reduces_the_exact_objective(gplvm_data):
    start = fit_gplvm(gplvm_data, trainer="algorithm1", num_steps=0)
    fit = fit_gplvm(gplvm_data, trainer="algorithm1", num_steps=100, seed=0)
    assert not fit.model.is_sparse
    assert fit.loss_history.shape == (100,)
    assert np.mean(fit.loss_history[-20:]) < np.mean(fit.loss_history[:20])
    assert gplvm_nll(fit.model) < gplvm_nll(start.model) - 100.0


def test_callback_sees_progress_and_can_stop(gplvm_data):
    seen = []

    def callback(step, loss):
        seen.append((step, loss))
        return len(seen) >= 2

    fit = fit_gplvm(
        gplvm_data, trainer="sparse", num_steps=SMALL_STEPS, num_inducing=30, callback=callback
    )
    assert fit.stopped_early
    assert [step for step, _ in seen] == [25, 50]
    assert fit.steps == 50 and fit.loss_history.shape == (50,)
    assert seen[1][1] < seen[0][1]


def test_a_callback_taking_losses_gets_every_steps_loss_and_can_still_stop(gplvm_data):
    chunks = []

    def callback(step, loss, *, losses):
        chunks.append((step, loss, np.array(losses)))
        assert not losses.flags.writeable  # a view of the fit's history may not be changed
        return step >= 50

    fit = fit_gplvm(gplvm_data, trainer="sparse", num_steps=SMALL_STEPS, num_inducing=30,
                    callback=callback)
    assert fit.stopped_early and fit.steps == 50
    assert [step for step, _, _ in chunks] == [25, 50]
    assert [len(losses) for _, _, losses in chunks] == [25, 25]
    assert all(losses[-1] == loss for _, loss, losses in chunks)
    # every step was reported, in order: the chunks are the fit's whole loss history
    np.testing.assert_array_equal(np.concatenate([c[2] for c in chunks]), fit.loss_history)
    assert len(np.unique(fit.loss_history)) == 50
    # **kwargs takes them too; a plain (step, loss) callback gets exactly two arguments
    seen_kwargs, plain = [], []
    fit_gplvm(gplvm_data, trainer="sparse", num_steps=30, num_inducing=30,
              callback=lambda step, loss, **extra: seen_kwargs.append(len(extra["losses"])))
    fit_gplvm(gplvm_data, trainer="sparse", num_steps=30, num_inducing=30,
              callback=lambda *args: plain.append(args))
    assert seen_kwargs == [25, 5]
    assert [len(args) for args in plain] == [2, 2] and [a[0] for a in plain] == [25, 30]


def test_accepts_losses_reads_the_callbacks_signature():
    from imfo_runtime.learning.gplvm.fit import accepts_losses

    class Panel:
        def __call__(self, step, loss, losses=None):
            return False

    def keyword_only(step, loss, *, losses):
        return False

    assert accepts_losses(Panel()) and accepts_losses(keyword_only)
    assert accepts_losses(lambda step, loss, **kwargs: None)
    assert not accepts_losses(lambda step, loss: None) and not accepts_losses(None)
    assert not accepts_losses(lambda *losses: None)  # positional only: not a keyword
    assert not accepts_losses(print)


def test_train_imfo_forwards_every_steps_loss_to_a_callback_that_takes_them(learning_demos):
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import train_imfo

    subset = DemoSet(learning_demos.actions[::6], dict(learning_demos.meta))
    calls = []

    class Enough(Exception):
        pass

    def with_losses(stage, steps, total, loss, losses=None):
        calls.append((stage, steps, total, loss, losses))
        raise Enough

    def plain(stage, steps, total, loss):
        calls.append((stage, steps, total, loss, "plain"))
        raise Enough

    for callback in (with_losses, plain):
        with pytest.raises(Enough):
            # the joint fit's planned total (30 steps); the sector layout's (the default here)
            # counts its decoder's steps too (tests/learning/test_sector_layout.py)
            train_imfo(subset, seed=0, num_steps=30, num_inducing=20, callback=callback,
                       rls_latent="joint")
    (stage, steps, total, loss, losses), second = calls
    assert (stage, steps, total) == ("joint", 25, 30)
    assert losses.shape == (25,) and losses[-1] == loss and np.all(np.isfinite(losses))
    assert second[:3] == ("joint", 25, 30) and second[4] == "plain"


def test_projection_of_training_frames_lands_on_their_latents(gplvm_data, sparse_fit, exact_fit):
    for fit, worst in ((sparse_fit, 0.6), (exact_fit, 0.1)):
        model = fit.model
        latent = np.asarray(model.latent)
        projected = project_to_latent(model, gplvm_data[:60])
        error = np.linalg.norm(projected - latent[:60], axis=1) / latent.std(axis=0).mean()
        assert np.median(error) < 0.02
        assert np.max(error) < worst  # a loose sparse fit may prefer a neighbouring latent


def test_projection_does_not_worsen_the_predictive_likelihood(gplvm_data, sparse_fit):
    model = sparse_fit.model
    frames = gplvm_data[100:160]
    standardised = (frames - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    projected = project_to_latent(model, frames)

    def objective(points):
        mean, variance = projection.predict_standardised(model, jnp.asarray(points))
        total = np.asarray(variance) + float(np.exp(model.kernel.log_noise_variance))
        return 5.5 * np.log(total) + 0.5 * np.sum((standardised - np.asarray(mean)) ** 2, 1) / total

    # the optimum is at least as good as the training latent of each frame
    assert np.all(objective(projected) <= objective(np.asarray(model.latent[100:160])) + 1e-9)


def test_projection_of_perturbed_frames_stays_close(gplvm_data, sparse_fit):
    model = sparse_fit.model
    rng = np.random.default_rng(0)
    noisy = gplvm_data[:100] + 0.01 * gplvm_data.std(axis=0) * rng.normal(size=(100, 11))
    projected = project_to_latent(model, noisy)
    decoded, _ = decode_latent(model, projected)
    std = np.asarray(model.data_std)
    assert np.sqrt(np.mean(((decoded - gplvm_data[:100]) / std) ** 2)) < 0.1


def test_projection_compiles_once_per_shape(gplvm_data, sparse_fit):
    model = sparse_fit.model
    project_to_latent(model, gplvm_data[:40])
    traces = projection.PROJECTION_TRACES["count"]
    project_to_latent(model, gplvm_data[40:80] + 0.001)
    project_to_latent(model, gplvm_data[80:120], smooth=3.0)
    assert projection.PROJECTION_TRACES["count"] == traces
    project_to_latent(model, gplvm_data[:41])
    assert projection.PROJECTION_TRACES["count"] == traces + 1


def test_smoothing_shortens_the_latent_trajectory(gplvm_data, sparse_fit):
    model = sparse_fit.model
    rng = np.random.default_rng(1)
    noisy = gplvm_data[:50] + 0.05 * gplvm_data.std(axis=0) * rng.normal(size=(50, 11))
    raw = project_to_latent(model, noisy)
    smooth = project_to_latent(model, noisy, smooth=5.0)
    length = lambda path: np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))  # noqa: E731
    assert length(smooth) < 0.8 * length(raw)
    np.testing.assert_allclose(smooth.mean(axis=0), raw.mean(axis=0), atol=1e-9)


def test_decoding_training_latents_reconstructs_the_data(gplvm_data, sparse_fit, exact_fit):
    for fit in (sparse_fit, exact_fit):
        mean, variance = decode_latent(fit.model, np.asarray(fit.model.latent))
        std = np.asarray(fit.model.data_std)
        rmse = np.sqrt(np.mean(((mean - gplvm_data) / std) ** 2))
        assert rmse < (0.08 if fit.model.is_sparse else 0.03)
        assert rmse == pytest.approx(reconstruction_rmse(fit.model), rel=1e-6)
        assert variance.shape == (300,) and np.all(variance > 0)
        far, far_variance = decode_latent(fit.model, np.full((1, 2), 50.0))
        # far from the data the GP reverts to the mean with the prior variance
        np.testing.assert_allclose(far[0], np.asarray(fit.model.data_mean), atol=1e-9)
        assert far_variance[0] == pytest.approx(float(np.exp(fit.model.kernel.log_signal_variance)))


def test_exact_model_local_variance_is_a_tight_upper_bound(exact_fit):
    from imfo_runtime.learning.gplvm.kernel import ard_rbf

    model = exact_fit.model
    rng = np.random.default_rng(2)
    points = np.asarray(model.latent[::7]) + 0.05 * rng.normal(size=(43, 2))
    _, local = decode_latent(model, points)
    kernel = model.kernel
    latent = model.latent
    covariance = np.asarray(ard_rbf(latent, latent, kernel)) + np.exp(
        float(kernel.log_noise_variance)
    ) * np.eye(300)
    cross = np.asarray(ard_rbf(jnp.asarray(points), latent, kernel))
    full = np.exp(float(kernel.log_signal_variance)) - np.sum(
        cross * np.linalg.solve(covariance, cross.T).T, axis=1
    )
    assert np.all(local >= full - 1e-9)
    np.testing.assert_allclose(local, full, rtol=0.05, atol=1e-8)


def test_model_round_trips_through_plain_arrays(gplvm_data, sparse_fit, exact_fit):
    for fit in (sparse_fit, exact_fit):
        arrays = gplvm_to_arrays(fit.model)
        assert all(isinstance(value, np.ndarray) for value in arrays.values())
        restored = gplvm_from_arrays(arrays)
        points = np.asarray(fit.model.latent[:10])
        np.testing.assert_array_equal(
            decode_latent(restored, points)[0], decode_latent(fit.model, points)[0]
        )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"y": np.zeros(10)}, r"y: shape \(10,\) is not 2-D"),
        ({"y": np.zeros((3, 11))}, r"y: shape \(3, 11\) has too few rows"),
        ({"trainer": "newton"}, r"trainer: 'newton' is not one of sparse, exact, algorithm1"),
        ({"num_steps": -1}, r"num_steps: -1 is not a non-negative integer"),
        ({"latent_dim": 0}, r"latent_dim: 0 is not a positive integer"),
        ({"optimiser": "sgd"}, r"optimiser: 'sgd' is not one of lbfgs, optax_lbfgs, adam"),
    ],
)
def test_bad_fit_arguments_raise_one_line_input_errors(gplvm_data, kwargs, message):
    arguments = {"y": gplvm_data, "num_steps": 0, **kwargs}
    with pytest.raises(InputError, match=message) as error:
        fit_gplvm(**arguments)
    assert "\n" not in str(error.value)


def test_nan_data_is_refused_with_its_position(gplvm_data):
    bad = gplvm_data.copy()
    bad[7, 3] = np.nan
    with pytest.raises(InputError, match=r"y: value nan at row 7 column 3 is not finite"):
        fit_gplvm(bad, num_steps=0)


def test_bad_projection_and_decoding_inputs(gplvm_data, sparse_fit):
    model = sparse_fit.model
    with pytest.raises(InputError, match=r"y_new: shape \(5, 8\) is not \(T, 11\)"):
        project_to_latent(model, gplvm_data[:5, :8])
    frames = gplvm_data[:5].copy()
    frames[2, 10] = np.inf
    with pytest.raises(InputError, match=r"y_new: value inf at row 2 column 10 is not finite"):
        project_to_latent(model, frames)
    with pytest.raises(InputError, match=r"smooth: -1.0 is not a finite number >= 0"):
        project_to_latent(model, gplvm_data[:5], smooth=-1.0)
    with pytest.raises(InputError, match=r"x: shape \(4, 3\) is not \(T, 2\)"):
        decode_latent(model, np.zeros((4, 3)))
    with pytest.raises(InputError, match=r"init_model: trained on data of shape \(300, 11\)"):
        fit_gplvm(gplvm_data[:100], num_steps=0, init_model=model)
    with pytest.raises(InputError, match=r"objective: 'sparse' needs a model with inducing"):
        gplvm_nll(model._replace(inducing=None, decode_variance=None), objective="sparse")


@pytest.mark.parametrize("optimiser", ["optax_lbfgs", "lbfgs"])
def test_alternative_optimisers_reduce_the_bound(gplvm_data, optimiser):
    fit = fit_gplvm(
        gplvm_data, trainer="sparse", num_steps=25, num_inducing=30, optimiser=optimiser
    )
    assert fit.loss_history.shape == (25,)
    assert fit.final_loss < fit.loss_history[0] - 50.0


def test_blas_thread_limit_is_scoped():
    from imfo_runtime.learning.gplvm.blas import _openblas, blas_threads

    library = _openblas()
    assert library is not None  # the venv's scipy ships OpenBLAS
    before = library.scipy_openblas_get_num_threads()
    with blas_threads(1):
        assert library.scipy_openblas_get_num_threads() == 1
    assert library.scipy_openblas_get_num_threads() == before


def test_a_pinned_blas_count_holds_in_every_thread_until_the_outer_scope_ends():
    import threading

    from imfo_runtime.learning.gplvm.blas import _openblas, blas_threads, pinned_blas_threads

    library = _openblas()
    before = library.scipy_openblas_get_num_threads()
    seen: list[int] = []

    def other_thread() -> None:
        with blas_threads(2):  # would change the process's count, but the pin holds
            seen.append(library.scipy_openblas_get_num_threads())
        seen.append(library.scipy_openblas_get_num_threads())

    with pinned_blas_threads(1):
        with pinned_blas_threads(1):  # nested: the inner end does not release the pin
            pass
        worker = threading.Thread(target=other_thread)
        worker.start()
        worker.join()
        assert library.scipy_openblas_get_num_threads() == 1
    assert seen == [1, 1]
    assert library.scipy_openblas_get_num_threads() == before
    with blas_threads(1):  # unpinned again: scopes act
        assert library.scipy_openblas_get_num_threads() == 1
