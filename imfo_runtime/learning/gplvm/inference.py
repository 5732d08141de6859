"""Cached inference paths of exact GPLVMs: decoding and projection with the model's inference cache.

See `project` (module docstring) for what they compute and `model.inference_cache` for the cache;
`project.decode_standardised` / `project.project_standardised` dispatch here (`project` imports this module; the numerics both share live in `predictive`). Batches are padded
to a `batch_bucket_size`, so a new batch size seldom recompiles.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm.kernel import (
    SQUARED_DISTANCE_CUTOFF,
    ard_rbf,
    noise_variance,
    signal_variance,
)
from imfo_runtime.learning.gplvm.model import GPLVM, InferenceCache, LocalFactor
from imfo_runtime.learning.gplvm.padding import bucket_size
from imfo_runtime.learning.gplvm.predictive import (
    PROJECTION_TRACES,
    VARIANCE_FLOOR,
    local_variance,
    solve_positive_definite,
)

__all__ = [
    "CACHED_PROJECTION_ITERATIONS",
    "PROJECTION_TOLERANCE",
    "batch_bucket_size",
    "decode_cached",
    "project_cached",
]

PROJECTION_TOLERANCE = 1e-10  # a frame stops once a step lowers its objective by less (relative)
# the cached path's cap: its frames stop early, and at 12 steps the iteration has not converged on
# most held-out frames (bench/gplvm_inference.py: objective per cap)
CACHED_PROJECTION_ITERATIONS = 24


def batch_bucket_size(count: int) -> int:
    """The padded batch size for `count` rows: 8, 16, then four sizes per octave (<= 25% padding).

    Args:
        count: rows in the batch, >= 1.

    Returns:
        The smallest bucket >= count (`padding.bucket_size`, this path's rule).
    """
    return bucket_size(count, per_octave=4, smallest=8)


def _scaled_squared(model: GPLVM, points: Float[Array, "T q"]) -> Float[Array, "T N"]:
    """Lengthscale-scaled squared distances to the training latents, unclipped (as the reference
    nearest-latent search computes them; `ard_rbf` computes the same before clipping at 0)."""
    inverse_scale = jnp.exp(-model.kernel.log_lengthscales)
    a = points * inverse_scale
    b = model.latent * inverse_scale
    return jnp.sum(a * a, axis=1)[:, None] + jnp.sum(b * b, axis=1)[None, :] - 2.0 * (a @ b.T)


def _rbf_of_squared(model: GPLVM, squared: Float[Array, "T N"]) -> Float[Array, "T N"]:
    """`ard_rbf` from the squared distances (same clip and cut-off)."""
    squared = jnp.maximum(squared, 0.0)
    near = squared < SQUARED_DISTANCE_CUTOFF
    value = jnp.exp(-0.5 * jnp.minimum(squared, SQUARED_DISTANCE_CUTOFF))
    return signal_variance(model.kernel) * jnp.where(near, value, 0.0)


def _cached_factor(cache: InferenceCache, index: Int[Array, " T"]) -> LocalFactor:
    return LocalFactor(cache.factors.points[index], cache.factors.inverse_chol[index])


@jax.jit
def decode_cached(model: GPLVM, cache: InferenceCache,
                  points: Float[Array, "T q"]) -> tuple[Array, Array]:
    squared = _scaled_squared(model, points)
    mean = _rbf_of_squared(model, squared) @ model.decode_weights
    factors = _cached_factor(cache, jnp.argmin(squared, axis=1))
    variance = jax.vmap(lambda p, f: local_variance(model, p, f))(points, factors)
    return mean * model.data_std + model.data_mean, jnp.maximum(variance, VARIANCE_FLOOR)


def _objective_derivatives(
    model: GPLVM, targets: Float[Array, "T D"], points: Float[Array, "T q"], factor: LocalFactor
) -> tuple[Float[Array, " T"], Float[Array, "T q"], Float[Array, "T q q"]]:
    """Value, gradient and Hessian of each frame's objective (`_frame_objective`), analytically.

    With k_n = k(x, x_n) and r_n = (x - x_n) / l^2: d mu / dx = -sum_n k_n r_n alpha_n and
    d2 mu / dx2 = sum_n k_n (r_n r_n^T - diag(1/l^2)) alpha_n, so the mean, its Jacobian and the
    residual-weighted Hessian take two GEMMs over the N training latents; the local variance
    |L^-1 k_S(x)|^2 likewise over the m neighbours; then the chain rule through
    f = D/2 log v + |y - mu|^2 / (2 v).
    """
    kernel = model.kernel
    inverse_square = jnp.exp(-2.0 * kernel.log_lengthscales)
    frames, outputs = targets.shape
    diagonal = jnp.diag(inverse_square)
    # mean, Jacobian (T, q, D), residual-weighted curvature
    k = _rbf_of_squared(model, _scaled_squared(model, points))  # (T, N)
    # per latent axis (q is tiny): (T, N) arrays only, which XLA fuses into a few loops
    r = [
        (points[:, a, None] - model.latent[None, :, a]) * inverse_square[a]
        for a in range(points.shape[1])
    ]
    weights = model.decode_weights
    mean = k @ weights
    jacobian = jnp.stack([-(k * r_a) @ weights for r_a in r], axis=1)  # (T, q, D)
    residual = targets - mean
    error = jnp.sum(residual**2, axis=1)
    ks = k * (residual @ weights.T)  # k_n (alpha_n . residual)
    ks_total = jnp.sum(ks, axis=1)
    weighted = jnp.stack(
        [
            jnp.stack([jnp.sum(ks * r_a * r_b, axis=1) for r_b in r], axis=1)
            for r_a in r
        ],
        axis=1,
    ) - ks_total[:, None, None] * diagonal
    grad_error = -2.0 * jnp.einsum("tqd,td->tq", jacobian, residual)
    hess_error = 2.0 * (jnp.einsum("tad,tbd->tab", jacobian, jacobian) - weighted)
    # local variance of f and its derivatives
    cross = jax.vmap(lambda p, local: ard_rbf(p[None, :], local, kernel)[0])(points, factor.points)
    rr = (points[:, None, :] - factor.points) * inverse_square  # (T, m, q)
    inverse = factor.inverse_chol
    half = jnp.einsum("tij,tj->ti", inverse, cross)
    half_jac = -jnp.einsum("tij,tjq->tiq", inverse, cross[:, :, None] * rr)
    back = jnp.einsum("tij,ti->tj", inverse, half) * cross
    variance = signal_variance(kernel) - jnp.sum(half * half, axis=1)
    grad_var = -2.0 * jnp.einsum("tiq,ti->tq", half_jac, half)
    hess_var = jnp.einsum("tia,tib->tab", half_jac, half_jac)
    hess_var = hess_var + jnp.einsum("tma,tmb->tab", back[:, :, None] * rr, rr)
    hess_var = -2.0 * (hess_var - jnp.sum(back, axis=1)[:, None, None] * diagonal)
    floored = variance < VARIANCE_FLOOR
    variance = jnp.where(floored, VARIANCE_FLOOR, variance)
    grad_var = jnp.where(floored[:, None], 0.0, grad_var)
    hess_var = jnp.where(floored[:, None, None], 0.0, hess_var)
    # chain rule through f(error, v)
    total = variance + noise_variance(kernel)
    value = 0.5 * outputs * jnp.log(total) + 0.5 * error / total
    d_v = 0.5 * outputs / total - 0.5 * error / total**2
    d_e = 0.5 / total
    d_ev = -0.5 / total**2
    d_vv = -0.5 * outputs / total**2 + error / total**3
    gradient = d_v[:, None] * grad_var + d_e[:, None] * grad_error
    cross_term = grad_error[:, :, None] * grad_var[:, None, :]
    hessian = (
        d_v[:, None, None] * hess_var
        + d_e[:, None, None] * hess_error
        + d_ev[:, None, None] * (cross_term + jnp.swapaxes(cross_term, 1, 2))
        + d_vv[:, None, None] * grad_var[:, :, None] * grad_var[:, None, :]
    )
    return value, gradient, hessian


# (step count, point, value, gradient, Hessian, damping, done) of every frame
_NewtonCarry = tuple[Array, Array, Array, Array, Array, Array, Array]


def _batched_newton(evaluate: Callable[[Array], tuple[Array, Array, Array]],
                    start: Float[Array, "T q"], iterations: int) -> Array:
    """`_damped_newton` on all frames at once, each frame stopping when converged.

    A frame is done once an accepted step lowers its objective by less than
    `PROJECTION_TOLERANCE` (relative) or its step is negligible; the loop ends when all are.
    """
    size = start.shape[1]
    eye = jnp.eye(size, dtype=start.dtype)
    solve = jax.vmap(solve_positive_definite)

    def body(carry: _NewtonCarry) -> _NewtonCarry:
        step_count, point, value, grad, hess, damping, done = carry
        curvature = 0.5 * (hess + jnp.swapaxes(hess, 1, 2))
        diagonal = jnp.diagonal(curvature, axis1=1, axis2=2)
        off_diagonal = jnp.sum(jnp.abs(curvature), axis=2) - jnp.abs(diagonal)
        indefinite = jnp.maximum(jnp.max(off_diagonal - diagonal, axis=1), 0.0)
        scale = jnp.max(jnp.abs(diagonal), axis=1) + 1e-12
        shift = indefinite + damping * scale
        step = -solve(curvature + shift[:, None, None] * eye, grad)
        candidate = point + step
        new_value, new_grad, new_hess = evaluate(candidate)
        accept = jnp.isfinite(new_value) & (new_value < value) & ~done
        # converged: a near-Newton step (little damping) that barely lowered the objective
        small = (value - new_value) <= PROJECTION_TOLERANCE * (1.0 + jnp.abs(value))
        done = done | (accept & small & (damping <= 1e-2))
        point = jnp.where(accept[:, None], candidate, point)
        value = jnp.where(accept, new_value, value)
        grad = jnp.where(accept[:, None], new_grad, grad)
        hess = jnp.where(accept[:, None, None], new_hess, hess)
        damping = jnp.where(accept, damping * 0.3, damping * 5.0)
        return step_count + 1, point, value, grad, hess, damping, done

    def cond(carry: _NewtonCarry) -> Array:
        return (carry[0] < iterations) & ~jnp.all(carry[6])

    value, grad, hess = evaluate(start)
    frames = start.shape[0]
    damping = jnp.full((frames,), 1e-3, dtype=start.dtype)
    done = jnp.zeros((frames,), dtype=bool)
    carry = (jnp.asarray(0), start, value, grad, hess, damping, done)
    return jax.lax.while_loop(cond, body, carry)[1]


def _whittaker_masked(latent: Array, smooth: Array, count: Array) -> Array:
    """`whittaker_smooth` of the first `count` rows; padding rows are left as they are."""
    frames = latent.shape[0]
    if frames < 2:
        return latent
    pairs = (jnp.arange(frames - 1) + 1 < count).astype(latent.dtype)
    difference = jnp.diff(jnp.eye(frames, dtype=latent.dtype), axis=0) * pairs[:, None]
    system = jnp.eye(frames, dtype=latent.dtype) + smooth * difference.T @ difference
    return jnp.linalg.solve(system, latent)


@partial(jax.jit, static_argnames=("iterations",))
def project_cached(
    model: GPLVM,
    cache: InferenceCache,
    targets: Float[Array, "T D"],
    smooth: Float[Array, ""],
    count: Int[Array, ""],
    *,
    iterations: int,
) -> Float[Array, "T q"]:
    PROJECTION_TRACES["count"] += 1
    decoded = cache.reconstruction
    squared = (
        jnp.sum(targets**2, axis=1)[:, None]
        + jnp.sum(decoded**2, axis=1)[None, :]
        - 2.0 * targets @ decoded.T
    )
    index = jnp.argmin(squared, axis=1)
    factor = _cached_factor(cache, index)
    latent = _batched_newton(
        lambda x: _objective_derivatives(model, targets, x, factor), model.latent[index], iterations
    )
    return jax.lax.cond(
        smooth > 0.0, lambda x: _whittaker_masked(x, smooth, count), lambda x: x, latent
    )


