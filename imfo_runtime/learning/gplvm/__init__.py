"""GPLVM public API: fit, project (data -> latent), decode (latent -> data), objective values.

The GPLVMs need JAX in float64 (the exact model's Cholesky of an N x N covariance with a small
noise variance): the entry points switch it on (`imfo_runtime.enable_float64()`, see
`imfo_runtime.precision`) before any array is made; fitting and loading check it.

It also switches on JAX's persistent compilation cache (`configure_compilation_cache`: the
user's cache directory, `IMFO_JAX_CACHE=0` opts out).

The public functions run with scipy's OpenBLAS limited to one thread (see `blas`: its
worker threads otherwise fight XLA's for the two cores, 10x slower), except the exact model's
host-side N x N factorisation, which uses every core.

Paper Sec. 3.1.2 and Algorithm 1. Modules: `kernel` (ARD RBF), `objectives` (exact
marginal likelihood with a hand-written VJP, Titsias bound; GPy's definitions and constants),
`lbfgs` (compact L-BFGS), `trainers` (exact / sparse / Algorithm 1), `fit`
(stages and the loop), `model` (the pytree and its cached decode factors), `project`
(projection and decoding; it dispatches to `inference`, the cached paths), `predictive` (the
numerics both paths share), `padding` (bucketed batch sizes), `evaluate` (objective values),
`back_constraint` (the back-constrained GPLVM and its priors), `sector_layout` (speed sectors
of one shared action layout), `blas` (BLAS threads),
`latent_quality` (silhouette, step ratios), `toydata` (stand-in data for tests and benchmarks).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.back_constraint import (
    BackConstraint,
    BackConstraintConfig,
    back_constraint_latent,
    fit_back_constrained,
)
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.evaluate import gplvm_nll, reconstruction_rmse
from imfo_runtime.learning.gplvm.fit import (
    DEFAULT_OPTIMISER,
    DEFAULT_STEPS,
    DEFAULT_WARMUP_STEPS,
    GPLVMFit,
    check_finite_rows,
    fit_gplvm,
    pca_latent,
    planned_steps,
)
from imfo_runtime.learning.gplvm.kernel import KernelParams, noise_variance
from imfo_runtime.learning.gplvm.latent_quality import silhouette, step_ratio, step_ratios
from imfo_runtime.learning.gplvm.model import (
    GPLVM,
    build_gplvm,
    gplvm_from_arrays,
    gplvm_to_arrays,
)
from imfo_runtime.learning.gplvm.objectives import GPLVMParams
from imfo_runtime.learning.gplvm.project import (
    decode_standardised,
    predict_standardised,
    project_standardised,
)
from imfo_runtime.learning.gplvm.sector_layout import (
    SectorLayout,
    SectorLayoutConfig,
    fit_sector_gplvm,
    planned_sector_steps,
    refit_decoder,
    sector_latent,
    sector_prefix_costs,
)

__all__ = [
    "BackConstraint",
    "BackConstraintConfig",
    "back_constraint_latent",
    "fit_back_constrained",
    "SectorLayout",
    "SectorLayoutConfig",
    "fit_sector_gplvm",
    "sector_latent",
    "sector_prefix_costs",
    "planned_sector_steps",
    "refit_decoder",
    "silhouette",
    "step_ratio",
    "step_ratios",
    "configure_compilation_cache",
    "default_cache_dir",
    "GPLVM",
    "GPLVMFit",
    "KernelParams",
    "fit_gplvm",
    "planned_steps",
    "project_to_latent",
    "decode_latent",
    "gplvm_nll",
    "reconstruction_rmse",
    "pca_latent",
    "gplvm_to_arrays",
    "gplvm_from_arrays",
    "GPLVMParams",
    "build_gplvm",
    "noise_variance",
    "predict_standardised",
    "DEFAULT_STEPS",
    "DEFAULT_WARMUP_STEPS",
    "DEFAULT_OPTIMISER",
]


CACHE_ENV = "IMFO_JAX_CACHE"  # "0" / "off" / "false" / "no": no persistent compilation cache
CACHE_DIR_ENV = "IMFO_JAX_CACHE_DIR"  # where it goes (default: the user's cache dir)
CACHE_MIN_COMPILE_SECONDS = 0.2  # compilations faster than this are not written


def default_cache_dir() -> Path:
    """`$XDG_CACHE_HOME/imfo/jax`, else `~/.cache/imfo/jax` (never inside the repository)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "imfo" / "jax"


def configure_compilation_cache() -> str | None:
    """Switch on JAX's persistent compilation cache for this process, unless opted out.

    A fresh process then reads the GPLVM fit's compiled programs from disk instead of compiling
    them again (the sparse fit's main loop, its decode factors and its final bound: ~2-4 s of a
    cold fit on two cores). Runs once at import; a directory the user gave JAX itself
    (`JAX_COMPILATION_CACHE_DIR` or `jax.config`) is kept. Opt out with `IMFO_JAX_CACHE=0`;
    `IMFO_JAX_CACHE_DIR` picks the directory. Only compilations of at least
    CACHE_MIN_COMPILE_SECONDS are written (a few MB per fitted size; JAX caps the directory's
    size only with the `filelock` package, not a dependency here, so it is left uncapped).

    Returns:
        The cache directory in use, or None when the cache is off.
    """
    if os.environ.get(CACHE_ENV, "1").strip().lower() in ("0", "off", "false", "no"):
        return None
    if jax.config.jax_compilation_cache_dir:
        return str(jax.config.jax_compilation_cache_dir)
    path = Path(os.environ.get(CACHE_DIR_ENV) or default_cache_dir())
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home etc.: run without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_SECONDS)
    return str(path)


configure_compilation_cache()


def _validate_frames(model: GPLVM, array: np.ndarray, *, name: str, columns: int) -> np.ndarray:
    values = np.asarray(array, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != columns or values.shape[0] < 1:
        raise InputError(f"{name}: shape {values.shape} is not (T, {columns}) with T >= 1")
    check_finite_rows(values, name=name)
    return values


@blas_threads(1)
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


@blas_threads(1)
def decode_latent(
    model: GPLVM, x: Float[np.ndarray, "T q"]
) -> tuple[Float[np.ndarray, "T D"], Float[np.ndarray, " T"]]:
    """GP posterior mean (original units) and variance of f (standardised units) at latent points.

    The variance is the model's confidence in a decoded frame (shared by all columns); for exact
    models it is conditioned on the nearest training latents (see `model`).
    """
    points = _validate_frames(model, x, name="x", columns=int(model.latent.shape[1]))
    mean, variance = decode_standardised(model, jnp.asarray(points))
    return np.asarray(mean), np.asarray(variance)
