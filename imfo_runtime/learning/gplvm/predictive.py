"""Numerics shared by the reference and the cached projection paths (`project`, `inference`).

Both paths condition the GP on a point's nearest training latents (`local_variance`), floor the
variance at `VARIANCE_FLOOR`, solve the q x q Newton systems by `solve_positive_definite`, and
count their compilations in `PROJECTION_TRACES`; one home here keeps the two paths' numbers the
same and lets `project` dispatch to `inference` without either importing the other both ways.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jaxtyping import Array, Float

from imfo_runtime.learning.gplvm.kernel import ard_rbf, signal_variance
from imfo_runtime.learning.gplvm.model import GPLVM, LocalFactor

__all__ = ["PROJECTION_TRACES", "VARIANCE_FLOOR", "local_variance", "solve_positive_definite"]

VARIANCE_FLOOR = 1e-10
# Incremented each time the projection is traced (i.e. compiled): tests check a second call reuses it.
PROJECTION_TRACES = {"count": 0}


def local_variance(model: GPLVM, point: Float[Array, " q"], factor: LocalFactor) -> Array:
    """Posterior variance of f at a point conditioned on the factor's training neighbours.

    Args:
        model: a fitted exact GPLVM.
        point: (q,) latent point.
        factor: the local factor (neighbour latents and L^-1) to condition on.

    Returns:
        () the function variance (not yet floored at VARIANCE_FLOOR).
    """
    cross = ard_rbf(point[None, :], factor.points, model.kernel)[0]
    half = factor.inverse_chol @ cross
    return signal_variance(model.kernel) - jnp.sum(half * half)


def solve_positive_definite(matrix: Array, vector: Array) -> Array:
    """Solve a small SPD system by an unrolled Cholesky (q x q, q tiny; no LAPACK call)."""
    size = matrix.shape[0]
    # entries are traced scalars, filled before they are read
    lower: list[list[Any]] = [[None] * size for _ in range(size)]
    for i in range(size):
        for j in range(i + 1):
            total = matrix[i, j] - sum(lower[i][k] * lower[j][k] for k in range(j))
            lower[i][j] = jnp.sqrt(total) if i == j else total / lower[j][j]
    forward: list[Any] = []
    for i in range(size):
        forward.append((vector[i] - sum(lower[i][k] * forward[k] for k in range(i))) / lower[i][i])
    solution: list[Any] = [None] * size
    for i in reversed(range(size)):
        rest = sum(lower[k][i] * solution[k] for k in range(i + 1, size))
        solution[i] = (forward[i] - rest) / lower[i][i]
    return jnp.stack(solution)
