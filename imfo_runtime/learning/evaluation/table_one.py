"""The paper's evaluation protocol (Section 4.1) and Table I: novel actions, perturbations, metrics.

Protocol of :func:`evaluate_model` (``seed`` seeds everything below):

1. Novel actions: for each (kind, object) pair, a normal-speed action synthesised with a seed
   derived from ``seed`` (never one of the training set's), and its "artificially generated"
   low- and high-speed versions — the same synthesis seed at a low / high duration, i.e. the
   spatially equivalent action at another speed. Durations are drawn from the demonstrator's
   bands (:func:`imfo_runtime.demos.synth.draw_duration`).
2. M perturbed versions of each (action, speed): smooth random offsets of the nine joint-centre
   coordinates (Gaussian-filtered white noise, each joint centre's offset scaled to
   ``perturbation_rms`` metres RMS), timestamps and grasp id untouched.
3. Each perturbed action is reproduced with :func:`~imfo_runtime.learning.reproduction.reproduce`
   (no requested duration: the robot's execution time is the decoded one). The speed-limit
   check is off here (a metric needs every reproduction); the fraction of reproductions whose
   joint speeds would exceed the JACO's limits is reported in ``details``.
4. E_HLS, E_RLS, E_EF, E_t per speed (see :mod:`imfo_runtime.learning.metrics`), each with
   its normaliser (``record["normaliser"]``) and its unsquared physical figures
   (``record["physical"]``): docs/metrics.md describes the JSON.
5. Speed separation (:func:`speed_separation`): a k-NN classifier on the training HLS points
   (their speed labels) labels every frame of unperturbed held-out actions projected into HLS;
   an action's label is its frames' majority. Measured on ``speed_sets`` sets of 27 held-out
   actions (the Table I actions, then sets with seeds derived from ``seed``), so that one miss
   moves the per-action accuracy by under 1 %.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np
from scipy.spatial import cKDTree

from imfo_runtime.demos.schema import KINDS, OBJECTS
from imfo_runtime.demos.synth import draw_duration, synthesize_action
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.parallel import map_in_threads
from imfo_runtime.learning.metrics import (
    PAPER_TABLE_I,
    SPEED_KEYS,
    cluster_covariances,
    end_effector_error,
    end_effector_rms,
    latent_consistency_error,
    latent_rms_mahalanobis,
    summarise,
    timing_abs_errors,
    timing_error,
)
from imfo_runtime.learning.model import IMFOModel
from imfo_runtime.learning.perturbation import perturb_has
from imfo_runtime.learning.reproduction import Reproduction, reproduce
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.kinematics import grip_path

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import Action

__all__ = [
    "METRIC_NAMES",
    "evaluate_model",
    "format_table",
    "heldout_set_seed",
    "knn_speed_labels",
    "novel_actions",
    "perturb_has",
    "speed_separation",
]

METRIC_NAMES = ("E_HLS", "E_RLS", "E_EF", "E_t")
_SPEEDS = ("low", "normal", "high")


def novel_actions(*, seed: int, pairs: tuple[tuple[str, str], ...] | None = None,
                  frames: int = 100, teacher: str = "retarget") -> list[dict[str, Any]]:
    """Novel normal-speed actions and their artificial low/high versions.

    Args:
        seed: seeds the synthesis seeds and the durations.
        pairs: (kind, object) pairs; default every kind with every object (9 actions).
        frames: frames per action.
        teacher: the robot rows' correspondence (:data:`~imfo_runtime.demos.teachers.TEACHERS`;
            the model's training teacher, ``IMFOModel.teacher``); the HAS does not depend on it.

    Returns:
        One dict per pair: ``{"kind", "target", "seed", "low": Action, "normal": ..., "high": ...}``.
    """

    if pairs is None:
        pairs = tuple((kind, target) for kind in KINDS for target in OBJECTS)
    master = np.random.SeedSequence([int(seed), 31337])
    duration_rng = np.random.default_rng(master.spawn(1)[0])
    synth_seeds = np.random.default_rng(master.spawn(2)[1]).integers(2**31, 2**32, len(pairs))
    result = []
    for index, (kind, target) in enumerate(pairs):
        entry: dict[str, Any] = {"kind": kind, "target": target, "seed": int(synth_seeds[index])}
        for speed in _SPEEDS:
            entry[speed] = synthesize_action(kind=kind, target=target,
                                             duration=draw_duration(duration_rng, speed),
                                             seed=int(synth_seeds[index]), frames=frames,
                                             action_id=index, speed=speed, teacher=teacher)
        result.append(entry)
    return result


def heldout_set_seed(seed: int, index: int) -> int:
    """The seed of held-out set ``index`` of :func:`speed_separation` (set 0: ``seed`` itself)."""
    return int(seed) if index == 0 else int(
        np.random.SeedSequence([int(seed), 2718, index]).generate_state(1)[0])


def knn_speed_labels(train_latent: np.ndarray, train_speeds: np.ndarray,
                     query: np.ndarray, *, k: int = 7) -> np.ndarray:
    """k-NN speed label (majority of the k nearest training latent points) of each query point."""
    tree = cKDTree(np.asarray(train_latent))
    _, index = tree.query(np.asarray(query), k=k)
    labels = np.asarray(train_speeds)[np.atleast_2d(index)]
    # (mypy cannot type a lambda with a default; row=row binds each row for ruff's B023)
    return np.array([max(_SPEEDS, key=lambda s, row=row: int(np.sum(row == s)))  # type: ignore[misc]
                     for row in labels])


def majority(labels: np.ndarray) -> str:
    """The speed label most frequent in ``labels`` (ties: the first of slow, normal, fast)."""
    return max(_SPEEDS, key=lambda s: int(np.sum(labels == s)))


def speed_separation(model: IMFOModel, *, seed: int, sets: int = 4, knn_k: int = 7,
                     pairs: tuple[tuple[str, str], ...] | None = None,
                     frames: int = 100,
                     first_set: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """How well HLS separates speeds: k-NN speed labels of held-out actions' latent points.

    Args:
        model: the trained model.
        seed: the first set is ``novel_actions(seed=seed)`` (Table I's actions); set i > 0 uses
            a seed derived from (seed, i).
        sets: number of held-out sets (each: every (kind, object) pair at low, normal, high).
        knn_k: neighbours of the classifier (training HLS points and their speed labels).
        pairs, frames: as for :func:`novel_actions`.
        first_set: ``novel_actions(seed=seed, pairs=pairs, frames=frames)`` when the caller has
            already synthesised it (:func:`evaluate_model`), else None.

    Returns:
        ``{"per_action": fraction, "per_frame": fraction, "actions": n, "frames": n,
        "confusion": {true: {predicted: count}}, "missed": [[set, kind, object, speed,
        predicted], ...]}`` (per action: the majority label of its frames).
    """
    if isinstance(sets, bool) or not isinstance(sets, int) or sets < 1:
        raise InputError(f"sets: value {sets!r} is not an integer >= 1")
    confusion = {s: dict.fromkeys(_SPEEDS, 0) for s in _SPEEDS}
    frame_hits = frame_total = 0
    missed = []
    for index in range(sets):
        set_seed = heldout_set_seed(seed, index)
        held_out = first_set if index == 0 and first_set is not None else novel_actions(
            seed=set_seed, pairs=pairs, frames=frames)
        for entry in held_out:
            for speed in _SPEEDS:
                predicted = knn_speed_labels(model.hls, model.train_speeds,
                                             model.project_human(entry[speed].has), k=knn_k)
                frame_hits += int(np.sum(predicted == speed))
                frame_total += len(predicted)
                label = majority(predicted)
                confusion[speed][label] += 1
                if label != speed:
                    missed.append([index, entry["kind"], entry["target"], speed, label])
    actions = sum(sum(row.values()) for row in confusion.values())
    return {"per_action": sum(confusion[s][s] for s in _SPEEDS) / actions,
            "per_frame": frame_hits / frame_total, "actions": actions, "frames": frame_total,
            "knn_k": knn_k, "confusion": confusion, "missed": missed}


def _normalisers(model: IMFOModel, human_s: dict[str, np.ndarray]) -> dict[str, Any]:
    """What each metric's squared quantity was divided by, per Table I speed key."""
    q = float(model.hls.shape[1])
    q_rls = float(model.rls.shape[1])
    spread = float(model.hand_spread)
    return {
        "E_HLS": {"text": f"q = {q:g} (latent dimension), with S = covariance of the speed's "
                          "training cluster in HLS", "short": f"q = {q:g}", "unit": "1",
                  "value": dict.fromkeys(SPEED_KEYS.values(), q)},
        "E_RLS": {"text": f"q = {q_rls:g} (latent dimension), with S = covariance of the speed's "
                          "training cluster in RLS", "short": f"q = {q_rls:g}", "unit": "1",
                  "value": dict.fromkeys(SPEED_KEYS.values(), q_rls)},
        "E_EF": {"text": "total variance of the training hand positions (model.hand_spread)",
                 "short": f"{spread:.4f} m^2 hand var", "unit": "m^2",
                 "value": dict.fromkeys(SPEED_KEYS.values(), spread)},
        "E_t": {"text": "human duration squared, t_HAS^2, per copy (value: its mean over the "
                        "speed's copies)", "short": "t_HAS^2", "unit": "s^2",
                "value": {SPEED_KEYS[s]: float(np.mean(human_s[s] ** 2)) if human_s[s].size
                          else None for s in _SPEEDS}},
    }


@runtime_checkable
class _HandSpread(Protocol):
    """What :func:`_physical` reads of the model: the spread E_EF is a percentage of."""

    @property
    def hand_spread(self) -> float: ...


def _physical(model: _HandSpread, latent_rms: dict[str, dict[str, list[float]]],
              ef_paths: dict[str, list[tuple[np.ndarray, np.ndarray]]],
              human_s: dict[str, np.ndarray], robot_s: dict[str, np.ndarray]) -> dict[str, Any]:
    """The unsquared figures, in physical units, of every Table I cell (pooled over its copies)."""
    result: dict[str, Any] = {
        metric: {SPEED_KEYS[s]: {"rms_mahalanobis": float(np.sqrt(np.mean(
            np.square(latent_rms[metric][s]))))} if latent_rms[metric][s] else None
            for s in _SPEEDS}
        for metric in ("E_HLS", "E_RLS")
    }
    result["E_EF"] = {}
    result["E_t"] = {}
    for s in _SPEEDS:
        if not ef_paths[s]:
            result["E_EF"][SPEED_KEYS[s]] = result["E_t"][SPEED_KEYS[s]] = None
            continue
        rms_m = end_effector_rms(np.concatenate([h for h, _ in ef_paths[s]]),
                                 np.concatenate([r for _, r in ef_paths[s]]))
        result["E_EF"][SPEED_KEYS[s]] = {
            "rms_mm": 1000.0 * rms_m,
            "rms_percent_of_spread": 100.0 * rms_m / float(np.sqrt(model.hand_spread))}
        rel, diff = timing_abs_errors(human_s[s], robot_s[s])
        result["E_t"][SPEED_KEYS[s]] = {
            "mean_abs_rel_percent": float(np.mean(rel)),
            "rms_rel_percent": float(np.sqrt(np.mean(rel ** 2))),
            "mean_abs_s": float(np.mean(diff)),
            "mean_human_s": float(np.mean(human_s[s]))}
    return result


def evaluate_model(model: IMFOModel, *, seed: int, M: int = 50,
                   pairs: tuple[tuple[str, str], ...] | None = None,
                   perturbation_rms: float = 0.01, frames: int = 100,
                   knn_k: int = 7, speed_sets: int = 4,
                   shaping: Literal["correspond", "warp", "blend", "decoder"] = "correspond",
                   held_out: Sequence[Action] | None = None,
                   workers: int | None = None, teacher: str = "retarget") -> dict[str, Any]:
    """Table I for a model (paper Section 4.1, Eqs. 2-5) plus the speed-separation accuracy.

    Args:
        model: the trained model.
        seed: seeds the novel actions, their durations and the perturbations.
        M: perturbed versions per action and speed (the paper's 50).
        pairs: (kind, object) pairs to use (default all 9).
        perturbation_rms: RMS offset of each joint centre (m).
        frames: frames per novel action.
        knn_k: neighbours of the speed classifier.
        speed_sets: held-out sets of actions for the speed separation (:func:`speed_separation`).
        held_out: held-out demonstrations (e.g. real recordings, ``imfo evaluate --demos``) to
            use instead of the generator's novel actions: each counts under its own speed label.
            A speed with no action, or one the model has no training cluster of (E_HLS / E_RLS
            need it), gets None cells and a reason in ``record["missing"]``.
        shaping: how :func:`~imfo_runtime.learning.reproduction.reproduce` forms the joints
            ("correspond", the default, "warp", "blend" or "decoder", the paper's path; reproduce() refuses
            others).
        workers: threads reproducing the perturbed copies side by side (None: one per core,
            at most :data:`~.parallel.MAX_WORKERS`; 1: in this thread). The figures do not
            depend on it.
        teacher: the novel actions' robot rows' correspondence (the model's training teacher);
            Table I's metrics use their human side only, so the figures do not depend on it.
            A non-default one is named in ``details["teacher"]``.

    Returns:
        ``{"E_HLS": {"L": {"mean", "std"}, "N": .., "H": ..}, "E_RLS": .., "E_EF": .., "E_t": ..,
        "normaliser": {metric: {"text", "short", "unit", "value": {"L", "N", "H"}}},
        "physical": {metric: {"L": {...}, "N": .., "H": ..}}, "speed_accuracy": fraction,
        "details": {...}}`` (metric values in %; the physical figures' keys name their units,
        see docs/metrics.md).
    """

    if isinstance(M, bool) or not isinstance(M, int) or M < 2:
        raise InputError(f"M: value {M!r} is not an integer >= 2")
    started = time.perf_counter()
    cov_hls = cluster_covariances(model.hls, model.train_speeds)
    cov_rls = cluster_covariances(model.rls, model.train_speeds)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4242]))
    if held_out is None:
        actions = novel_actions(seed=seed, pairs=pairs, frames=frames, teacher=teacher)
        items = [(speed, entry[speed]) for entry in actions for speed in _SPEEDS]
    else:
        actions = [{"kind": a.kind, "target": a.target, "seed": None, a.speed: a}
                   for a in held_out]
        items = [(a.speed, a) for a in held_out]
        if not items:
            raise InputError("held_out: no demonstration to evaluate on")
    values: dict[str, dict[str, list[np.ndarray]]] = {m: {s: [] for s in _SPEEDS}
                                                      for m in METRIC_NAMES}
    # unsquared figures: per action (equal M x T weights, so pooled RMS = sqrt(mean of squares))
    latent_rms: dict[str, dict[str, list[float]]] = {m: {s: [] for s in _SPEEDS}
                                                     for m in ("E_HLS", "E_RLS")}
    ef_paths: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {s: [] for s in _SPEEDS}
    t_human: dict[str, list[np.ndarray]] = {s: [] for s in _SPEEDS}
    t_robot: dict[str, list[np.ndarray]] = {s: [] for s in _SPEEDS}
    reproduce_seconds: list[float] = []
    over_limit = out_of_reach = 0
    unreachable_actions: list[int] = []
    # every perturbation drawn first, in the order the loop below used to draw them (same rng
    # stream, same copies), so the reproductions can run side by side
    perturbed = [[perturb_has(base.has, rng=rng, rms=perturbation_rms) for _ in range(M)]
                 for _, base in items]

    def reproduce_timed(has: np.ndarray) -> tuple[Reproduction | None, float]:
        tic = time.perf_counter()
        try:
            rep = reproduce(model, has, check_speed=False, shaping=shaping)
        except InputError:
            return None, 0.0  # a perturbed hand path past the JACO's reach (real reaches)
        return rep, time.perf_counter() - tic

    with map_in_threads(workers) as mapper:
        reproduced = mapper(reproduce_timed, [has for copies in perturbed for has in copies])
    for index, (speed, base) in enumerate(items):
        if True:  # one block per (speed, action), as Table I's cells pool them
            hls, rls, human, robot, human_t, robot_t = [], [], [], [], [], []
            for copy, has in enumerate(perturbed[index]):
                rep, seconds = reproduced[index * M + copy]
                if rep is None:
                    out_of_reach += 1
                    continue
                reproduce_seconds.append(seconds)
                over_limit += int(rep.peak_speed_ratio > 1.0)
                hls.append(rep.hls)
                rls.append(rep.rls)
                human.append(hand_to_grip(has[:, 6:9]))
                robot.append(grip_path(rep.joints))
                human_t.append(has[-1, 10] - has[0, 10])
                robot_t.append(rep.decoded_duration)
            if not human:
                unreachable_actions.append(int(base.action_id))
                continue
            human_arr, robot_arr = np.asarray(human), np.asarray(robot)
            hls_arr, rls_arr = np.asarray(hls), np.asarray(rls)
            if speed in cov_hls and speed in cov_rls:
                values["E_HLS"][speed].append(latent_consistency_error(hls_arr, cov_hls[speed]))
                values["E_RLS"][speed].append(latent_consistency_error(rls_arr, cov_rls[speed]))
                latent_rms["E_HLS"][speed].append(latent_rms_mahalanobis(hls_arr, cov_hls[speed]))
                latent_rms["E_RLS"][speed].append(latent_rms_mahalanobis(rls_arr, cov_rls[speed]))
            values["E_EF"][speed].append(end_effector_error(human_arr, robot_arr,
                                                            spread=model.hand_spread))
            values["E_t"][speed].append(timing_error(np.asarray(human_t), np.asarray(robot_t)))
            ef_paths[speed].append((human_arr, robot_arr))
            t_human[speed].append(np.asarray(human_t, dtype=np.float64))
            t_robot[speed].append(np.asarray(robot_t, dtype=np.float64))
    if not reproduce_seconds:
        raise InputError(f"held_out: every perturbed action ({out_of_reach}) is out of the "
                         "JACO's reach")
    record: dict[str, Any] = {
        metric: {SPEED_KEYS[s]: summarise(np.concatenate(values[metric][s])).to_dict()
                 if values[metric][s] else None for s in _SPEEDS}
        for metric in METRIC_NAMES
    }
    record["missing"] = _missing_cells(values, cov_hls, cov_rls)
    human_s = {s: np.concatenate(t_human[s]) if t_human[s] else np.zeros(0) for s in _SPEEDS}
    robot_s = {s: np.concatenate(t_robot[s]) if t_robot[s] else np.zeros(0) for s in _SPEEDS}
    record["normaliser"] = _normalisers(model, human_s)
    record["physical"] = _physical(model, latent_rms, ef_paths, human_s, robot_s)
    separation = (speed_separation(model, seed=seed, sets=speed_sets, knn_k=knn_k, pairs=pairs,
                                   frames=frames, first_set=actions) if held_out is None
                  else _held_out_speed_accuracy(model, held_out, knn_k=knn_k))
    record["speed_accuracy"] = separation["per_action"]
    if len(np.unique(model.train_speeds)) < 2:
        record["speed_accuracy"] = None
        record["missing"]["speed_accuracy"] = {
            "all": "the model was trained on one speed class: there is no speed to tell apart"}
    record["details"] = {
        "seed": int(seed), "M": M, "actions": len(actions), "perturbation_rms_m": perturbation_rms,
        "pairs": [[e["kind"], e["target"]] for e in actions],
        "held_out": None if held_out is None else [int(a.action_id) for a in held_out],
        "speed_accuracy_frames": separation["per_frame"], "knn_k": knn_k,
        "speed_actions": separation["actions"], "speed_confusion": separation["confusion"],
        "speed_missed": separation["missed"],
        # kept for older readers: the same numbers as record["physical"]
        "E_EF_rms_mm": {k: v and v["rms_mm"] for k, v in record["physical"]["E_EF"].items()},
        "E_t_mean_abs_percent": {k: v and v["mean_abs_rel_percent"]
                                 for k, v in record["physical"]["E_t"].items()},
        "inverse_method": model.inverse.method, "shaping": shaping,
        "association_reflected": bool(model.association.reflected),
        "reproduce_ms_median": 1000 * float(np.median(reproduce_seconds)),
        "speed_limit_exceeded_fraction": over_limit / len(reproduce_seconds),
        "perturbations_out_of_reach": out_of_reach, "perturbations": M * len(items),
        "actions_out_of_reach": unreachable_actions,
        "seconds": time.perf_counter() - started,
    }
    if teacher != "retarget":  # beside the default only: today's records unchanged
        record["details"]["teacher"] = teacher
    return record


def _missing_cells(values: dict[str, dict[str, list[Any]]], cov_hls: dict[str, Any],
                   cov_rls: dict[str, Any]
                   ) -> dict[str, dict[str, str]]:
    """Why a Table I cell is None: no action of that speed, or no training cluster of it."""
    missing: dict[str, dict[str, str]] = {}
    for metric, per_speed in values.items():
        for speed, cell in per_speed.items():
            if cell:
                continue
            if metric in ("E_HLS", "E_RLS") and not (speed in cov_hls and speed in cov_rls):
                reason = f"the model has no {speed!r} training cluster (S of Eqs. 2-3)"
            else:
                reason = f"no {speed!r} action to evaluate"
            missing.setdefault(metric, {})[SPEED_KEYS[speed]] = reason
    return missing


def _held_out_speed_accuracy(model: IMFOModel, held_out: Sequence[Action], *,
                             knn_k: int) -> dict[str, Any]:
    """k-NN speed labels of given held-out actions (per action: the majority of its frames)."""
    confusion = {s: dict.fromkeys(_SPEEDS, 0) for s in _SPEEDS}
    frame_hits = frame_total = 0
    missed = []
    for action in held_out:
        predicted = knn_speed_labels(model.hls, model.train_speeds,
                                     model.project_human(action.has), k=knn_k)
        frame_hits += int(np.sum(predicted == action.speed))
        frame_total += len(predicted)
        label = majority(predicted)
        confusion[action.speed][label] += 1
        if label != action.speed:
            missed.append([0, action.kind, action.target, action.speed, label])
    hits = sum(confusion[s][s] for s in _SPEEDS)
    return {"per_action": hits / len(held_out), "per_frame": frame_hits / frame_total,
            "actions": len(held_out), "frames": frame_total, "confusion": confusion,
            "missed": missed}


_FOOTER = (
    "paper: its Table I was measured on its own 30 training actions, with normalisers it does "
    "not state.",
    "ours: Eqs. 2-5 on held-out novel actions, divided by the normalisers shown. The two columns "
    "are not comparable numbers; at most their orders of magnitude can be read side by side.",
    "E_HLS / E_RLS measure only the copies' scatter around their own mean: they cannot fail "
    "(0.000 for a projection that copies a training trajectory; E_HLS ignores G_T).",
)


def _cell_physical(metric: str, cell: dict[str, float] | None) -> str:
    if not cell:
        return "-"
    if metric in ("E_HLS", "E_RLS"):
        return f"{cell['rms_mahalanobis']:.3f} sd RMS Mahalanobis"
    if metric == "E_EF":
        return f"{cell['rms_mm']:.1f} mm RMS = {cell['rms_percent_of_spread']:.1f} % of spread"
    return f"|rel| {cell['mean_abs_rel_percent']:.2f} %, {cell['mean_abs_s']:.3f} s mean"


def _cell_normaliser(metric: str, entry: dict[str, Any] | None, key: str) -> str:
    if not entry:
        return "-"
    if metric == "E_t":
        value = entry["value"][key]
        return "-" if value is None else f"mean t_HAS^2 {value:.1f} s^2"
    return str(entry["short"])


def format_table(record: dict[str, Any]) -> str:
    """Table I: ours (mean +/- std, %) with its normaliser and unsquared figure, the paper's beside.

    The paper's cells are printed for reference only: they are not comparable numbers (footer).
    """
    normalisers = record.get("normaliser", {})
    physical = record.get("physical", {})
    lines = [f"{'metric':<7}{'speed':<7}{'ours mean +/- std (%)':>22}  {'divided by':<23}"
             f"{'unsquared':<35}{'paper mean +/- std (%)':>22}"]
    for metric in METRIC_NAMES:
        for key in ("L", "N", "H"):
            ours, paper = record[metric][key], PAPER_TABLE_I[metric][key]
            ours_text = ("n/a" if ours is None else f"{ours['mean']:.3f} +/- {ours['std']:.3f}")
            paper_text = f"{paper['mean']:.1f} +/- {paper['std']:.1f}"
            norm_text = _cell_normaliser(metric, normalisers.get(metric), key)
            phys_text = _cell_physical(metric, physical.get(metric, {}).get(key))
            lines.append(f"{metric:<7}{key:<7}{ours_text:>22}  {norm_text:<23}{phys_text:<35}"
                         f"{paper_text:>22}")
    lines.extend(f"{metric} {key}: n/a, {reason}"
                 for metric, cells in record.get("missing", {}).items()
                 for key, reason in cells.items() if metric != "speed_accuracy")
    lines.extend(_FOOTER)
    details = record.get("details", {})
    if details.get("perturbations_out_of_reach"):
        dropped = details.get("actions_out_of_reach") or []
        lines.append(f"perturbed human actions out of the JACO's reach, not scored: "
                     f"{details['perturbations_out_of_reach']} of {details['perturbations']}"
                     + (f" (every perturbation of action(s) {', '.join(map(str, dropped))})"
                        if dropped else ""))
    if record["speed_accuracy"] is None:
        lines.append("speed accuracy: n/a (the model was trained on one speed class)")
        return "\n".join(lines)
    lines.append(f"speed accuracy (k-NN on HLS, per action): {record['speed_accuracy']:.3f}"
                 + (f" of {details['speed_actions']} held-out actions"
                    if "speed_actions" in details else "")
                 + (f"; per frame {details['speed_accuracy_frames']:.3f}"
                    if "speed_accuracy_frames" in details else ""))
    return "\n".join(lines)
