"""Projection of a whole action into a latent space at once (HAS -> HLS, paper Section 3.3 a).

A GPLVM without back-constraints tears the data manifold: on the demonstrations each action's
latent trajectory is a chain of short strands, and strands of different actions lie side by side.
Projecting frames one by one (``gplvm.project_to_latent``) lets neighbouring frames of a new action
land on strands of different training actions, and smoothing such a path afterwards drags it into
the empty space between strands, where the decoder returns nonsense.

Here the action is projected as one trajectory:

1. start: the training action closest to the new one in standardised data space, compared frame
   by frame at equal phase (every action is resampled to the new one's frame count), timestamp
   column included — the nearest action at the nearest speed; the ``candidates`` closest ones are
   each tried;
2. refinement: all T latents together minimise the negative predictive log-likelihood of the
   frames, ``sum_t D/2 log v(x_t) + |y_t - mu(x_t)|^2 / (2 v(x_t))``, plus a shape prior
   ``smoothness/2 * sum_t |(x_{t+1} - x_t) - (s_{t+1} - s_t)|^2 / h^2`` that keeps the steps of the
   start trajectory s (h: its mean step), by optax L-BFGS for a fixed number of iterations, in one
   jitted call (compiled once per (T, D, candidates));
3. the candidate with the lowest objective wins.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import GPLVM, noise_variance, predict_standardised

__all__ = [
    "PROJECTION_TRACES",
    "TrajectoryBank",
    "build_trajectory_bank",
    "project_trajectory",
]

PROJECTION_TRACES = {"count": 0}
"""Incremented whenever the jitted refinement is traced (tests check a second call reuses it)."""


class TrajectoryBank(NamedTuple):
    """The training actions as (A, T, D) standardised frames and (A, T, q) latents at equal phase."""

    data: np.ndarray
    latent: np.ndarray


def _resample(values: np.ndarray, frames: int) -> np.ndarray:
    phase_old = np.linspace(0.0, 1.0, values.shape[0])
    phase_new = np.linspace(0.0, 1.0, frames)
    return np.stack([np.interp(phase_new, phase_old, values[:, j])
                     for j in range(values.shape[1])], axis=1)


def build_trajectory_bank(model: GPLVM, action_ids: np.ndarray, *, frames: int) -> TrajectoryBank:
    """Group a GPLVM's training frames by action (contiguous, in time order) at ``frames`` phases."""
    action_ids = np.asarray(action_ids)
    data, latent = np.asarray(model.data), np.asarray(model.latent)
    if len(action_ids) != len(data):
        raise InputError(f"action_ids: {len(action_ids)} labels for {len(data)} training frames")
    _, first = np.unique(action_ids, return_index=True)
    data_list, latent_list = [], []
    for start in np.sort(first):
        stop = start + 1
        while stop < len(action_ids) and action_ids[stop] == action_ids[start]:
            stop += 1
        data_list.append(_resample(data[start:stop], frames))
        latent_list.append(_resample(latent[start:stop], frames))
    return TrajectoryBank(np.stack(data_list), np.stack(latent_list))


def _objective(model: GPLVM, targets: Array, start: Array, smoothness: Array,
               column_noise: Array, x: Array) -> Array:
    mean, variance = predict_standardised(model, x)
    total = (variance + noise_variance(model.kernel))[:, None] + column_noise[None, :]
    fit = 0.5 * jnp.sum(jnp.log(total) + (targets - mean) ** 2 / total)
    start_steps = jnp.diff(start, axis=0)
    scale = jnp.mean(jnp.sum(start_steps**2, axis=1)) + 1e-12
    shape = jnp.sum((jnp.diff(x, axis=0) - start_steps) ** 2) / scale
    return fit + 0.5 * smoothness * shape


@partial(jax.jit, static_argnames=("iterations",))
def _refine(model: GPLVM, targets: Array, starts: Array, smoothness: Array,
            column_noise: Array, *, iterations: int) -> tuple[Array, Array]:
    PROJECTION_TRACES["count"] += 1
    optimizer = optax.lbfgs(memory_size=10, linesearch=optax.scale_by_zoom_linesearch(
        max_linesearch_steps=15, initial_guess_strategy="one"))

    def one(start: Array) -> tuple[Array, Array]:
        def loss(x: Array) -> Array:
            return _objective(model, targets, start, smoothness, column_noise, x)

        value_and_grad = optax.value_and_grad_from_state(loss)

        def step(carry: tuple[Array, Any], _: None) -> tuple[tuple[Array, Any], None]:
            x, state = carry
            value, grad = value_and_grad(x, state=state)
            updates, state = optimizer.update(grad, state, x, value=value, grad=grad,
                                              value_fn=loss)
            return (optax.apply_updates(x, updates), state), None

        (x, _), _ = jax.lax.scan(step, (start, optimizer.init(start)), None, length=iterations)
        return x, loss(x)

    return jax.vmap(one)(starts)


def project_trajectory(model: GPLVM, bank: TrajectoryBank, y_new: Float[np.ndarray, "T D"], *,
                       smoothness: float = 1.0, iterations: int = 30,
                       candidates: int = 3,
                       column_noise: Float[np.ndarray, " D"] | None = None) -> np.ndarray:
    """Latent trajectory (T, q) of a new action (frames in original units), see module docstring.

    Args:
        model: the fitted GPLVM.
        bank: its training actions (:func:`build_trajectory_bank`, same frame count T).
        y_new: (T, D) the action's frames.
        smoothness: weight of the start trajectory's shape prior (0: frames independent).
        iterations: L-BFGS iterations.
        candidates: nearest training actions tried as starts.

    Returns:
        (T, q) latents.
    """
    y_new = np.asarray(y_new, dtype=np.float64)
    if y_new.ndim != 2 or y_new.shape[1] != bank.data.shape[2] or y_new.shape[0] != bank.data.shape[1]:
        raise InputError(f"y_new: shape {y_new.shape} is not ({bank.data.shape[1]}, "
                         f"{bank.data.shape[2]})")
    if not np.all(np.isfinite(y_new)):
        raise InputError("y_new: values must be finite")
    targets = (y_new - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    noise = np.zeros(targets.shape[1]) if column_noise is None else np.asarray(column_noise, float)
    weights = 1.0 / (float(np.exp(np.asarray(model.kernel.log_noise_variance))) + noise)
    distance = np.sum(weights * (bank.data - targets[None]) ** 2, axis=(1, 2))
    order = np.argsort(distance, kind="stable")[:max(1, min(candidates, len(distance)))]
    latents, values = _refine(model, jnp.asarray(targets), jnp.asarray(bank.latent[order]),
                              jnp.asarray(float(smoothness)), jnp.asarray(noise),
                              iterations=int(iterations))
    return np.asarray(latents[int(jnp.argmin(values))])
