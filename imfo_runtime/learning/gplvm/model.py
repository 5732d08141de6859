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

Exact models also get an inference cache (`inference_cache`), built on first use and kept per model
object: every training latent's local factor L_i^-1 (N x m x m, the same factor decoding would
otherwise refactorise per query) and the training reconstruction mu(X) = K alpha (projection's
start). It is keyed on the identity of the model's arrays (held by weak references, evicted when
they are freed), so a model with any array replaced gets its own; least recently used entries
are dropped beyond `INFERENCE_CACHE_BYTES`.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm.kernel import KernelParams, ard_rbf, noise_variance
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    PaddedTargets,
    exact_covariance,
    logdet_alpha,
    sparse_factors,
)
from imfo_runtime.precision import require_float64

__all__ = [
    "GPLVM",
    "LOCAL_VARIANCE_NEIGHBOURS",
    "build_gplvm",
    "neighbour_table",
    "gplvm_params",
    "gplvm_to_arrays",
    "gplvm_from_arrays",
    "InferenceCache",
    "LocalFactor",
    "inference_cache",
    "local_factor",
    "INFERENCE_CACHE_BYTES",
    "INFERENCE_CACHE_STATS",
]

LOCAL_VARIANCE_NEIGHBOURS = 96
INFERENCE_CACHE_BYTES = 1 << 30  # all cached models together; a model beyond it is not cached
# builds and hits, for tests and benches
INFERENCE_CACHE_STATS = {"builds": 0, "hits": 0}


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
    data: Float[Array, "N D"] | PaddedTargets,
    *,
    data_mean: Float[np.ndarray | Array, " D"],
    data_std: Float[np.ndarray | Array, " D"],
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
    data: Float[Array, "N D"] | PaddedTargets,
    *,
    data_mean: Float[np.ndarray | Array, " D"],
    data_std: Float[np.ndarray | Array, " D"],
) -> GPLVM:
    """The decode factors, in one jitted call (op by op it spent ~2 s compiling small kernels)."""
    if params.inducing is None:
        # (exact models are never fitted on padded rows: PaddedTargets is the sparse path's)
        _, alpha = logdet_alpha(exact_covariance(params.latent, params.kernel),
                                data)  # type: ignore[arg-type]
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
        data=data,  # type: ignore[arg-type]  # PaddedTargets for a moment: fit.py puts the rows back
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
    require_float64("gplvm_from_arrays")
    kernel = KernelParams(*(jnp.asarray(arrays[f"kernel_{name}"]) for name in _KERNEL_FIELDS))
    values: dict[str, Any] = {
        name: (jnp.asarray(arrays[name]) if name in arrays else None) for name in _ARRAY_FIELDS
    }
    return GPLVM(kernel=kernel, **values)


class LocalFactor(NamedTuple):
    """Training latents near a point and the inverse Cholesky factor of their noisy covariance."""

    points: Float[Array, "m q"]
    inverse_chol: Float[Array, "m m"]  # L^-1 with L L^T = K_local + sigma_n^2 I


def local_factor(
    latent: Float[Array, "N q"], kernel: KernelParams, index: Int[Array, " m"]
) -> LocalFactor:
    """The local factor of the training latents `index` (one m x m Cholesky and inverse)."""
    local = latent[index]
    covariance = ard_rbf(local, local, kernel)
    eye = jnp.eye(local.shape[0], dtype=local.dtype)
    chol = jnp.linalg.cholesky(covariance + noise_variance(kernel) * eye)
    return LocalFactor(local, solve_triangular(chol, eye, lower=True))


class InferenceCache(NamedTuple):
    """What exact-model inference needs that depends on the trained model only.

    Attributes:
        factors: the local factor of every training latent's neighbour-table row
            (points (N, m, q), inverse_chol (N, m, m)).
        reconstruction: mu(X) = K(X, X) alpha, the decoded training latents (N, D), standardised.
    """

    factors: LocalFactor
    reconstruction: Float[Array, "N D"]


@jax.jit
def _build_cache(model: GPLVM) -> InferenceCache:
    # lax.map, one factor at a time (see project._local_factors: batched LAPACK deadlocks on two
    # threads); the same ops as decoding's per-query factor, so the factors are the same numbers
    factors = jax.lax.map(
        lambda index: local_factor(model.latent, model.kernel, index), model.neighbour_table
    )
    reconstruction = jax.lax.map(
        lambda row: ard_rbf(row[None, :], model.latent, model.kernel)[0] @ model.decode_weights,
        model.latent,
        batch_size=256,
    )
    return InferenceCache(factors, reconstruction)


_CACHE: OrderedDict[tuple[int, ...], tuple[tuple[weakref.ref[Any], ...], InferenceCache, int]] = (
    OrderedDict()
)


def _keyed_arrays(model: GPLVM) -> tuple[Any, ...]:
    kernel = model.kernel
    return (
        model.latent,
        model.data,
        model.decode_weights,
        model.neighbour_table,
        kernel.log_lengthscales,
        kernel.log_signal_variance,
        kernel.log_noise_variance,
    )


def inference_cache(model: GPLVM) -> InferenceCache | None:
    """The model's inference cache, built on first use; None where it cannot be kept.

    None for sparse models, models without a neighbour table, traced models (inside someone
    else's jit/vmap) and models whose cache would not fit `INFERENCE_CACHE_BYTES`: callers then
    take the uncached path, which gives the same numbers.

    Args:
        model: a fitted GPLVM.

    Returns:
        The cache, or None.
    """
    if model.inducing is not None or model.neighbour_table is None:
        return None
    arrays = _keyed_arrays(model)
    if any(isinstance(array, jax.core.Tracer) for array in arrays):
        return None
    key = tuple(id(array) for array in arrays)
    entry = _CACHE.get(key)
    if entry is not None and all(ref() is array for ref, array in zip(entry[0], arrays, strict=True)):
        _CACHE.move_to_end(key)
        INFERENCE_CACHE_STATS["hits"] += 1
        return entry[1]
    count, neighbours = model.neighbour_table.shape
    size = 8 * count * (neighbours * neighbours + neighbours * model.latent.shape[1])
    size += 8 * count * model.data.shape[1]
    if size > INFERENCE_CACHE_BYTES:
        return None
    try:
        refs = tuple(weakref.ref(array) for array in arrays)
    except TypeError:  # e.g. a plain float in the pytree: nothing to key the cache on
        return None
    cache = _build_cache(model)
    INFERENCE_CACHE_STATS["builds"] += 1
    _CACHE[key] = (refs, cache, size)
    weakref.finalize(arrays[0], _CACHE.pop, key, None)
    while sum(item[2] for item in _CACHE.values()) > INFERENCE_CACHE_BYTES:
        _CACHE.popitem(last=False)
    return cache
