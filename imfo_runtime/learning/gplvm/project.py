"""Out-of-sample projection (data -> latent) and decoding (latent -> data) with a fitted GPLVM.

Projection (HAS -> HLS, paper Sec. 3.3 step a) keeps the model fixed and, for each new frame y*,
minimises the negative predictive log-likelihood
    f(x) = D/2 log v(x) + |y* - mu(x)|^2 / (2 v(x)),   v(x) = var_f(x) + sigma_n^2,
starting from the best of the latents of y*'s nearest training frames in data space, by a damped
Newton (Levenberg-Marquardt) iteration with exact 2x2 Hessians: a fixed Adam step overshoots when the
learned lengthscale is short. All frames run at once (vmap) in one jitted call; an optional
Whittaker smoother then solves (I + smooth D^T D) X_s = X along the trajectory (D: first
differences), the minimiser of |X_s - X|^2 + smooth |D X_s|^2.

Exact models with an inference cache (`model.inference_cache`: every training latent's local
factor and the decoded training latents, built once per model) take faster paths, the batch padded
to a `batch_bucket_size` so a new batch size seldom recompiles:
- decoding reads the local factor of each point's nearest training latent from the cache instead
  of refactorising it: the same numbers (to round-off) as `decode_standardised_reference`;
- projection starts each frame at the training latent whose decoded frame is nearest to it (over
  all N, not the c nearest training frames), and runs the same damped Newton iteration on all
  frames as one batch with analytic gradients and Hessians (one pass over the N training latents
  per iteration, GEMMs rather than per-frame autodiff), stopping once every frame has converged.
The `*_reference` functions are the uncached paths (used for sparse and traced models, and by
the benchmarks and tests as the baseline).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm.inference import (
    CACHED_PROJECTION_ITERATIONS,
    batch_bucket_size,
    decode_cached,
    project_cached,
)
from imfo_runtime.learning.gplvm.kernel import (
    ard_rbf,
    noise_variance,
    signal_variance,
)
from imfo_runtime.learning.gplvm.model import GPLVM, LocalFactor, inference_cache, local_factor
from imfo_runtime.learning.gplvm.padding import pad_rows
from imfo_runtime.learning.gplvm.predictive import (
    PROJECTION_TRACES,
    VARIANCE_FLOOR,
    local_variance,
    solve_positive_definite,
)

__all__ = [
    "predict_standardised",
    "decode_standardised",
    "decode_standardised_reference",
    "project_standardised",
    "project_standardised_reference",
    "whittaker_smooth",
    "PROJECTION_TRACES",
    "PROJECTION_ITERATIONS",
    "PROJECTION_CANDIDATES",
]

PROJECTION_ITERATIONS = 12
# Whether exact models project on the cached path (gplvm.inference). Off: on the 3000-frame bench
# model it reaches a lower objective than the reference (mean 83 vs 101, median -6.6 vs 30) but
# needs 24 steps for it and takes ~1.3x longer (bench/gplvm_inference.py), so today's path stays.
CACHED_PROJECTION = False
PROJECTION_CANDIDATES = 3


def _nearest_rows(points: Array, reference: Array, count: int) -> Int[Array, "T c"]:
    """Indices of the `count` rows of `reference` nearest to each point, nearest first.

    `count` rounds of argmin with masking: for a handful of candidates this is far cheaper on
    CPU than `lax.top_k`, which sorts each row (58 ms for 100 x 3000).
    """
    squared = (
        jnp.sum(points**2, axis=1)[:, None]
        + jnp.sum(reference**2, axis=1)[None, :]
        - 2.0 * points @ reference.T
    )
    chosen = []
    for _ in range(count):
        index = jnp.argmin(squared, axis=1)
        chosen.append(index)
        squared = squared.at[jnp.arange(points.shape[0]), index].set(jnp.inf)
    return jnp.stack(chosen, axis=1)


def _local_neighbours(model: GPLVM, points: Float[Array, "T q"]) -> Array:
    """Indices (T, m) of training latents strongly correlated with each point.

    The neighbour-table row of the nearest training latent in the kernel's own metric (each axis
    divided by its ARD lengthscale: Euclidean neighbours miss the points that matter along a
    short-lengthscale axis).
    """
    inverse_scale = jnp.exp(-model.kernel.log_lengthscales)
    nearest = _nearest_rows(points * inverse_scale, model.latent * inverse_scale, 1)[:, 0]
    return model.neighbour_table[nearest]


def _local_factors(model: GPLVM, neighbours: Int[Array, "T m"]) -> LocalFactor:
    """One factor per row of neighbour indices.

    `lax.map`, not `vmap`: batched LAPACK calls (jaxlib's ParallelBatchMap) deadlock on a
    two-thread CPU pool when XLA runs two of them concurrently; one matrix at a time they cannot,
    and the matrices are small (m x m). Storing L^-1 turns every later solve into a matmul.
    """
    return jax.lax.map(lambda index: local_factor(model.latent, model.kernel, index), neighbours)


def _mean(model: GPLVM, point: Float[Array, " q"]) -> Float[Array, " D"]:
    basis = model.latent if model.inducing is None else model.inducing
    return ard_rbf(point[None, :], basis, model.kernel)[0] @ model.decode_weights


def _mean_and_variance(model: GPLVM, point: Float[Array, " q"], factor: LocalFactor | None):
    """Standardised predictive mean (D,) and function variance () at one latent point."""
    if model.inducing is not None:
        cross = ard_rbf(point[None, :], model.inducing, model.kernel)[0]
        mean = cross @ model.decode_weights
        variance = signal_variance(model.kernel) - cross @ model.decode_variance @ cross
    else:
        mean = _mean(model, point)
        variance = local_variance(model, point, factor)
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
    cross = ard_rbf(points, model.latent, model.kernel)
    mean = cross @ model.decode_weights
    factors = _local_factors(model, _local_neighbours(model, points))
    variance = jax.vmap(lambda p, f: local_variance(model, p, f))(points, factors)
    return mean, jnp.maximum(variance, VARIANCE_FLOOR)


@jax.jit
def decode_standardised_reference(model: GPLVM, points: Float[Array, "T q"]):
    """Uncached jitted decoding: mean in original units (T, D) and function variance (T,)."""
    mean, variance = predict_standardised(model, points)
    return mean * model.data_std + model.data_mean, variance


def _frame_objective(
    model: GPLVM, target: Array, point: Array, factor: LocalFactor | None
) -> Array:
    mean, variance = _mean_and_variance(model, point, factor)
    total = variance + noise_variance(model.kernel)
    outputs = target.shape[0]
    return 0.5 * outputs * jnp.log(total) + 0.5 * jnp.sum((target - mean) ** 2) / total


def _damped_newton(objective, start: Array, iterations: int) -> Array:
    """Levenberg-Marquardt-damped Newton steps that only accept decreases of the objective.

    The Hessian is shifted by its Gershgorin bound (positive definite whatever its sign) plus a
    damping term that shrinks after accepted steps and grows after rejected ones.
    """
    gradient = jax.grad(objective)
    hessian = jax.hessian(objective)
    eye = jnp.eye(start.shape[0], dtype=start.dtype)

    def body(_: Int[Array, ""], carry: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
        point, value, damping = carry
        grad = gradient(point)
        curvature = hessian(point)
        curvature = 0.5 * (curvature + curvature.T)
        diagonal = jnp.diag(curvature)
        off_diagonal = jnp.sum(jnp.abs(curvature), axis=1) - jnp.abs(diagonal)
        indefinite = jnp.maximum(jnp.max(off_diagonal - diagonal), 0.0)
        scale = jnp.max(jnp.abs(diagonal)) + 1e-12
        shift = indefinite + damping * scale
        step = -solve_positive_definite(curvature + shift * eye, grad)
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
def project_standardised_reference(
    model: GPLVM,
    targets: Float[Array, "T D"],
    smooth: Float[Array, ""],
    *,
    iterations: int = PROJECTION_ITERATIONS,
    candidates: int = PROJECTION_CANDIDATES,
) -> Float[Array, "T q"]:
    """Uncached latents of standardised frames (module docstring); one compilation per shape."""
    PROJECTION_TRACES["count"] += 1
    candidates = min(candidates, model.data.shape[0])
    nearest = _nearest_rows(targets, model.data, candidates)  # (T, c) nearest frames in data space
    starts = model.latent[nearest]  # (T, c, q)

    if model.inducing is None:
        # pick each start by its data fit, then factor its neighbourhood once: the neighbour set
        # stays fixed during the few Newton steps, so each evaluation costs O(m^2)
        def best_start(target: Array, frame_starts: Array) -> Array:
            misfit = jax.vmap(lambda p: jnp.sum((target - _mean(model, p)) ** 2))(frame_starts)
            return frame_starts[jnp.argmin(misfit)]

        start = jax.vmap(best_start)(targets, starts)
        factors = _local_factors(model, _local_neighbours(model, start))
    else:

        def best_start(target: Array, frame_starts: Array) -> Array:
            values = jax.vmap(lambda p: _frame_objective(model, target, p, None))(frame_starts)
            return frame_starts[jnp.argmin(values)]

        start = jax.vmap(best_start)(targets, starts)
        factors = None

    def one_frame(target: Array, frame_start: Array, factor: LocalFactor | None) -> Array:
        return _damped_newton(
            lambda p: _frame_objective(model, target, p, factor), frame_start, iterations
        )

    latent = jax.vmap(one_frame)(targets, start, factors)
    return jax.lax.cond(smooth > 0.0, lambda x: whittaker_smooth(x, smooth), lambda x: x, latent)


# ---- dispatch: cached paths (gplvm.inference) where the model has a cache --------------


def decode_standardised(
    model: GPLVM, points: Float[Array, "T q"]
) -> tuple[Float[Array, "T D"], Float[Array, " T"]]:
    """Decoding: mean in original units and function variance (standardised) at latent points.

    Exact models with an inference cache read each point's local factor from it (same numbers as
    `decode_standardised_reference`, to round-off), padded to `batch_bucket_size` rows; others take
    the reference path.

    Args:
        model: a fitted GPLVM.
        points: (T, q) latent points.

    Returns:
        Mean (T, D) and variance (T,).
    """
    cache = inference_cache(model)
    if cache is None or isinstance(points, jax.core.Tracer):
        return decode_standardised_reference(model, points)
    count = points.shape[0]
    mean, variance = decode_cached(model, cache, pad_rows(points, batch_bucket_size(count)))
    return mean[:count], variance[:count]


def project_standardised(
    model: GPLVM,
    targets: Float[Array, "T D"],
    smooth: Float[Array, ""] | float,
    *,
    iterations: int | None = None,
    candidates: int = PROJECTION_CANDIDATES,
) -> Float[Array, "T q"]:
    """Latents of standardised frames (see module docstring).

    Args:
        model: a fitted GPLVM.
        targets: (T, D) standardised frames.
        smooth: Whittaker smoothing weight (0: none).
        iterations: at most this many damped Newton steps per frame (None: PROJECTION_ITERATIONS
            on the reference path, CACHED_PROJECTION_ITERATIONS with early stopping on the cached).
        candidates: training frames tried as starts (reference path only; the cached path tries
            every training latent by its decoded frame).

    Returns:
        (T, q) latents.
    """
    cache = inference_cache(model) if CACHED_PROJECTION else None
    if cache is None or any(isinstance(a, jax.core.Tracer) for a in (targets, smooth)):
        return project_standardised_reference(
            model,
            targets,
            smooth,
            iterations=PROJECTION_ITERATIONS if iterations is None else iterations,
            candidates=candidates,
        )
    count = targets.shape[0]
    latent = project_cached(
        model,
        cache,
        pad_rows(targets, batch_bucket_size(count)),
        jnp.asarray(smooth),
        jnp.asarray(count),
        iterations=CACHED_PROJECTION_ITERATIONS if iterations is None else iterations,
    )
    return latent[:count]
