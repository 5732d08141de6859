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
kernel construction. The sparse bound costs O(N M^2); on plain targets it is differentiated by
autodiff (the original graph, kept for the default data), on `PaddedTargets` (bucketed large N)
its O(N) part, `psi_statistics`, has a hand-written VJP and masks the padded rows.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float
from scipy.linalg import lapack

from imfo_runtime.learning.gplvm.blas import all_cores, blas_threads
from imfo_runtime.learning.gplvm.kernel import (
    SQUARED_DISTANCE_CUTOFF,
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
    "psi_statistics",
    "psi_kernel",
    "PaddedTargets",
    "padded_targets",
    "exact_covariance",
    "logdet_alpha",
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
def _host_logdet_alpha(covariance: np.ndarray | Array, targets: np.ndarray | Array
                       ) -> tuple[np.float64, np.ndarray]:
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
def _host_logdet_alpha_inverse(covariance: np.ndarray | Array, targets: np.ndarray | Array
                               ) -> tuple[np.float64, np.ndarray, np.ndarray]:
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


def logdet_alpha(covariance: Float[jax.Array, "N N"], targets: Float[jax.Array, "N D"]
                 ) -> tuple[jax.Array, jax.Array]:
    """log|K| and alpha = K^-1 Y by a host Cholesky (LAPACK through a pure callback).

    Args:
        covariance: (N, N) the SPD covariance K.
        targets: (N, D) the right-hand sides Y.

    Returns:
        () log|K| and (N, D) alpha, both float64.
    """
    shapes = (
        jax.ShapeDtypeStruct((), jnp.float64),
        jax.ShapeDtypeStruct(targets.shape, jnp.float64),
    )
    return jax.pure_callback(
        _host_logdet_alpha, shapes, covariance, targets, vmap_method="sequential"
    )


def _logdet_alpha_inverse(covariance: Array, targets: Array) -> tuple[Array, Array, Array]:
    shapes = (
        jax.ShapeDtypeStruct((), jnp.float64),
        jax.ShapeDtypeStruct(targets.shape, jnp.float64),
        jax.ShapeDtypeStruct(covariance.shape, jnp.float64),
    )
    return jax.pure_callback(
        _host_logdet_alpha_inverse, shapes, covariance, targets, vmap_method="sequential"
    )


def _nll_value(logdet: Array, alpha: Array, targets: Array) -> Array:
    count, outputs = targets.shape
    return 0.5 * (count * outputs * LOG_2PI + outputs * logdet + jnp.sum(alpha * targets))


HOST_LAPACK_MIN_SIZE = 1024  # from this N on, LAPACK on the host beats XLA's in-graph Cholesky


def _device_logdet_alpha(covariance: Array, targets: Array) -> tuple[Array, Array, Array]:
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
        logdet, alpha = logdet_alpha(covariance, targets)
    return _nll_value(logdet, alpha, targets)


def _exact_nll_forward(covariance: Array, targets: Array) -> tuple[Array, tuple[Array, Array]]:
    if covariance.shape[0] < HOST_LAPACK_MIN_SIZE:
        logdet, alpha, chol = _device_logdet_alpha(covariance, targets)
        eye = jnp.eye(covariance.shape[0], dtype=covariance.dtype)
        inverse = jax.scipy.linalg.cho_solve((chol, True), eye)
    else:
        logdet, alpha, inverse = _logdet_alpha_inverse(covariance, targets)
    return _nll_value(logdet, alpha, targets), (alpha, inverse)


def _exact_nll_backward(residuals: tuple[Array, Array], cotangent: Array) -> tuple[Array, Array]:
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


class PaddedTargets(NamedTuple):
    """Targets padded to a bucket size, with the mask saying which rows are real.

    `values_t` is `values` transposed, made once on the host: the VJP's G_P Y^T product with an
    in-graph transpose ran 2x slower on XLA's CPU backend.
    """

    values: Float[Array, "N D"]  # padded rows zero
    values_t: Float[Array, "D N"]
    mask: Float[Array, " N"]  # 1.0 real, 0.0 padding

    @property
    def dtype(self) -> np.dtype[Any]:
        """The values' dtype (`model._build_factors` reads `data.dtype`)."""
        return self.values.dtype


def padded_targets(targets: Float[np.ndarray, "N D"], size: int) -> PaddedTargets:
    """`targets` padded with zero rows to `size` rows, with its mask.

    Args:
        targets: (N, D) standardised rows.
        size: padded row count, >= N.

    Returns:
        The padded targets (float64 device arrays).
    """
    rows = np.asarray(targets, dtype=np.float64)
    if size < rows.shape[0]:
        raise ValueError(f"size: {size} is below the {rows.shape[0]} rows to pad")
    values = np.zeros((size, rows.shape[1]))
    values[: rows.shape[0]] = rows
    mask = np.zeros((size,))
    mask[: rows.shape[0]] = 1.0
    return PaddedTargets(jnp.asarray(values), jnp.asarray(np.ascontiguousarray(values.T)),
                         jnp.asarray(mask))


def psi_kernel(
    inducing: Float[Array, "M q"], latent: Float[Array, "N q"], kernel: KernelParams
) -> Float[Array, "M N"]:
    """`ard_rbf(inducing, latent, kernel)` with the squared distances summed from broadcast
    differences, one term per latent axis: XLA fuses them with the exp into one pass over the
    M x N values (4.7 vs 17 ms for the distances at 100 x 30720; the q = 2 matmul of the
    |a|^2 + |b|^2 - 2 a.b form runs slowly on its CPU backend), and they are exact, not a
    difference of large terms. Same cut-off to exact zeros as `ard_rbf`."""
    inverse_scale = jnp.exp(-kernel.log_lengthscales)
    a = inducing * inverse_scale
    b = latent * inverse_scale
    squared = sum((a[:, k, None] - b[None, :, k]) ** 2 for k in range(a.shape[1]))
    near = squared < SQUARED_DISTANCE_CUTOFF
    value = jnp.exp(-0.5 * jnp.minimum(squared, SQUARED_DISTANCE_CUTOFF))
    return signal_variance(kernel) * jnp.where(near, value, 0.0)


@jax.custom_vjp
def psi_statistics(
    inducing: Float[Array, "M q"],
    latent: Float[Array, "N q"],
    kernel: KernelParams,
    targets_t: Float[Array, "D N"],
    mask: Float[Array, " N"],
) -> tuple[Float[Array, "M M"], Float[Array, "M D"]]:
    """Phi = K_mn diag(mask) K_nm (GPy's psi2) and P = K_mn diag(mask) Y, the only O(N) parts.

    A row with mask 0 (bucket padding) contributes exactly nothing: its kernel column is
    multiplied by 0 before either product, so its latent gets an exactly zero gradient.
    The hand-written VJP forms d K = (G + G^T) K m + G_P Y^T with one M x M x N GEMM and the
    kernel's gradient from W = d K o K with row and column sums as matrix products (XLA's CPU
    reduction over the long axis of an M x N array took 27 ms at N = 30000, a dot 0.6 ms).
    """
    cross = psi_kernel(inducing, latent, kernel) * mask[None, :]
    return cross @ cross.T, cross @ targets_t.T


# the residuals of psi_statistics' VJP: (inducing, latent, kernel, targets_t, mask, psi kernel)
_PsiResiduals = tuple[Array, Array, KernelParams, Array, Array, Array]


def _psi_forward(inducing: Array, latent: Array, kernel: KernelParams, targets_t: Array,
                 mask: Array) -> tuple[tuple[Array, Array], _PsiResiduals]:
    values = psi_kernel(inducing, latent, kernel)
    cross = values * mask[None, :]
    outputs = (cross @ cross.T, cross @ targets_t.T)
    return outputs, (inducing, latent, kernel, targets_t, mask, values)


def _psi_backward(residuals: _PsiResiduals, cotangents: tuple[Array, Array]
                  ) -> tuple[Array, Array, KernelParams, Array, Array]:
    inducing, latent, kernel, targets_t, mask, values = residuals
    d_psi2, d_psi1y = cotangents
    cross = values * mask[None, :]
    d_cross = (d_psi2 + d_psi2.T) @ cross + d_psi1y @ targets_t
    weights = d_cross * cross  # = d K o K, zero on padded columns
    dim = latent.shape[1]
    ones_n = jnp.ones((latent.shape[0], 1), latent.dtype)
    ones_m = jnp.ones((inducing.shape[0], 1), latent.dtype)
    by_latent = weights @ jnp.concatenate([latent, ones_n], axis=1)  # (M, q+1): W X | rows
    by_inducing = jnp.concatenate([inducing, ones_m], axis=1).T @ weights  # (q+1, N): Z^T W | cols
    weights_x, rows = by_latent[:, :dim], by_latent[:, dim]
    weights_z, columns = by_inducing[:dim].T, by_inducing[dim]
    inverse_square = jnp.exp(-2.0 * kernel.log_lengthscales)
    d_inducing = (weights_x - rows[:, None] * inducing) * inverse_square
    d_latent = (weights_z - columns[:, None] * latent) * inverse_square
    spread = (rows @ (inducing * inducing) + columns @ (latent * latent)
              - 2.0 * jnp.sum(inducing * weights_x, axis=0))
    d_kernel = KernelParams(
        log_lengthscales=spread * inverse_square,
        log_signal_variance=jnp.sum(rows),
        log_noise_variance=jnp.zeros_like(kernel.log_noise_variance),
    )
    d_targets_t = d_psi1y.T @ cross
    d_mask = ones_m[:, 0] @ (d_cross * values)
    return d_inducing, d_latent, d_kernel, d_targets_t, d_mask


psi_statistics.defvjp(_psi_forward, _psi_backward)


def sparse_factors(
    params: GPLVMParams, targets: Float[Array, "N D"] | PaddedTargets
) -> SparseFactors:
    """L_m, L_B, c and tr(A A^T) of the bound.

    Only two products touch all N points, Phi = K_mn K_nm (one M x N x M GEMM, GPy's psi2) and
    K_mn Y; everything after is M x M. This avoids the (M x M) \\ (M x N) triangular solve of
    the textbook form, which XLA runs far slower than a GEMM (and autodiff doubles).

    Without a mask the products are autodiffed through `ard_rbf_reverse`, exactly the graph the
    default fits (N ~ 3000) were made with: their Adam runs are chaotic, and a gradient that
    differs in the last bits (the same maths, summed in another order) moves the final bound by
    0.2-5 %. With a mask (the bucketed large-data path of `fit`) they go through
    `psi_statistics` and its cheaper hand-written VJP.

    Args:
        params: latents, kernel and inducing inputs.
        targets: (N, D) standardised data, or `PaddedTargets` (rows padded, with their mask).

    Returns:
        The factors.
    """
    noise = noise_variance(params.kernel)
    chol_inducing = jnp.linalg.cholesky(inducing_covariance(params.inducing, params.kernel))
    if isinstance(targets, PaddedTargets):
        psi2, psi1y = psi_statistics(
            params.inducing, params.latent, params.kernel, targets.values_t, targets.mask
        )
    else:  # the original graph, kept op for op (see the docstring)
        cross = ard_rbf_reverse(params.inducing, params.latent, params.kernel)
        psi2, psi1y = cross @ cross.T, cross @ targets
    left = solve_triangular(chol_inducing, psi2, lower=True)
    whitened = solve_triangular(chol_inducing, left.T, lower=True)  # L_m^-1 Phi L_m^-T
    whitened = 0.5 * (whitened + whitened.T)
    count = params.inducing.shape[0]
    chol_b = jnp.linalg.cholesky(jnp.eye(count, dtype=psi2.dtype) + whitened / noise)
    projected = solve_triangular(chol_inducing, psi1y, lower=True)
    projected_targets = solve_triangular(chol_b, projected, lower=True) / noise
    return SparseFactors(chol_inducing, chol_b, projected_targets, jnp.trace(whitened) / noise)


def sparse_negative_bound(
    params: GPLVMParams, targets: Float[Array, "N D"] | PaddedTargets
) -> Float[Array, ""]:
    """Negative Titsias bound, an upper bound on the exact NLL at the same (X, beta).

    Args:
        params: latents, kernel and inducing inputs.
        targets: (N, D) standardised data, or `PaddedTargets`: then only the real rows count
            (a padded row adds exactly nothing; its latent is not used).

    Returns:
        The negative bound.
    """
    factors = sparse_factors(params, targets)
    if isinstance(targets, PaddedTargets):
        outputs = targets.values.shape[1]
        count = jnp.sum(targets.mask)
        squares = jnp.sum(targets.values * targets.values)
    else:
        count, outputs = targets.shape
        squares = jnp.sum(targets * targets)
    noise = noise_variance(params.kernel)
    trace_knn = count * signal_variance(params.kernel)
    bound = (
        -0.5 * count * outputs * (LOG_2PI + jnp.log(noise))
        - outputs * jnp.sum(jnp.log(jnp.diag(factors.chol_b)))
        - 0.5 * squares / noise
        + 0.5 * jnp.sum(factors.projected_targets**2)
        - 0.5 * outputs * trace_knn / noise
        + 0.5 * outputs * factors.trace_projection
    )
    return -bound
