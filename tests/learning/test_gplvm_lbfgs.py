"""The compact L-BFGS converges on standard problems inside jitted scans."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import imfo_runtime.learning.gplvm  # noqa: F401  (switches on float64)
from imfo_runtime.learning.gplvm.lbfgs import lbfgs_init, lbfgs_update


def _minimise(function, start, steps):
    value_and_grad = jax.value_and_grad(function)

    @jax.jit
    def run(position):
        state = lbfgs_init(position)

        def step(carry, _):
            new, trials = lbfgs_update(value_and_grad, carry)
            return new, (new.value, trials)

        return jax.lax.scan(step, state, None, length=steps)

    return run(start)


def test_rosenbrock_reaches_its_minimum():
    def rosenbrock(x):
        return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)

    state, (values, trials) = _minimise(rosenbrock, jnp.asarray([-1.2, 1.0, -0.5, 0.8]), 150)
    assert float(values[0]) == float(rosenbrock(jnp.asarray([-1.2, 1.0, -0.5, 0.8])))
    np.testing.assert_allclose(np.asarray(state.position), 1.0, atol=1e-6)
    assert np.all(np.diff(np.asarray(values)) <= 1e-12)  # monotone: Armijo steps only
    assert int(np.sum(trials)) < 150 * 3


def test_matches_scipy_lbfgs_on_an_ill_conditioned_quadratic():
    from scipy.optimize import minimize

    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.normal(size=(30, 30)))
    matrix = basis @ np.diag(np.logspace(0, 3, 30)) @ basis.T
    optimum = rng.normal(size=30)

    def quadratic(x):
        return 0.5 * (x - optimum) @ matrix @ (x - optimum)

    state, _ = _minimise(quadratic, jnp.zeros(30), 81)  # the first step only evaluates
    scipy_result = minimize(
        quadratic,
        np.zeros(30),
        jac=lambda x: matrix @ (x - optimum),
        method="L-BFGS-B",
        options={"maxcor": 10, "maxiter": 80, "ftol": 0.0, "gtol": 0.0},
    )
    assert float(state.value) < 1e-3 * quadratic(np.zeros(30))
    assert float(state.value) <= 1.5 * scipy_result.fun
