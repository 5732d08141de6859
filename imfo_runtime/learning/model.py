"""The IMFO model bundle: both GPLVMs, G_T, INV_Tr and the normalisers; train, save, load.

Learning (paper Section 3.1, Fig. 1): the human GPLVM (HAS -> HLS) and the robot GPLVM
(RAS -> RLS) are fitted on the paired demonstrations, G_T is fitted between the corresponding
latent points (Procrustes, Eq. 1), and INV_Tr (RLS -> RAS) is built and chosen on held-out error.
The human GPLVM's rows are HAS plus the action's duration (:func:`human_features`), so that HLS
separates speeds on every frame, not only where the timestamps differ.

How the two latent spaces are laid out (``rls_latent``; measured on the shipped demonstrations,
see docs/metrics.md and the model report):

- "auto" (default): "sector" where the set can be laid out in sectors, else "joint"
  (:func:`choose_latent`: at least 2 speed classes with distinct mean durations, at least the
  layout's ``centres`` frames, latent_dim 2, a duration column, a trainer other than
  "algorithm1"); the model's report keeps the layout chosen (``rls_latent``) and why
  (``rls_latent_auto``). Measured on the shipped set (README, issue 30; ``bench/latent.py
  --models joint sector``, seed 0), sector vs joint: silhouette by speed +0.583 vs -0.018,
  largest step 4.2x vs 483x the median, 30 % prefix speed 0.861 vs 0.583.
- "joint": one GPLVM on the paired rows [HAS | RAS] (the shared GPLVM of Shon et al.,
  NIPS 2005, for human-to-robot imitation), split into the human and the robot GPLVM: same
  latents and kernel, each with its own normaliser and decoder. Kinesthetic teaching gives the
  frame-by-frame correspondence, so HLS and RLS coincide and G_T comes out as the identity
  (residual ~0); novel actions are reproduced to ~2 cm.
- "hls": the robot GPLVM is fitted on RAS starting from the human latents; G_T's residual is
  ~0.06-0.1 latent units, which the robot decoder's short lengthscales turn into 0.1-0.3 rad.
- "bc": the joint layout with a back-constrained GPLVM (:mod:`~imfo_runtime.learning.gplvm.
  back_constraint`): every latent point an RBF function of its human features, the speed classes
  in their own sectors (a supervised prior), optionally a dynamics prior; a human action's HLS
  path is the back-constraint's output (``ProjectionConfig.method`` "back_constraint").
- "sector": the joint layout with speed sectors of one shared action layout
  (:mod:`~imfo_runtime.learning.gplvm.sector_layout`): a back-constraint maps each frame's
  speed-free features (wrist path, grasp, phase) to one 2-D layout, and the action's speed class
  rolls it onto its own sector (a rotation), so the same action sits at the same relative place
  in every sector; a human action's HLS path is one step (``ProjectionConfig.method`` "sector").
- "pca": the paper's two independent PCA-initialised fits; the spaces differ by far more than a
  rigid motion here (residual ~1.6, i.e. the size of the space), so reproduction fails.
The bundle also keeps what evaluation and reproduction need: the speed label of every training
frame (cluster covariances, k-NN speed classifier), the per-speed duration statistics and the
hand-position spread (E_EF's normaliser).

The training set (:mod:`.training_set`): :func:`train_imfo` rounds the demonstrations onto the
1e-9 grid of :mod:`imfo_runtime.demos.fingerprint` before anything is fitted, so files equal to
round-off train to the same model, and the model keeps them (``training``): the commands that
need the training set take it from the model, and refuse a file whose fingerprint differs.

File format (:func:`save_model` / :func:`load_model`): one ``.npz`` without pickle — arrays
``hls.*``, ``rls.*`` (the GPLVMs' own array form), ``assoc.*``, ``inverse.*``, ``train.*``, and
since schema 3 ``demos.*`` (the training set, in :func:`~imfo_runtime.demos.io.save_demos`'s
layout) — and a JSON header with ``format`` "imfo-model", ``schema_version``
:data:`MODEL_SCHEMA_VERSION`, the sha256 of the arrays, and the scalar fields, training report
and ``training`` (fingerprint, path, the set's meta). Schema 2 files (no training set) still
load, with ``training`` None.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, NamedTuple, cast

import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.schema import KINDS, Action, DemoSet
from imfo_runtime.errors import InputError
from imfo_runtime.learning.association import Association, apply_association, fit_association
from imfo_runtime.learning.gplvm import (
    GPLVM,
    GPLVMFit,
    GPLVMParams,
    build_gplvm,
    fit_gplvm,
    gplvm_from_arrays,
    gplvm_to_arrays,
    planned_steps,
    project_to_latent,
    reconstruction_rmse,
)
from imfo_runtime.learning.gplvm.back_constraint import (
    BackConstraint,
    BackConstraintConfig,
    back_constraint_from_arrays,
    back_constraint_latent,
    back_constraint_to_arrays,
    fit_back_constrained,
)
from imfo_runtime.learning.gplvm.fit import DEFAULT_STEPS, accepts_losses
from imfo_runtime.learning.gplvm.sector_layout import (
    SectorLayout,
    SectorLayoutConfig,
    fit_sector_gplvm,
    planned_sector_steps,
    sector_latent,
    sector_layout_from_arrays,
    sector_layout_to_arrays,
)
from imfo_runtime.learning.inverse import InverseMap, choose_inverse, fit_inverse_map
from imfo_runtime.learning.perturbation import perturb_has
from imfo_runtime.learning.serialization import read_archive, write_archive
from imfo_runtime.learning.training_set import TrainingSet, training_set_of
from imfo_runtime.learning.trajectory_projection import (
    TrajectoryBank,
    build_trajectory_bank,
    project_trajectory,
)

__all__ = [
    "MODEL_FORMAT",
    "MODEL_SCHEMA_VERSION",
    "READABLE_MODEL_SCHEMAS",
    "LATENT_LAYOUTS",
    "DEFAULT_LATENT",
    "DURATION_COLUMNS",
    "choose_latent",
    "human_features",
    "IMFOModel",
    "ProjectionConfig",
    "TrainProgress",
    "load_model",
    "save_model",
    "train_imfo",
]

MODEL_FORMAT = "imfo-model"
MODEL_SCHEMA_VERSION = 3
READABLE_MODEL_SCHEMAS = (2, 3)
"""Schema versions :func:`load_model` reads: 2 (no training set kept) and 3."""
SPEED_ORDER = ("low", "normal", "high")
LATENT_LAYOUTS = ("auto", "joint", "hls", "pca", "bc", "sector")
"""``rls_latent`` values: "auto" picks "sector" or "joint" for the set (:func:`choose_latent`)."""
DEFAULT_LATENT: Final = "auto"
"""The default ``rls_latent`` of :func:`train_imfo` (and the CLI's and workbench's)."""
PROJECTION_METHODS = ("trajectory", "frames", "back_constraint", "sector")
DURATION_COLUMNS = 1
PROJECTION_MEMO = 256
"""How many human actions' projections an :class:`IMFOModel` keeps (``project_human``)."""
"""Default number of duration columns appended to HAS for the human GPLVM (:func:`human_features`)."""
_HAS_TIME = 10


class ProjectionConfig(NamedTuple):
    """How a human action is projected into HLS (see :mod:`.trajectory_projection`).

    Attributes:
        method: "trajectory" (whole action, nearest-action start, per-column measurement noise),
            "frames" (``gplvm.project_to_latent``, frame by frame) or "back_constraint" (the
            model's back-constraint at every frame: one step; models trained with layout "bc")
            or "sector" (the sector layout's, layout "sector").
        joint_noise: assumed accuracy (m, standard deviation) of a new action's joint-centre
            coordinates; shoulder columns vary by only 5-17 mm in the demonstrations, so without
            it a centimetre of measurement noise would outweigh the whole wrist path.
        time_noise: the same for the timestamp column (s).
        duration_noise: the same for the duration columns (s). Wider than the demonstrator's
            spread within a speed class (about 1 s), so the columns choose the speed's strands
            without picking single training actions by their exact duration.
        smoothness: weight of the start trajectory's shape prior.
        iterations: L-BFGS iterations of the refinement.
        candidates: nearest training actions tried as starts (1: the nearest only; with more,
            a start from a neighbouring speed's strand can fit the frames equally well off the
            strand, which lost the speed class of 2 of 27 held-out actions; measured seeds 1, 7).
        frame_smooth: Whittaker smoothing for method "frames".
    """

    method: str = "trajectory"
    joint_noise: float = 0.02
    time_noise: float = 0.1
    duration_noise: float = 1.0
    smoothness: float = 1.0
    iterations: int = 20
    candidates: int = 1
    frame_smooth: float = 0.0

    def column_noise(self, data_std: np.ndarray) -> np.ndarray:
        """Per-column measurement noise variance of the human features (HAS, then the duration
        columns of :func:`human_features`, if any) in the GPLVM's standardised units."""
        std = np.asarray(data_std, dtype=np.float64)
        noise = np.zeros(std.shape[0])
        noise[:9] = (self.joint_noise / std[:9]) ** 2
        noise[10] = (self.time_noise / std[10]) ** 2
        noise[11:] = (self.duration_noise / std[11:]) ** 2
        return noise


def human_features(has: Float[np.ndarray, "T 11"], *, duration_columns: int) -> np.ndarray:
    """The human GPLVM's data rows of one action: HAS, then its duration (s) in
    ``duration_columns`` constant columns.

    The timestamp alone cannot tell speeds apart where actions start (t = 0 at every speed) and
    where slow and fast strands cross; the duration column does on every frame, so every frame's
    latent point lies among its own speed (k-NN speed accuracy per frame, docs/metrics.md).
    Repeating the column weights it in the GPLVM's likelihood like a larger variance would.
    """
    has = np.asarray(has, dtype=np.float64)
    duration = float(has[-1, _HAS_TIME] - has[0, _HAS_TIME])
    return np.hstack([has, np.full((has.shape[0], int(duration_columns)), duration)])

TrainProgress = Callable[..., Any]
"""``callback(stage, steps_done, steps_total, loss)``; stage is "joint", "hls" or "rls". A callback
that takes a keyword ``losses`` (or ``**kwargs``) also gets the chunk's per-step losses
(``losses=``, a (k,) array ending at ``steps_done``; ``fit_gplvm``'s callback)."""


@dataclass(frozen=True, eq=False)
class IMFOModel:
    """The learned IMFO model (paper Fig. 1).

    Attributes:
        hls_model: the human GPLVM (HAS -> HLS), with its data normaliser.
        rls_model: the robot GPLVM (RAS -> RLS), with its data normaliser.
        association: G_T, HLS -> RLS.
        inverse: INV_Tr, RLS -> RAS (method chosen on held-out error).
        train_speeds: (N,) speed label of every training frame.
        train_action_ids: (N,) action id of every training frame.
        train_kinds: (N,) kind (reach / grasp / place) of every training frame; None in files
            written before it was kept (then recognition may pick any kind).
        hand_spread: total variance (m^2) of the training hand positions (E_EF's normaliser).
        durations: per speed, (mean, min, max) training duration (s).
        projection: how :func:`~imfo_runtime.learning.reproduction.reproduce` projects a human
            action into HLS.
        hls_loss_history, rls_loss_history: the two fits' objective per step.
        report: JSON-able training report (trainer, seed, losses, choices; the training
            demonstrations' ``teacher`` and ``spatial_groups`` where they name them); saved.
        training: the training demonstrations, their fingerprint and path
            (:class:`~imfo_runtime.learning.training_set.TrainingSet`); None in files written
            before it was kept (schema 2).
        timings: wall-clock seconds of the training stages (not saved: a file depends only on
            the demonstrations and the seed, byte for byte).
        back_constraint: the human features -> HLS map of a "bc" model, None otherwise.
        sector_layout: the human features -> HLS map of a "sector" model, None otherwise.
    """

    hls_model: GPLVM
    rls_model: GPLVM
    association: Association
    inverse: InverseMap
    train_speeds: np.ndarray
    train_action_ids: np.ndarray
    hand_spread: float
    durations: dict[str, tuple[float, float, float]]
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    hls_loss_history: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rls_loss_history: np.ndarray = field(default_factory=lambda: np.zeros(0))
    report: dict[str, Any] = field(default_factory=dict)
    train_kinds: np.ndarray | None = None
    training: TrainingSet | None = None
    timings: dict[str, float] = field(default_factory=dict, compare=False)
    back_constraint: BackConstraint | None = None
    sector_layout: SectorLayout | None = None
    _banks: dict[int, TrajectoryBank] = field(default_factory=dict, init=False, repr=False,
                                              compare=False)
    _projections: OrderedDict[tuple[Any, ...], np.ndarray] = field(default_factory=OrderedDict,
                                                         init=False, repr=False, compare=False)

    def trajectory_bank(self, frames: int) -> TrajectoryBank:
        """The training actions resampled to ``frames`` phases (cached per frame count)."""
        if frames not in self._banks:
            self._banks[frames] = build_trajectory_bank(self.hls_model, self.train_action_ids,
                                                        frames=frames)
        return self._banks[frames]

    @property
    def teacher(self) -> str:
        """The training demonstrations' teacher (their ``meta["teacher"]``).

        The correspondence (:mod:`imfo_runtime.demos.teachers`) held-out truths follow;
        "retarget" when the demonstrations named none (and in files written before it was kept).
        """
        return str(self.report.get("teacher", "retarget"))

    @property
    def spatial_groups(self) -> tuple[tuple[int, ...], ...]:
        """The training demonstrations' ``meta["spatial_groups"]``; empty when they had none.

        Each group: the action ids of one spatial action at several speeds.
        """
        groups = self.report.get("spatial_groups", ())
        return tuple(tuple(int(i) for i in group) for group in groups)

    @property
    def real_action_ids(self) -> tuple[int, ...]:
        """The training actions that are recordings (their ``meta["retargeted"]``: robot rows
        made by retargeting a human-only recording); empty when none were (or in older files)."""
        return tuple(int(i) for i in self.report.get("real_actions", ()))

    @property
    def duration_columns(self) -> int:
        """How many duration columns the human GPLVM's rows carry after HAS (:func:`human_features`)."""
        return int(np.shape(self.hls_model.data_mean)[0]) - 11

    def project_human(self, has: np.ndarray) -> np.ndarray:
        """HAS (T, 11) -> HLS (T, q) with the model's :class:`ProjectionConfig`.

        The projection is deterministic, so the last :data:`PROJECTION_MEMO` results are kept,
        keyed by the exact bytes of ``has``: an evaluation reproduces each human action by
        several methods, and each reproduction projects it at every speed class's duration.
        """
        config = self.projection
        if config.method not in PROJECTION_METHODS:
            raise InputError(f"projection.method: {config.method!r} is not one of "
                             f"{', '.join(PROJECTION_METHODS)}")
        if config.method == "back_constraint" and self.back_constraint is None:
            raise InputError("projection.method: 'back_constraint' needs a model trained with "
                             "layout bc (this one has no back-constraint)")
        if config.method == "sector" and self.sector_layout is None:
            raise InputError("projection.method: 'sector' needs a model trained with layout "
                             "sector (this one has none)")
        values = np.ascontiguousarray(has, dtype=np.float64)
        key = (values.shape, hashlib.blake2b(values.tobytes(), digest_size=20).digest())
        kept = self._projections.get(key)
        if kept is not None:
            with contextlib.suppress(KeyError):  # another thread may have just dropped it
                self._projections.move_to_end(key)
            return kept.copy()
        features = human_features(values, duration_columns=self.duration_columns)
        if config.method == "sector":
            latent = sector_latent(self.sector_layout, features)  # type: ignore[arg-type]
        elif config.method == "back_constraint":
            latent = back_constraint_latent(self.back_constraint, features)  # type: ignore[arg-type]
        elif config.method == "frames":
            latent = project_to_latent(self.hls_model, features, smooth=config.frame_smooth)
        else:
            latent = project_trajectory(
                self.hls_model, self.trajectory_bank(int(values.shape[0])), features,
                smoothness=config.smoothness, iterations=config.iterations,
                candidates=config.candidates,
                column_noise=config.column_noise(np.asarray(self.hls_model.data_std)))
        latent = np.asarray(latent)
        self._projections[key] = latent.copy()
        if len(self._projections) > PROJECTION_MEMO:
            with contextlib.suppress(KeyError):
                self._projections.popitem(last=False)
        return latent

    @property
    def human(self) -> GPLVM:
        """The human GPLVM (alias of ``hls_model``, as docs/notation.md names it)."""
        return self.hls_model

    @property
    def robot(self) -> GPLVM:
        """The robot GPLVM (alias of ``rls_model``)."""
        return self.rls_model

    @property
    def hls(self) -> np.ndarray:
        """(N, q) training latents of the human GPLVM."""
        return np.asarray(self.hls_model.latent)

    @property
    def rls(self) -> np.ndarray:
        """(N, q) training latents of the robot GPLVM."""
        return np.asarray(self.rls_model.latent)


def _frame_labels(demos: Any) -> tuple[np.ndarray, np.ndarray]:
    speeds, ids = [], []
    for action in demos.actions:
        speeds.extend([action.speed] * action.frames)
        ids.extend([action.action_id] * action.frames)
    return np.asarray(speeds, dtype=str), np.asarray(ids, dtype=np.int64)


def _durations(demos: Any) -> dict[str, tuple[float, float, float]]:
    result: dict[str, tuple[float, float, float]] = {}
    for speed in SPEED_ORDER:
        values = [a.duration for a in demos.actions if a.speed == speed]
        if values:
            result[speed] = (float(np.mean(values)), float(np.min(values)), float(np.max(values)))
    return result


def _normalised(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean, std = data.mean(axis=0), data.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    return (data - mean) / std, mean, std


def _gplvm_on(params: GPLVMParams, data: np.ndarray) -> GPLVM:
    """A GPLVM with the given latents and kernel over ``data`` (its own normaliser, decoder)."""
    standardised, mean, std = _normalised(data)
    return build_gplvm(params, jnp.asarray(standardised), data_mean=mean, data_std=std)


def _split_joint(model: GPLVM, has: np.ndarray, ras: np.ndarray) -> tuple[GPLVM, GPLVM]:
    params = GPLVMParams(model.latent, model.kernel, model.inducing)
    return _gplvm_on(params, has), _gplvm_on(params, ras)


def _sector_order(demos: Any) -> list[str]:
    """The demonstrated speed classes by increasing mean duration (the sectors' order)."""
    durations = _durations(demos)
    return sorted(durations, key=lambda name: durations[name][0])


def _sector_codes(speeds: np.ndarray, demos: Any) -> np.ndarray:
    """Every training frame's sector: its speed class's rank by mean duration."""
    order = _sector_order(demos)
    if len(order) < 2:
        raise InputError(f"demos: speed classes {order}; layout sector needs at least 2")
    return np.array([order.index(str(s)) for s in speeds], dtype=np.int64)


def _sector_boundaries(demos: Any) -> np.ndarray:
    """Durations (s) between consecutive sectors for new actions: the set's speed thresholds
    where its classes are the three of the label rule, else the geometric midpoints of the
    classes' mean durations (a set relabelled by hand)."""
    order = _sector_order(demos)
    thresholds = dict(getattr(demos, "meta", {}) or {}).get("thresholds") or {}
    if order == ["high", "normal", "low"]:
        return np.array([float(thresholds.get("high_below", 7.0)),
                         float(thresholds.get("low_from", 14.0))])
    means = np.array([_durations(demos)[name][0] for name in order])
    return np.sqrt(means[1:] * means[:-1])


def choose_latent(demos: Any, *, trainer: str = "sparse", latent_dim: int = 2,
                  duration_columns: int = DURATION_COLUMNS,
                  sector_layout: SectorLayoutConfig | None = None,
                  ) -> tuple[Literal["sector", "joint"], str]:
    """The layout ``rls_latent="auto"`` trains: "sector" where the set can be laid out in speed
    sectors, else "joint" (what an explicit ``rls_latent="sector"`` refuses).

    Returns:
        (the layout, one line saying why).
    """
    config = sector_layout or SectorLayoutConfig()
    if trainer == "algorithm1":
        return "joint", "trainer algorithm1 has no sector form"
    if latent_dim != 2 or duration_columns < 1:
        return "joint", (f"sector needs latent_dim 2 and a duration column (latent_dim "
                         f"{latent_dim}, duration_columns {duration_columns})")
    order = _sector_order(demos)
    if len(order) < 2:
        return "joint", f"speed classes {order}: sector needs at least 2"
    means = [_durations(demos)[name][0] for name in order]
    if not all(b > a for a, b in zip(means, means[1:], strict=False)):
        return "joint", "speed classes with equal mean durations: no sector order"
    frames = sum(int(a.frames) for a in demos.actions)
    if frames < max(config.centres, 4):
        return "joint", f"{frames} frames: sector needs at least {max(config.centres, 4)}"
    return "sector", f"{len(order)} speed classes, {frames} frames"


def _reproduction_path(model: IMFOModel, demos: Any, *, seed: int,
                       rms: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """RLS points of every demonstrated action, perturbed (so no input is a training frame) and
    projected like a reproduction, with the robot rows they should decode to."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 5150]))
    points, targets = [], []
    for action in demos.actions:
        hls = model.project_human(perturb_has(action.has, rng=rng, rms=rms))
        points.append(apply_association(model.association, hls))
        targets.append(np.asarray(action.ras))
    return np.concatenate(points), np.concatenate(targets)


def train_imfo(demos: Any, *, seed: int = 0,
               trainer: Literal["sparse", "exact", "algorithm1"] = "sparse",
               num_steps: int | None = None, num_inducing: int = 100, latent_dim: int = 2,
               rls_latent: Literal["auto", "joint", "hls", "pca", "bc", "sector"] = DEFAULT_LATENT,
               back_constraint: BackConstraintConfig | None = None,
               sector_layout: SectorLayoutConfig | None = None,
               inverse_samples: int = 2000, inverse_heldout: int = 500,
               inverse_method: Literal["auto", "rbf", "decoder"] = "auto",
               projection: ProjectionConfig | None = None,
               duration_columns: int = DURATION_COLUMNS,
               callback: TrainProgress | None = None,
               stop_requested: Callable[[], bool] | None = None,
               source: str | None = None) -> IMFOModel:
    """Learn the IMFO model from paired demonstrations (paper Section 3.1).

    Args:
        demos: a ``DemoSet`` (``actions`` with ``has``/``ras``/``speed``/``action_id``,
            ``has_matrix()``, ``ras_matrix()``).
        seed: seeds the GPLVM fits and the inverse map's configuration sampling.
        trainer: GPLVM trainer ("sparse", "exact" or "algorithm1").
        num_steps: optimiser steps per GPLVM fit (the trainer's default when None).
        num_inducing: inducing points of a sparse fit.
        latent_dim: q (the paper's 2).
        rls_latent: latent layout, "auto", "joint", "hls", "pca", "bc" or "sector" (module
            docstring); "auto" (default) trains "sector" where :func:`choose_latent` finds the
            set can be laid out in sectors, else "joint"; the report's ``rls_latent`` is the
            layout trained, ``rls_latent_auto`` why it was chosen.
        back_constraint: the "bc" layout's back-constraint and priors (default
            :class:`~imfo_runtime.learning.gplvm.back_constraint.BackConstraintConfig`;
            ``num_steps`` overrides its steps); trainer "exact" gives it the exact decoder.
        sector_layout: the "sector" layout's settings (default :class:`~imfo_runtime.learning.
            gplvm.sector_layout.SectorLayoutConfig`; ``num_steps`` overrides its steps, trainer
            "exact" gives it the exact decoder); it needs latent_dim 2 and a duration column.
        inverse_samples, inverse_heldout: sampled configurations for INV_Tr's RBF and its
            smoothing choice.
        inverse_method: "auto" (the error on the perturbed demonstrations' reproduction path
            decides, see :func:`~imfo_runtime.learning.inverse.choose_inverse`), "rbf" or
            "decoder".
        projection: how :func:`~imfo_runtime.learning.reproduction.reproduce` projects human
            actions (default :class:`ProjectionConfig`).
        duration_columns: duration columns appended to HAS for the human GPLVM (0: HAS only;
            see :func:`human_features`).
        callback: ``callback(stage, steps_done, steps_total, loss)`` after every chunk of steps
            of the fits; stage is "joint", "hls" or "rls". One that takes a keyword ``losses``
            (or ``**kwargs``) also gets ``losses=``, the chunk's per-step losses ((k,) array,
            the last one ``loss``), so a live curve can show every step.
        stop_requested: asked while a fit runs (`fit_gplvm`'s, the sector layout's); True stops
            it within ~20 ms at the last chunk reported (the notebook's Stop: a later fit then
            runs no step; the "bc" layout reports once, at the end, and cannot be stopped).
        source: the demonstrations' file, recorded in the model's ``training`` (None: made in
            memory).

    Returns:
        The trained :class:`IMFOModel`.
    """

    if rls_latent not in LATENT_LAYOUTS:
        raise InputError(f"rls_latent: {rls_latent!r} is not one of {', '.join(LATENT_LAYOUTS)}")
    if trainer not in DEFAULT_STEPS:
        raise InputError(f"trainer: {trainer!r} is not one of {', '.join(DEFAULT_STEPS)}")
    if not getattr(demos, "actions", None):
        raise InputError("demos: no actions to learn from")
    if rls_latent in ("bc", "sector") and trainer == "algorithm1":
        raise InputError(f"trainer: 'algorithm1' has no back-constrained form; use sparse or "
                         f"exact with layout {rls_latent}")
    if rls_latent == "sector" and (latent_dim != 2 or duration_columns < 1):
        raise InputError(f"latent_dim/duration_columns: values {latent_dim!r}/{duration_columns!r};"
                         " layout sector needs latent_dim 2 and at least 1 duration column")
    if isinstance(duration_columns, bool) or not isinstance(duration_columns, int) or \
            not 0 <= duration_columns <= 8:
        raise InputError(f"duration_columns: value {duration_columns!r} is not an integer in [0, 8]")
    if not isinstance(demos, DemoSet):
        demos = DemoSet(tuple(demos.actions), dict(getattr(demos, "meta", {}) or {}))
    # Everything below learns from the rounded set: files equal to round-off give one model.
    training = training_set_of(demos, path=source)
    demos = training.demos
    chosen_because = None
    if rls_latent == "auto":
        rls_latent, chosen_because = choose_latent(
            demos, trainer=trainer, latent_dim=latent_dim, duration_columns=duration_columns,
            sector_layout=sector_layout)
    has = np.concatenate([human_features(a.has, duration_columns=duration_columns)
                          for a in demos.actions])
    ras = np.asarray(demos.ras_matrix())
    speeds, ids = _frame_labels(demos)
    total = DEFAULT_STEPS[trainer] if num_steps is None else int(num_steps)
    started = time.perf_counter()
    with_losses = accepts_losses(callback)

    def stage_progress(stage: str, stage_total: int) -> Callable[..., bool]:
        """A fit's chunk callback that reports as ``stage`` of ``stage_total`` steps."""
        def on_chunk(steps: int, loss: float, *, losses: np.ndarray) -> bool:
            # Forward the callback's answer: True stops the fit (the notebook's Stop button);
            # every step's loss to a callback that takes them.
            if callback is None:
                return False
            if with_losses:
                return bool(callback(stage, steps, stage_total, loss, losses=losses))
            return bool(callback(stage, steps, stage_total, loss))
        return on_chunk

    def fit(stage: str, data: np.ndarray, stage_seed: int,
            init_model: GPLVM | None = None) -> GPLVMFit:
        stage_total = planned_steps(len(data), trainer=trainer, num_steps=num_steps)
        return fit_gplvm(data, latent_dim=latent_dim, trainer=trainer, num_steps=num_steps,
                         num_inducing=num_inducing, seed=stage_seed, init_model=init_model,
                         callback=stage_progress(stage, stage_total),
                         stop_requested=stop_requested)

    fits: dict[str, Any] = {}
    constraint = None
    layout: SectorLayout | None = None
    if rls_latent == "bc":
        bc_config = back_constraint or BackConstraintConfig()
        if num_steps is not None:
            bc_config = dataclasses.replace(bc_config, steps=int(num_steps))
        codes = np.array([SPEED_ORDER.index(s) if s in SPEED_ORDER else 0 for s in speeds])
        fits["joint"], constraint = fit_back_constrained(
            np.hstack([has, ras]), input_columns=int(has.shape[1]), trajectory_ids=ids,
            speed_codes=codes, config=bc_config, latent_dim=latent_dim, num_inducing=num_inducing,
            exact=trainer == "exact", seed=seed)
        if callback is not None:
            callback("joint", bc_config.steps, bc_config.steps, fits["joint"].final_loss)
        if projection is None:
            projection = ProjectionConfig(method="back_constraint")
    elif rls_latent == "sector":
        sector_config = sector_layout or SectorLayoutConfig()
        if num_steps is not None:
            sector_config = dataclasses.replace(sector_config, steps=int(num_steps))
        # the layout's and then the decoder's chunks: one stage of the workbench's curve
        sector_total = planned_sector_steps(sector_config, exact=trainer == "exact")
        fits["joint"], layout = fit_sector_gplvm(
            np.hstack([has, ras]), sector_codes=_sector_codes(speeds, demos),
            boundaries=_sector_boundaries(demos), config=sector_config,
            num_inducing=num_inducing, exact=trainer == "exact", seed=seed,
            callback=stage_progress("joint", sector_total), stop_requested=stop_requested)
        if projection is None:
            projection = ProjectionConfig(method="sector")
    elif rls_latent == "joint":
        fits["joint"] = fit("joint", np.hstack([has, ras]), seed)
    if "joint" in fits:  # one GPLVM over [HAS | RAS]: its latents are both spaces'
        hls_model, rls_model = _split_joint(fits["joint"].model, has, ras)
        hls_history = rls_history = np.asarray(fits["joint"].loss_history)
    else:
        fits["hls"] = fit("hls", has, seed)
        hls_model = fits["hls"].model
        start = None
        if rls_latent == "hls":
            start = _gplvm_on(GPLVMParams(hls_model.latent, hls_model.kernel, hls_model.inducing),
                              ras)
        fits["rls"] = fit("rls", ras, seed + 1, start)
        rls_model = fits["rls"].model
        hls_history = np.asarray(fits["hls"].loss_history)
        rls_history = np.asarray(fits["rls"].loss_history)
    association = fit_association(np.asarray(hls_model.latent), np.asarray(rls_model.latent))
    inverse_started = time.perf_counter()
    inverse = fit_inverse_map(rls_model, ras, seed=seed, samples=inverse_samples,
                              heldout=inverse_heldout, method=inverse_method)
    model = IMFOModel(
        hls_model=hls_model, rls_model=rls_model, association=association,
        inverse=inverse, train_speeds=speeds, train_action_ids=ids,
        train_kinds=np.asarray([a.kind for a in demos.actions for _ in range(a.frames)], dtype=str),
        hand_spread=float(np.sum(has[:, 6:9].var(axis=0))), durations=_durations(demos),
        projection=projection or ProjectionConfig(),
        hls_loss_history=hls_history, rls_loss_history=rls_history, training=training,
        back_constraint=constraint, sector_layout=layout)
    stopped = any(f.stopped_early for f in fits.values())
    if not stopped:
        rls_points, ras_targets = _reproduction_path(model, demos, seed=seed)
        inverse = choose_inverse(inverse, rls_model, rls_points, ras_targets,
                                 method=inverse_method)
    # else: a fit stopped by its callback (the workbench's Stop) keeps the held-out choice of
    # fit_inverse_map: the reproduction-path check projects every action (about 30 s with
    # the exact trainer), which would make Stop wait that long for a model not finished anyway
    timings = {f"fit_{stage}": float(f.seconds) for stage, f in fits.items()}
    timings["inverse"] = float(time.perf_counter() - inverse_started)
    timings["total"] = float(time.perf_counter() - started)
    report: dict[str, Any] = {
        "trainer": trainer, "seed": int(seed), "num_steps": total, "rls_latent": rls_latent,
        "num_inducing": int(num_inducing), "latent_dim": int(latent_dim),
        "duration_columns": int(duration_columns),
        "frames": int(has.shape[0]), "actions": len(demos.actions),
        "final_loss": {stage: float(f.final_loss) for stage, f in fits.items()},
        # a stopped fit skips these figures too (a prediction at every frame each)
        "hls_rmse_standardised": None if stopped else reconstruction_rmse(hls_model),
        "rls_rmse_standardised": None if stopped else reconstruction_rmse(rls_model),
        "association_reflected": bool(association.reflected),
        "association_residual_rms": float(association.residual_rms),
        "inverse_method": inverse.method,
        "inverse_heldout_rbf_percent": inverse.heldout_rbf,
        "inverse_heldout_decoder_percent": inverse.heldout_decoder,
        "inverse_sampled_rbf_percent": inverse.sampled_rbf,
        "inverse_sampled_decoder_percent": inverse.sampled_decoder,
        "inverse_rbf_smoothing": inverse.smoothing,
    }
    if chosen_because is not None:
        report["rls_latent_auto"] = chosen_because
    if rls_latent == "bc":
        report["back_constraint"] = dataclasses.asdict(bc_config)
    if rls_latent == "sector":
        report["sector_layout"] = dataclasses.asdict(sector_config)
    if stopped:  # only then: a finished training keeps today's bytes
        report["stopped_early"] = True
        report["inverse_chosen_on"] = "sampled held-out configurations (stopped fit)"
    # The training demonstrations' teacher and spatial groups, only where the file names them:
    # a model of default demonstrations keeps today's bytes (no key means "retarget").
    demos_meta = dict(getattr(demos, "meta", {}) or {})
    if demos_meta.get("teacher", "retarget") != "retarget":
        report["teacher"] = str(demos_meta["teacher"])
    if "spatial_groups" in demos_meta:
        report["spatial_groups"] = [[int(i) for i in group]
                                    for group in demos_meta["spatial_groups"]]
    trained = {int(a.action_id) for a in demos.actions}
    real = sorted(int(i) for i in demos_meta.get("retargeted", []) if int(i) in trained)
    if real:  # recorded (retargeted) actions: the warp keeps their shapes apart (issue 24)
        report["real_actions"] = real
    return dataclasses.replace(model, inverse=inverse, report=report, timings=timings)


def save_model(model: IMFOModel, path: str | os.PathLike[str]) -> Path:
    """Write the model to one ``.npz`` file (no pickle; JSON header, schema version, sha256)."""
    arrays: dict[str, np.ndarray] = {}
    for prefix, gplvm in (("hls", model.hls_model), ("rls", model.rls_model)):
        arrays.update({f"{prefix}.{k}": v for k, v in gplvm_to_arrays(gplvm).items()})
    arrays["assoc.rotation"] = np.asarray(model.association.rotation, dtype=np.float64)
    arrays["assoc.translation"] = np.asarray(model.association.translation, dtype=np.float64)
    arrays["inverse.centres"] = np.asarray(model.inverse.centres, dtype=np.float64)
    arrays["inverse.values"] = np.asarray(model.inverse.values, dtype=np.float64)
    arrays["inverse.joint_range"] = np.asarray(model.inverse.joint_range, dtype=np.float64)
    speed_codes = np.array([SPEED_ORDER.index(s) if s in SPEED_ORDER else -1
                            for s in model.train_speeds], dtype=np.int8)
    arrays["train.speed_codes"] = speed_codes
    arrays["train.action_ids"] = np.asarray(model.train_action_ids, dtype=np.int64)
    if model.train_kinds is not None:
        arrays["train.kind_codes"] = np.array([KINDS.index(k) for k in model.train_kinds],
                                              dtype=np.int8)
    arrays["train.hls_loss_history"] = np.asarray(model.hls_loss_history, dtype=np.float64)
    arrays["train.rls_loss_history"] = np.asarray(model.rls_loss_history, dtype=np.float64)
    if model.training is not None:
        arrays.update(_demos_arrays(model.training.demos))
    if model.back_constraint is not None:
        arrays.update({f"bc.{k}": v for k, v in back_constraint_to_arrays(model.back_constraint).items()})
    if model.sector_layout is not None:
        arrays.update({f"sector.{k}": v
                       for k, v in sector_layout_to_arrays(model.sector_layout).items()})
    meta: dict[str, Any] = {
        "association": {"reflected": bool(model.association.reflected),
                        "residual_rms": float(model.association.residual_rms),
                        "scale": float(model.association.scale)},
        "inverse": {"method": model.inverse.method, "kernel": model.inverse.kernel,
                    "smoothing": float(model.inverse.smoothing),
                    "heldout_rbf": float(model.inverse.heldout_rbf),
                    "heldout_decoder": float(model.inverse.heldout_decoder),
                    "sampled_rbf": float(model.inverse.sampled_rbf),
                    "sampled_decoder": float(model.inverse.sampled_decoder)},
        "speed_order": list(SPEED_ORDER),
        "hand_spread": float(model.hand_spread),
        "durations": {k: list(v) for k, v in model.durations.items()},
        "projection": model.projection._asdict(),
        "report": model.report,
    }
    if model.training is not None:
        meta["training"] = {"fingerprint": model.training.fingerprint,
                            "path": model.training.path,
                            "meta": dict(model.training.demos.meta)}
    return write_archive(path, arrays, file_format=MODEL_FORMAT,
                         schema_version=MODEL_SCHEMA_VERSION, meta=meta)


def _demos_arrays(demos: DemoSet) -> dict[str, np.ndarray]:
    """The training set as ``demos.*`` arrays (the columns of ``save_demos``'s layout)."""
    actions = list(demos)
    return {
        "demos.has": np.asarray(demos.has_matrix(), dtype=np.float64),
        "demos.ras": np.asarray(demos.ras_matrix(), dtype=np.float64),
        "demos.frames": np.array([a.frames for a in actions], dtype=np.int64),
        "demos.action_id": np.array([a.action_id for a in actions], dtype=np.int64),
        "demos.kind": np.array([a.kind for a in actions], dtype="<U16"),
        "demos.target": np.array([a.target for a in actions], dtype="<U16"),
        "demos.speed": np.array([a.speed for a in actions], dtype="<U16"),
    }


def _training_set(arrays: dict[str, np.ndarray], record: dict[str, Any], path: Any) -> TrainingSet:
    """The :class:`TrainingSet` a schema-3 file keeps, its fingerprint checked."""
    stops = np.cumsum(arrays["demos.frames"])
    starts = stops - arrays["demos.frames"]
    actions = tuple(
        Action(arrays["demos.has"][start:stop], arrays["demos.ras"][start:stop],
               str(kind), str(target), str(speed), int(action_id))
        for start, stop, kind, target, speed, action_id in zip(
            starts, stops, arrays["demos.kind"], arrays["demos.target"], arrays["demos.speed"],
            arrays["demos.action_id"], strict=True))
    kept = training_set_of(DemoSet(actions, dict(record["meta"])), path=record["path"])
    if kept.fingerprint != record["fingerprint"]:
        raise InputError(f"model file '{path}': training set's sha256 {kept.fingerprint} is not "
                         f"the recorded {record['fingerprint']}; the file is inconsistent")
    return kept


def _sub(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k[len(prefix) + 1:]: v for k, v in arrays.items() if k.startswith(prefix + ".")}


def load_model(path: str | os.PathLike[str]) -> IMFOModel:
    """Read a model written by :func:`save_model`; a wrong or corrupt file raises InputError."""
    arrays, header = read_archive(path, file_format=MODEL_FORMAT,
                                  schema_version=READABLE_MODEL_SCHEMAS)
    meta = header.get("meta", {})
    try:
        hls_model = gplvm_from_arrays(_sub(arrays, "hls"))
        rls_model = gplvm_from_arrays(_sub(arrays, "rls"))
        assoc_meta, inverse_meta = meta["association"], meta["inverse"]
        association = Association(arrays["assoc.rotation"], arrays["assoc.translation"],
                                  bool(assoc_meta["reflected"]), float(assoc_meta["residual_rms"]),
                                  float(assoc_meta["scale"]))
        inverse = InverseMap(str(inverse_meta["method"]), arrays["inverse.centres"],
                             arrays["inverse.values"], str(inverse_meta["kernel"]),
                             float(inverse_meta["smoothing"]), float(inverse_meta["heldout_rbf"]),
                             float(inverse_meta["heldout_decoder"]), arrays["inverse.joint_range"],
                             float(inverse_meta["sampled_rbf"]),
                             float(inverse_meta["sampled_decoder"]))
        order = list(meta["speed_order"])
        speeds = np.asarray([order[c] for c in arrays["train.speed_codes"]], dtype=str)
        kinds = (np.asarray([KINDS[c] for c in arrays["train.kind_codes"]], dtype=str)
                 if "train.kind_codes" in arrays else None)
        training = (_training_set(arrays, meta["training"], path) if "training" in meta
                    else None)
        return IMFOModel(
            hls_model=hls_model, rls_model=rls_model, association=association, inverse=inverse,
            train_speeds=speeds, train_action_ids=arrays["train.action_ids"],
            hand_spread=float(meta["hand_spread"]),
            durations={k: cast("tuple[float, float, float]", tuple(float(x) for x in v))
                       for k, v in meta["durations"].items()},
            projection=ProjectionConfig(**meta["projection"]),
            hls_loss_history=arrays["train.hls_loss_history"],
            rls_loss_history=arrays["train.rls_loss_history"], report=dict(meta["report"]),
            train_kinds=kinds, training=training,
            back_constraint=(back_constraint_from_arrays(_sub(arrays, "bc"))
                             if "bc.weights" in arrays else None),
            sector_layout=(sector_layout_from_arrays(_sub(arrays, "sector"))
                           if "sector.angles" in arrays else None))
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"model file '{path}': content incomplete or inconsistent "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                         ) from None
