"""GPLVM objectives: constants, the hand-written gradient, and the sparse bound's relation to the exact."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

import imfo_runtime.learning.gplvm  # noqa: F401  (switches on float64)
from imfo_runtime.learning.gplvm.kernel import (
    SQUARED_DISTANCE_CUTOFF,
    KernelParams,
    ard_rbf,
    init_kernel_params,
)
from imfo_runtime.learning.gplvm.objectives import (
    EXACT_JITTER,
    INDUCING_JITTER,
    GPLVMParams,
    exact_negative_log_likelihood,
    sparse_negative_bound,
)


def _problem(seed: int, count: int = 40, outputs: int = 3, inducing: int = 8):
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(count, 2))
    targets = np.sin(latent @ rng.normal(size=(2, outputs))) + 0.1 * rng.normal(
        size=(count, outputs)
    )
    kernel = KernelParams(
        log_lengthscales=jnp.log(jnp.asarray(rng.uniform(0.5, 1.5, 2))),
        log_signal_variance=jnp.log(jnp.asarray(rng.uniform(0.5, 2.0))),
        log_noise_variance=jnp.log(jnp.asarray(rng.uniform(0.01, 0.2))),
    )
    z = rng.normal(size=(inducing, 2))
    return GPLVMParams(jnp.asarray(latent), kernel, jnp.asarray(z)), jnp.asarray(targets)


def _reference_nll(params: GPLVMParams, targets):
    """Plain-JAX exact NLL, differentiated by autodiff (the reference for the custom VJP)."""
    count = params.latent.shape[0]
    noise = jnp.exp(params.kernel.log_noise_variance) + EXACT_JITTER
    covariance = ard_rbf(params.latent, params.latent, params.kernel) + noise * jnp.eye(count)
    chol = jnp.linalg.cholesky(covariance)
    alpha = jax.scipy.linalg.cho_solve((chol, True), targets)
    outputs = targets.shape[1]
    return 0.5 * (
        targets.size * jnp.log(2 * jnp.pi)
        + 2 * outputs * jnp.sum(jnp.log(jnp.diag(chol)))
        + jnp.sum(alpha * targets)
    )


def test_exact_nll_matches_gaussian_log_density_with_all_constants():
    params, targets = _problem(0)
    covariance = np.array(ard_rbf(params.latent, params.latent, params.kernel))
    covariance += (np.exp(float(params.kernel.log_noise_variance)) + EXACT_JITTER) * np.eye(40)
    expected = -sum(
        multivariate_normal(np.zeros(40), covariance).logpdf(np.asarray(targets[:, d]))
        for d in range(targets.shape[1])
    )
    exact_params = params._replace(inducing=None)
    assert float(exact_negative_log_likelihood(exact_params, targets)) == pytest.approx(
        expected, rel=1e-10
    )


def test_hand_written_gradient_matches_autodiff():
    params, targets = _problem(1)
    exact_params = params._replace(inducing=None)
    ours = jax.grad(exact_negative_log_likelihood)(exact_params, targets)
    reference = jax.grad(_reference_nll)(exact_params, targets)
    for got, want in zip(jax.tree.leaves(ours), jax.tree.leaves(reference), strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-7, atol=1e-9)


def test_sparse_bound_matches_dense_formula():
    params, targets = _problem(2)
    x, z = np.asarray(params.latent), np.asarray(params.inducing)
    knm = np.array(ard_rbf(params.latent, params.inducing, params.kernel))
    kmm = np.array(ard_rbf(params.inducing, params.inducing, params.kernel))
    kmm += INDUCING_JITTER * np.eye(len(z))
    q = knm @ np.linalg.solve(kmm, knm.T)
    noise = np.exp(float(params.kernel.log_noise_variance))
    signal = np.exp(float(params.kernel.log_signal_variance))
    log_density = sum(
        multivariate_normal(np.zeros(len(x)), q + noise * np.eye(len(x))).logpdf(targets[:, d])
        for d in range(targets.shape[1])
    )
    trace = targets.shape[1] / (2 * noise) * (len(x) * signal - np.trace(q))
    assert float(sparse_negative_bound(params, targets)) == pytest.approx(
        -(log_density - trace), rel=1e-9
    )


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), inducing=st.sampled_from([3, 8]))
def test_sparse_bound_never_beats_exact_likelihood(seed, inducing):
    params, targets = _problem(seed, inducing=inducing)
    exact = float(exact_negative_log_likelihood(params._replace(inducing=None), targets))
    bound = float(sparse_negative_bound(params, targets))
    assert bound >= exact - 1e-6 * abs(exact)


def test_sparse_bound_is_tight_when_inducing_inputs_are_the_latents():
    params, targets = _problem(4)
    exact = float(exact_negative_log_likelihood(params._replace(inducing=None), targets))
    bound = float(sparse_negative_bound(params._replace(inducing=params.latent), targets))
    assert bound == pytest.approx(exact, abs=0.05)
    assert bound >= exact - 1e-6


def test_kernel_hand_written_gradient_matches_autodiff():
    from imfo_runtime.learning.gplvm.kernel import ard_rbf_reverse

    params, _ = _problem(5)
    rng = np.random.default_rng(5)
    cotangent = jnp.asarray(rng.normal(size=(40, 8)))

    def contract(function):
        return lambda x, z, kernel: jnp.sum(function(x, z, kernel) * cotangent)

    arguments = (params.latent, params.inducing, params.kernel)
    ours = jax.grad(contract(ard_rbf_reverse), argnums=(0, 1, 2))(*arguments)
    reference = jax.grad(contract(ard_rbf), argnums=(0, 1, 2))(*arguments)
    for got, want in zip(jax.tree.leaves(ours), jax.tree.leaves(reference), strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-10, atol=1e-12)


def test_kernel_is_symmetric_and_flushes_tiny_values_to_zero():
    kernel = init_kernel_params(2, lengthscale=0.1, signal_variance=2.0)
    points = jnp.asarray([[0.0, 0.0], [0.05, 0.0], [10.0, 10.0]])
    matrix = np.asarray(ard_rbf(points, points, kernel))
    np.testing.assert_allclose(matrix, matrix.T)
    np.testing.assert_allclose(np.diag(matrix), 2.0)
    assert matrix[0, 1] == pytest.approx(2.0 * np.exp(-0.5 * 0.25))
    assert matrix[0, 2] == 0.0  # 0.5 * 2e4 >> SQUARED_DISTANCE_CUTOFF / 2
    assert SQUARED_DISTANCE_CUTOFF / 2 < 708  # cut before subnormals


def test_exact_nll_is_nan_not_crash_for_an_indefinite_covariance():
    from imfo_runtime.learning.gplvm.objectives import exact_nll_from_covariance

    bad = -jnp.eye(5)
    assert np.isnan(float(exact_nll_from_covariance(bad, jnp.ones((5, 2)))))
