"""GPLVM public API: fit, project (data -> latent), decode (latent -> data), objective values.

Importing this module switches JAX to float64 (`jax_enable_x64`): the exact model's Cholesky of an
N x N covariance with a small noise variance needs it, and it must hold before any array is made,
whoever imports first.

Paper Sec. 3.1.2 and Algorithm 1; see `gplvm_objectives` for the objectives (same definition and
constants as GPy's), `gplvm_trainers` for the three trainers, `gplvm_project` for projection/decoding.
"""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Literal  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jaxtyping import Float  # noqa: E402

from imfo_runtime.errors import InputError  # noqa: E402
from imfo_runtime.learning.gplvm_kernel import KernelParams, init_kernel_params  # noqa: E402
from imfo_runtime.learning.gplvm_model import (  # noqa: E402
    GPLVM,
    build_gplvm,
    gplvm_from_arrays,
    gplvm_params,
    gplvm_to_arrays,
)
from imfo_runtime.learning.gplvm_objectives import (  # noqa: E402
    GPLVMParams,
    exact_negative_log_likelihood,
    sparse_negative_bound,
)
from imfo_runtime.learning.gplvm_project import (  # noqa: E402
    decode_standardised,
    predict_standardised,
    project_standardised,
)
from imfo_runtime.learning.gplvm_trainers import (  # noqa: E402
    OPTIMISER_NAMES,
    TRAINER_NAMES,
    make_trainer,
)  # noqa: E402

__all__ = [
    "GPLVM",
    "GPLVMFit",
    "KernelParams",
    "fit_gplvm",
    "project_to_latent",
    "decode_latent",
    "gplvm_nll",
    "reconstruction_rmse",
    "pca_latent",
    "gplvm_to_arrays",
    "gplvm_from_arrays",
    "DEFAULT_STEPS",
]

DEFAULT_STEPS = {"sparse": 400, "exact": 30, "algorithm1": 2000}
EXACT_WARMUP_STEPS = 300

ProgressCallback = Callable[[int, float], bool | None]


@dataclass(frozen=True)
class GPLVMFit:
    """Result of `fit_gplvm`.

    Attributes:
        model: the fitted GPLVM (decode factors cached).
        loss_history: objective value at the start of every step (negative log-likelihood; the
            negative Titsias bound for "sparse"; Algorithm 1's subset NLL scaled to N points).
        trainer: which trainer ran.
        seconds: wall time of the fit, compilation and any warm-up stage included.
        steps: optimiser steps taken (this stage only).
        evaluations: objective evaluations (L-BFGS line-search trials included; this stage only).
        final_loss: the objective of the returned model (`gplvm_nll(model)`).
        stopped_early: whether the callback asked to stop.
        warmup: the sparse fit an exact fit started from, if it ran one.
    """

    model: GPLVM
    loss_history: np.ndarray
    trainer: str
    seconds: float
    steps: int
    evaluations: int
    final_loss: float
    stopped_early: bool
    warmup: GPLVMFit | None = None


def _validate_data(y: np.ndarray, *, latent_dim: int) -> np.ndarray:
    array = np.asarray(y, dtype=np.float64)
    if array.ndim != 2:
        raise InputError(f"y: shape {array.shape} is not 2-D; expected (N, D) rows of frames")
    count, columns = array.shape
    if count < latent_dim + 2 or columns < 1:
        raise InputError(
            f"y: shape {array.shape} has too few rows; need at least {latent_dim + 2} frames and 1 column"
        )
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        row, column = bad[0]
        raise InputError(
            f"y: value {array[row, column]} at row {row} column {column} is not finite"
        )
    return array


def _validate_choice(latent_dim: int, trainer: str, num_steps: int | None, num_inducing: int):
    if not isinstance(latent_dim, int | np.integer) or latent_dim < 1:
        raise InputError(f"latent_dim: {latent_dim!r} is not a positive integer")
    if trainer not in TRAINER_NAMES:
        raise InputError(f"trainer: {trainer!r} is not one of {', '.join(TRAINER_NAMES)}")
    if num_steps is not None and (not isinstance(num_steps, int | np.integer) or num_steps < 0):
        raise InputError(f"num_steps: {num_steps!r} is not a non-negative integer")
    if not isinstance(num_inducing, int | np.integer) or num_inducing < 1:
        raise InputError(f"num_inducing: {num_inducing!r} is not a positive integer")


def pca_latent(data: Float[np.ndarray, "N D"], latent_dim: int) -> Float[np.ndarray, "N q"]:
    """PCA scores of centred data, each column scaled to unit variance (GPy's initialisation).

    The sign of each component is fixed (largest-magnitude loading positive) for determinism.
    """
    centred = data - data.mean(axis=0)
    _, _, components = np.linalg.svd(centred, full_matrices=False)
    components = components[:latent_dim]
    signs = np.sign(components[np.arange(components.shape[0]), np.argmax(np.abs(components), 1)])
    scores = centred @ (components * signs[:, None]).T
    if scores.shape[1] < latent_dim:
        scores = np.hstack([scores, np.zeros((scores.shape[0], latent_dim - scores.shape[1]))])
    std = scores.std(axis=0)
    return scores / np.where(std > 0, std, 1.0)


def _initial_params(
    data: np.ndarray,
    *,
    latent_dim: int,
    sparse: bool,
    num_inducing: int,
    seed: int,
    init_model: GPLVM | None,
) -> GPLVMParams:
    if init_model is not None:
        latent = jnp.asarray(init_model.latent)
        kernel = init_model.kernel
        inducing = init_model.inducing
    else:
        latent = jnp.asarray(pca_latent(data, latent_dim))
        kernel = init_kernel_params(
            latent_dim, lengthscale=1.0, signal_variance=1.0, noise_variance=0.1
        )
        inducing = None
    if sparse and inducing is None:
        rng = np.random.default_rng(seed)
        count = latent.shape[0]
        chosen = np.sort(rng.choice(count, size=min(num_inducing, count), replace=False))
        inducing = latent[chosen]
    if not sparse:
        inducing = None
    return GPLVMParams(latent, kernel, inducing)


def _check_warm_start(init_model: GPLVM, data: np.ndarray, latent_dim: int) -> None:
    if tuple(init_model.data.shape) != data.shape:
        raise InputError(
            f"init_model: trained on data of shape {tuple(init_model.data.shape)}, "
            f"not the given {data.shape}; a warm start needs the same frames"
        )
    if init_model.latent.shape[1] != latent_dim:
        raise InputError(
            f"init_model: latent_dim {init_model.latent.shape[1]} differs from latent_dim {latent_dim}"
        )


def _run(trainer, params, targets, *, num_steps, callback):
    state = trainer.init(params, targets)
    history: list[np.ndarray] = []
    evaluations = 0
    steps = 0
    stopped = False
    while steps < num_steps:
        state, values, trials = trainer.run_chunk(state, targets)
        take = min(trainer.chunk, num_steps - steps)
        values = np.asarray(values)[:take]
        history.append(values)
        evaluations += int(np.sum(np.asarray(trials)[:take]))
        steps += take
        if callback is not None and callback(steps, float(values[-1])):
            stopped = True
            break
    final = trainer.params_of(state)
    final_value = trainer.value_of(state)
    loss_history = np.concatenate(history) if history else np.zeros((0,))
    return final, final_value, loss_history, steps, evaluations, stopped


def fit_gplvm(
    y: Float[np.ndarray, "N D"],
    *,
    latent_dim: int = 2,
    trainer: Literal["sparse", "exact", "algorithm1"] = "sparse",
    num_steps: int | None = None,
    num_inducing: int = 100,
    seed: int = 0,
    init_model: GPLVM | None = None,
    callback: ProgressCallback | None = None,
    warmup_steps: int = EXACT_WARMUP_STEPS,
    optimiser: Literal["lbfgs", "optax_lbfgs", "adam"] = "lbfgs",
) -> GPLVMFit:
    """Fit a GPLVM to data rows (each column standardised inside; the model keeps the normaliser).

    Args:
        y: (N, D) data, e.g. stacked HAS rows (timestamp column included: it separates speeds).
        latent_dim: q, the latent dimension (the paper's 2).
        trainer: "sparse" (Titsias bound, L-BFGS), "exact" (exact marginal likelihood, L-BFGS; warm
            started from a sparse fit of `warmup_steps` steps unless `init_model` is given), or
            "algorithm1" (the paper's subset + momentum updates).
        num_steps: optimiser steps (`DEFAULT_STEPS[trainer]` when None); the last chunk may be cut.
        num_inducing: M, inducing points of the sparse model.
        seed: seeds the inducing-point choice and Algorithm 1's subsets; same seed, same model.
        init_model: a model fitted on the same data to start from (warm start).
        callback: called as `callback(steps_done, last_loss)` after every chunk; returning True stops.
        warmup_steps: sparse steps before an exact fit that has no `init_model`.
        optimiser: "lbfgs" (compact L-BFGS, the fastest measured), "optax_lbfgs" or "adam"
            (cosine-decayed) for the sparse and exact trainers; Algorithm 1 has its own updates.

    Returns:
        GPLVMFit with the model and its loss history.
    """
    _validate_choice(latent_dim, trainer, num_steps, num_inducing)
    if optimiser not in OPTIMISER_NAMES:
        raise InputError(f"optimiser: {optimiser!r} is not one of {', '.join(OPTIMISER_NAMES)}")
    raw = _validate_data(y, latent_dim=latent_dim)
    started = time.perf_counter()
    mean = raw.mean(axis=0)
    std = raw.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    data = (raw - mean) / std
    if init_model is not None:
        _check_warm_start(init_model, data, latent_dim)
    warmup = None
    if trainer == "exact" and init_model is None and warmup_steps > 0:
        warmup = fit_gplvm(
            raw,
            latent_dim=latent_dim,
            trainer="sparse",
            num_steps=warmup_steps,
            num_inducing=num_inducing,
            seed=seed,
            callback=callback,
        )
        init_model = warmup.model
        if warmup.stopped_early:
            return warmup
    params = _initial_params(
        data,
        latent_dim=latent_dim,
        sparse=trainer == "sparse",
        num_inducing=num_inducing,
        seed=seed,
        init_model=init_model,
    )
    steps_wanted = DEFAULT_STEPS[trainer] if num_steps is None else int(num_steps)
    runner = make_trainer(trainer, optimiser=optimiser, seed=seed, total_steps=steps_wanted)
    targets = jnp.asarray(data)
    final, final_value, history, steps, evaluations, stopped = _run(
        runner, params, targets, num_steps=steps_wanted, callback=callback
    )
    model = build_gplvm(final, targets, data_mean=mean, data_std=std)
    final_loss = gplvm_nll(model) if final_value is None else float(final_value)
    return GPLVMFit(
        model=model,
        loss_history=history,
        trainer=trainer,
        seconds=time.perf_counter() - started,
        steps=steps,
        evaluations=evaluations,
        final_loss=final_loss,
        stopped_early=stopped,
        warmup=warmup,
    )


def gplvm_nll(model: GPLVM, *, objective: Literal["auto", "exact", "sparse"] = "auto") -> float:
    """Negative log-likelihood on the model's standardised training data, as GPy reports it.

    Args:
        model: a fitted GPLVM.
        objective: "exact" (-log p(Y|X, beta)), "sparse" (negative Titsias bound, needs inducing
            inputs) or "auto" (the model's own: sparse if it has inducing inputs).
    """
    if objective not in ("auto", "exact", "sparse"):
        raise InputError(f"objective: {objective!r} is not one of auto, exact, sparse")
    if objective == "auto":
        objective = "sparse" if model.is_sparse else "exact"
    if objective == "sparse":
        if not model.is_sparse:
            raise InputError(
                "objective: 'sparse' needs a model with inducing inputs; this one is exact"
            )
        return float(sparse_negative_bound(gplvm_params(model), model.data))
    params = GPLVMParams(model.latent, model.kernel, None)
    return float(exact_negative_log_likelihood(params, model.data))


def _validate_frames(model: GPLVM, array: np.ndarray, *, name: str, columns: int) -> np.ndarray:
    values = np.asarray(array, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != columns or values.shape[0] < 1:
        raise InputError(f"{name}: shape {values.shape} is not (T, {columns}) with T >= 1")
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        row, column = bad[0]
        raise InputError(
            f"{name}: value {values[row, column]} at row {row} column {column} is not finite"
        )
    return values


def project_to_latent(
    model: GPLVM, y_new: Float[np.ndarray, "T D"], *, smooth: float = 0.0
) -> Float[np.ndarray, "T q"]:
    """Latent points of new frames with the model fixed (HAS -> HLS, paper Sec. 3.3 a).

    Each frame starts at the best latent of its nearest training frames (data space) and takes
    damped Newton steps on the predictive likelihood; all frames in one jitted, vmapped call
    (compiled once per (T, D)).

    Args:
        model: a fitted GPLVM.
        y_new: (T, D) frames in original units.
        smooth: >= 0; Whittaker smoothing weight along the trajectory (0: none).

    Returns:
        (T, q) latents.
    """
    columns = int(model.data.shape[1])
    frames = _validate_frames(model, y_new, name="y_new", columns=columns)
    if not math.isfinite(float(smooth)) or float(smooth) < 0.0:
        raise InputError(f"smooth: {smooth!r} is not a finite number >= 0")
    standardised = (frames - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    latent = project_standardised(model, jnp.asarray(standardised), jnp.asarray(float(smooth)))
    return np.asarray(latent)


def decode_latent(
    model: GPLVM, x: Float[np.ndarray, "T q"]
) -> tuple[Float[np.ndarray, "T D"], Float[np.ndarray, " T"]]:
    """GP posterior mean (original units) and variance of f (standardised units) at latent points.

    The variance is the model's confidence in a decoded frame (shared by all columns); for exact
    models it is conditioned on the nearest training latents (see `gplvm_model`).
    """
    points = _validate_frames(model, x, name="x", columns=int(model.latent.shape[1]))
    mean, variance = decode_standardised(model, jnp.asarray(points))
    return np.asarray(mean), np.asarray(variance)


def reconstruction_rmse(model: GPLVM) -> float:
    """RMSE, in standardised units, of decoding the training latents against the training data."""
    mean, _ = predict_standardised(model, model.latent)
    return float(jnp.sqrt(jnp.mean((mean - model.data) ** 2)))
