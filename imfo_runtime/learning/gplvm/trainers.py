"""GPLVM trainers behind one interface: pure `init` / `run_chunk` pairs over pytrees.

Three trainers share the `Trainer` record:

- "exact": L-BFGS on the exact negative log marginal likelihood, whose gradient is the
  hand-written VJP of `objectives`;
- "sparse": L-BFGS on the negative Titsias bound, latents, kernel and inducing inputs jointly;
- "algorithm1": the paper's Algorithm 1 (Sec. 3.1.2): each step draws random centres, takes them
  with their latent-space neighbours as the active subset, and moves X and beta by momentum updates
  along the subset's exact log-likelihood gradient (steps 4-10).

The exact and sparse objectives take one of three optimisers: "lbfgs" (the compact L-BFGS of
`lbfgs`, the default), "optax_lbfgs" (optax.lbfgs with its zoom line search) or "adam"
(optax.adam on a cosine-decay schedule); `bench/gplvm.py --compare-optimisers` compares them.

`run_chunk(state, targets)` advances `chunk` steps inside one jitted `lax.scan`, so the Python shell
only runs once per chunk (progress callbacks, stop requests). Each step returns an objective value
and the objective evaluations it used (line-search trials included): for "lbfgs" the value after
the step (its first step only evaluates the start), for the others the value it started from.
"""

from __future__ import annotations

import inspect
import threading
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, Int

from imfo_runtime.learning.gplvm.kernel import KernelParams
from imfo_runtime.learning.gplvm.lbfgs import LbfgsState, lbfgs_init, lbfgs_update
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    PaddedTargets,
    exact_negative_log_likelihood,
    sparse_negative_bound,
)

__all__ = [
    "Trainer",
    "Algorithm1Config",
    "Algorithm1State",
    "TRAINER_NAMES",
    "OPTIMISER_NAMES",
    "make_trainer",
    "accepts_losses",
    "run_chunks",
]

TRAINER_NAMES = ("sparse", "exact", "algorithm1")
LBFGS_MEMORY = 10
ADAM_LEARNING_RATE = 0.1  # cosine-decayed to 2% over the run
OPTIMISER_NAMES = ("lbfgs", "optax_lbfgs", "adam")

_OBJECTIVES: dict[str, Callable[[GPLVMParams, Array], Array]] = {
    "exact": exact_negative_log_likelihood,
    "sparse": sparse_negative_bound,
}


class Trainer(NamedTuple):
    """One trainer: `init(params, targets)` -> state; `run_chunk(state, targets)` -> (state,
    losses (chunk,), evaluations (chunk,)); `params_of(state)` -> the current parameters;
    `value_of(state)` -> the objective there when the optimiser tracks it, else None."""

    name: str
    chunk: int
    init: Callable[[GPLVMParams, Float[Array, "N D"]], Any]
    run_chunk: Callable[[Any, Float[Array, "N D"]], tuple[Any, Array, Array]]
    params_of: Callable[[Any], GPLVMParams]
    value_of: Callable[[Any], Array | None] = lambda state: None


class FlatLbfgsState(NamedTuple):
    """Compact L-BFGS state over the flattened parameters, with a template for unflattening."""

    lbfgs: LbfgsState
    template: GPLVMParams


def _flat_objective(objective_name: str, template: GPLVMParams, targets: Array | PaddedTargets):
    objective = _OBJECTIVES[objective_name]
    _, unravel = ravel_pytree(template)

    def value_and_grad(position: Array):
        value, grad = jax.value_and_grad(objective)(unravel(position), targets)
        return value, ravel_pytree(grad)[0]

    return value_and_grad, unravel


@partial(jax.jit, static_argnames=("objective_name", "chunk"))
def _lbfgs_chunk(
    state: FlatLbfgsState, targets: Array | PaddedTargets, *, objective_name: str, chunk: int
) -> tuple[FlatLbfgsState, Float[Array, " chunk"], Int[Array, " chunk"]]:
    value_and_grad, _ = _flat_objective(objective_name, state.template, targets)

    def step(carry: LbfgsState, _: None):
        new, trials = lbfgs_update(value_and_grad, carry)
        return new, (new.value, trials)

    lbfgs, (values, trials) = jax.lax.scan(step, state.lbfgs, None, length=chunk)
    return FlatLbfgsState(lbfgs, state.template), values, trials


def _lbfgs_trainer(objective_name: str, *, chunk: int, memory_size: int = LBFGS_MEMORY) -> Trainer:
    def init(params: GPLVMParams, targets: Array | PaddedTargets) -> FlatLbfgsState:
        del targets  # the first step evaluates (see lbfgs_init)
        position, _ = ravel_pytree(params)
        return FlatLbfgsState(lbfgs_init(position, memory_size=memory_size), params)

    def run_chunk(state: FlatLbfgsState, targets: Array | PaddedTargets):
        return _lbfgs_chunk(state, targets, objective_name=objective_name, chunk=chunk)

    def params_of(state: FlatLbfgsState) -> GPLVMParams:
        _, unravel = ravel_pytree(state.template)
        return unravel(state.lbfgs.position)

    return Trainer(objective_name, chunk, init, run_chunk, params_of, lambda s: s.lbfgs.value)


class OptaxState(NamedTuple):
    """Parameters and an optax optimiser state."""

    params: GPLVMParams
    opt_state: Any


def _optax_optimizer(name: str, total_steps: int, learning_rate: float):
    if name == "optax_lbfgs":
        linesearch = optax.scale_by_zoom_linesearch(
            max_linesearch_steps=20, initial_guess_strategy="one"
        )
        return optax.lbfgs(memory_size=10, linesearch=linesearch)
    schedule = optax.cosine_decay_schedule(learning_rate, max(total_steps, 1), alpha=0.02)
    return optax.adam(schedule)


@partial(
    jax.jit,
    static_argnames=("objective_name", "optimiser", "chunk", "total_steps", "learning_rate"),
)
def _optax_chunk(
    state: OptaxState,
    targets: Array | PaddedTargets,
    *,
    objective_name: str,
    optimiser: str,
    chunk: int,
    total_steps: int,
    learning_rate: float,
):
    objective = _OBJECTIVES[objective_name]
    optimizer = _optax_optimizer(optimiser, total_steps, learning_rate)

    def loss(params: GPLVMParams) -> Array:
        return objective(params, targets)

    if optimiser == "optax_lbfgs":
        value_and_grad = optax.value_and_grad_from_state(loss)
    else:

        def value_and_grad(params, state):
            del state
            return jax.value_and_grad(loss)(params)

    def step(carry: OptaxState, _: None):
        value, grad = value_and_grad(carry.params, state=carry.opt_state)
        updates, opt_state = optimizer.update(
            grad, carry.opt_state, carry.params, value=value, grad=grad, value_fn=loss
        )
        params = optax.apply_updates(carry.params, updates)
        if optimiser == "optax_lbfgs":
            trials = optax.tree.get(opt_state, "num_linesearch_steps")
        else:
            trials = jnp.asarray(1, jnp.int32)
        return OptaxState(params, opt_state), (value, trials)

    state, (values, trials) = jax.lax.scan(step, state, None, length=chunk)
    return state, values, trials


def _optax_trainer(
    objective_name: str, *, optimiser: str, chunk: int, total_steps: int, learning_rate: float
) -> Trainer:
    optimizer = _optax_optimizer(optimiser, total_steps, learning_rate)

    def init(params: GPLVMParams, targets: Array | PaddedTargets) -> OptaxState:
        del targets
        return OptaxState(params, optimizer.init(params))

    def run_chunk(state: OptaxState, targets: Array | PaddedTargets):
        return _optax_chunk(
            state,
            targets,
            objective_name=objective_name,
            optimiser=optimiser,
            chunk=chunk,
            total_steps=total_steps,
            learning_rate=learning_rate,
        )

    return Trainer(objective_name, chunk, init, run_chunk, lambda state: state.params)


class Algorithm1Config(NamedTuple):
    """Step sizes of Algorithm 1 (momentum mu, rate n for X and for beta) and the subset size.

    Gradients are normalised per output column (X) and per subset entry (beta) so that the rates do
    not depend on D or on the subset size, and clipped (per latent point, and for beta as a whole)
    at `clip`: with a small noise variance a raw GPLVM gradient grows like 1/sigma_n^2 and plain
    momentum steps would throw points across the latent space.
    """

    centres: int = 16
    subset_size: int = 256
    momentum_latent: float = 0.9
    rate_latent: float = 0.002
    momentum_kernel: float = 0.9
    rate_kernel: float = 0.002
    clip: float = 1.0


def _clip_rows(gradient: Array, limit: float) -> Array:
    norms = jnp.linalg.norm(gradient, axis=-1, keepdims=True)
    return gradient * jnp.minimum(1.0, limit / jnp.maximum(norms, 1e-30))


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
        grad_latent = _clip_rows(grad_latent / outputs, config.clip)
        flat_kernel, unravel_kernel = ravel_pytree(grad_kernel)
        grad_kernel = unravel_kernel(_clip_rows(flat_kernel / (subset_size * outputs), config.clip))
        velocity_latent = config.momentum_latent * carry.velocity_latent
        velocity_latent = velocity_latent.at[subset].add(-config.rate_latent * grad_latent)
        velocity_kernel = jax.tree.map(
            lambda v, g: config.momentum_kernel * v - config.rate_kernel * g,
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
    def init(params: GPLVMParams, targets: Array | PaddedTargets) -> Algorithm1State:
        del targets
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
    optimiser: str = "lbfgs",
    chunk: int | None = None,
    seed: int = 0,
    total_steps: int = 1000,
    learning_rate: float = ADAM_LEARNING_RATE,
    algorithm1: Algorithm1Config | None = None,
) -> Trainer:
    """The trainer called `name` ("sparse", "exact" or "algorithm1").

    Args:
        name: which trainer.
        optimiser: "lbfgs", "optax_lbfgs" or "adam" for the sparse and exact objectives.
        chunk: steps per jitted chunk (callback granularity); a per-trainer default when None.
        seed: seeds Algorithm 1's subset draws.
        total_steps: planned steps (the length of Adam's decay schedule).
        learning_rate: Adam's initial step size.
        algorithm1: Algorithm 1's step sizes.
    """
    if name not in TRAINER_NAMES:
        raise ValueError(f"trainer: {name!r} is not one of {', '.join(TRAINER_NAMES)}")
    if optimiser not in OPTIMISER_NAMES:
        raise ValueError(f"optimiser: {optimiser!r} is not one of {', '.join(OPTIMISER_NAMES)}")
    if name == "algorithm1":
        return _algorithm1_trainer(
            chunk=chunk or 50, seed=seed, config=algorithm1 or Algorithm1Config()
        )
    chunk = chunk or (25 if name == "sparse" else 2)
    if optimiser == "lbfgs":
        return _lbfgs_trainer(name, chunk=chunk)
    return _optax_trainer(
        name,
        optimiser=optimiser,
        chunk=chunk,
        total_steps=total_steps,
        learning_rate=learning_rate,
    )


def accepts_losses(callback: Callable[..., object] | None) -> bool:
    """Whether ``callback`` takes a ``losses`` keyword (by name, or through ``**kwargs``).

    Args:
        callback: a progress callback, or None.

    Returns:
        True when it can be called as ``callback(..., losses=array)``; False for None and for
        callables whose signature cannot be read (they get the positional arguments only).
    """
    if callback is None:
        return False
    try:
        parameters = inspect.signature(callback).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind is inspect.Parameter.VAR_KEYWORD
               or (p.name == "losses" and p.kind in (inspect.Parameter.KEYWORD_ONLY,
                                                     inspect.Parameter.POSITIONAL_OR_KEYWORD))
               for p in parameters)


# How often a waiting `run_chunks` asks `stop_requested` while a chunk computes.
STOP_POLL_S = 0.02


def _chunk_unless_stopped(trainer: Trainer, state: Any, targets: Any,
                          stop_requested: Callable[[], bool]) -> tuple[Any, np.ndarray, np.ndarray] | None:
    """One chunk, computed in a worker thread while ``stop_requested`` is polled; None when a
    stop came first (the chunk is abandoned: it finishes in the background, its result dropped).

    A jitted chunk cannot be interrupted, and one exact-GP step on ~3000 frames takes seconds:
    waiting for it made Stop take as long (issue 29)."""
    outcome: list[Any] = []
    done = threading.Event()

    def work() -> None:
        try:
            new_state, values, trials = trainer.run_chunk(state, targets)
            outcome.append((new_state, np.asarray(values), np.asarray(trials)))  # computed
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            outcome.append(exc)
        done.set()

    threading.Thread(target=work, name="gplvm-chunk", daemon=True).start()
    while not done.wait(STOP_POLL_S):
        if stop_requested():
            return None
    if isinstance(outcome[0], BaseException):
        raise outcome[0]
    return outcome[0]


def run_chunks(trainer: Trainer, params: Any, targets, *, num_steps: int,
               callback: Callable[..., bool | None] | None, offset: int,
               stop_requested: Callable[[], bool] | None = None):
    """Run ``num_steps`` trainer steps chunk by chunk, reporting each chunk to ``callback``.

    The callback is called as ``callback(steps_done, last_loss)``, plus ``losses=`` (the chunk's
    (take,) per-step losses, a read-only copy) when it takes that keyword; the only host round
    trip is once per chunk.

    Args:
        trainer: from `make_trainer` (or any `Trainer`, e.g. the sector layout's).
        params: the start (the trainer's parameter pytree: `GPLVMParams` for `make_trainer`'s).
        targets: (N, D) standardised data or `PaddedTargets` (whatever the trainer's chunk takes).
        num_steps: steps to run (the last chunk's extra steps are discarded).
        callback: progress callback, or None; returning True stops.
        offset: steps done in earlier stages (added to ``steps_done``).
        stop_requested: polled before each chunk and every `STOP_POLL_S` while one computes;
            True stops at once, with the parameters of the last chunk reported (the chunk in
            flight is dropped). None: chunks run in this thread, stopped by the callback only.

    Returns:
        (params, tracked value or None, per-step losses, steps, evaluations, stopped).
    """
    state = trainer.init(params, targets)
    history: list[np.ndarray] = []
    evaluations = steps = 0
    stopped = False
    with_losses = accepts_losses(callback)
    while steps < num_steps:
        if stop_requested is None:
            state, values, trials = trainer.run_chunk(state, targets)
        else:
            chunk_result = (None if stop_requested()
                            else _chunk_unless_stopped(trainer, state, targets, stop_requested))
            if chunk_result is None:
                stopped = True
                break
            state, values, trials = chunk_result
        take = min(trainer.chunk, num_steps - steps)
        values = np.asarray(values)[:take]
        history.append(values)
        evaluations += int(np.sum(np.asarray(trials)[:take]))
        steps += take
        if callback is None:
            continue
        if with_losses:
            chunk = np.array(values, dtype=np.float64)
            chunk.flags.writeable = False
            answer = callback(offset + steps, float(values[-1]), losses=chunk)
        else:
            answer = callback(offset + steps, float(values[-1]))
        if answer:
            stopped = True
            break
    loss_history = np.concatenate(history) if history else np.zeros((0,))
    return (
        trainer.params_of(state),
        trainer.value_of(state),
        loss_history,
        steps,
        evaluations,
        stopped,
    )
