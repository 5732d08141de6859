"""Cached exact-GPLVM inference: equal to the reference decode, projection not worse, cache keyed."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from imfo_runtime.learning.gplvm import decode_latent, project_to_latent
from imfo_runtime.learning.gplvm import model as gplvm_model
from imfo_runtime.learning.gplvm import project as projection
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.inference import batch_bucket_size as bucket_size


def _reference_decode(model, points):
    with blas_threads(1):
        mean, variance = projection.decode_standardised_reference(model, jnp.asarray(points))
    return np.asarray(mean), np.asarray(variance)


def _objective(model, frames, latent):
    targets = (frames - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    mean, variance = projection.predict_standardised(model, jnp.asarray(latent))
    total = np.asarray(variance) + float(np.exp(model.kernel.log_noise_variance))
    residual = targets - np.asarray(mean)
    return 0.5 * targets.shape[1] * np.log(total) + 0.5 * np.sum(residual**2, 1) / total


def test_bucket_sizes_pad_by_at_most_a_quarter():
    assert [bucket_size(n) for n in (1, 8, 9, 16, 17, 33, 100, 128, 129)] == [
        8, 8, 16, 16, 20, 40, 112, 128, 160,
    ]
    for count in range(17, 3000, 7):
        assert count <= bucket_size(count) < 1.25 * count + 1


def test_cached_decode_equals_the_reference(exact_fit):
    model = exact_fit.model
    rng = np.random.default_rng(5)
    latent = np.asarray(model.latent)
    points = np.concatenate([latent[::3] + 0.02 * rng.normal(size=latent[::3].shape),
                             np.full((1, latent.shape[1]), 50.0)])  # one far from the data
    builds = gplvm_model.INFERENCE_CACHE_STATS["builds"]
    mean, variance = decode_latent(model, points)
    assert gplvm_model.inference_cache(model) is not None
    assert gplvm_model.INFERENCE_CACHE_STATS["builds"] <= builds + 1
    ref_mean, ref_variance = _reference_decode(model, points)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(variance, ref_variance, rtol=1e-9)
    assert not np.array_equal(variance[:-1], np.full(len(points) - 1, variance[-1]))
    # another batch size in the same bucket reuses the cache and gives the same rows
    again, _ = decode_latent(model, points[:-3])
    np.testing.assert_allclose(again, mean[:-3], rtol=1e-12)


def test_the_cache_is_per_model_and_rebuilt_for_a_changed_one(exact_fit):
    model = exact_fit.model
    first = gplvm_model.inference_cache(model)
    hits = gplvm_model.INFERENCE_CACHE_STATS["hits"]
    assert gplvm_model.inference_cache(model) is first
    assert gplvm_model.INFERENCE_CACHE_STATS["hits"] == hits + 1
    shorter = model.kernel._replace(log_lengthscales=model.kernel.log_lengthscales - 0.3)
    changed = model._replace(kernel=shorter)
    other = gplvm_model.inference_cache(changed)
    assert other is not first
    assert not np.allclose(np.asarray(other.factors.inverse_chol), np.asarray(first.factors.inverse_chol))
    points = np.asarray(model.latent[:20]) + 0.03
    np.testing.assert_allclose(
        decode_latent(changed, points)[1], _reference_decode(changed, points)[1], rtol=1e-9
    )
    assert gplvm_model.inference_cache(model) is first  # the first model's entry is still there


def test_sparse_and_oversized_models_take_the_reference_path(sparse_fit, exact_fit, monkeypatch):
    assert gplvm_model.inference_cache(sparse_fit.model) is None
    gplvm_model._CACHE.clear()
    monkeypatch.setattr(gplvm_model, "INFERENCE_CACHE_BYTES", 1000)
    model = exact_fit.model
    assert gplvm_model.inference_cache(model) is None
    points = np.asarray(model.latent[:10])
    np.testing.assert_array_equal(decode_latent(model, points)[0], _reference_decode(model, points)[0])


@pytest.fixture
def cached_projection(monkeypatch):
    monkeypatch.setattr(projection, "CACHED_PROJECTION", True)


def test_projection_takes_the_reference_path_by_default(gplvm_data, exact_fit):
    model = exact_fit.model
    with blas_threads(1):
        standardised = (gplvm_data[:20] - np.asarray(model.data_mean)) / np.asarray(model.data_std)
        reference = projection.project_standardised_reference(model, jnp.asarray(standardised), 0.0)
    np.testing.assert_array_equal(project_to_latent(model, gplvm_data[:20]), np.asarray(reference))


def test_cached_projection_is_not_worse_than_the_reference(gplvm_data, exact_fit, cached_projection):
    model = exact_fit.model
    rng = np.random.default_rng(7)
    std = np.asarray(model.data_std)
    frames = gplvm_data[::5] + 0.05 * std * rng.normal(size=gplvm_data[::5].shape)
    with blas_threads(1):
        standardised = (frames - np.asarray(model.data_mean)) / std
        reference = np.asarray(
            projection.project_standardised_reference(model, jnp.asarray(standardised), 0.0)
        )
    cached = project_to_latent(model, frames)
    assert gplvm_model.inference_cache(model) is not None
    new_objective, old_objective = _objective(model, frames, cached), _objective(model, frames, reference)
    assert np.mean(new_objective) <= np.mean(old_objective) + 1e-6
    assert np.median(new_objective) <= np.median(old_objective) + 1e-6
    decoded = lambda latent: decode_latent(model, latent)[0]  # noqa: E731
    new_rmse = np.sqrt(np.mean(((decoded(cached) - frames) / std) ** 2))
    old_rmse = np.sqrt(np.mean(((decoded(reference) - frames) / std) ** 2))
    assert new_rmse <= old_rmse * 1.05


def test_cached_projection_smooths_only_the_real_frames(gplvm_data, exact_fit, cached_projection):
    model = exact_fit.model
    frames = gplvm_data[:37]  # padded to a bucket of 40
    raw = project_to_latent(model, frames)
    smooth = project_to_latent(model, frames, smooth=4.0)
    with blas_threads(1):
        expected = np.asarray(projection.whittaker_smooth(jnp.asarray(raw), jnp.asarray(4.0)))
    np.testing.assert_allclose(smooth, expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("count", [37, 39])
def test_cached_projection_compiles_once_per_bucket(gplvm_data, exact_fit, count, cached_projection):
    model = exact_fit.model
    project_to_latent(model, gplvm_data[:38])
    traces = projection.PROJECTION_TRACES["count"]
    project_to_latent(model, gplvm_data[:count])
    assert projection.PROJECTION_TRACES["count"] == traces
