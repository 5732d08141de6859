"""A back-constrained GPLVM: every latent point a smooth function of its data point (issue 30).

A plain GPLVM keeps points that are far apart in the latent space far apart in the data, not
the reverse, so neighbouring frames of one action can be torn apart. The back-constraint
(Lawrence & Quinonero-Candela, ICML 2006) makes the latent point an RBF expansion of the data
point, x(y) = sum_j a_j exp(-|f(y) - f(c_j)|^2 / (2 w^2)), over P centres c_j (training rows
chosen by the seed), f the standardised input columns, w the width; the GPLVM's objective is
minimised over the weights A (P, q), the kernel and the inducing points instead of free
latents. Nearby data rows then get nearby latents, and a new row's latent is x(y) itself: one
matrix product, no optimisation (projection in one step).

Two optional priors over the latents, added to the negative Titsias bound:
- speed sectors (supervised): each training frame's latent has the prior N(r u_s, I), u_s the
  unit vector at angle 2 pi s / S of its speed class s, r = `sector_radius`: the speed classes
  occupy their own sectors, and the data term spreads the actions within each;
- dynamics (GPDM-style, Wang, Fleet & Hertzmann 2008, with a linear second-order dynamics):
  `dynamics_weight / 2 * sum_t |x_{t+1} - 2 x_t + x_{t-1}|^2` over each trajectory's frames.

The back-constraint's inputs are the first `input_columns` columns of the data (the human
features of a joint [HAS | duration | RAS] row: a human action's latent needs no robot rows).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.fit import GPLVMFit, check_finite_rows, pca_latent
from imfo_runtime.learning.gplvm.kernel import KernelParams, init_kernel_params
from imfo_runtime.learning.gplvm.model import build_gplvm
from imfo_runtime.learning.gplvm.objectives import GPLVMParams, sparse_negative_bound
from imfo_runtime.precision import require_float64

__all__ = [
    "BackConstraint",
    "BackConstraintConfig",
    "back_constraint_latent",
    "back_constraint_to_arrays",
    "back_constraint_from_arrays",
    "check_config_fields",
    "fit_back_constrained",
    "rbf_design",
]


@dataclass(frozen=True)
class BackConstraintConfig:
    """How a back-constrained GPLVM is fitted.

    Attributes:
        width: w, the RBF back-constraint's width in standardised input units (> 0).
        centres: P, training rows used as the expansion's centres (>= 2).
        sector_radius: r, distance of each speed class's prior mean from the origin (> 0).
        sector_weight: weight of the speed-sector prior (0: none; 1: the N(r u_s, I) prior).
        dynamics_weight: weight of the second-difference dynamics prior (0: none).
        steps: Adam steps (cosine-decayed learning rate).
        learning_rate: Adam's initial learning rate.
        ridge: ridge of the least-squares start of A (standardised latent units).
    """

    width: float = 2.0
    centres: int = 300
    sector_radius: float = 3.0
    sector_weight: float = 1.0
    dynamics_weight: float = 0.0
    steps: int = 300
    learning_rate: float = 0.05
    ridge: float = 1e-3

    def __post_init__(self) -> None:
        check_config_fields(self, what="back-constraint",
                            positive=("width", "sector_radius", "learning_rate", "ridge"),
                            non_negative=("sector_weight", "dynamics_weight"),
                            integers=(("centres", 2), ("steps", 0)))


def check_config_fields(config: object, *, what: str, positive: tuple[str, ...] = (),
                        non_negative: tuple[str, ...] = (),
                        integers: tuple[tuple[str, int], ...] = ()) -> None:
    """Check a layout config's fields: finite numbers > 0 (``positive``), >= 0
    (``non_negative``), and integers at least a minimum (``integers``: (name, minimum)).

    Raises:
        InputError: the first bad field, named with its value and what is allowed.
    """
    for names, bound, low in ((positive, "> 0", 0.0), (non_negative, ">= 0", None)):
        for name in names:
            value = getattr(config, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not math.isfinite(value) or value < 0 or (low is not None and value <= low):
                raise InputError(f"{what} {name}: value {value!r} is not a number {bound}")
    for name, minimum in integers:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise InputError(f"{what} {name}: value {value!r} is not an integer >= {minimum}")


class BackConstraint(NamedTuple):
    """x(y) = k(f(y), C) A: the trained back-constraint (numpy arrays, a pytree).

    Attributes:
        centres: (P, F) the centres' standardised inputs.
        weights: A, (P, q).
        input_mean: (F,) mean of the training inputs (original units).
        input_std: (F,) their standard deviation (1 where constant).
        width: (,) w.
    """

    centres: Float[np.ndarray, "P F"]
    weights: Float[np.ndarray, "P q"]
    input_mean: Float[np.ndarray, " F"]
    input_std: Float[np.ndarray, " F"]
    width: Float[np.ndarray, ""]


def rbf_design(inputs: Float[Array, "N F"], centres: Float[Array, "P F"],
               width: float | Array) -> Float[Array, "N P"]:
    """The back-constraint's RBF features exp(-|f - c_j|^2 / (2 w^2)) of rows and centres.

    Args:
        inputs: (N, F) standardised input rows.
        centres: (P, F) standardised centres.
        width: w (> 0).

    Returns:
        (N, P) features.
    """
    squared = (jnp.sum(inputs**2, 1)[:, None] + jnp.sum(centres**2, 1)[None, :]
               - 2.0 * inputs @ centres.T)
    return jnp.exp(-0.5 * jnp.maximum(squared, 0.0) / width**2)


def back_constraint_latent(constraint: BackConstraint,
                           inputs: Float[np.ndarray, "T F"]) -> Float[np.ndarray, "T q"]:
    """The latent points of data rows: one RBF expansion (numpy; ~0.1 ms per 100 rows).

    Args:
        constraint: the trained back-constraint.
        inputs: (T, F) rows of the back-constraint's input columns, original units.

    Returns:
        (T, q) latents.
    """
    values = np.asarray(inputs, dtype=np.float64)
    columns = constraint.centres.shape[1]
    if values.ndim != 2 or values.shape[1] != columns:
        raise InputError(f"inputs: shape {values.shape} is not (T, {columns})")
    check_finite_rows(values, name="inputs")
    scaled = (values - constraint.input_mean) / constraint.input_std
    centres = np.asarray(constraint.centres)
    # einsum, not BLAS: numpy's OpenBLAS splits a product differently when two evaluation
    # threads call it at once, which moved figures at round-off between 1 and 2 workers
    squared = (np.sum(scaled**2, 1)[:, None] + np.sum(centres**2, 1)[None, :]
               - 2.0 * np.einsum("tf,pf->tp", scaled, centres))
    kernel = np.exp(-0.5 * np.maximum(squared, 0.0) / float(constraint.width) ** 2)
    return np.einsum("tp,pq->tq", kernel, np.asarray(constraint.weights))


def back_constraint_to_arrays(constraint: BackConstraint) -> dict[str, np.ndarray]:
    """Plain arrays of a back-constraint (npz without pickle)."""
    return {name: np.asarray(getattr(constraint, name), dtype=np.float64)
            for name in BackConstraint._fields}


def back_constraint_from_arrays(arrays: dict[str, np.ndarray]) -> BackConstraint:
    """Inverse of `back_constraint_to_arrays` (KeyError where a field is missing)."""
    return BackConstraint(*(np.asarray(arrays[name], dtype=np.float64)
                            for name in BackConstraint._fields))


def _second_differences(trajectory_ids: np.ndarray) -> np.ndarray:
    """(K, 3) row triples (t-1, t, t+1) inside one trajectory (rows of a trajectory contiguous)."""
    ids = np.asarray(trajectory_ids)
    rows = np.arange(1, ids.shape[0] - 1)
    inside = (ids[rows - 1] == ids[rows]) & (ids[rows + 1] == ids[rows])
    middle = rows[inside]
    return np.stack([middle - 1, middle, middle + 1], axis=1).astype(np.int32)


class _Trainable(NamedTuple):
    weights: Float[Array, "P q"]
    kernel: KernelParams
    inducing: Float[Array, "M q"]


def _sector_means(codes: np.ndarray, classes: int, radius: float, latent_dim: int) -> np.ndarray:
    angles = 2.0 * np.pi * np.asarray(codes, dtype=np.float64) / classes
    means = np.zeros((codes.shape[0], latent_dim))
    means[:, 0] = radius * np.cos(angles)
    if latent_dim > 1:
        means[:, 1] = radius * np.sin(angles)
    return means


def _objective(params: _Trainable, arrays: tuple[Array, ...],
               weights: tuple[float, float]) -> Array:
    """Negative Titsias bound of the back-constrained latents plus the sector and dynamics priors."""
    design, targets, means, triples = arrays
    sector_weight, dynamics_weight = weights
    latent = design @ params.weights
    value = sparse_negative_bound(GPLVMParams(latent, params.kernel, params.inducing),
                                  targets)
    if sector_weight:
        value = value + 0.5 * sector_weight * jnp.sum((latent - means) ** 2)
    if dynamics_weight and triples.shape[0]:
        second = latent[triples[:, 0]] - 2.0 * latent[triples[:, 1]] + latent[triples[:, 2]]
        value = value + 0.5 * dynamics_weight * jnp.sum(second**2)
    return value


@blas_threads(1)
def fit_back_constrained(
    y: Float[np.ndarray, "N D"],
    *,
    input_columns: int,
    trajectory_ids: Int[np.ndarray, " N"],
    speed_codes: Int[np.ndarray, " N"] | None = None,
    config: BackConstraintConfig = BackConstraintConfig(),
    latent_dim: int = 2,
    num_inducing: int = 100,
    exact: bool = False,
    seed: int = 0,
) -> tuple[GPLVMFit, BackConstraint]:
    """Fit a back-constrained GPLVM (sparse Titsias bound, Adam) with the optional priors.

    Args:
        y: (N, D) data rows (standardised per column inside, as `fit_gplvm`).
        input_columns: F, the leading columns the back-constraint reads (1..D).
        trajectory_ids: (N,) trajectory of every row (rows of one trajectory contiguous).
        speed_codes: (N,) speed class 0..S-1 of every row for the sector prior; None: no prior.
        config: the back-constraint and its priors.
        latent_dim: q.
        num_inducing: M, inducing points of the sparse bound.
        exact: build the exact GP decoder (K^-1 Y over all N latents) on the trained latents
            instead of the sparse one (the fit itself always uses the sparse bound: an exact
            objective costs ~2 s per evaluation at N = 3000).
        seed: chooses the centres and the inducing points; same seed, same model.

    Returns:
        (the fit, its model's latents = the back-constraint at the training rows; the
        back-constraint).
    """
    require_float64("fit_back_constrained")
    started = time.perf_counter()
    raw = np.asarray(y, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[0] < max(config.centres, latent_dim + 2):
        raise InputError(f"y: shape {raw.shape} has fewer rows than the {config.centres} "
                         "back-constraint centres")
    check_finite_rows(raw, name="y")
    if isinstance(input_columns, bool) or not isinstance(input_columns, int) or \
            not 1 <= input_columns <= raw.shape[1]:
        raise InputError(f"input_columns: value {input_columns!r} is not an integer in "
                         f"[1, {raw.shape[1]}]")
    ids = np.asarray(trajectory_ids)
    if ids.shape != (raw.shape[0],):
        raise InputError(f"trajectory_ids: shape {ids.shape} is not ({raw.shape[0]},)")
    mean, std = raw.mean(axis=0), raw.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    data = (raw - mean) / std
    inputs = data[:, :input_columns]
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4242]))
    centre_rows = np.sort(rng.choice(raw.shape[0], size=config.centres, replace=False))
    centres = inputs[centre_rows]
    design = np.asarray(rbf_design(jnp.asarray(inputs), jnp.asarray(centres), config.width))
    start = pca_latent(data, latent_dim)
    prior_means = np.zeros((raw.shape[0], latent_dim))
    sector = speed_codes is not None and config.sector_weight > 0
    if sector:
        codes = np.asarray(speed_codes)
        if codes.shape != (raw.shape[0],) or codes.min() < 0:
            raise InputError(f"speed_codes: shape {codes.shape} is not ({raw.shape[0]},) of "
                             "classes >= 0")
        prior_means = _sector_means(codes, int(codes.max()) + 1, config.sector_radius, latent_dim)
        start = prior_means + 0.5 * start  # start inside the sectors; the fit spreads them
    # least-squares start: the back-constraint that best reproduces the start latents
    gram = design.T @ design + config.ridge * raw.shape[0] * np.eye(config.centres)
    weights0 = np.linalg.solve(gram, design.T @ start)
    latent0 = design @ weights0
    inducing_rows = np.sort(rng.choice(raw.shape[0], size=min(num_inducing, raw.shape[0]),
                                       replace=False))
    trainable = _Trainable(jnp.asarray(weights0), init_kernel_params(latent_dim, noise_variance=0.1),
                           jnp.asarray(latent0[inducing_rows]))
    targets = jnp.asarray(data)
    design_j = jnp.asarray(design)
    means_j = jnp.asarray(prior_means)
    triples = jnp.asarray(_second_differences(ids))
    sector_weight = float(config.sector_weight) if sector else 0.0
    dynamics_weight = float(config.dynamics_weight)

    schedule = optax.cosine_decay_schedule(config.learning_rate, max(config.steps, 1), alpha=0.02)
    optimiser = optax.adam(schedule)
    weights = (sector_weight, dynamics_weight)

    @jax.jit
    def run(params: _Trainable, arrays: tuple[Array, ...]) -> tuple[_Trainable, Array]:
        def step(carry: tuple[_Trainable, Any], _: None) -> tuple[tuple[_Trainable, Any], Array]:
            current, state = carry
            value, grad = jax.value_and_grad(_objective)(current, arrays, weights)
            updates, state = optimiser.update(grad, state, current)
            return (optax.apply_updates(current, updates), state), value

        (final, _), values = jax.lax.scan(step, (params, optimiser.init(params)), None,
                                          length=config.steps)
        return final, jnp.append(values, _objective(final, arrays, weights))

    final, history = run(trainable, (design_j, targets, means_j, triples))
    latent = design_j @ final.weights
    params = GPLVMParams(latent, final.kernel, None if exact else final.inducing)
    model = build_gplvm(params, targets, data_mean=mean, data_std=std)
    history_np = np.asarray(history)
    fit = GPLVMFit(model=model, loss_history=history_np,
                   trainer="exact-bc" if exact else "sparse-bc",
                   seconds=time.perf_counter() - started, steps=config.steps,
                   evaluations=config.steps + 1, final_loss=float(history_np[-1]),
                   stopped_early=False)
    constraint = BackConstraint(centres=centres, weights=np.asarray(final.weights),
                                input_mean=mean[:input_columns], input_std=std[:input_columns],
                                width=np.asarray(float(config.width)))
    return fit, constraint
