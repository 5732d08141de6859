"""GPLVM objectives: the exact GP marginal likelihood and Titsias' sparse variational bound.

Both return the NEGATIVE log (marginal) likelihood with every constant included, the same quantity
GPy minimises (`GPy.models.GPLVM` / `SparseGPLVM` objective: no prior on the latents), so values
compare like with like on the same standardised data:

    exact:  -log p(Y|X, beta) = ND/2 log 2pi + D/2 log|K| + 1/2 tr(K^-1 Y Y^T),
            K = K_f(X, X) + (sigma_n^2 + 1e-8) I                      (GPy adds the same 1e-8)
    sparse: -[log N(Y | 0, Q_nn + sigma_n^2 I) - D/(2 sigma_n^2) tr(K_nn - Q_nn)],
            Q_nn = K_nm K_mm^-1 K_mn  (Titsias 2009; GPy's VarDTC)

The exact objective carries a hand-written VJP: dNLL/dK = 1/2 (D K^-1 - alpha alpha^T) with K^-1
from the Cholesky factor (LAPACK potrf + potri on the host through `jax.pure_callback`, about half
the flops of a JAX cho_solve against the identity), and autodiff only through the cheap O(N^2 q)
kernel construction. The sparse bound costs O(N M^2) and is differentiated by autodiff.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float
from scipy.linalg import lapack

from imfo_runtime.learning.gplvm.blas import all_cores, blas_threads
from imfo_runtime.learning.gplvm.kernel import (
    KernelParams,
    ard_rbf_reverse,
    noise_variance,
    signal_variance,
)

__all__ = [
    "GPLVMParams",
    "EXACT_JITTER",
    "INDUCING_JITTER",
    "exact_nll_from_covariance",
    "exact_negative_log_likelihood",
    "sparse_negative_bound",
    "exact_covariance",
]

LOG_2PI = math.log(2.0 * math.pi)
# the N x N host factorisation is the one BLAS call big enough to profit from every core
HOST_BLAS_THREADS = all_cores()
EXACT_JITTER = 1e-8  # added to the noise variance on the diagonal, as GPy's exact inference does
# on K_mm, absolute, as GPy's VarDTC; a failed Cholesky gives NaN and the line search backs off
INDUCING_JITTER = 1e-8


class GPLVMParams(NamedTuple):
    """What the trainers optimise: latents X, kernel parameters beta and (sparse only) inducing Z."""

    latent: Float[Array, "N q"]
    kernel: KernelParams
    inducing: Float[Array, "M q"] | None


def exact_covariance(latent: Float[Array, "N q"], kernel: KernelParams) -> Float[Array, "N N"]:
    """K = K_f(X, X) + (sigma_n^2 + jitter) I."""
    count = latent.shape[0]
    diagonal = noise_variance(kernel) + EXACT_JITTER
    return ard_rbf_reverse(latent, latent, kernel) + diagonal * jnp.eye(count, dtype=latent.dtype)


def _cholesky_with_retry(covariance: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor (upper triangle left dirty), adding jitter on failure like GPy's jitchol."""
    factor, info = lapack.dpotrf(covariance, lower=1, clean=0)
    if info == 0:
        return factor
    jitter = float(np.mean(np.diag(covariance))) * 1e-6
    for _ in range(5):
        factor, info = lapack.dpotrf(
            covariance + jitter * np.eye(covariance.shape[0]), lower=1, clean=0
        )
        if info == 0:
            return factor
        jitter *= 10.0
    return None


@blas_threads(HOST_BLAS_THREADS)
def _host_logdet_alpha(covariance: np.ndarray, targets: np.ndarray):
    """log|K| and alpha = K^-1 Y on the host (NaN when K is not positive definite)."""
    covariance = np.asarray(covariance, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    factor = _cholesky_with_retry(covariance)
    if factor is None:
        return np.float64(np.nan), np.full_like(targets, np.nan)
    logdet = 2.0 * np.sum(np.log(np.diag(factor)))
    alpha, _ = lapack.dpotrs(factor, targets, lower=1)
    return np.float64(logdet), alpha


@blas_threads(HOST_BLAS_THREADS)
def _host_logdet_alpha_inverse(covariance: np.ndarray, targets: np.ndarray):
    """log|K|, alpha = K^-1 Y and K^-1 (potri: inverse from the Cholesky factor, N^3 in all)."""
    covariance = np.asarray(covariance, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    factor = _cholesky_with_retry(covariance)
    if factor is None:
        nan_inverse = np.full_like(covariance, np.nan)
        return np.float64(np.nan), np.full_like(targets, np.nan), nan_inverse
    logdet = 2.0 * np.sum(np.log(np.diag(factor)))
    alpha, _ = lapack.dpotrs(factor, targets, lower=1)
    inverse, _ = lapack.dpotri(factor, lower=1)
    lower = np.tril(inverse)
    inverse = lower + np.tril(inverse, -1).T
    return np.float64(logdet), alpha, inverse


def _logdet_alpha(covariance, targets):
    shapes = (
        jax.ShapeDtypeStruct((), jnp.float64),
        jax.ShapeDtypeStruct(targets.shape, jnp.float64),
    )
    return jax.pure_callback(
        _host_logdet_alpha, shapes, covariance, targets, vmap_method="sequential"
    )


def _logdet_alpha_inverse(covariance, targets):
    shapes = (
        jax.ShapeDtypeStruct((), jnp.float64),
        jax.ShapeDtypeStruct(targets.shape, jnp.float64),
        jax.ShapeDtypeStruct(covariance.shape, jnp.float64),
    )
    return jax.pure_callback(
        _host_logdet_alpha_inverse, shapes, covariance, targets, vmap_method="sequential"
    )


def _nll_value(logdet, alpha, targets):
    count, outputs = targets.shape
    return 0.5 * (count * outputs * LOG_2PI + outputs * logdet + jnp.sum(alpha * targets))


HOST_LAPACK_MIN_SIZE = 1024  # from this N on, LAPACK on the host beats XLA's in-graph Cholesky


def _device_logdet_alpha(covariance, targets):
    chol = jnp.linalg.cholesky(covariance)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(chol)))
    return logdet, jax.scipy.linalg.cho_solve((chol, True), targets), chol


@jax.custom_vjp
def exact_nll_from_covariance(
    covariance: Float[Array, "N N"], targets: Float[Array, "N D"]
) -> Float[Array, ""]:
    """-log N(Y | 0, K) summed over the D independent columns (all constants included).

    Small problems (Algorithm 1's subsets, tests) factorise in-graph; large ones on the host.
    """
    if covariance.shape[0] < HOST_LAPACK_MIN_SIZE:
        logdet, alpha, _ = _device_logdet_alpha(covariance, targets)
    else:
        logdet, alpha = _logdet_alpha(covariance, targets)
    return _nll_value(logdet, alpha, targets)


def _exact_nll_forward(covariance, targets):
    if covariance.shape[0] < HOST_LAPACK_MIN_SIZE:
        logdet, alpha, chol = _device_logdet_alpha(covariance, targets)
        eye = jnp.eye(covariance.shape[0], dtype=covariance.dtype)
        inverse = jax.scipy.linalg.cho_solve((chol, True), eye)
    else:
        logdet, alpha, inverse = _logdet_alpha_inverse(covariance, targets)
    return _nll_value(logdet, alpha, targets), (alpha, inverse)


def _exact_nll_backward(residuals, cotangent):
    alpha, inverse = residuals
    outputs = alpha.shape[1]
    d_covariance = 0.5 * (outputs * inverse - alpha @ alpha.T)
    return cotangent * d_covariance, cotangent * alpha


exact_nll_from_covariance.defvjp(_exact_nll_forward, _exact_nll_backward)


def exact_negative_log_likelihood(
    params: GPLVMParams, targets: Float[Array, "N D"]
) -> Float[Array, ""]:
    """Exact GPLVM objective -log p(Y | X, beta) (Lawrence 2005; paper Sec. 3.1.2)."""
    return exact_nll_from_covariance(exact_covariance(params.latent, params.kernel), targets)


class SparseFactors(NamedTuple):
    """Intermediate factors of the Titsias bound, reused by the decoder."""

    chol_inducing: Float[Array, "M M"]  # L_m, K_mm = L_m L_m^T
    chol_b: Float[Array, "M M"]  # L_B, B = I + A A^T, A = L_m^-1 K_mn / sigma_n
    projected_targets: Float[Array, "M D"]  # c = L_B^-1 A Y / sigma_n
    trace_projection: Float[Array, ""]  # tr(A A^T) = tr(Q_nn) / sigma_n^2


def inducing_covariance(inducing: Float[Array, "M q"], kernel: KernelParams) -> Float[Array, "M M"]:
    """K_mm plus GPy's jitter."""
    count = inducing.shape[0]
    return ard_rbf_reverse(inducing, inducing, kernel) + INDUCING_JITTER * jnp.eye(
        count, dtype=inducing.dtype
    )


def sparse_factors(params: GPLVMParams, targets: Float[Array, "N D"]) -> SparseFactors:
    """L_m, L_B, c and tr(A A^T) of the bound.

    Only two products touch all N points, Phi = K_mn K_nm (one M x N x M GEMM, GPy's psi2) and
    K_mn Y; everything after is M x M. This avoids the (M x M) \\ (M x N) triangular solve of the
    textbook form, which XLA runs far slower than a GEMM (and autodiff doubles).
    """
    noise = noise_variance(params.kernel)
    chol_inducing = jnp.linalg.cholesky(inducing_covariance(params.inducing, params.kernel))
    cross = ard_rbf_reverse(params.inducing, params.latent, params.kernel)
    psi2 = cross @ cross.T
    left = solve_triangular(chol_inducing, psi2, lower=True)
    whitened = solve_triangular(chol_inducing, left.T, lower=True)  # L_m^-1 Phi L_m^-T
    whitened = 0.5 * (whitened + whitened.T)
    count = params.inducing.shape[0]
    chol_b = jnp.linalg.cholesky(jnp.eye(count, dtype=cross.dtype) + whitened / noise)
    projected = solve_triangular(chol_inducing, cross @ targets, lower=True)
    projected_targets = solve_triangular(chol_b, projected, lower=True) / noise
    return SparseFactors(chol_inducing, chol_b, projected_targets, jnp.trace(whitened) / noise)


def sparse_negative_bound(params: GPLVMParams, targets: Float[Array, "N D"]) -> Float[Array, ""]:
    """Negative Titsias bound, an upper bound on the exact NLL at the same (X, beta)."""
    factors = sparse_factors(params, targets)
    count, outputs = targets.shape
    noise = noise_variance(params.kernel)
    trace_knn = count * signal_variance(params.kernel)
    bound = (
        -0.5 * count * outputs * (LOG_2PI + jnp.log(noise))
        - outputs * jnp.sum(jnp.log(jnp.diag(factors.chol_b)))
        - 0.5 * jnp.sum(targets * targets) / noise
        + 0.5 * jnp.sum(factors.projected_targets**2)
        - 0.5 * outputs * trace_knn / noise
        + 0.5 * outputs * factors.trace_projection
    )
    return -bound
