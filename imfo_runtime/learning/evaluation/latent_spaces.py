"""The figures of the paper's Fig. 5 claims, measured on a trained model (issue 30).

Per latent space (HLS, RLS): the silhouette of the training points by speed, by kind and by
object (:func:`~imfo_runtime.learning.gplvm.latent_quality.silhouette`), and by kind and object
among each speed class's own points (do actions stay apart within a speed's sector?), beside the
same silhouettes of the GPLVMs' own standardised training rows (the no-learning baseline: what
the human and robot data themselves separate, before any latent space); the largest
frame-to-frame step over the median step of every training trajectory and of every held-out
action projected by the model's own projection (``IMFOModel.project_human``; its RLS image by
G_T); held-out speed recognition from a prefix beside the raw k-NN baselines
(:func:`~imfo_runtime.learning.evaluation.speed_recognition.speed_recognition`); and the
projection time per 100 frames.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.learning.association import apply_association
from imfo_runtime.learning.evaluation.speed_recognition import speed_recognition
from imfo_runtime.learning.evaluation.table_one import heldout_set_seed, novel_actions
from imfo_runtime.learning.gplvm.latent_quality import silhouette, step_ratios
from imfo_runtime.learning.model import IMFOModel

__all__ = ["JUMP_FACTOR", "latent_space_figures", "format_latent_space_figures"]

JUMP_FACTOR = 20.0
"""A step more than this many median steps counts as a jump (the issue's "torn" curves)."""


def _ratios(ratios: np.ndarray) -> dict[str, float]:
    return {"max": float(np.max(ratios)), "median": float(np.median(ratios)),
            "over_5": int(np.sum(ratios > 5.0)), "over_20": int(np.sum(ratios > JUMP_FACTOR)),
            "count": int(ratios.size)}


def _jumps(latent: np.ndarray, ids: np.ndarray) -> list[int]:
    """Per trajectory, how many steps exceed JUMP_FACTOR times its median step."""
    counts = []
    _, first = np.unique(ids, return_index=True)
    for index in np.sort(first):
        steps = np.linalg.norm(np.diff(latent[ids == ids[index]], axis=0), axis=1)
        counts.append(int(np.sum(steps > JUMP_FACTOR * np.median(steps))))
    return counts


def _within_speed(points: np.ndarray, speeds: np.ndarray, labels: np.ndarray) -> float:
    """Mean over speed classes of the silhouette by ``labels`` among that class's points."""
    values = [silhouette(points[speeds == speed], labels[speeds == speed])
              for speed in np.unique(speeds) if np.unique(labels[speeds == speed]).size > 1]
    return float(np.mean(values)) if values else float("nan")


def latent_space_figures(model: IMFOModel, *, seed: int = 0, sets: int = 4,
                         prefix: float = 0.3, timing_actions: int = 9) -> dict[str, Any]:
    """Measure a trained model's latent spaces as the issue's figures.

    Args:
        model: a trained model that keeps its training set (schema 3), >= 1 duration column.
        seed: seeds the held-out sets (as ``speed_recognition``).
        sets: held-out sets of 27 actions (9 pairs x 3 speeds), >= 1.
        prefix: the fraction of each held-out action speed is recognised from, in (0, 1].
        timing_actions: held-out actions timed for the projection time (after one warm-up).

    Returns:
        ``{"silhouette": {"hls"|"rls": {"speed", "kind", "object", "kind_object"}},
        "silhouette_within_speed": {"hls"|"rls": {"kind_object"}}, "training_steps":
        {"hls"|"rls": {"max", "median", "over_5", "over_20", "count"}}, "silhouette_data":
        {"has"|"ras": {"speed", "kind", "object", "kind_object", "kind_object_in_speed"}} (the
        baseline: the human and robot GPLVMs' standardised training rows), "training_jumps":
        {"min", "max"} (steps over JUMP_FACTOR medians per HLS trajectory), "heldout_steps":
        {...as training_steps}, "recognition": {"prefix", "latent", "raw_knn_wrist_time",
        "raw_knn"}, "project_ms_per_100_frames", "seconds"}``.
    """
    if model.training is None:
        raise InputError("model: keeps no training set (schema 2); train it again")
    if isinstance(timing_actions, bool) or not isinstance(timing_actions, int) or \
            timing_actions < 1:
        raise InputError(f"timing_actions: value {timing_actions!r} is not an integer >= 1")
    started = time.perf_counter()
    actions = list(model.training.demos.actions)
    labels = {"speed": np.asarray(model.train_speeds),
              "kind": np.asarray([a.kind for a in actions for _ in range(a.frames)]),
              "object": np.asarray([a.target for a in actions for _ in range(a.frames)])}
    labels["kind_object"] = np.char.add(np.char.add(labels["kind"], "/"), labels["object"])
    ids = np.asarray(model.train_action_ids)
    spaces = {"hls": model.hls, "rls": model.rls}
    result: dict[str, Any] = {
        "silhouette": {name: {label: silhouette(points, values) for label, values in labels.items()}
                       for name, points in spaces.items()},
        # within each speed class: a layout with speed sectors repeats every action in each
        # sector, so the silhouettes over all points above cannot say whether they stay apart
        "silhouette_within_speed": {
            name: {"kind_object": _within_speed(points, labels["speed"], labels["kind_object"])}
            for name, points in spaces.items()},
        "training_steps": {name: _ratios(step_ratios(points, ids))
                           for name, points in spaces.items()},
    }
    # the data's own separation: a latent space above it has pulled groups apart (a torn one can,
    # by making every action an island), one below it has merged what the data keeps apart
    rows = {"has": np.asarray(model.hls_model.data), "ras": np.asarray(model.rls_model.data)}
    result["silhouette_data"] = {
        name: {**{label: silhouette(data, values) for label, values in labels.items()},
               "kind_object_in_speed": _within_speed(data, labels["speed"],
                                                     labels["kind_object"])}
        for name, data in rows.items()}
    jumps = _jumps(model.hls, ids)
    result["training_jumps"] = {"min": min(jumps), "max": max(jumps)}
    held_out = [entry[s] for i in range(sets)
                for entry in novel_actions(seed=heldout_set_seed(seed, i), teacher=model.teacher)
                for s in ("low", "normal", "high")]
    if not held_out:
        raise InputError(f"sets: value {sets!r} gives no held-out actions")
    timed = held_out[:timing_actions]
    model.project_human(np.asarray(timed[0].has) + 1e-12)  # compile once, outside the timing
    clock = time.perf_counter()
    hls_paths = [model.project_human(a.has) for a in timed]
    elapsed = time.perf_counter() - clock
    frames = sum(a.frames for a in timed)
    hls_paths += [model.project_human(a.has) for a in held_out[len(timed):]]
    rls_paths = [apply_association(model.association, path) for path in hls_paths]
    stacked_ids = np.concatenate([np.full(path.shape[0], i) for i, path in enumerate(hls_paths)])
    result["heldout_steps"] = {
        "hls": _ratios(step_ratios(np.concatenate(hls_paths), stacked_ids)),
        "rls": _ratios(step_ratios(np.concatenate(rls_paths), stacked_ids))}
    result["project_ms_per_100_frames"] = 1e3 * elapsed * 100.0 / frames
    record = speed_recognition(model, seed=seed, sets=sets, prefixes=(prefix,))
    row = record["rows"][0]
    result["recognition"] = {"prefix": prefix, "actions": record["actions"],
                             **{name: row[name]["accuracy"]
                                for name in ("latent", "raw_knn_wrist_time", "raw_knn")}}
    result["seconds"] = time.perf_counter() - started
    return result


def format_latent_space_figures(records: dict[str, dict[str, Any]]) -> str:
    """A short table of several models' :func:`latent_space_figures`, one column per model.

    Args:
        records: model name -> its record.

    Returns:
        The table's lines, joined.
    """
    names = list(records)
    rows: list[tuple[str, Any]] = []
    for space in ("hls", "rls"):
        for label in ("speed", "kind", "object", "kind_object"):
            rows.append((f"silhouette {space} by {label}",
                         lambda r, s=space, lb=label: f"{r['silhouette'][s][lb]:+.3f}"))
    for space in ("hls", "rls"):
        rows.append((f"silhouette {space} kind/obj in speed",
                     lambda r, s=space: "-" if "silhouette_within_speed" not in r else
                     f"{r['silhouette_within_speed'][s]['kind_object']:+.3f}"))
    for space in ("has", "ras"):
        for label, title in (("speed", "by speed"), ("kind_object", "by kind/obj"),
                             ("kind_object_in_speed", "kind/obj in speed")):
            rows.append((f"  {space.upper()} rows {title}",
                         lambda r, s=space, lb=label: "-" if "silhouette_data" not in r else
                         f"{r['silhouette_data'][s][lb]:+.3f}"))
    for key, title in (("training_steps", "train"), ("heldout_steps", "held-out")):
        for space in ("hls", "rls"):
            rows.append((f"max/median step {title} {space}",
                         lambda r, k=key, s=space: f"{r[k][s]['max']:.1f} (>5x: {r[k][s]['over_5']})"))
    rows.append(("jumps >20x per train action", lambda r: "{min}-{max}".format(**r["training_jumps"])))
    rows.append(("speed @prefix latent", lambda r: f"{r['recognition']['latent']:.3f}"))
    rows.append(("speed @prefix raw wrist+t", lambda r: f"{r['recognition']['raw_knn_wrist_time']:.3f}"))
    rows.append(("project ms / 100 frames", lambda r: f"{r['project_ms_per_100_frames']:.1f}"))
    width = max(len(title) for title, _ in rows) + 2
    lines = [" " * width + "".join(f"{name:>18}" for name in names)]
    for title, cell in rows:
        lines.append(f"{title:<{width}}" + "".join(f"{cell(records[n]):>18}" for n in names))
    return "\n".join(lines)
