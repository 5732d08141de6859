"""Speed sectors of one shared action layout: a GPLVM whose speed classes are rotations (issue 30).

The back-constrained GPLVM with a sector prior (:mod:`.back_constraint`) put every speed class
in its own sector but laid each sector out on its own: the same action landed at unrelated
places in the three sectors, so "the nearest demonstration of another speed" was no longer the
same action, and the reproduction, which recognises one demonstration per speed class by its
distance in the latent space, got worse. Here the layout is built so that a speed class is an
angle and nothing else:

- a back-constraint z(y) (RBF, :func:`~.back_constraint.back_constraint_latent`) maps the
  *speed-free* features of a frame, its wrist path, grasp id and phase t / D (D the action's
  duration), to a 2-D point of one shared action layout; actions at different speeds with the
  same path get the same z;
- the latent point is that layout rolled onto the sector of the action's speed class k:
  ``x = (r + z_1) (cos(theta_k + z_2 / r), sin(theta_k + z_2 / r))``, theta_k = 2 pi k / S,
  classes by increasing duration. Rotating a point by 2 pi / S moves it to the same place of the
  same action at the next speed; the sectors do not overlap while |z_2| < pi r / S and
  z_1 > -r (a prior N(0, spread^2) on z keeps them there);
- the GPLVM objective (negative Titsias bound over all data columns) is minimised over the
  back-constraint's weights, the kernel and the inducing points, plus the prior on z;
- then, the latents fixed, the decoder alone (kernel and ``decoder_inducing`` inducing points)
  is fitted again to the same bound: the layout's 100 inducing points cannot hold 30 separate
  curves' robot joints (they decoded G_T(HLS) of held-out actions 77.1 mm from the truth, the
  check allows 40), and fitting the layout with more of them changes the layout for the worse
  (silhouette by speed 0.552 -> 0.438, largest step 4.0x -> 9.7x at 300).

A new action's class comes from its duration (``boundaries``: the speed thresholds), so its
latent trajectory is one step; with the duration unknown (a prefix), every class is tried and
the prefix is rotated into each sector and compared with that sector's training actions at equal
phase, never across sectors (:func:`sector_prefix_costs`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.back_constraint import (
    BackConstraint,
    back_constraint_from_arrays,
    back_constraint_latent,
    back_constraint_to_arrays,
    check_config_fields,
    rbf_design,
)
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.fit import (
    GPLVMFit,
    ProgressCallback,
    check_finite_rows,
    pca_latent,
)
from imfo_runtime.learning.gplvm.kernel import KernelParams, init_kernel_params
from imfo_runtime.learning.gplvm.model import build_gplvm
from imfo_runtime.learning.gplvm.objectives import GPLVMParams, sparse_negative_bound
from imfo_runtime.learning.gplvm.trainers import Trainer, run_chunks
from imfo_runtime.precision import require_float64

__all__ = [
    "LAYOUT_COLUMNS",
    "SectorLayout",
    "SectorLayoutConfig",
    "fit_sector_gplvm",
    "layout_inputs",
    "planned_sector_steps",
    "refit_decoder",
    "sector_prefix_costs",
    "sector_latent",
    "sector_layout_from_arrays",
    "sector_layout_to_arrays",
    "sector_of_duration",
]

LAYOUT_COLUMNS = (6, 7, 8, 9)
"""HAS columns the shared layout reads besides the phase: the wrist path and the grasp id. The
shoulder and elbow columns are left out: they carry per-demonstration offsets (5-17 mm) that
differ between one action's speeds, which would place its three versions apart."""
_HAS_TIME = 10
_DURATION = 11
CHUNK_STEPS = 25
"""Adam steps per jitted chunk of a sector fit: how often its progress callback is called and its
stop request asked (the workbench's live loss curve and Stop)."""


@dataclass(frozen=True)
class SectorLayoutConfig:
    """How a sector-layout GPLVM is fitted.

    Attributes:
        width: w, the back-constraint's RBF width in standardised input units (> 0); measured
            on the shipped set (seed 0): 1.5 tore curves (largest step 17.6x the median), 3
            6.7x, 4 at most 4.0x on training and 4.2x on held-out actions.
        centres: P, training rows used as the RBF centres (>= 2).
        radius: r, the distance of the shared layout's centre from the origin (> 0).
        spread: the prior standard deviation of the shared layout z (> 0); spread / r sets how
            far the sectors are apart (1 / 3: the prior's 3-sigma edge at the sector's border).
        phase_weight: scale of the standardised phase column in the back-constraint's inputs
            (> 0); larger keeps neighbouring frames of one action apart where the hand rests.
        steps: Adam steps (cosine-decayed learning rate), >= 0.
        learning_rate: Adam's initial learning rate (> 0).
        ridge: ridge of the least-squares start of the weights (> 0).
        decoder_inducing: inducing points of the decoder fitted again on the trained latents
            (>= 0; 0: keep the layout fit's decoder; an exact decoder, ``exact=True``, keeps
            the layout fit's kernel and is not fitted again). Measured on the shipped set
            (``imfo evaluate --seed 1``'s ``robot_decoding``, limit 40 mm; training seeds
            0 / 1 / 2 / 3): 0: 77.1 mm at seed 0; 200: 37.1 / 39.8 / 41.2 / 37.5 mm;
            300: 32.6 / 36.5 / 36.8 / 31.0 mm.
        decoder_steps: Adam steps of that fit (>= 1).
    """

    width: float = 4.0
    centres: int = 300
    radius: float = 3.0
    spread: float = 1.0
    phase_weight: float = 2.0
    steps: int = 300
    learning_rate: float = 0.05
    ridge: float = 1e-3
    decoder_inducing: int = 300
    decoder_steps: int = 100

    def __post_init__(self) -> None:
        check_config_fields(
            self, what="sector layout",
            positive=("width", "radius", "spread", "phase_weight", "learning_rate", "ridge"),
            integers=(("centres", 2), ("steps", 0), ("decoder_inducing", 0),
                      ("decoder_steps", 1)))


def planned_sector_steps(config: SectorLayoutConfig, *, exact: bool = False) -> int:
    """Steps a sector fit's progress callback counts to: the layout's, then the decoder's where
    it is fitted again (not for an exact decoder, nor with ``decoder_inducing`` 0)."""
    refit = not exact and config.decoder_inducing > 0
    return config.steps + (config.decoder_steps if refit else 0)


class SectorLayout(NamedTuple):
    """The trained layout: z = back-constraint(speed-free inputs), rolled onto a class's sector.

    Attributes:
        constraint: the back-constraint over :func:`layout_inputs` (its centres, weights,
            input normaliser and width).
        angles: (S,) theta_k of each sector, classes by increasing duration.
        boundaries: (S - 1,) durations (s) between consecutive classes, increasing.
        radius: (,) r.
    """

    constraint: BackConstraint
    angles: Float[np.ndarray, " S"]
    boundaries: Float[np.ndarray, " B"]
    radius: Float[np.ndarray, ""]


def layout_inputs(features: Float[np.ndarray, "T F"], *,
                  duration: float | None = None) -> Float[np.ndarray, "T 5"]:
    """The speed-free inputs of human-feature rows: wrist path, grasp id and phase t / D.

    Args:
        features: (T, >= 11) rows of HAS, then (optionally) the duration column(s).
        duration: D (s); None: the rows' duration column (column 11).

    Returns:
        (T, 5) inputs in original units (phase in [0, 1] inside the action).
    """
    values = np.asarray(features, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] < (11 if duration is not None else 12):
        raise InputError(f"features: shape {values.shape} is not (T, >= "
                         f"{11 if duration is not None else 12}) human-feature rows")
    seconds = values[:, _DURATION] if duration is None else np.full(values.shape[0],
                                                                     float(duration))
    if np.any(~np.isfinite(seconds)) or np.any(seconds <= 0):
        raise InputError("duration: not a finite duration > 0 s")
    return np.hstack([values[:, list(LAYOUT_COLUMNS)], (values[:, _HAS_TIME] / seconds)[:, None]])


def sector_of_duration(layout: SectorLayout, durations: np.ndarray) -> np.ndarray:
    """Sector index (by increasing duration) of each duration (s), by ``layout.boundaries``."""
    return np.searchsorted(np.asarray(layout.boundaries), np.asarray(durations, dtype=np.float64),
                           side="right")


def _rolled(z: Any, angle: Any, radius: Any, xp: Any) -> Any:
    """(r + z_1)(cos, sin)(theta + z_2 / r): the layout rolled onto the sector at ``angle``."""
    rho = radius + z[:, 0]
    phi = angle + z[:, 1] / radius
    return xp.stack([rho * xp.cos(phi), rho * xp.sin(phi)], axis=1)


def sector_latent(layout: SectorLayout, features: Float[np.ndarray, "T F"], *,
                  sector: int | None = None,
                  duration: float | None = None) -> Float[np.ndarray, "T 2"]:
    """Latent points of human-feature rows: one matrix product and a rotation (no optimisation).

    Args:
        layout: the trained layout.
        features: (T, >= 11) HAS rows, then the duration column (needed unless ``duration``).
        sector: the class to place them in (0..S-1); None: from each row's duration.
        duration: D (s) to take the phase with instead of the duration column.

    Returns:
        (T, 2) latents.
    """
    inputs = layout_inputs(features, duration=duration)
    z = back_constraint_latent(layout.constraint, inputs)
    angles = np.asarray(layout.angles)
    if sector is None:
        seconds = (np.asarray(features)[:, _DURATION] if duration is None
                   else np.full(inputs.shape[0], float(duration)))
        index = sector_of_duration(layout, seconds)
    else:
        if isinstance(sector, bool) or not isinstance(sector, int | np.integer) or \
                not 0 <= int(sector) < angles.size:
            raise InputError(f"sector: value {sector!r} is not an integer in [0, {angles.size})")
        index = np.full(inputs.shape[0], int(sector))
    return np.asarray(_rolled(z, angles[index], float(layout.radius), np))


def sector_prefix_costs(layout: SectorLayout, has: Float[np.ndarray, "T 11"], *,
                        durations: Float[np.ndarray, " S"],
                        train_latent: Float[np.ndarray, "N 2"],
                        train_phase: Float[np.ndarray, " N"],
                        train_ids: Int[np.ndarray, " N"],
                        train_sectors: Int[np.ndarray, " N"]) -> Float[np.ndarray, "T S"]:
    """Per prefix and class: how far the prefix, rotated into the class's sector, lies from the
    nearest training action of that sector, compared at equal phase.

    For class k the frames are given the class's duration D_k (phase t / D_k) and placed by the
    layout in sector k; each training action of sector k is read at the same phases (linear
    interpolation along its own phase); the cost of the prefix of n frames is the smallest, over
    those actions, sum of squared latent distances over its n frames. Only sector k's actions are
    compared (a sector's neighbours are its own speed's); the duration column is never read (a
    prefix does not know it). At the right duration the prefix's wrist path and phase are a
    training action's, so its latent is that action's; at a wrong one the path is at the wrong
    phase. (The decoder's likelihood of the prefix in each sector was tried first: 0.42 of 108
    held-out actions at a 30 % prefix, seed 0, against 0.86 here.)

    Args:
        layout: the trained layout.
        has: (T, 11) frames (HAS, original units) in time order.
        durations: (S,) the duration (s) to try for each class (classes by increasing duration).
        train_latent: (N, 2) the training latents.
        train_phase: (N,) each training frame's phase t / D.
        train_ids: (N,) its action (an action's frames contiguous, phase increasing).
        train_sectors: (N,) its sector.

    Returns:
        (T, S) cumulative costs: row n - 1 scores the prefix of n frames (lower: nearer).
    """
    frames = np.asarray(has, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 11 or frames.shape[0] < 1:
        raise InputError(f"has: shape {frames.shape} is not (T >= 1, 11)")
    check_finite_rows(frames, name="has")
    seconds = np.asarray(durations, dtype=np.float64)
    if seconds.shape != np.shape(layout.angles):
        raise InputError(f"durations: shape {seconds.shape} is not ({np.size(layout.angles)},)")
    latent, phase = np.asarray(train_latent), np.asarray(train_phase)
    ids, sectors = np.asarray(train_ids), np.asarray(train_sectors)
    if not latent.shape[0] == phase.shape[0] == ids.shape[0] == sectors.shape[0]:
        raise InputError("train_latent/train_phase/train_ids/train_sectors: lengths "
                         f"{latent.shape[0]}/{phase.shape[0]}/{ids.shape[0]}/{sectors.shape[0]}"
                         " differ")
    _, first = np.unique(ids, return_index=True)
    costs = np.full((frames.shape[0], seconds.size), np.inf)
    for k, duration in enumerate(seconds):
        query = sector_latent(layout, frames, sector=k, duration=float(duration))
        at = frames[:, _HAS_TIME] / float(duration)
        for start in np.sort(first):
            rows = ids == ids[start]
            if sectors[start] != k:
                continue
            reference = np.stack([np.interp(at, phase[rows], latent[rows, j]) for j in range(2)],
                                 axis=1)
            costs[:, k] = np.minimum(costs[:, k],
                                     np.cumsum(np.sum((query - reference) ** 2, axis=1)))
    return costs


def sector_layout_to_arrays(layout: SectorLayout) -> dict[str, np.ndarray]:
    """Plain arrays of a layout (npz without pickle)."""
    arrays = {f"bc.{k}": v for k, v in back_constraint_to_arrays(layout.constraint).items()}
    arrays.update({name: np.asarray(getattr(layout, name), dtype=np.float64)
                   for name in ("angles", "boundaries", "radius")})
    return arrays


def sector_layout_from_arrays(arrays: dict[str, np.ndarray]) -> SectorLayout:
    """Inverse of :func:`sector_layout_to_arrays` (KeyError where a field is missing)."""
    constraint = back_constraint_from_arrays(
        {k[3:]: v for k, v in arrays.items() if k.startswith("bc.")})
    return SectorLayout(constraint, *(np.asarray(arrays[name], dtype=np.float64)
                                      for name in ("angles", "boundaries", "radius")))


class _Trainable(NamedTuple):
    weights: Float[Array, "P 2"]
    kernel: KernelParams
    inducing: Float[Array, "M 2"]


def _objective(params: _Trainable, arrays: tuple[Array, ...], spread: float,
               radius: float) -> Array:
    """Negative Titsias bound of the rolled latents plus the N(0, spread^2) prior on z."""
    design, targets, angles = arrays
    z = design @ params.weights
    latent = _rolled(z, angles, radius, jnp)
    value = sparse_negative_bound(GPLVMParams(latent, params.kernel, params.inducing), targets)
    return value + 0.5 * jnp.sum(z**2) / spread**2


def _adam_trainer(objective: Callable[[Any, Any], Array], *, name: str, learning_rate: float,
                  steps: int, alpha: float) -> Trainer:
    """Adam on ``objective(params, targets)`` with a cosine-decayed rate over exactly ``steps``
    steps, run `CHUNK_STEPS` at a time (the targets an argument, not a constant of the jitted
    chunk: large constants made compiling the sector fit take as long as running it).

    ``run_chunks`` runs whole chunks; the steps of the last chunk past ``steps`` leave the
    parameters and the optimiser state as they are, so a fit of any length is the same fit.
    """
    optimiser = optax.adam(optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=alpha))

    def init(params: Any, _targets: Any) -> tuple[Any, Any, Array]:
        return params, optimiser.init(params), jnp.zeros((), dtype=jnp.int32)

    @jax.jit
    def run_chunk(state: tuple[Any, Any, Array], targets: Any
                  ) -> tuple[tuple[Any, Any, Array], Array, Array]:
        def step(carry: tuple[Any, Any, Array], _: None) -> tuple[tuple[Any, Any, Array], Array]:
            current, opt_state, count = carry
            value, grad = jax.value_and_grad(objective)(current, targets)
            updates, next_state = optimiser.update(grad, opt_state, current)
            active = count < steps

            def kept(new: Any, old: Any) -> Any:
                return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, old)
            return (kept(optax.apply_updates(current, updates), current),
                    kept(next_state, opt_state), count + active.astype(jnp.int32)), value

        state, values = jax.lax.scan(step, state, None, length=CHUNK_STEPS)
        return state, values, jnp.ones((CHUNK_STEPS,), dtype=jnp.int32)

    return Trainer(name, CHUNK_STEPS, init, run_chunk, lambda state: state[0])


def refit_decoder(latent: Float[Array, "N 2"], data: Float[Array, "N D"], *,
                  kernel: KernelParams, inducing: Float[Array, "M 2"], steps: int,
                  learning_rate: float = 0.02, callback: ProgressCallback | None = None,
                  offset: int = 0, stop_requested: Callable[[], bool] | None = None,
                  ) -> tuple[KernelParams, Array, Array, bool]:
    """Fit a sparse decoder's kernel and inducing points to fixed latents (negative Titsias bound,
    Adam with a cosine-decayed rate).

    Args:
        latent: (N, 2) the trained latents (not changed).
        data: (N, D) the standardised data rows.
        kernel: the start kernel.
        inducing: (M, 2) the start inducing points.
        steps: Adam steps (>= 1).
        learning_rate: Adam's initial rate.
        callback: ``callback(steps_done, loss[, losses=])`` after every `CHUNK_STEPS` steps
            (``run_chunks``' convention); True stops.
        offset: steps done before this fit (added to ``steps_done``).
        stop_requested: polled while a chunk computes; True stops.

    Returns:
        (kernel, inducing points, the bound before each step run and after the last, whether
        the callback or ``stop_requested`` stopped the fit).
    """
    def loss(decoder: tuple[KernelParams, Array], fixed: tuple[Array, Array]) -> Array:
        return sparse_negative_bound(GPLVMParams(fixed[0], *decoder), fixed[1])

    trainer = _adam_trainer(loss, name="sector-decoder", learning_rate=learning_rate,
                            steps=steps, alpha=0.05)
    (kernel_out, inducing_out), _, values, _, _, stopped = run_chunks(
        trainer, (kernel, inducing), (latent, data), num_steps=steps, callback=callback, offset=offset,
        stop_requested=stop_requested)
    history = np.append(values, float(jax.jit(loss)((kernel_out, inducing_out), (latent, data))))
    return kernel_out, inducing_out, jnp.asarray(history), stopped


@blas_threads(1)
def fit_sector_gplvm(
    y: Float[np.ndarray, "N D"],
    *,
    sector_codes: Int[np.ndarray, " N"],
    boundaries: Float[np.ndarray, " B"],
    config: SectorLayoutConfig = SectorLayoutConfig(),
    num_inducing: int = 100,
    exact: bool = False,
    seed: int = 0,
    callback: ProgressCallback | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> tuple[GPLVMFit, SectorLayout]:
    """Fit a sector-layout GPLVM (2-D latents; sparse Titsias bound, Adam).

    Args:
        y: (N, D) data rows: HAS (11 columns), the duration column(s), then any other columns
            (the robot's), standardised per column inside as ``fit_gplvm`` does.
        sector_codes: (N,) class of every row, 0..S-1 by increasing duration (S >= 2).
        boundaries: (S - 1,) increasing durations (s) between the classes, for new actions.
        config: the layout and its fit.
        num_inducing: M, inducing points of the sparse bound.
        exact: build the exact GP decoder on the trained latents instead of the sparse one (the
            fit itself uses the sparse bound, as :func:`~.back_constraint.fit_back_constrained`).
        seed: chooses the centres and the inducing points; same seed, same model.
        callback: ``callback(steps_done, loss[, losses=])`` after every `CHUNK_STEPS` steps of the
            layout fit and then of the decoder's, steps counted across both (``config.steps`` +
            ``config.decoder_steps`` where the decoder is fitted again); True stops.
        stop_requested: polled while a chunk computes (``run_chunks``); True stops within
            ``STOP_POLL_S``. A stopped fit keeps the parameters of its last finished chunk and
            skips the decoder's fit (``stopped_early``).

    Returns:
        (the fit, its model's latents the rolled layout at the training rows, its loss history
        the layout fit's objective and then the decoder fit's bound; the layout).
    """
    require_float64("fit_sector_gplvm")
    started = time.perf_counter()
    raw = np.asarray(y, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] < 12 or raw.shape[0] < max(config.centres, 4):
        raise InputError(f"y: shape {raw.shape} is not (N >= {config.centres}, >= 12) rows of "
                         "HAS and a duration column")
    check_finite_rows(raw, name="y")
    codes = np.asarray(sector_codes)
    if codes.shape != (raw.shape[0],) or codes.min() < 0:
        raise InputError(f"sector_codes: shape {codes.shape} is not ({raw.shape[0]},) of classes "
                         ">= 0")
    classes = int(codes.max()) + 1
    limits = np.asarray(boundaries, dtype=np.float64)
    if classes < 2 or limits.shape != (classes - 1,) or np.any(np.diff(limits) <= 0):
        raise InputError(f"boundaries: {limits.tolist()} are not {classes - 1} increasing "
                         f"durations between {classes} classes (at least 2)")
    mean, std = raw.mean(axis=0), raw.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    data = (raw - mean) / std
    inputs = layout_inputs(raw)
    input_mean, input_std = inputs.mean(axis=0), inputs.std(axis=0)
    # the phase's weight folded into its normaliser: the back-constraint standardises its inputs
    input_std = np.where(input_std > 1e-12, input_std, 1.0)
    input_std[-1] /= config.phase_weight
    scaled = (inputs - input_mean) / input_std
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4243]))
    centre_rows = np.sort(rng.choice(raw.shape[0], size=config.centres, replace=False))
    centres = scaled[centre_rows]
    design = np.asarray(rbf_design(jnp.asarray(scaled), jnp.asarray(centres), config.width))
    # start: the speed-free inputs' PCA as the shared layout, inside the prior
    start = config.spread * pca_latent(scaled, 2)
    gram = design.T @ design + config.ridge * raw.shape[0] * np.eye(config.centres)
    weights0 = np.linalg.solve(gram, design.T @ start)
    angles = 2.0 * np.pi * np.arange(classes) / classes
    row_angles = angles[codes]
    latent0 = _rolled(design @ weights0, row_angles, config.radius, np)
    inducing_rows = np.sort(rng.choice(raw.shape[0], size=min(num_inducing, raw.shape[0]),
                                       replace=False))
    trainable = _Trainable(jnp.asarray(weights0), init_kernel_params(2, noise_variance=0.1),
                           jnp.asarray(latent0[inducing_rows]))
    arrays = (jnp.asarray(design), jnp.asarray(data), jnp.asarray(row_angles))
    spread, radius = float(config.spread), float(config.radius)
    def objective(params: _Trainable, targets: tuple[Array, ...]) -> Array:
        return _objective(params, targets, spread, radius)

    trainer = _adam_trainer(objective, name="sector-layout", learning_rate=config.learning_rate,
                            steps=config.steps, alpha=0.02)
    final, _, values, _, _, stopped = run_chunks(
        trainer, trainable, arrays, num_steps=config.steps, callback=callback, offset=0,
        stop_requested=stop_requested)
    history = jnp.asarray(np.append(values, float(jax.jit(objective)(final, arrays))))
    constraint = BackConstraint(centres=centres, weights=np.asarray(final.weights),
                                input_mean=input_mean, input_std=input_std,
                                width=np.asarray(float(config.width)))
    layout = SectorLayout(constraint, angles, limits, np.asarray(radius))
    latent = jnp.asarray(_rolled(design @ np.asarray(final.weights), row_angles, radius, np))
    kernel, inducing = final.kernel, final.inducing
    evaluations = len(values) + 1
    if not exact and config.decoder_inducing > 0 and not stopped:
        decoder_rows = np.sort(rng.choice(raw.shape[0], size=min(config.decoder_inducing,
                                                                 raw.shape[0]), replace=False))
        kernel, inducing, decoder_history, stopped = refit_decoder(
            latent, jnp.asarray(data), kernel=kernel, inducing=latent[decoder_rows],
            steps=config.decoder_steps, callback=callback, offset=config.steps,
            stop_requested=stop_requested)
        history = jnp.concatenate([history, decoder_history])
        evaluations += len(decoder_history)
    params = GPLVMParams(latent, kernel, None if exact else inducing)
    model = build_gplvm(params, jnp.asarray(data), data_mean=mean, data_std=std)
    history_np = np.asarray(history)
    fit = GPLVMFit(model=model, loss_history=history_np,
                   trainer="exact-sector" if exact else "sparse-sector",
                   seconds=time.perf_counter() - started, steps=len(values),
                   evaluations=evaluations, final_loss=float(history_np[-1]),
                   stopped_early=stopped)
    return fit, layout
