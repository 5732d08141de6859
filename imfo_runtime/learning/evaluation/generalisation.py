"""Every method on every held-out case, scored against the JACO's ground truth in physical units.

Per case and method (:func:`score_trajectory`), the method's trajectory is resampled at equal
phase (time over its duration) onto the truth's frames and scored:

- ``end_error_mm``: grip site at the last frame vs the truth's (mm);
- ``path_rms_mm``: RMS over frames of the grip-site distance to the truth's grip path (mm);
- ``joint_rms_pct``: RMS over frames and joints of the joint error in % of each joint's range in
  the training demonstrations (continuous joints compared the short way round);
- ``follow``: 1 - end error / displacement (displaced cases only): 1 follows the moved target,
  0 goes where the object was demonstrated;
- ``duration_error_pct``: |achieved - requested| / requested (%) (0 for every method that
  time-scales its answer exactly; kept so that a method that does not is seen);
- ``peak_speed_ratio``: largest joint speed over the JACO's limit;
- ``refused`` and ``fastest_feasible_s`` (:func:`~.methods.run_method`'s rule, one for all).

A refused request scores no figures (its trajectory breaks the limits); rows (:func:`rows_of`)
average the answered cases of one (method, set, displacement, duration) and give the worst case
as ``*_max`` (``follow_min`` for follow). Latent figures that can fail (:func:`latent_rows`):
the human GPLVM's reconstruction of a held-out action from its projection beside what copying
the nearest training action would give, and the robot GPLVM's decoding of G_T(HLS) against the
truth's grip path.
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from imfo_runtime.demos.io import load_demos
from imfo_runtime.errors import InputError
from imfo_runtime.formulas import wrap_angle
from imfo_runtime.learning.association import apply_association
from imfo_runtime.learning.evaluation.heldout import HeldOutCase
from imfo_runtime.learning.evaluation.method_types import Method, MethodRequest, MethodResult
from imfo_runtime.learning.evaluation.methods import DEFAULT_METHOD, make_method, run_method
from imfo_runtime.learning.evaluation.parallel import map_in_threads
from imfo_runtime.learning.gplvm import decode_latent
from imfo_runtime.learning.reproduction.timing import peak_speed_ratio
from imfo_runtime.learning.training_set import check_training_set
from imfo_runtime.robot.jaco import CONTINUOUS_JOINTS
from imfo_runtime.robot.kinematics import grip_path

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "FIGURES",
    "check_training_demos",
    "evaluate_generalisation",
    "format_cell",
    "format_generalisation",
    "joint_ranges",
    "latent_rows",
    "rows_of",
    "score_trajectory",
    "training_demos",
]

FIGURES = ("end_error_mm", "path_rms_mm", "joint_rms_pct", "follow", "duration_error_pct",
           "peak_speed_ratio")
"""The per-case figures a row averages."""


def joint_ranges(train_demos: DemoSet) -> np.ndarray:
    """(6,) each joint's range (rad) over every frame of the training demonstrations."""
    joints = np.concatenate([a.joints for a in train_demos])
    return np.maximum(joints.max(axis=0) - joints.min(axis=0), 1e-6)


def _at_phase(times: np.ndarray, joints: np.ndarray, frames: int) -> np.ndarray:
    phase = (times - times[0]) / (times[-1] - times[0])
    target = np.linspace(0.0, 1.0, frames)
    return np.stack([np.interp(target, phase, joints[:, j]) for j in range(joints.shape[1])], 1)


def score_trajectory(times: np.ndarray, joints: np.ndarray, *, truth_joints: np.ndarray,
                     requested: float, displacement_m: float,
                     ranges: np.ndarray) -> dict[str, float | None]:
    """The figures of one trajectory against its truth (module docstring).

    Args:
        times: (T,) the method's times (s).
        joints: (T, 6) its joint angles (rad).
        truth_joints: (T', 6) the truth's joints, evenly spaced in time.
        requested: the requested duration (s).
        displacement_m: the target's displacement (m; 0 for none: ``follow`` is None).
        ranges: (6,) joint ranges for ``joint_rms_pct``.

    Returns:
        ``{figure: value}`` for every name in :data:`FIGURES`.
    """

    times = np.asarray(times, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    truth_joints = np.asarray(truth_joints, dtype=np.float64)
    resampled = _at_phase(times, joints, len(truth_joints))
    ours, truth = grip_path(resampled), grip_path(truth_joints)
    distance = np.linalg.norm(ours - truth, axis=1)
    delta = resampled - truth_joints
    continuous = list(CONTINUOUS_JOINTS)
    delta[:, continuous] = wrap_angle(delta[:, continuous])
    end_mm = 1000.0 * float(distance[-1])
    return {
        "end_error_mm": end_mm,
        "path_rms_mm": 1000.0 * float(np.sqrt(np.mean(distance**2))),
        "joint_rms_pct": 100.0 * float(np.sqrt(np.mean((delta / ranges) ** 2))),
        "follow": None if displacement_m <= 0 else 1.0 - end_mm / (1000.0 * displacement_m),
        "duration_error_pct": 100.0 * abs(float(times[-1] - times[0]) - requested) / requested,
        "peak_speed_ratio": peak_speed_ratio(times, joints)[0],
    }


def _request(case: HeldOutCase) -> MethodRequest:
    return MethodRequest(np.asarray(case.human.has), case.kind, case.target, case.grasp_id,
                         case.requested_duration)


def _row_key(case: HeldOutCase) -> tuple[str, float, float | None]:
    return (case.set, round(case.displacement_m, 6), case.duration_s)


def rows_of(method: str, scored: list[tuple[HeldOutCase, MethodResult, dict[str, Any] | None]]
            ) -> list[dict[str, Any]]:
    """Aggregate one method's scored cases into rows, one per (set, displacement, duration)."""
    groups: dict[tuple[Any, ...], list[Any]] = {}
    for item in scored:
        groups.setdefault(_row_key(item[0]), []).append(item)
    rows = []
    for (set_name, displacement, duration), items in groups.items():
        answered = [figures for _, result, figures in items if figures is not None]
        refused = [result for _, result, _ in items if result.refused]
        fastest = [r.fastest_feasible_s for r in refused if r.fastest_feasible_s is not None]
        row: dict[str, Any] = {
            "method": method, "default": method == DEFAULT_METHOD, "set": set_name,
            "displacement_m": displacement, "duration_s": duration, "n": len(items),
            "answered": len(answered), "refused": len(refused) / len(items),
            "refused_n": len(refused),
            "fastest_feasible_s": float(np.mean(fastest)) if fastest else None,
            "truth_over_limit": sum(int(c.truth_peak_speed_ratio > 1.0) for c, _, _ in items),
        }
        for name in FIGURES:
            values = [f[name] for f in answered if f[name] is not None]
            row[name] = float(np.mean(values)) if values else None
            worst = (min if name == "follow" else max)(values) if values else None
            row[f"{name}_{'min' if name == 'follow' else 'max'}"] = worst
        rows.append(row)
    return rows


def latent_rows(model: IMFOModel, cases: list[HeldOutCase],
                train_demos: DemoSet) -> list[dict[str, Any]]:
    """Latent figures of the held-out cases at their own duration, per (set, displacement).

    - ``hls_reconstruction_mm``: RMS wrist distance between the held-out HAS and the human
      GPLVM's decoding of its projection (what the latent trajectory holds of this action);
    - ``nearest_training_mm``: RMS wrist distance (equal phase) between the held-out HAS and the
      nearest training action of the same kind and object (what a copied training trajectory
      reconstructs at best);
    - ``rls_path_mm``: RMS grip-site distance between the robot GPLVM's decoding of G_T(HLS)
      (joints through forward kinematics) and the truth's grip path.
    """

    groups: dict[tuple[Any, ...], list[tuple[float, float, float]]] = {}
    for case in cases:
        if case.duration_s is not None:
            continue
        has = np.asarray(case.human.has)
        hls = model.project_human(has)
        decoded = decode_latent(model.hls_model, hls)[0]
        wrist = has[:, 6:9]
        reconstruction = float(np.sqrt(np.mean(np.sum((decoded[:, 6:9] - wrist) ** 2, 1))))
        # of the same kind and object; of any kind where training has none (imported sets)
        pool = [a for a in train_demos if a.kind == case.kind and a.target == case.target]
        nearest = min(
            float(np.sqrt(np.mean(np.sum((_at_phase(a.times, a.has[:, 6:9], len(wrist))
                                           - wrist) ** 2, 1))))
            for a in (pool or list(train_demos)))
        ras = decode_latent(model.rls_model, apply_association(model.association, hls))[0]
        rls_path = float(np.sqrt(np.mean(np.sum(
            (grip_path(ras[:, :6]) - grip_path(case.truth.joints)) ** 2, 1))))
        groups.setdefault((case.set, round(case.displacement_m, 6)), []).append(
            (reconstruction, nearest, rls_path))
    rows = []
    for (set_name, displacement), values in groups.items():
        array = 1000.0 * np.asarray(values)
        rows.append({"set": set_name, "displacement_m": displacement, "n": len(values),
                     "hls_reconstruction_mm": float(array[:, 0].mean()),
                     "nearest_training_mm": float(array[:, 1].mean()),
                     "rls_path_mm": float(array[:, 2].mean())})
    return rows


def evaluate_generalisation(model: IMFOModel | None, cases: list[HeldOutCase], *,
                            train_demos: DemoSet, methods: tuple[str, ...],
                            method_overrides: dict[str, Method] | None = None,
                            workers: int | None = None) -> dict[str, Any]:
    """Run ``methods`` on ``cases`` and return the rows, the latent rows and the timings.

    Args:
        model: the trained model (None: only baselines can run, no latent rows).
        cases: the held-out cases (:func:`~.heldout.build_heldout_sets`).
        train_demos: the model's training demonstrations (every baseline's data).
        methods: method names (:data:`~.methods.METHOD_NAMES`).
        method_overrides: ``{name: callable}`` replacing a built method (a check's stand-in).
        workers: threads running the cases side by side (None: one per core, at most
            :data:`~.parallel.MAX_WORKERS`; 1: in this thread); the rows do not depend on it
            (``seconds`` is each method's wall time over its cases).

    Returns:
        ``{"rows": [...], "latent": [...], "seconds": {method: s}}``.
    """
    ranges = joint_ranges(train_demos)
    rows: list[dict[str, Any]] = []
    seconds: dict[str, float] = {}
    for name in methods:
        method = (method_overrides or {}).get(name) or make_method(name, model=model,
                                                                   train_demos=train_demos)
        started = time.perf_counter()

        def scored_case(case: HeldOutCase, method: Method = method
                        ) -> tuple[HeldOutCase, MethodResult, dict[str, float | None] | None]:
            result = run_method(method, _request(case))
            figures = None
            if not result.refused and result.trajectory is not None:
                figures = score_trajectory(*result.trajectory, truth_joints=case.truth.joints,
                                           requested=case.requested_duration,
                                           displacement_m=case.displacement_m, ranges=ranges)
            return case, result, figures

        with map_in_threads(workers) as mapper:
            scored = mapper(scored_case, list(cases))
        seconds[name] = time.perf_counter() - started
        rows.extend(rows_of(name, scored))
    latent = latent_rows(model, list(cases), train_demos) if model is not None else []
    return {"rows": rows, "latent": latent, "seconds": seconds}


def check_training_demos(model: IMFOModel, train_demos: DemoSet, *, source: str,
                         field: str = "--train-demos") -> None:
    """Refuse demonstrations that are not the model's training set (the baselines' data must be
    exactly what the model learned from).

    A model that keeps its training set is checked by fingerprint
    (:func:`~imfo_runtime.learning.training_set.check_training_set`); one written before it was
    kept (schema 2) by its robot GPLVM's training rows.

    Args:
        model: the model.
        train_demos: the demonstrations given as its training set.
        source: where they came from (named in the error).
        field: the argument that gave them (named in the error).

    Raises:
        InputError: the fingerprints differ, or (schema 2) the robot rows differ from the robot
            GPLVM's training rows.
    """
    if model.training is not None:
        check_training_set(model.training, train_demos, source=source, field=field)
        return
    rows = np.asarray(model.rls_model.data) * np.asarray(model.rls_model.data_std) + np.asarray(
        model.rls_model.data_mean)
    ras = train_demos.ras_matrix()
    if ras.shape != rows.shape or not np.allclose(ras, rows, atol=1e-6):
        raise InputError(f"{field}: {source} is not the model's training set ({ras.shape[0]} "
                         f"robot rows against the model's {rows.shape[0]}, or different values); "
                         "give the demonstrations the model was trained on")


def training_demos(model: IMFOModel, path: str | os.PathLike[str] | None = None, *,
                   field: str = "--train-demos") -> DemoSet:
    """The model's training demonstrations: the set it keeps, or the file given, checked.

    Args:
        model: the model.
        path: a demonstrations file given as its training set (None: the model's own record).
        field: the argument that gave ``path`` (named in errors).

    Returns:
        The training :class:`~imfo_runtime.demos.schema.DemoSet`: the set the model keeps
        whenever it keeps one (a matching file holds the same values to 1e-9).

    Raises:
        InputError: ``path`` is not the training set (:func:`check_training_demos`), or no path
            was given and the model keeps no training set (a schema-2 file).
    """
    if path is None:
        if model.training is None:
            raise InputError(f"{field}: the model file keeps no training set (written before "
                             "schema 3): give the demonstrations it was trained on with "
                             f"{field} FILE, or retrain it with imfo train")
        return model.training.demos
    demos = load_demos(path)
    check_training_demos(model, demos, source=str(path), field=field)
    # The kept set, not the file: equal to 1e-9, and the figures then do not depend on which
    return demos if model.training is None else model.training.demos


def format_cell(row: dict[str, Any] | None, *, follow: bool = True) -> str:
    """One row's table cell: ``path/end`` mm, then ``f<follow>`` (with ``follow`` and a value),
    ``r<refused>`` when some cases were refused; ``refused k/n`` when all were, ``-`` for none."""
    if row is None:
        return "-"
    if row["path_rms_mm"] is None:
        return f"refused {row['refused_n']}/{row['n']}"
    text = f"{row['path_rms_mm']:.1f}/{row['end_error_mm']:.1f}"
    if follow and row["follow"] is not None:
        text += f" f{row['follow']:.2f}"
    if row["refused_n"]:
        text += f" r{row['refused_n']}"
    return text


def format_generalisation(rows: list[dict[str, Any]]) -> str:
    """The rows as a table: one line per (set, displacement, duration), one column per method;
    each cell "path RMS / end error" (mm), "f" the share of the displacement followed, "r" the
    number of refused requests."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    keys = list(dict.fromkeys((r["set"], r["displacement_m"], r["duration_s"]) for r in rows))
    index = {(r["method"], r["set"], r["displacement_m"], r["duration_s"]): r for r in rows}
    width = 23
    header = f"{'set':<10}{'cm':>5}{'s':>6}{'n':>5}  " + "".join(
        f" {m + (' *' if m == DEFAULT_METHOD else ''):>{width}}" for m in methods)
    lines = ["path RMS / end error (mm) vs the JACO's ground truth; f: share of the displacement "
             "followed; r: refused (* = default method)", header]
    for set_name, displacement, duration in keys:
        first = next(r for r in rows if (r["set"], r["displacement_m"], r["duration_s"])
                     == (set_name, displacement, duration))
        label = f"{set_name:<10}{100 * displacement:>5.0f}" + (
            f"{'own':>6}" if duration is None else f"{duration:>6g}") + f"{first['n']:>5}  "
        lines.append(label + "".join(
            f" {format_cell(index.get((m, set_name, displacement, duration))):>{width}}"
            for m in methods))
    return "\n".join(lines)
