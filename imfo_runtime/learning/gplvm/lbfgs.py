"""A compact L-BFGS (`init` / `update`) for jitted `lax.scan` loops over a flat parameter vector.

optax.lbfgs with its zoom line search works, but its graph (cubic interpolation, many branches,
the objective traced twice) takes 2-3x longer to compile than the objective's own value-and-grad,
and compile time dominates a 10 s fit on two cores. This version keeps the classic two-loop
recursion (Nocedal & Wright, Alg. 7.4) and a backtracking Armijo line search with quadratic
interpolation; curvature pairs with s^T y <= 0 are skipped instead of enforcing Wolfe, which keeps
the inverse-Hessian estimate positive definite. One objective evaluation per step when the unit
step is accepted (the usual case once the memory has filled).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

__all__ = ["LbfgsState", "lbfgs_init", "lbfgs_update"]

ValueAndGrad = Callable[[Array], tuple[Array, Array]]

ARMIJO = 1e-4
MAX_BACKTRACKS = 20


class LbfgsState(NamedTuple):
    """Position, its value and gradient, and the circular memory of (s, y, 1/s^T y) pairs."""

    position: Float[Array, " P"]
    value: Float[Array, ""]
    gradient: Float[Array, " P"]
    s_memory: Float[Array, "m P"]
    y_memory: Float[Array, "m P"]
    rho_memory: Float[Array, " m"]
    head: Int[Array, ""]  # slot the next pair goes to
    count: Int[Array, ""]  # pairs stored (<= m)


def lbfgs_init(position: Array, *, memory_size: int = 10) -> LbfgsState:
    """A state at `position` with an empty memory and no evaluation yet (value = +inf).

    The first `lbfgs_update` then only evaluates the objective there (its search direction is 0
    and any finite value is accepted), so the objective is traced once, inside the update, and a
    jitted loop compiles it once.
    """
    size = position.shape[0]
    return LbfgsState(
        position=position,
        value=jnp.asarray(jnp.inf, position.dtype),
        gradient=jnp.zeros_like(position),
        s_memory=jnp.zeros((memory_size, size), position.dtype),
        y_memory=jnp.zeros((memory_size, size), position.dtype),
        rho_memory=jnp.zeros((memory_size,), position.dtype),
        head=jnp.asarray(0, jnp.int32),
        count=jnp.asarray(0, jnp.int32),
    )


def _direction(state: LbfgsState) -> Array:
    """-H g by the two-loop recursion over the stored pairs, newest first."""
    memory = state.s_memory.shape[0]
    newest = (state.head - 1) % memory

    def backward(i, carry):
        vector, alphas = carry
        slot = (state.head - 1 - i) % memory
        valid = i < state.count
        alpha = jnp.where(valid, state.rho_memory[slot] * (state.s_memory[slot] @ vector), 0.0)
        return vector - alpha * state.y_memory[slot], alphas.at[i].set(alpha)

    vector, alphas = jax.lax.fori_loop(
        0, memory, backward, (state.gradient, jnp.zeros((memory,), state.position.dtype))
    )
    y_last = state.y_memory[newest]
    first_scale = 1.0 / jnp.maximum(jnp.linalg.norm(state.gradient), 1e-12)
    scale = jnp.where(
        state.count > 0,
        (state.s_memory[newest] @ y_last) / jnp.maximum(y_last @ y_last, 1e-300),
        first_scale,
    )
    vector = scale * vector

    def forward(j, vector):
        i = memory - 1 - j  # oldest first
        slot = (state.head - 1 - i) % memory
        valid = i < state.count
        beta = state.rho_memory[slot] * (state.y_memory[slot] @ vector)
        return vector + jnp.where(valid, alphas[i] - beta, 0.0) * state.s_memory[slot]

    return -jax.lax.fori_loop(0, memory, forward, vector)


def lbfgs_update(
    value_and_grad: ValueAndGrad, state: LbfgsState
) -> tuple[LbfgsState, Int[Array, ""]]:
    """One L-BFGS step; returns the new state and the number of objective evaluations it took."""
    direction = _direction(state)
    slope = state.gradient @ direction
    # fall back to scaled steepest descent if the memory gives no descent direction
    descent = slope < 0.0
    steepest = -state.gradient / jnp.maximum(jnp.linalg.norm(state.gradient), 1e-12)
    direction = jnp.where(descent, direction, steepest)
    slope = jnp.where(descent, slope, state.gradient @ direction)

    def trial(step):
        value, gradient = value_and_grad(state.position + step * direction)
        accepted = jnp.isfinite(value) & (value <= state.value + ARMIJO * step * slope)
        return value, gradient, accepted

    def search_continue(carry):
        _, _, _, accepted, trials = carry
        return (~accepted) & (trials < MAX_BACKTRACKS)

    def search_body(carry):
        step, value, _, _, trials = carry
        # minimiser of the quadratic through f(0), f'(0) and f(step), kept within [0.1, 0.5] step
        curvature = value - state.value - slope * step
        interpolated = -slope * step * step / jnp.maximum(2.0 * curvature, 1e-300)
        interpolated = jnp.where(jnp.isfinite(value) & (curvature > 0), interpolated, 0.1 * step)
        step = jnp.clip(interpolated, 0.1 * step, 0.5 * step)
        value, gradient, accepted = trial(step)
        return step, value, gradient, accepted, trials + 1

    first_value, first_gradient, first_accepted = trial(jnp.asarray(1.0, state.position.dtype))
    step, value, gradient, accepted, trials = jax.lax.while_loop(
        search_continue,
        search_body,
        (
            jnp.asarray(1.0, state.position.dtype),
            first_value,
            first_gradient,
            first_accepted,
            jnp.asarray(1, jnp.int32),
        ),
    )

    s = step * direction
    y = gradient - state.gradient
    curvature = s @ y
    keep_pair = accepted & (curvature > 1e-10 * jnp.linalg.norm(s) * jnp.linalg.norm(y))
    memory = state.s_memory.shape[0]
    head = state.head
    new_memory = LbfgsState(
        position=state.position,
        value=state.value,
        gradient=state.gradient,
        s_memory=state.s_memory.at[head].set(s),
        y_memory=state.y_memory.at[head].set(y),
        rho_memory=state.rho_memory.at[head].set(1.0 / jnp.where(keep_pair, curvature, 1.0)),
        head=(head + 1) % memory,
        count=jnp.minimum(state.count + 1, memory),
    )
    memory_state = jax.tree.map(lambda new, old: jnp.where(keep_pair, new, old), new_memory, state)
    # a failed search means the memory misleads: forget it and keep the position
    reset_count = jnp.where(accepted, memory_state.count, 0)
    new_state = memory_state._replace(
        position=jnp.where(accepted, state.position + s, state.position),
        value=jnp.where(accepted, value, state.value),
        gradient=jnp.where(accepted, gradient, state.gradient),
        count=reset_count,
    )
    return new_state, trials
