"""ARD squared-exponential (RBF) kernel with Gaussian noise: the GPLVM's covariance (the paper's beta).

Parameters are kept in log space so that every optimiser step stays in the valid (positive) region.
The GPLVMs run in float64: the entry points switch JAX to it (`imfo_runtime.enable_float64()`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

SQUARED_DISTANCE_CUTOFF = 138.0  # exp(-69) ~ 1e-30

__all__ = [
    "SQUARED_DISTANCE_CUTOFF",
    "KernelParams",
    "init_kernel_params",
    "ard_rbf",
    "ard_rbf_reverse",
    "ard_rbf_diag",
    "scaled_squared_distances",
    "lengthscales",
    "signal_variance",
    "noise_variance",
]


class KernelParams(NamedTuple):
    """Kernel hyper-parameters beta, in log space.

    Attributes:
        log_lengthscales: one log lengthscale per latent dimension (ARD), shape (q,).
        log_signal_variance: log of the RBF amplitude sigma_f^2, shape ().
        log_noise_variance: log of the Gaussian noise variance sigma_n^2, shape ().
    """

    log_lengthscales: Float[Array, " q"]
    log_signal_variance: Float[Array, ""]
    log_noise_variance: Float[Array, ""]


def init_kernel_params(
    latent_dim: int,
    *,
    lengthscale: float = 1.0,
    signal_variance: float = 1.0,
    noise_variance: float = 0.1,
) -> KernelParams:
    """Kernel parameters with the given starting values (natural units, converted to logs)."""
    return KernelParams(
        log_lengthscales=jnp.full((latent_dim,), jnp.log(lengthscale), dtype=jnp.float64),
        log_signal_variance=jnp.asarray(jnp.log(signal_variance), dtype=jnp.float64),
        log_noise_variance=jnp.asarray(jnp.log(noise_variance), dtype=jnp.float64),
    )


def lengthscales(params: KernelParams) -> Float[Array, " q"]:
    """Lengthscales in latent units."""
    return jnp.exp(params.log_lengthscales)


def signal_variance(params: KernelParams) -> Float[Array, ""]:
    """RBF amplitude sigma_f^2."""
    return jnp.exp(params.log_signal_variance)


def noise_variance(params: KernelParams) -> Float[Array, ""]:
    """Gaussian noise variance sigma_n^2."""
    return jnp.exp(params.log_noise_variance)


def scaled_squared_distances(
    x1: Float[Array, "n1 q"], x2: Float[Array, "n2 q"], params: KernelParams
) -> Float[Array, "n1 n2"]:
    """Squared distances after dividing each latent axis by its lengthscale.

    Uses |a|^2 + |b|^2 - 2 a.b (one matmul instead of an (n1, n2, q) difference tensor, which
    keeps the exact model's N x N autodiff cheap); clipped at 0 against round-off.
    """
    inverse_scale = jnp.exp(-params.log_lengthscales)
    a = x1 * inverse_scale
    b = x2 * inverse_scale
    squared = jnp.sum(a * a, axis=-1)[:, None] + jnp.sum(b * b, axis=-1)[None, :] - 2.0 * (a @ b.T)
    return jnp.maximum(squared, 0.0)


def ard_rbf(
    x1: Float[Array, "n1 q"], x2: Float[Array, "n2 q"], params: KernelParams
) -> Float[Array, "n1 n2"]:
    """k(x, x') = sigma_f^2 exp(-0.5 sum_k (x_k - x'_k)^2 / l_k^2), noise not included.

    Values below exp(-0.5 * SQUARED_DISTANCE_CUTOFF) (about 1e-30) are set to exactly 0: once the
    lengthscales shrink, most entries would otherwise be subnormal floats, and the GEMMs and
    Cholesky factorisations over them run 10-20x slower on x86 CPUs.
    """
    squared = scaled_squared_distances(x1, x2, params)
    near = squared < SQUARED_DISTANCE_CUTOFF
    value = jnp.exp(-0.5 * jnp.minimum(squared, SQUARED_DISTANCE_CUTOFF))
    return signal_variance(params) * jnp.where(near, value, 0.0)


@jax.custom_vjp
def ard_rbf_reverse(
    x1: Float[Array, "n1 q"], x2: Float[Array, "n2 q"], params: KernelParams
) -> Float[Array, "n1 n2"]:
    """`ard_rbf` with a hand-written reverse-mode gradient, for the training objectives.

    With W = G o K (G the cotangent), the gradients are a few matmuls:
        dx1 = (W x2 - rowsum(W) x1) / l^2,   dx2 = (W^T x1 - colsum(W) x2) / l^2,
        d log l_k = sum_ij W_ij (x1_ik - x2_jk)^2 / l_k^2,   d log sigma_f^2 = sum W,
    about 3x cheaper than autodiff through the distance expansion, exp and cut-off (the N x N
    kernel of the exact model: 450 ms -> ~0.1 s). Not forward-differentiable: projection (which
    takes Hessians) uses `ard_rbf`.
    """
    return ard_rbf(x1, x2, params)


def _ard_rbf_forward(x1, x2, params):
    kernel = ard_rbf(x1, x2, params)
    return kernel, (x1, x2, params, kernel)


def _ard_rbf_backward(residuals, cotangent):
    x1, x2, params, kernel = residuals
    weights = cotangent * kernel
    inverse_square = jnp.exp(-2.0 * params.log_lengthscales)
    rows = jnp.sum(weights, axis=1)
    columns = jnp.sum(weights, axis=0)
    weights_x2 = weights @ x2
    d_x1 = (weights_x2 - rows[:, None] * x1) * inverse_square
    d_x2 = (weights.T @ x1 - columns[:, None] * x2) * inverse_square
    spread = rows @ (x1 * x1) + columns @ (x2 * x2) - 2.0 * jnp.sum(x1 * weights_x2, axis=0)
    d_params = KernelParams(
        log_lengthscales=spread * inverse_square,
        log_signal_variance=jnp.sum(weights),
        log_noise_variance=jnp.zeros_like(params.log_noise_variance),
    )
    return d_x1, d_x2, d_params


ard_rbf_reverse.defvjp(_ard_rbf_forward, _ard_rbf_backward)


def ard_rbf_diag(x: Float[Array, "n q"], params: KernelParams) -> Float[Array, " n"]:
    """The kernel's diagonal k(x_i, x_i) = sigma_f^2."""
    return jnp.full((x.shape[0],), signal_variance(params), dtype=x.dtype)
