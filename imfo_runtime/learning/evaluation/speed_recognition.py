"""Speed recognition from an action's first frames: what HLS adds beyond the duration.

:func:`~imfo_runtime.learning.evaluation.table_one.speed_separation` labels whole held-out
actions whose HLS rows carry the action's duration (:func:`~imfo_runtime.learning.model.
human_features`), and the 7 s / 14 s rule on that duration alone (:func:`~imfo_runtime.demos.
labels.label_speed`) labels them as well. Here the same held-out actions are labelled from
prefixes (their first ``round(p * T)`` frames), where the duration is not yet known, by:

- ``duration_rule``: the threshold rule on the duration (p = 1 only; None before the end);
- ``raw_knn``: k-NN on raw HAS frames (joint centres and timestamp, standardised with the
  training rows' mean/std) against the training frames, majority over the prefix's frames —
  the no-latent baseline for a prefix (elapsed time alone only gives the duration to one who
  knows p, which a real prefix does not);
- ``raw_knn_wrist_time``: the same on the wrist (hand) coordinates and timestamp only: the
  shoulder columns (std 5-17 mm, per-action offsets) dominate ``raw_knn``'s distances;
- ``latent``: HLS points of the prefix's frames projected frame by frame with the duration
  column marginalised out (:func:`_prefix_gplvm`), k-NN on the training HLS points; for a model
  with speed sectors (layout "sector") the prefix is rotated into each class's sector instead
  and the class whose sector holds the nearest training action at equal phase wins
  (:func:`~imfo_runtime.learning.gplvm.sector_layout.sector_prefix_costs`: a decision per
  prefix, not a vote of frames);
- ``latent_with_duration`` (p = 1 only): ``speed_separation`` itself (full action, duration
  known, the model's own projection).

``credit`` is latent minus the best no-latent baseline (duration rule, raw k-NNs) at each
prefix. Labels per frame, an action's label is its frames' majority (ties as speed_separation).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from imfo_runtime.demos.labels import label_speed
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.table_one import (
    heldout_set_seed,
    knn_speed_labels,
    majority,
    novel_actions,
    speed_separation,
)
from imfo_runtime.learning.gplvm import GPLVM, noise_variance, project_to_latent
from imfo_runtime.learning.gplvm.sector_layout import sector_prefix_costs
from imfo_runtime.learning.model import IMFOModel

__all__ = ["format_speed_recognition", "speed_recognition"]

_RAW_COLUMNS = {"raw_knn": [*range(9), 10],  # joint-centre xyz and timestamp
                "raw_knn_wrist_time": [6, 7, 8, 10]}  # the wrist (hand) path and timestamp
_METHODS = ("duration_rule", *_RAW_COLUMNS, "latent", "latent_with_duration")


def _prefix_gplvm(model: IMFOModel) -> GPLVM:
    """The human GPLVM for frames whose duration is unknown: duration columns (11:) marginalised
    out, HAS columns weighted by the model's measurement noise.

    Duration: the GP's output columns are independent given the latent point and share one
    kernel, so marginalising an unobserved column is exactly dropping it from the decoder, the
    normaliser and the training data (the start search). Filling it with the training mean
    instead pulls every frame to normal-speed strands (seed 1, a 300-step sparse model: 40/108 at p = 1, chance).
    Weights: ``project_to_latent`` takes no per-column noise, so without them the shoulder
    columns (std 5-17 mm, mostly per-action offsets) outweigh the wrist path (seed 1: 39, 43,
    58, 80 of 108 at p = 0.2, 0.3, 0.5, 1 unweighted; 55, 68, 90, 101 weighted). Column j is
    scaled by w_j = sqrt(s2 / (s2 + n_j)) (s2: the kernel's noise variance, n_j:
    ``ProjectionConfig.column_noise``), i.e. the model's own column noise where the predictive
    variance is s2 (at the training points).
    """
    gplvm = model.hls_model
    s2 = float(noise_variance(gplvm.kernel))
    noise = model.projection.column_noise(np.asarray(gplvm.data_std))[:11]
    w = np.sqrt(s2 / (s2 + noise))
    return gplvm._replace(data_mean=gplvm.data_mean[:11], data_std=gplvm.data_std[:11] / w,
                          data=gplvm.data[:, :11] * w,
                          decode_weights=gplvm.decode_weights[:, :11] * w)


def _sector_prefix_labels(model: IMFOModel, stacked: np.ndarray,
                          starts: np.ndarray) -> np.ndarray:
    """Per frame, the speed class of the prefix ending there (sector layout): the class whose
    sector holds the nearest training action at equal phase (``sector_prefix_costs``)."""
    assert model.sector_layout is not None
    order = sorted(model.durations, key=lambda name: model.durations[name][0])
    gplvm = model.hls_model
    rows = np.asarray(gplvm.data)[:, 10:12] * np.asarray(gplvm.data_std)[10:12] + \
        np.asarray(gplvm.data_mean)[10:12]
    sectors = np.array([order.index(str(s)) for s in model.train_speeds])
    durations = np.array([model.durations[name][0] for name in order])
    labels = np.empty(stacked.shape[0], dtype=object)
    for start, stop in zip(starts[:-1], starts[1:], strict=True):
        costs = sector_prefix_costs(model.sector_layout, stacked[start:stop], durations=durations,
                                    train_latent=model.hls, train_phase=rows[:, 0] / rows[:, 1],
                                    train_ids=np.asarray(model.train_action_ids),
                                    train_sectors=sectors)
        labels[start:stop] = np.asarray(order)[np.argmin(costs, axis=1)]
    return labels.astype(str)


def _entry(hits: int, total: int, frame_hits: int | None = None,
           frames: int | None = None) -> dict[str, Any]:
    entry: dict[str, Any] = {"accuracy": hits / total, "correct": hits, "total": total}
    if frames and frame_hits is not None:
        entry["per_frame"] = frame_hits / frames
    return entry


def _check(prefixes: Sequence[float], sets: int, knn_k: int) -> tuple[float, ...]:
    if isinstance(sets, bool) or not isinstance(sets, int) or sets < 1:
        raise InputError(f"sets: value {sets!r} is not an integer >= 1")
    if isinstance(knn_k, bool) or not isinstance(knn_k, int) or knn_k < 2:
        # knn_speed_labels with k = 1 labels all queries by the first one's neighbour
        raise InputError(f"knn_k: value {knn_k!r} is not an integer >= 2")
    if isinstance(prefixes, str) or not isinstance(prefixes, Sequence) or not prefixes:
        raise InputError(f"prefixes: value {prefixes!r} is not a non-empty sequence of numbers")
    for value in prefixes:
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value) or not 0.0 < value <= 1.0:
            raise InputError(f"prefix: value {value!r} is not a number in (0, 1]")
    return tuple(float(p) for p in prefixes)


def speed_recognition(model: IMFOModel, *, seed: int, sets: int = 4,
                      prefixes: Sequence[float] = (0.2, 0.3, 0.5, 1.0), knn_k: int = 7,
                      train_demos: Any = None) -> dict[str, Any]:
    """Speed accuracy on prefixes of held-out actions: rules, raw k-NN and HLS side by side.

    Args:
        model: the trained model (its human GPLVM must carry >= 1 duration column).
        seed: held-out sets as in ``speed_separation(model, seed=seed, sets=sets)``.
        sets: number of held-out sets (27 actions each by default), >= 1.
        prefixes: fractions p in (0, 1]; a prefix is the first ``max(1, round(p * T))`` frames.
        knn_k: neighbours of the k-NN classifiers (>= 2).
        train_demos: the training ``DemoSet`` for the raw k-NN's frames (default: the human
            GPLVM's training rows, de-standardised); its frames must match ``model.train_speeds``.

    Returns:
        ``{"prefixes", "actions", "knn_k", "seed", "sets", "rows": [{"prefix", "frames",
        "duration_rule", "raw_knn", "raw_knn_wrist_time", "latent", "latent_with_duration"}],
        "credit": [{"prefix", "baseline", "best_baseline", "latent", "latent_with_duration"}],
        "seconds"}``; each method entry is ``{"accuracy", "correct", "total"}`` (+
        ``"per_frame"`` for the k-NN ones) or None where it does not apply (p < 1).
    """
    prefixes = _check(prefixes, sets, knn_k)
    if model.duration_columns < 1:
        raise InputError("model: the human GPLVM has no duration column (duration_columns 0)")
    started = time.perf_counter()
    gplvm = model.hls_model
    mean, std = np.asarray(gplvm.data_mean), np.asarray(gplvm.data_std)
    speeds = np.asarray(model.train_speeds)
    if train_demos is None:
        train_has = np.asarray(gplvm.data)[:, :11] * std[:11] + mean[:11]
    else:
        train_has = np.asarray(train_demos.has_matrix())
        if train_has.shape[0] != speeds.shape[0]:
            raise InputError(f"train_demos: {train_has.shape[0]} frames, the model was trained "
                             f"on {speeds.shape[0]}")
    held_out = [novel_actions(seed=heldout_set_seed(seed, i)) for i in range(sets)]
    actions = [(entry[s], s) for group in held_out for entry in group
               for s in ("low", "normal", "high")]
    stacked = np.concatenate([a.has for a, _ in actions])
    # Frames are projected and labelled independently (no smoothing), so a prefix's labels are
    # the first ones of the whole action's: one batched call serves every prefix.
    labels = {name: knn_speed_labels((train_has[:, c] - mean[c]) / std[c], speeds,
                                     (stacked[:, c] - mean[c]) / std[c], k=knn_k)
              for name, c in _RAW_COLUMNS.items()}
    starts = np.cumsum([0] + [a.frames for a, _ in actions])
    sectors = model.sector_layout is not None
    labels["latent"] = (_sector_prefix_labels(model, stacked, starts) if sectors else
                        knn_speed_labels(model.hls, speeds,
                                         project_to_latent(_prefix_gplvm(model), stacked), k=knn_k))
    rule_hits = sum(label_speed(a.duration) == s for a, s in actions)
    rows, credit = [], []
    for p in prefixes:
        row: dict[str, Any] = {"prefix": p, "frames": max(1, round(p * actions[0][0].frames)),
                               **dict.fromkeys(_METHODS)}
        for name, frame_labels in labels.items():
            hits = frame_hits = frames = 0
            for index, (action, speed) in enumerate(actions):
                part = frame_labels[starts[index]:starts[index] + max(1, round(p * action.frames))]
                # a sector model labels the prefix as a whole (its last frame's label)
                decided = part[-1] if sectors and name == "latent" else majority(part)
                hits += int(decided == speed)
                frame_hits += int(np.sum(part == speed))
                frames += len(part)
            row[name] = _entry(hits, len(actions), frame_hits, frames)
        if p == 1.0:
            row["duration_rule"] = _entry(rule_hits, len(actions))
            separation = speed_separation(model, seed=seed, sets=sets, knn_k=knn_k,
                                          first_set=held_out[0])
            confusion = separation["confusion"]
            row["latent_with_duration"] = _entry(
                sum(confusion[s][s] for s in confusion), separation["actions"],
                round(separation["per_frame"] * separation["frames"]), separation["frames"])
        baselines = {k: row[k]["accuracy"] for k in ("duration_rule", *_RAW_COLUMNS) if row[k]}
        best = max(baselines, key=baselines.__getitem__)
        credit.append({"prefix": p, "baseline": best, "best_baseline": baselines[best],
                       "latent": row["latent"]["accuracy"] - baselines[best],
                       "latent_with_duration": None if row["latent_with_duration"] is None
                       else row["latent_with_duration"]["accuracy"] - baselines[best]})
        rows.append(row)
    return {"prefixes": list(prefixes), "actions": len(actions), "knn_k": knn_k,
            "seed": int(seed), "sets": sets, "rows": rows, "credit": credit,
            "seconds": time.perf_counter() - started}


def format_speed_recognition(record: dict[str, Any]) -> str:
    """A short text table of :func:`speed_recognition`'s record (per-action accuracy).

    Args:
        record: the dict :func:`speed_recognition` returned.

    Returns:
        One line per prefix (``-`` where a method does not apply), then the credit lines.
    """
    short = {"duration_rule": "duration", "raw_knn": "raw", "raw_knn_wrist_time": "raw wrist+t",
             "latent": "latent", "latent_with_duration": "latent+duration"}
    lines = [f"{'prefix':>6}{'frames':>7}" + "".join(f"{short[n]:>17}" for n in _METHODS)]
    for row in record["rows"]:
        cells = [f"{row[n]['accuracy']:.3f} ({row[n]['correct']:>3})" if row[n] else "-"
                 for n in _METHODS]
        lines.append(f"{row['prefix']:>6.2f}{row['frames']:>7}" + "".join(f"{c:>17}" for c in cells))
    for entry in record["credit"]:
        extra = "" if entry["latent_with_duration"] is None else \
            f", latent+duration {entry['latent_with_duration']:+.3f}"
        lines.append(f"credit at p={entry['prefix']:.2f} (vs {entry['baseline']} "
                     f"{entry['best_baseline']:.3f}): latent {entry['latent']:+.3f}{extra}")
    lines.append(f"per action (correct of {record['actions']} held-out actions), k = "
                 f"{record['knn_k']}, seed {record['seed']}")
    return "\n".join(lines)
