"""Fitting a GPLVM: validation, standardisation, PCA start, warm-up stages, the trainer loop.

Defaults, measured on the 3000 x 11 demos (bench/gplvm.py; GPy sparse: bound -30111 after 1000
evaluations in 168 s):
- "sparse": Adam (lr 0.1, cosine decay) for 300 steps from PCA (paper Algorithm 1 step 2): bound
  -31775 .. -33437 over seeds 0-3 in about 3 s warm, 7 s with compilation. Same step budget:
  L-BFGS -28376, optax L-BFGS -28595, Adam -31775 (lr 0.05). Adam's noisy early steps move the
  latents globally; L-BFGS refines locally and settles in a poorer layout.
- optional coarse-to-fine warm-up (`warmup_steps` > 0 on N >= COARSE_MIN_FRAMES frames): fit
  every k-th frame (about COARSE_FRAMES), project the others into that latent space, then fit all
  (L-BFGS: -30645 after 300 + 200 steps, against -30019 after 1000 plain steps).
- "exact" without `init_model` starts from a sparse fit with EXACT_WARMUP_INDUCING (300) inducing
  points and runs L-BFGS: each evaluation factorises the N x N covariance, so the optimiser with
  the fewest evaluations wins, and the closer the start the fewer it needs. GPy's full GPLVM
  (200 evaluations, 475 s, NLL -91776) was reached after 78 s from a 100-point warm-up and after
  41 s from a 300-point one (warm-up included; final NLL -112139 after 70 exact steps).
- "algorithm1" starts from PCA, as the paper does.

Large data (issue 17; bench/gplvm_scaling.py): from LARGE_DATA_FRAMES frames on, the sparse
trainer pads N to `trainer_bucket_size` (<= 12.5 % more rows, masked: a padded row adds exactly nothing to
the bound and gets a zero gradient) so that every N of a bucket shares one compiled program, and
the bound's O(N) part goes through `objectives.psi_statistics` (hand-written VJP). Below it the
original graph runs unchanged, bit for bit (the default ~3000-frame data: their Adam run is
chaotic, and a last-bit change of the gradient moves the final bound by 0.2-5 %). The final bound
is one jitted call (op by op it compiled ~60 small kernels, ~4.5 s of a 3000-frame fit).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.evaluate import gplvm_nll
from imfo_runtime.learning.gplvm.kernel import init_kernel_params
from imfo_runtime.learning.gplvm.model import GPLVM, build_gplvm, gplvm_params
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    PaddedTargets,
    padded_targets,
    sparse_negative_bound,
)
from imfo_runtime.learning.gplvm.padding import bucket_size
from imfo_runtime.learning.gplvm.project import project_standardised
from imfo_runtime.learning.gplvm.trainers import (
    OPTIMISER_NAMES,
    TRAINER_NAMES,
    accepts_losses,
    make_trainer,
    run_chunks,
)
from imfo_runtime.precision import require_float64

__all__ = [
    "GPLVMFit",
    "accepts_losses",
    "fit_gplvm",
    "planned_steps",
    "pca_latent",
    "DEFAULT_STEPS",
    "DEFAULT_WARMUP_STEPS",
    "DEFAULT_OPTIMISER",
    "COARSE_MIN_FRAMES",
    "EXACT_WARMUP_INDUCING",
    "check_finite_rows",
    "COARSE_FRAMES",
    "LARGE_DATA_FRAMES",
    "trainer_bucket_size",
]

DEFAULT_STEPS = {"sparse": 300, "exact": 150, "algorithm1": 2000}
DEFAULT_WARMUP_STEPS = {"sparse": 0, "exact": DEFAULT_STEPS["sparse"], "algorithm1": 0}
DEFAULT_OPTIMISER = {"sparse": "adam", "exact": "lbfgs", "algorithm1": "lbfgs"}
EXACT_WARMUP_INDUCING = 300
COARSE_MIN_FRAMES = 1500
COARSE_FRAMES = 750
# From this many frames on, the sparse trainer pads N up to `trainer_bucket_size` (a masked bound: padded
# rows add exactly nothing) and uses the hand-written psi-statistics VJP. Below it the original
# graph runs unchanged: the default data (~3000 frames) give the same model bit for bit.
LARGE_DATA_FRAMES = 8192
BUCKET_STEPS = 8  # buckets per doubling of N: at most 1/8 = 12.5 % padding

ProgressCallback = Callable[..., bool | None]
"""``callback(steps_done, loss)`` after every chunk of steps; a callback that also takes a keyword
``losses`` (or ``**kwargs``) gets the chunk's per-step losses as ``losses=`` (see `fit_gplvm`)."""


@dataclass(frozen=True)
class GPLVMFit:
    """Result of `fit_gplvm`.

    Attributes:
        model: the fitted GPLVM (decode factors cached).
        loss_history: objective per step of this stage (negative log-likelihood for "exact", the
            negative Titsias bound for "sparse", both after the step, the first entry at the start;
            for "algorithm1" the subset NLL scaled to N points at the start of each step).
        trainer: which trainer ran.
        seconds: wall time, compilation and warm-up stages included.
        steps: optimiser steps of this stage.
        evaluations: objective evaluations of this stage (line-search trials included).
        final_loss: the objective of the returned model (as `gplvm_nll(model)`).
        stopped_early: whether the callback or ``stop_requested`` asked to stop.
        warmup: the fit this one started from (the coarse fit for "sparse", the sparse fit for
            "exact"), or None.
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
            f"y: shape {array.shape} has too few rows; need at least {latent_dim + 2} frames"
        )
    check_finite_rows(array, name="y")
    return array


def check_finite_rows(values: np.ndarray, *, name: str) -> None:
    """Raise InputError naming the first non-finite entry (row, column) of a 2-D array."""
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        row, column = bad[0]
        raise InputError(
            f"{name}: value {values[row, column]} at row {row} column {column} is not finite"
        )


def _check_count(name: str, value, *, minimum: int, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        kind = "positive" if minimum == 1 else "non-negative"
        raise InputError(f"{name}: {value!r} is not a {kind} integer")


def _validate_choices(*, latent_dim, trainer, num_steps, num_inducing, warmup_steps, optimiser):
    _check_count("latent_dim", latent_dim, minimum=1)
    if trainer not in TRAINER_NAMES:
        raise InputError(f"trainer: {trainer!r} is not one of {', '.join(TRAINER_NAMES)}")
    _check_count("num_steps", num_steps, minimum=0, allow_none=True)
    _check_count("num_inducing", num_inducing, minimum=1)
    _check_count("warmup_steps", warmup_steps, minimum=0, allow_none=True)
    if optimiser is not None and optimiser not in OPTIMISER_NAMES:
        raise InputError(f"optimiser: {optimiser!r} is not one of {', '.join(OPTIMISER_NAMES)}")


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


def _start_params(
    data: np.ndarray,
    *,
    latent_dim: int,
    sparse: bool,
    num_inducing: int,
    seed: int,
    init: GPLVMParams | None,
) -> GPLVMParams:
    if init is None:
        latent = jnp.asarray(pca_latent(data, latent_dim))
        kernel = init_kernel_params(latent_dim, noise_variance=0.1)
        inducing = None
    else:
        latent, kernel, inducing = jnp.asarray(init.latent), init.kernel, init.inducing
    if sparse and inducing is None:
        rng = np.random.default_rng(seed)
        count = latent.shape[0]
        chosen = np.sort(rng.choice(count, size=min(num_inducing, count), replace=False))
        inducing = latent[chosen]
    return GPLVMParams(latent, kernel, inducing if sparse else None)


def _check_warm_start(init_model: GPLVM, data: np.ndarray, latent_dim: int) -> None:
    if tuple(init_model.data.shape) != data.shape:
        raise InputError(
            f"init_model: trained on data of shape {tuple(init_model.data.shape)}, "
            f"not the given {data.shape}; a warm start needs the same frames"
        )
    if init_model.latent.shape[1] != latent_dim:
        raise InputError(
            f"init_model: latent_dim {init_model.latent.shape[1]} differs from {latent_dim}"
        )


def trainer_bucket_size(count: int) -> int:
    """Rows the sparse trainer pads `count` frames to (`count` itself below LARGE_DATA_FRAMES).

    From LARGE_DATA_FRAMES on: the next multiple of 2^(floor(log2 count) - 3), i.e. eight
    buckets per doubling (BUCKET_STEPS), at most 12.5 % padding; every N in a bucket shares one
    compilation. The rule is `padding.bucket_size` with this trainer's parameters (read at call
    time, so tests can move the threshold).

    Args:
        count: frames.

    Returns:
        The padded row count (>= count).
    """
    return bucket_size(count, per_octave=BUCKET_STEPS, exact_below=LARGE_DATA_FRAMES)


@jax.jit
def _sparse_value(
    params: GPLVMParams, targets: Float[jax.Array, "N D"] | PaddedTargets
) -> Float[jax.Array, ""]:
    """The negative Titsias bound, one compiled call (op by op it compiled ~60 small kernels)."""
    return sparse_negative_bound(params, targets)


def _pad_params(params: GPLVMParams, size: int) -> GPLVMParams:
    """Latents padded with zero rows to `size` (their kernel columns are masked out)."""
    latent = np.zeros((size, params.latent.shape[1]))
    latent[: params.latent.shape[0]] = np.asarray(params.latent)
    return params._replace(latent=jnp.asarray(latent))


def _coarse_subset(count: int) -> np.ndarray | None:
    if count < COARSE_MIN_FRAMES:
        return None
    return np.arange(0, count, math.ceil(count / COARSE_FRAMES))


def planned_steps(
    num_frames: int,
    *,
    trainer: str = "sparse",
    num_steps: int | None = None,
    warmup_steps: int | None = None,
    warm_start: bool = False,
) -> int:
    """Total steps `fit_gplvm` will report to its callback (warm-up stages included).

    `warm_start=True` for a fit given an `init_model` (it runs no warm-up stage).
    """
    steps = DEFAULT_STEPS[trainer] if num_steps is None else num_steps
    warmup = DEFAULT_WARMUP_STEPS[trainer] if warmup_steps is None else warmup_steps
    if warm_start:
        warmup = 0
    if trainer == "sparse":
        return steps + (warmup if _coarse_subset(num_frames) is not None else 0)
    if trainer == "exact" and warmup:
        return steps + planned_steps(num_frames, trainer="sparse", num_steps=warmup)
    return steps


def _fit(
    raw: np.ndarray,
    *,
    latent_dim: int,
    trainer: str,
    num_steps: int | None,
    num_inducing: int,
    seed: int,
    init: GPLVMParams | None,
    callback: ProgressCallback | None,
    warmup_steps: int | None,
    optimiser: str | None,
    offset: int,
    stop_requested: Callable[[], bool] | None = None,
) -> GPLVMFit:
    started = time.perf_counter()
    mean = raw.mean(axis=0)
    std = raw.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    data = (raw - mean) / std
    targets = jnp.asarray(data)
    warmup_wanted = DEFAULT_WARMUP_STEPS[trainer] if warmup_steps is None else warmup_steps
    common = dict(latent_dim=latent_dim, num_inducing=num_inducing, seed=seed, optimiser=optimiser)
    warmup = None
    subset = _coarse_subset(raw.shape[0])
    if init is None and warmup_wanted > 0 and trainer == "sparse" and subset is not None:
        warmup = _fit(
            raw[subset],
            trainer="sparse",
            num_steps=warmup_wanted,
            init=None,
            callback=callback,
            stop_requested=stop_requested,
            warmup_steps=0,
            offset=offset,
            **common,
        )
        offset += warmup.steps
        coarse = warmup.model
        latent = np.empty((raw.shape[0], latent_dim))
        latent[subset] = np.asarray(coarse.latent)
        rest = np.setdiff1d(np.arange(raw.shape[0]), subset)
        rest_data = (raw[rest] - np.asarray(coarse.data_mean)) / np.asarray(coarse.data_std)
        latent[rest] = np.asarray(project_standardised(coarse, jnp.asarray(rest_data), 0.0))
        init = GPLVMParams(jnp.asarray(latent), coarse.kernel, coarse.inducing)
    elif init is None and warmup_wanted > 0 and trainer == "exact":
        warmup = _fit(
            raw,
            trainer="sparse",
            num_steps=warmup_wanted,
            init=None,
            callback=callback,
            stop_requested=stop_requested,
            warmup_steps=None,
            offset=offset,
            **{**common, "num_inducing": max(num_inducing, EXACT_WARMUP_INDUCING)},
        )
        offset += planned_steps(raw.shape[0], trainer="sparse", num_steps=warmup_wanted)
        init = gplvm_params(warmup.model)
    if warmup is not None and warmup.stopped_early:
        num_steps = 0
    params = _start_params(
        data,
        latent_dim=latent_dim,
        sparse=trainer == "sparse",
        num_inducing=num_inducing,
        seed=seed,
        init=init,
    )
    steps_wanted = DEFAULT_STEPS[trainer] if num_steps is None else int(num_steps)
    runner = make_trainer(
        trainer,
        optimiser=DEFAULT_OPTIMISER[trainer] if optimiser is None else optimiser,
        seed=seed,
        total_steps=steps_wanted,
    )
    train_targets = targets
    if trainer == "sparse" and raw.shape[0] >= LARGE_DATA_FRAMES:
        size = trainer_bucket_size(raw.shape[0])
        train_targets = padded_targets(data, size)
        params = _pad_params(params, size)
    final, value, history, steps, evaluations, stopped = run_chunks(
        runner, params, train_targets, num_steps=steps_wanted, callback=callback, offset=offset,
        stop_requested=stop_requested,
    )
    model = _build_model(final, train_targets, targets, data_mean=mean, data_std=std)
    if value is not None and steps > 0:
        final_loss = float(value)
    elif trainer == "sparse":
        final_loss = float(_sparse_value(final, train_targets))
    else:
        final_loss = gplvm_nll(model)
    return GPLVMFit(
        model=model,
        loss_history=history,
        trainer=trainer,
        seconds=time.perf_counter() - started,
        steps=steps,
        evaluations=evaluations,
        final_loss=final_loss,
        stopped_early=stopped or (warmup is not None and warmup.stopped_early),
        warmup=warmup,
    )


def _build_model(
    final: GPLVMParams,
    train_targets: Float[jax.Array, "P D"] | PaddedTargets,
    targets: Float[jax.Array, "N D"],
    *,
    data_mean: Float[np.ndarray, " D"],
    data_std: Float[np.ndarray, " D"],
) -> GPLVM:
    """The model of the trained parameters.

    A padded fit is built padded (one compilation per bucket; the decode factors see only the
    real rows), then cut back to its real rows on the host (no per-N slice kernel).

    Args:
        final: trained parameters (latents padded like `train_targets`).
        train_targets: what the trainer saw: `targets` itself or their `PaddedTargets`.
        targets: (N, D) standardised data.
        data_mean, data_std: the normaliser.

    Returns:
        The model over the N real rows.
    """
    model = build_gplvm(final, train_targets, data_mean=data_mean, data_std=data_std)
    if isinstance(train_targets, PaddedTargets):
        latent = np.asarray(final.latent)[: targets.shape[0]]
        model = model._replace(latent=jnp.asarray(latent), data=targets)
    return model


@blas_threads(1)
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
    warmup_steps: int | None = None,
    optimiser: Literal["lbfgs", "optax_lbfgs", "adam"] | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> GPLVMFit:
    """Fit a GPLVM to data rows (each column standardised inside; the model keeps the normaliser).

    Args:
        y: (N, D) data, e.g. stacked HAS rows (timestamp column included: it separates speeds).
        latent_dim: q, the latent dimension (the paper's 2).
        trainer: "sparse" (Titsias bound, L-BFGS), "exact" (exact marginal likelihood, L-BFGS),
            or "algorithm1" (the paper's subset + momentum updates). See the module docstring
            for the warm-up stages.
        num_steps: optimiser steps of the main stage (`DEFAULT_STEPS[trainer]` when None).
        num_inducing: M, inducing points of the sparse model (the exact trainer's sparse warm-up
            uses at least EXACT_WARMUP_INDUCING).
        seed: seeds the inducing-point choice and Algorithm 1's subsets; same seed, same model.
        init_model: a model fitted on the same data to start from (no warm-up stage then).
        callback: called as `callback(steps_done, loss)` after every chunk of steps, steps counted
            across stages (`planned_steps` gives the total), `loss` the chunk's last step's;
            returning True stops (a stop in a warm-up stage skips the later stages). A callback
            that takes a keyword `losses` (or `**kwargs`) is also given `losses=`: the chunk's
            per-step losses, a (k,) float array for steps `steps_done - k + 1 .. steps_done`
            (every step, for a live curve); `losses[-1] == loss`.
        warmup_steps: steps of the warm-up stage (`DEFAULT_WARMUP_STEPS[trainer]` when None; 0:
            none, i.e. plain PCA start).
        optimiser: "adam" (cosine-decayed), "lbfgs" (compact L-BFGS) or "optax_lbfgs", for the
            sparse and exact trainers and their warm-up stages; None: `DEFAULT_OPTIMISER`, the
            fastest measured (Adam for the cheap sparse bound, L-BFGS for the exact objective).
        stop_requested: asked while the fit runs (see `run_chunks`); True stops it within
            `STOP_POLL_S`, with the parameters of the last chunk reported to ``callback`` (the
            chunk computing then is dropped; later stages are skipped). None: callback only.

    Returns:
        GPLVMFit with the model and its loss history.
    """
    require_float64("fit_gplvm")
    _validate_choices(
        latent_dim=latent_dim,
        trainer=trainer,
        num_steps=num_steps,
        num_inducing=num_inducing,
        warmup_steps=warmup_steps,
        optimiser=optimiser,
    )
    raw = _validate_data(y, latent_dim=latent_dim)
    init = None
    if init_model is not None:
        _check_warm_start(init_model, raw, latent_dim)
        init = gplvm_params(init_model)
    return _fit(
        raw,
        latent_dim=latent_dim,
        trainer=trainer,
        num_steps=num_steps,
        num_inducing=num_inducing,
        seed=seed,
        init=init,
        callback=callback,
        warmup_steps=warmup_steps,
        optimiser=optimiser,
        offset=0,
        stop_requested=stop_requested,
    )
