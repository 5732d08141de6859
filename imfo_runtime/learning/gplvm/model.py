"""The trained GPLVM as one pytree, with the factors decoding needs cached at build time.

Decoding never refactorises the training covariance:
- sparse model (inducing Z): mean(x) = k(x, Z) W with W = sigma^-2 Sigma K_mn Y, and
  var(x) = sigma_f^2 - k(x, Z) V k(Z, x) with V = K_mm^-1 - Sigma, Sigma = (K_mm + sigma^-2 K_mn K_nm)^-1
  (Titsias' predictive);
- exact model: mean(x) = k(x, X) alpha, alpha = K^-1 Y (one Cholesky at build time); the variance is
  conditioned on m = `LOCAL_VARIANCE_NEIGHBOURS` training points near x, an upper bound of the exact
  variance (conditioning on fewer points never lowers it) that is tight for an RBF kernel, O(m^3)
  per query instead of O(N^2). The neighbours are those of x's nearest training latent, from a
  table built once (N x m indices, nearest in the kernel's lengthscale-scaled metric): an argmin
  per query instead of a top-k over N.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm.kernel import KernelParams
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    _logdet_alpha,
    exact_covariance,
    sparse_factors,
)

__all__ = [
    "GPLVM",
    "LOCAL_VARIANCE_NEIGHBOURS",
    "build_gplvm",
    "neighbour_table",
    "gplvm_params",
    "gplvm_to_arrays",
    "gplvm_from_arrays",
]

LOCAL_VARIANCE_NEIGHBOURS = 96


class GPLVM(NamedTuple):
    """A fitted GPLVM (a JAX pytree; `inducing` and `decode_variance` are None for exact models).

    Attributes:
        latent: training latents X, (N, q).
        kernel: kernel parameters beta (log lengthscales (q,), log signal and noise variance).
        inducing: inducing inputs Z (M, q) of a sparse model, None for an exact one.
        data_mean: per-column mean of the training data, (D,) in original units.
        data_std: per-column standard deviation (1 where a column is constant), (D,).
        data: the training data standardised, (N, D).
        decode_weights: W (M, D) for sparse models, alpha = K^-1 Y (N, D) for exact ones.
        decode_variance: V = K_mm^-1 - Sigma (M, M) for sparse models, None for exact ones.
        neighbour_table: for exact models, the m training latents nearest to each training latent
            (N, m), nearest first; None for sparse ones.
    """

    latent: Float[Array, "N q"]
    kernel: KernelParams
    inducing: Float[Array, "M q"] | None
    data_mean: Float[Array, " D"]
    data_std: Float[Array, " D"]
    data: Float[Array, "N D"]
    decode_weights: Float[Array, "K D"]
    decode_variance: Float[Array, "M M"] | None
    neighbour_table: Int[Array, "N m"] | None = None

    @property
    def is_sparse(self) -> bool:
        """Whether the model is the inducing-point (Titsias) one."""
        return self.inducing is not None


def gplvm_params(model: GPLVM) -> GPLVMParams:
    """The trainable parameters of a model (for warm starts and objective evaluation)."""
    return GPLVMParams(model.latent, model.kernel, model.inducing)


def neighbour_table(params: GPLVMParams, *, neighbours: int) -> np.ndarray:
    """(N, m) indices of each training latent's nearest training latents (lengthscale-scaled)."""
    scaled = np.asarray(params.latent) * np.exp(-np.asarray(params.kernel.log_lengthscales))
    squared = np.sum(scaled**2, 1)[:, None] + np.sum(scaled**2, 1)[None, :] - 2 * scaled @ scaled.T
    count = min(neighbours, scaled.shape[0])
    nearest = np.argpartition(squared, count - 1, axis=1)[:, :count]
    order = np.argsort(np.take_along_axis(squared, nearest, axis=1), axis=1, kind="stable")
    return np.take_along_axis(nearest, order, axis=1).astype(np.int32)


def build_gplvm(
    params: GPLVMParams,
    data: Float[Array, "N D"],
    *,
    data_mean: Float[Array, " D"],
    data_std: Float[Array, " D"],
) -> GPLVM:
    """Assemble a model from trained parameters and cache its decode factors."""
    model = _build_factors(params, data, data_mean=data_mean, data_std=data_std)
    if params.inducing is None:
        table = neighbour_table(params, neighbours=LOCAL_VARIANCE_NEIGHBOURS)
        model = model._replace(neighbour_table=jnp.asarray(table))
    return model


@jax.jit
def _build_factors(
    params: GPLVMParams,
    data: Float[Array, "N D"],
    *,
    data_mean: Float[Array, " D"],
    data_std: Float[Array, " D"],
) -> GPLVM:
    """The decode factors, in one jitted call (op by op it spent ~2 s compiling small kernels)."""
    if params.inducing is None:
        _, alpha = _logdet_alpha(exact_covariance(params.latent, params.kernel), data)
        weights, variance = alpha, None
    else:
        factors = sparse_factors(params, data)
        chol_m, chol_b = factors.chol_inducing, factors.chol_b
        # W = L_m^-T L_B^-T c ;  V = L_m^-T (I - B^-1) L_m^-1
        weights = solve_triangular(
            chol_m.T,
            solve_triangular(chol_b.T, factors.projected_targets, lower=False),
            lower=False,
        )
        count = chol_m.shape[0]
        eye = jnp.eye(count, dtype=data.dtype)
        b_inverse_root = solve_triangular(chol_b, eye, lower=True)
        middle = eye - b_inverse_root.T @ b_inverse_root
        chol_m_inverse = solve_triangular(chol_m, eye, lower=True)
        variance = chol_m_inverse.T @ middle @ chol_m_inverse
        variance = 0.5 * (variance + variance.T)
    return GPLVM(
        latent=params.latent,
        kernel=params.kernel,
        inducing=params.inducing,
        data_mean=jnp.asarray(data_mean),
        data_std=jnp.asarray(data_std),
        data=data,
        decode_weights=weights,
        decode_variance=variance,
    )


_ARRAY_FIELDS = (
    "latent",
    "inducing",
    "data_mean",
    "data_std",
    "data",
    "decode_weights",
    "decode_variance",
    "neighbour_table",
)
_KERNEL_FIELDS = KernelParams._fields


def gplvm_to_arrays(model: GPLVM) -> dict[str, np.ndarray]:
    """Plain numpy arrays of a model (for npz files without pickle); None fields are left out."""
    arrays = {
        name: np.asarray(getattr(model, name))
        for name in _ARRAY_FIELDS
        if getattr(model, name) is not None
    }
    for name in _KERNEL_FIELDS:
        arrays[f"kernel_{name}"] = np.asarray(getattr(model.kernel, name))
    return arrays


def gplvm_from_arrays(arrays: dict[str, np.ndarray]) -> GPLVM:
    """Inverse of `gplvm_to_arrays` (missing `inducing` / `decode_variance` mean an exact model)."""
    kernel = KernelParams(*(jnp.asarray(arrays[f"kernel_{name}"]) for name in _KERNEL_FIELDS))
    values = {
        name: (jnp.asarray(arrays[name]) if name in arrays else None) for name in _ARRAY_FIELDS
    }
    return GPLVM(kernel=kernel, **values)
