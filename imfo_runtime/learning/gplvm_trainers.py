"""GPLVM trainers behind one interface: pure `init` / `run_chunk` pairs over pytrees.

Three trainers share the `Trainer` record:

- "exact": optax L-BFGS (zoom line search) on the exact negative log marginal likelihood, whose
  gradient is the hand-written VJP of `gplvm_objectives`;
- "sparse": optax L-BFGS on the negative Titsias bound, latents, kernel and inducing inputs jointly;
- "algorithm1": the paper's Algorithm 1 (Sec. 3.1.2): each step draws random centres, takes them
  with their latent-space neighbours as the active subset, and moves X and beta by momentum updates
  along the subset's exact log-likelihood gradient (steps 4-10).

`run_chunk(state, targets)` advances `chunk` steps inside one jitted `lax.scan`, so the Python shell
only runs once per chunk (progress callbacks, stop requests). Each step returns the objective value
it started from; L-BFGS states also count objective evaluations (line-search trials included).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm_kernel import KernelParams
from imfo_runtime.learning.gplvm_objectives import (
    GPLVMParams,
    exact_negative_log_likelihood,
    sparse_negative_bound,
)

__all__ = [
    "Trainer",
    "LbfgsState",
    "Algorithm1Config",
    "Algorithm1State",
    "TRAINER_NAMES",
    "make_trainer",
]

TRAINER_NAMES = ("sparse", "exact", "algorithm1")

_OBJECTIVES: dict[str, Callable[[GPLVMParams, Array], Array]] = {
    "exact": exact_negative_log_likelihood,
    "sparse": sparse_negative_bound,
}


class Trainer(NamedTuple):
    """One trainer: `state = init(params)`, `state, losses, evaluations = run_chunk(state, targets)`."""

    name: str
    chunk: int
    init: Callable[[GPLVMParams], Any]
    run_chunk: Callable[[Any, Float[Array, "N D"]], tuple[Any, Array, Array]]
    params_of: Callable[[Any], GPLVMParams]


class LbfgsState(NamedTuple):
    """L-BFGS trainer state: parameters and optax's state (memory, line-search value and grad)."""

    params: GPLVMParams
    opt_state: Any


def _lbfgs_optimizer(memory_size: int) -> optax.GradientTransformationExtraArgs:
    linesearch = optax.scale_by_zoom_linesearch(
        max_linesearch_steps=20, initial_guess_strategy="one"
    )
    return optax.lbfgs(memory_size=memory_size, linesearch=linesearch)


@partial(jax.jit, static_argnames=("objective_name", "chunk", "memory_size"))
def _lbfgs_chunk(
    state: LbfgsState,
    targets: Float[Array, "N D"],
    *,
    objective_name: str,
    chunk: int,
    memory_size: int,
) -> tuple[LbfgsState, Float[Array, " chunk"], Int[Array, " chunk"]]:
    objective = _OBJECTIVES[objective_name]
    optimizer = _lbfgs_optimizer(memory_size)

    def loss(params: GPLVMParams) -> Array:
        return objective(params, targets)

    value_and_grad = optax.value_and_grad_from_state(loss)

    def step(carry: LbfgsState, _: None):
        value, grad = value_and_grad(carry.params, state=carry.opt_state)
        updates, opt_state = optimizer.update(
            grad, carry.opt_state, carry.params, value=value, grad=grad, value_fn=loss
        )
        params = optax.apply_updates(carry.params, updates)
        trials = optax.tree.get(opt_state, "num_linesearch_steps")
        return LbfgsState(params, opt_state), (value, trials)

    state, (values, trials) = jax.lax.scan(step, state, None, length=chunk)
    return state, values, trials


def _lbfgs_trainer(objective_name: str, *, chunk: int, memory_size: int = 10) -> Trainer:
    optimizer = _lbfgs_optimizer(memory_size)

    def init(params: GPLVMParams) -> LbfgsState:
        return LbfgsState(params, optimizer.init(params))

    def run_chunk(state: LbfgsState, targets: Array):
        return _lbfgs_chunk(
            state, targets, objective_name=objective_name, chunk=chunk, memory_size=memory_size
        )

    return Trainer(objective_name, chunk, init, run_chunk, lambda state: state.params)


class Algorithm1Config(NamedTuple):
    """Step sizes of Algorithm 1 (momentum mu, rate n for X and for beta) and the subset size.

    Gradients are normalised per output column (X) and per subset entry (beta) so that the rates do
    not depend on D or on the subset size.
    """

    centres: int = 16
    subset_size: int = 256
    momentum_latent: float = 0.9
    rate_latent: float = 0.02
    momentum_kernel: float = 0.9
    rate_kernel: float = 0.01


class Algorithm1State(NamedTuple):
    """Algorithm 1 state: parameters, the momentum terms Delta X and Delta beta, the PRNG key."""

    params: GPLVMParams
    velocity_latent: Float[Array, "N q"]
    velocity_kernel: KernelParams
    key: Array


def _active_subset(latent: Array, key: Array, *, centres: int, subset_size: int) -> Array:
    """Indices of the `subset_size` points nearest to `centres` random latents (step 4).

    Ranking every point by its distance to the closest centre gives distinct indices, the centres
    themselves first, with a fixed subset size for jit.
    """
    count = latent.shape[0]
    centre_index = jax.random.choice(key, count, (centres,), replace=False)
    centre_points = latent[centre_index]
    squared = jnp.sum((latent[:, None, :] - centre_points[None, :, :]) ** 2, axis=-1)
    _, subset = jax.lax.top_k(-jnp.min(squared, axis=1), subset_size)
    return subset


@partial(jax.jit, static_argnames=("config", "chunk"))
def _algorithm1_chunk(
    state: Algorithm1State, targets: Array, *, config: Algorithm1Config, chunk: int
):
    count, outputs = targets.shape
    subset_size = min(config.subset_size, count)
    scale = count / subset_size

    def step(carry: Algorithm1State, _: None):
        key, subkey = jax.random.split(carry.key)
        subset = _active_subset(
            carry.params.latent,
            subkey,
            centres=min(config.centres, subset_size),
            subset_size=subset_size,
        )

        def subset_loss(latent_subset: Array, kernel: KernelParams) -> Array:
            return exact_negative_log_likelihood(
                GPLVMParams(latent_subset, kernel, None), targets[subset]
            )

        value, (grad_latent, grad_kernel) = jax.value_and_grad(subset_loss, argnums=(0, 1))(
            carry.params.latent[subset], carry.params.kernel
        )
        # steps 7-10: Delta_t = mu Delta_{t-1} + n dL/dtheta, with L the log-likelihood (= -NLL)
        velocity_latent = config.momentum_latent * carry.velocity_latent
        velocity_latent = velocity_latent.at[subset].add(
            -config.rate_latent * grad_latent / outputs
        )
        velocity_kernel = jax.tree.map(
            lambda v, g: (
                config.momentum_kernel * v - config.rate_kernel * g / (subset_size * outputs)
            ),
            carry.velocity_kernel,
            grad_kernel,
        )
        params = GPLVMParams(
            carry.params.latent + velocity_latent,
            jax.tree.map(jnp.add, carry.params.kernel, velocity_kernel),
            None,
        )
        return Algorithm1State(params, velocity_latent, velocity_kernel, key), value * scale

    state, values = jax.lax.scan(step, state, None, length=chunk)
    return state, values, jnp.ones((chunk,), dtype=jnp.int32)


def _algorithm1_trainer(*, chunk: int, seed: int, config: Algorithm1Config) -> Trainer:
    def init(params: GPLVMParams) -> Algorithm1State:
        params = GPLVMParams(params.latent, params.kernel, None)
        return Algorithm1State(
            params,
            jnp.zeros_like(params.latent),
            jax.tree.map(jnp.zeros_like, params.kernel),
            jax.random.key(seed),
        )

    def run_chunk(state: Algorithm1State, targets: Array):
        return _algorithm1_chunk(state, targets, config=config, chunk=chunk)

    return Trainer("algorithm1", chunk, init, run_chunk, lambda state: state.params)


def make_trainer(
    name: str,
    *,
    chunk: int | None = None,
    seed: int = 0,
    algorithm1: Algorithm1Config | None = None,
) -> Trainer:
    """The trainer called `name` ("sparse", "exact" or "algorithm1").

    Args:
        name: which trainer.
        chunk: steps per jitted chunk (callback granularity); a per-trainer default when None.
        seed: seeds Algorithm 1's subset draws.
        algorithm1: Algorithm 1's step sizes.
    """
    if name == "sparse":
        return _lbfgs_trainer("sparse", chunk=chunk or 25)
    if name == "exact":
        return _lbfgs_trainer("exact", chunk=chunk or 2)
    if name == "algorithm1":
        return _algorithm1_trainer(
            chunk=chunk or 50, seed=seed, config=algorithm1 or Algorithm1Config()
        )
    raise ValueError(f"trainer: {name!r} is not one of {', '.join(TRAINER_NAMES)}")
