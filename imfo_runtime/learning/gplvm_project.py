"""Out-of-sample projection (data -> latent) and decoding (latent -> data) with a fitted GPLVM.

Projection (HAS -> HLS, paper Sec. 3.3 step a) keeps the model fixed and, for each new frame y*,
minimises the negative predictive log-likelihood
    f(x) = D/2 log v(x) + |y* - mu(x)|^2 / (2 v(x)),   v(x) = var_f(x) + sigma_n^2,
starting from the best of the latents of y*'s nearest training frames in data space, by a damped
Newton (Levenberg-Marquardt) iteration with exact 2x2 Hessians: a fixed Adam step overshoots when the
learned lengthscale is short. All frames run at once (vmap) in one jitted call; an optional
Whittaker smoother then solves (I + smooth D^T D) X_s = X along the trajectory (D: first
differences), the minimiser of |X_s - X|^2 + smooth |D X_s|^2.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from imfo_runtime.learning.gplvm_kernel import ard_rbf, noise_variance, signal_variance
from imfo_runtime.learning.gplvm_model import GPLVM, LOCAL_VARIANCE_NEIGHBOURS

__all__ = [
    "predict_standardised",
    "decode_standardised",
    "project_standardised",
    "whittaker_smooth",
    "PROJECTION_TRACES",
    "PROJECTION_ITERATIONS",
    "PROJECTION_CANDIDATES",
]

PROJECTION_ITERATIONS = 12
PROJECTION_CANDIDATES = 3
VARIANCE_FLOOR = 1e-10
# Incremented each time the projection is traced (i.e. compiled): tests check a second call reuses it.
PROJECTION_TRACES = {"count": 0}


def _local_neighbours(model: GPLVM, points: Float[Array, "T q"]) -> Array:
    """Indices (T, m) of the m training latents nearest to each point."""
    count = model.latent.shape[0]
    neighbours = min(LOCAL_VARIANCE_NEIGHBOURS, count)
    squared = (
        jnp.sum(points**2, axis=1)[:, None]
        + jnp.sum(model.latent**2, axis=1)[None, :]
        - 2.0 * points @ model.latent.T
    )
    _, index = jax.lax.top_k(-squared, neighbours)
    return index


def _local_variance(model: GPLVM, point: Float[Array, " q"], neighbours: Array) -> Array:
    """Posterior variance of f at one point conditioned on the given training neighbours."""
    local = model.latent[neighbours]
    covariance = ard_rbf(local, local, model.kernel)
    covariance = covariance + noise_variance(model.kernel) * jnp.eye(
        local.shape[0], dtype=local.dtype
    )
    cross = ard_rbf(point[None, :], local, model.kernel)[0]
    chol = jnp.linalg.cholesky(covariance)
    half = jax.scipy.linalg.solve_triangular(chol, cross, lower=True)
    return signal_variance(model.kernel) - jnp.sum(half * half)


def _mean_and_variance(model: GPLVM, point: Float[Array, " q"], neighbours: Array | None):
    """Standardised predictive mean (D,) and function variance () at one latent point."""
    if model.inducing is not None:
        cross = ard_rbf(point[None, :], model.inducing, model.kernel)[0]
        mean = cross @ model.decode_weights
        variance = signal_variance(model.kernel) - cross @ model.decode_variance @ cross
    else:
        cross = ard_rbf(point[None, :], model.latent, model.kernel)[0]
        mean = cross @ model.decode_weights
        variance = _local_variance(model, point, neighbours)
    return mean, jnp.maximum(variance, VARIANCE_FLOOR)


def predict_standardised(
    model: GPLVM, points: Float[Array, "T q"]
) -> tuple[Float[Array, "T D"], Float[Array, " T"]]:
    """GP posterior mean (standardised units) and function variance at each latent point."""
    if model.inducing is not None:
        cross = ard_rbf(points, model.inducing, model.kernel)
        mean = cross @ model.decode_weights
        variance = signal_variance(model.kernel) - jnp.sum(
            (cross @ model.decode_variance) * cross, 1
        )
        return mean, jnp.maximum(variance, VARIANCE_FLOOR)
    neighbours = _local_neighbours(model, points)
    cross = ard_rbf(points, model.latent, model.kernel)
    mean = cross @ model.decode_weights
    variance = jax.vmap(lambda p, n: _local_variance(model, p, n))(points, neighbours)
    return mean, jnp.maximum(variance, VARIANCE_FLOOR)


@jax.jit
def decode_standardised(model: GPLVM, points: Float[Array, "T q"]):
    """Jitted decoding: mean in original units (T, D) and function variance (T,)."""
    mean, variance = predict_standardised(model, points)
    return mean * model.data_std + model.data_mean, variance


def _frame_objective(model: GPLVM, target: Array, point: Array, neighbours: Array | None) -> Array:
    mean, variance = _mean_and_variance(model, point, neighbours)
    total = variance + noise_variance(model.kernel)
    outputs = target.shape[0]
    return 0.5 * outputs * jnp.log(total) + 0.5 * jnp.sum((target - mean) ** 2) / total


def _damped_newton(objective, start: Array, iterations: int) -> Array:
    """Levenberg-Marquardt-damped Newton steps that only accept decreases of the objective."""
    gradient = jax.grad(objective)
    hessian = jax.hessian(objective)
    dimension = start.shape[0]
    eye = jnp.eye(dimension, dtype=start.dtype)

    def body(_: int, carry):
        point, value, damping = carry
        grad = gradient(point)
        curvature = hessian(point)
        curvature = 0.5 * (curvature + curvature.T)
        smallest = jnp.linalg.eigvalsh(curvature)[0]
        scale = jnp.max(jnp.abs(jnp.diag(curvature))) + 1e-12
        shift = jnp.maximum(-smallest, 0.0) * 1.01 + damping * scale
        step = -jnp.linalg.solve(curvature + shift * eye, grad)
        candidate = point + step
        candidate_value = objective(candidate)
        accept = jnp.isfinite(candidate_value) & (candidate_value < value)
        point = jnp.where(accept, candidate, point)
        value = jnp.where(accept, candidate_value, value)
        damping = jnp.where(accept, damping * 0.3, damping * 5.0)
        return point, value, damping

    initial = (start, objective(start), jnp.asarray(1e-3, dtype=start.dtype))
    point, _, _ = jax.lax.fori_loop(0, iterations, body, initial)
    return point


def whittaker_smooth(latent: Float[Array, "T q"], smooth: Float[Array, ""]) -> Float[Array, "T q"]:
    """argmin_Z |Z - X|^2 + smooth |D Z|^2 along the trajectory (D: first differences)."""
    frames = latent.shape[0]
    if frames < 2:
        return latent
    difference = jnp.diff(jnp.eye(frames, dtype=latent.dtype), axis=0)
    system = jnp.eye(frames, dtype=latent.dtype) + smooth * difference.T @ difference
    return jnp.linalg.solve(system, latent)


@partial(jax.jit, static_argnames=("iterations", "candidates"))
def project_standardised(
    model: GPLVM,
    targets: Float[Array, "T D"],
    smooth: Float[Array, ""],
    *,
    iterations: int = PROJECTION_ITERATIONS,
    candidates: int = PROJECTION_CANDIDATES,
) -> Float[Array, "T q"]:
    """Latents of standardised frames (see module docstring); one compilation per shape."""
    PROJECTION_TRACES["count"] += 1
    candidates = min(candidates, model.data.shape[0])
    squared = (
        jnp.sum(targets**2, axis=1)[:, None]
        + jnp.sum(model.data**2, axis=1)[None, :]
        - 2.0 * targets @ model.data.T
    )
    _, nearest = jax.lax.top_k(-squared, candidates)  # (T, c) nearest frames in data space
    starts = model.latent[nearest]  # (T, c, q)

    def one_frame(target: Array, frame_starts: Array) -> Array:
        if model.inducing is None:
            neighbour_sets = _local_neighbours(model, frame_starts)
            values = jax.vmap(lambda p, n: _frame_objective(model, target, p, n))(
                frame_starts, neighbour_sets
            )
            best = jnp.argmin(values)
            neighbours = neighbour_sets[best]
        else:
            values = jax.vmap(lambda p: _frame_objective(model, target, p, None))(frame_starts)
            best = jnp.argmin(values)
            neighbours = None
        return _damped_newton(
            lambda p: _frame_objective(model, target, p, neighbours), frame_starts[best], iterations
        )

    latent = jax.vmap(one_frame)(targets, starts)
    return jax.lax.cond(smooth > 0.0, lambda x: whittaker_smooth(x, smooth), lambda x: x, latent)
