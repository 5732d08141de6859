"""K-fold evaluation against the demonstrations themselves: no generator, no re-made truth.

Any demonstrations file (synthetic, imported, a user's own) is split into ``K`` folds of its
paired actions (:func:`split_folds`); for each fold a model is trained on the other folds
(:func:`~imfo_runtime.learning.model.train_imfo`), and every method of
:data:`~.methods.METHOD_NAMES` reproduces each held-out action's human side (its HAS, kind,
object and grasp id) from that model and those training demonstrations only. Two sets of rows:

- ``folds``: the held-out action at its own duration, scored against its own robot rows;
- ``cross_speed``: where the file holds the same spatial action at several speeds
  (``meta["spatial_groups"]``: lists of action ids, one list per spatial action), the held-out
  action reproduced at each twin's duration and scored against the twin's robot rows.

The split (:func:`split_folds`) is seeded and deterministic. Its units are the spatial groups
(an action's twins are held out together, never in its training folds) and, for every action
in no group, the action alone. Units are stratified by speed (a unit's sorted speed classes):
within a stratum they are shuffled, then ordered by their (kind, object) class in a seeded
order, and dealt round robin (one counter across strata), so fold sizes differ by at most one
unit, every fold holds about as many of each speed, and a class's units go to different folds
where there are enough folds. ``2 <= K <= units``.

Truth (:func:`truth_of`): an action's robot rows are ``"retargeted"`` where its id is in
``meta["retargeted"]`` (an imported human-only recording: the importer made them by IK along
the retargeted hand path, :mod:`imfo_runtime.demos.import_recording`), else ``"recorded"``
(taught or logged: synthetic files and robot logs). A file whose every action is retargeted has
no robot rows of its own and is refused (:func:`check_fold_demos`): scoring against them would
only measure how close each method is to plain retargeting. A file mixing both is evaluated,
rows split by truth.

Scoring is :func:`~.generalisation.score_trajectory` (path RMS and end error in mm, joint RMS
in % of each joint's range in the fold's training demonstrations, ...), rows are
:func:`~.generalisation.rows_of`'s, one per (method, set, truth, speed[, twin speed]) and one
over all speeds (``speed`` "all"), with ``set``, ``truth``, ``teacher`` (the file's
``meta["teacher"]``, "retarget" when absent), ``speed``, ``twin_speed`` and ``folds`` added.
A row's ``duration_s`` is None: every request is at its truth's own duration.

Cost: ``K`` trainings, one after another (each fold's model and methods are built, used and
dropped in turn; nothing is shared between folds, so folds could run in separate processes);
the held-out cases of a fold run on :func:`~.parallel.map_in_threads`, as the generalisation
protocol's do. ``fold_seconds`` gives each fold's training and evaluation time.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.generalisation import (
    format_cell,
    joint_ranges,
    rows_of,
    score_trajectory,
)
from imfo_runtime.learning.evaluation.heldout import HeldOutCase, cases_from_demos
from imfo_runtime.learning.evaluation.method_types import Method, MethodRequest, MethodResult
from imfo_runtime.learning.evaluation.methods import (
    DEFAULT_METHOD,
    METHOD_NAMES,
    check_method_names,
    make_method,
    run_method,
)
from imfo_runtime.learning.evaluation.parallel import map_in_threads
from imfo_runtime.learning.model import train_imfo

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import Action, DemoSet

__all__ = [
    "FOLD_SETS",
    "FoldCase",
    "FoldPlan",
    "check_fold_demos",
    "evaluate_folds",
    "format_folds",
    "spatial_units",
    "split_folds",
    "teacher_of",
    "truth_of",
]

FOLD_SETS = ("folds", "cross_speed")
"""The row sets of :func:`evaluate_folds`."""
_SPEED_ORDER = {"high": 0, "normal": 1, "low": 2}


class FoldPlan(NamedTuple):
    """A k-fold split of a demonstrations file.

    Attributes:
        folds: per fold, the held-out action ids (file order).
        units: the split's units: spatial groups and ungrouped single actions (ids).
        grouped: True when the file has ``meta["spatial_groups"]``.
        seed: the split's seed.
    """

    folds: tuple[tuple[int, ...], ...]
    units: tuple[tuple[int, ...], ...]
    grouped: bool
    seed: int


class FoldCase(NamedTuple):
    """One held-out request and its truth.

    Attributes:
        set: "folds" or "cross_speed".
        fold: the fold index.
        human: the held-out action (its HAS, kind, target and grasp id are the request).
        truth: the action whose robot rows score the answer (``human`` itself for "folds",
            a twin for "cross_speed").
        requested_s: the requested duration (s): the truth's own.
        truth_label: "recorded" or "retargeted" (:func:`truth_of` of ``truth``).
    """

    set: str
    fold: int
    human: Action
    truth: Action
    requested_s: float
    truth_label: str


def teacher_of(demos: DemoSet) -> str:
    """The name of the correspondence that made the file's robot rows (``meta["teacher"]``, a
    name or a mapping with a ``name``; "retarget", the generator's only rule, when absent)."""
    teacher = demos.meta.get("teacher", "retarget")
    if isinstance(teacher, Mapping):
        teacher = teacher.get("name", "retarget")
    return str(teacher)


def truth_of(demos: DemoSet) -> dict[int, str]:
    """``{action id: "recorded" | "retargeted"}`` (module docstring; ``meta["retargeted"]``)."""
    retargeted = {int(i) for i in demos.meta.get("retargeted", None) or ()}
    return {a.action_id: "retargeted" if a.action_id in retargeted else "recorded"
            for a in demos}


def check_fold_demos(demos: DemoSet, *, source: str = "demos") -> None:
    """Refuse a file k-fold evaluation cannot score: no action, or no recorded robot rows.

    Raises:
        InputError: an empty file, or one whose every action's robot rows were retargeted.
    """
    if not len(demos):
        raise InputError(f"{source}: the file holds no action (k-fold needs paired actions)")
    truths = truth_of(demos)
    if all(t == "retargeted" for t in truths.values()):
        raise InputError(f"{source}: the file has no robot rows of its own (all {len(truths)} "
                         "actions' robot rows were retargeted from a human-only recording, meta "
                         "'retargeted'); --folds needs paired demonstrations with recorded robot "
                         "rows")


def spatial_units(demos: DemoSet) -> tuple[tuple[tuple[int, ...], ...], bool]:
    """The split's units: ``meta["spatial_groups"]`` (checked) and each ungrouped action alone.

    Returns:
        ``(units, grouped)``: unit id tuples in file order of their first action, and whether
        the file has spatial groups.

    Raises:
        InputError: a group that is not a non-empty list of the file's action ids, or an id in
            two groups.
    """
    groups = demos.meta.get("spatial_groups")
    ids = demos.action_ids
    if groups is None:
        return tuple((i,) for i in ids), False
    if isinstance(groups, str | bytes) or not isinstance(groups, list | tuple):
        raise InputError(f"demos: field 'spatial_groups' value {groups!r} is not a list of lists "
                         "of action ids")
    known = set(ids)
    owner: dict[int, int] = {}
    for index, group in enumerate(groups):
        if isinstance(group, str | bytes) or not isinstance(group, list | tuple) or not group:
            raise InputError(f"demos: field 'spatial_groups' group {index} value {group!r} is not "
                             "a non-empty list of action ids")
        for value in group:
            if isinstance(value, bool) or not isinstance(value, int) or value not in known:
                raise InputError(f"demos: field 'spatial_groups' group {index} value {value!r} is "
                                 "not an action id of this file")
            if value in owner:
                raise InputError(f"demos: field 'spatial_groups' value {value} is in groups "
                                 f"{owner[value]} and {index} (an action is one spatial action)")
            owner[value] = index
    position = {i: n for n, i in enumerate(ids)}
    units = [tuple(sorted(int(v) for v in g)) for g in groups]
    units += [(i,) for i in ids if i not in owner]
    units.sort(key=lambda unit: min(position[i] for i in unit))
    return tuple(units), True


def split_folds(demos: DemoSet, *, folds: int, seed: int) -> FoldPlan:
    """Split the file's actions into ``folds`` folds (module docstring), seeded by ``seed``.

    Args:
        demos: the demonstrations.
        folds: K, in [2, number of units] (units: spatial groups and ungrouped actions).
        seed: the shuffle's seed (same seed, same split).

    Returns:
        The :class:`FoldPlan`.

    Raises:
        InputError: ``folds`` not an integer in range (the message names the unit count).
    """
    units, grouped = spatial_units(demos)
    count = len(units)
    what = "spatial groups and ungrouped actions" if grouped else "paired actions"
    if isinstance(folds, bool) or not isinstance(folds, int | np.integer) or \
            not 2 <= folds <= count:
        raise InputError(f"folds: value {folds!r} is not an integer in [2, {count}] (the file's "
                         f"{count} {what}{'; twins are held out together' if grouped else ''})")
    by_id = {a.action_id: a for a in demos}
    strata: dict[tuple[str, ...], list[tuple[int, ...]]] = {}
    for unit in units:
        key = tuple(sorted((by_id[i].speed for i in unit), key=lambda s: _SPEED_ORDER.get(s, 3)))
        strata.setdefault(key, []).append(unit)
    rng = np.random.default_rng(seed)
    order: list[tuple[int, ...]] = []
    for key in sorted(strata):
        stratum = [strata[key][i] for i in rng.permutation(len(strata[key]))]
        # then the (kind, object) classes in a seeded order, so that a class's units are dealt
        # to different folds (a training fold without the class leaves replay/dmp/promp nothing)
        classes = sorted({(by_id[u[0]].kind, by_id[u[0]].target) for u in stratum})
        rank = dict(zip(classes, rng.permutation(len(classes)), strict=True))
        stratum.sort(key=lambda u: rank[(by_id[u[0]].kind, by_id[u[0]].target)])
        order.extend(stratum)
    members: list[set[int]] = [set() for _ in range(folds)]
    for n, unit in enumerate(order):  # round robin across strata: sizes differ by <= 1 unit
        members[n % folds].update(unit)
    ids = demos.action_ids
    return FoldPlan(tuple(tuple(i for i in ids if i in m) for m in members), units, grouped,
                    int(seed))


def _check_train_config(train: Mapping[str, Any] | None) -> dict[str, Any]:

    config = dict(train or {})
    allowed = set(inspect.signature(train_imfo).parameters) - {"demos", "seed"}
    for key in config:
        if key not in allowed:
            raise InputError(f"train: key {key!r} is not a train_imfo setting (allowed: "
                             f"{', '.join(sorted(allowed))}; the fold's seed is the split's)")
    return config


def _fold_cases(demos: DemoSet, held_out: tuple[int, ...], fold: int,
                twins: Mapping[int, tuple[int, ...]], truths: Mapping[int, str]
                ) -> list[FoldCase]:
    cases: list[FoldCase] = []
    for action_id in held_out:
        action = demos.by_id(action_id)
        cases.append(FoldCase("folds", fold, action, action, action.duration,
                              truths[action_id]))
        for twin_id in twins.get(action_id, ()):
            twin = demos.by_id(twin_id)
            cases.append(FoldCase("cross_speed", fold, action, twin, twin.duration,
                                  truths[twin_id]))
    return cases


def _as_heldout(case: FoldCase) -> HeldOutCase:
    # rows_of reads set, displacement, duration (None: the truth's own) and the truth's peak
    base = cases_from_demos([case.truth], set_name=case.set)[0]
    return base._replace(human=case.human, speed=case.human.speed)


def evaluate_folds(demos: DemoSet, *, folds: int, seed: int = 0,
                   methods: tuple[str, ...] = METHOD_NAMES,
                   train: Mapping[str, Any] | None = None,
                   method_overrides: Mapping[str, Callable[..., Any]] | None = None,
                   fit: Callable[[DemoSet], Any] | None = None,
                   workers: int | None = None, source: str = "demos",
                   progress: Callable[[int, int, dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """K-fold and cross-speed rows of every method on ``demos`` (module docstring).

    Args:
        demos: the paired demonstrations (any source).
        folds: K (:func:`split_folds`).
        seed: the split's seed and every fold's training seed.
        methods: method names (:data:`~.methods.METHOD_NAMES`, or a name of
            ``method_overrides``).
        train: keyword settings for :func:`~imfo_runtime.learning.model.train_imfo` (e.g.
            ``num_steps``, ``num_inducing``, ``inverse_samples``); its defaults when None.
        method_overrides: ``{name: factory(model, train_demos) -> method}`` replacing or adding a
            method (a test's stand-in).
        fit: ``fit(train_demos) -> model`` training a fold's model (default
            ``train_imfo(train_demos, seed=seed, **train)``; a test's stand-in may return None
            when only baselines run).
        workers: threads for a fold's held-out cases (:func:`~.parallel.map_in_threads`; the rows
            do not depend on it).
        source: the file's name in error messages.
        progress: ``progress(fold, folds, seconds)`` after each fold.

    Returns:
        ``{"rows": [...], "plan": {...}, "fold_seconds": [...], "seconds": {method: s},
        "teacher": str, "truth": {"recorded": n, "retargeted": n}}``.

    Raises:
        InputError: a file without recorded robot rows, a bad fold count, method name or
            training setting.
    """

    check_fold_demos(demos, source=source)
    overrides = dict(method_overrides or {})
    methods = tuple(dict.fromkeys(methods))
    if not methods:
        check_method_names(methods)  # its error: no method at all
    if any(m not in overrides for m in methods):
        check_method_names(tuple(m for m in methods if m not in overrides))
    config = _check_train_config(train)
    plan = split_folds(demos, folds=folds, seed=seed)
    truths, teacher = truth_of(demos), teacher_of(demos)
    twins = {i: tuple(j for j in unit if j != i) for unit in plan.units if len(unit) > 1
             for i in unit} if plan.grouped else {}
    scored: dict[str, list[tuple[FoldCase, MethodResult, dict[str, Any] | None]]] = {m: [] for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    fold_seconds: list[dict[str, Any]] = []
    for fold, held_out in enumerate(plan.folds):
        held = set(held_out)
        train_demos = demos.replace_actions(a for a in demos if a.action_id not in held)
        started = time.perf_counter()
        model = (fit(train_demos) if fit is not None
                 else train_imfo(train_demos, seed=seed, **config))
        trained = time.perf_counter()
        ranges = joint_ranges(train_demos)
        cases = _fold_cases(demos, held_out, fold, twins, truths)
        for name in methods:
            factory = overrides.get(name)
            method = (factory(model, train_demos) if factory is not None
                      else make_method(name, model=model, train_demos=train_demos))
            method_started = time.perf_counter()

            def scored_case(case: FoldCase, method: Method = method, ranges: np.ndarray = ranges
                            ) -> tuple[FoldCase, MethodResult, dict[str, Any] | None]:
                request = MethodRequest(np.asarray(case.human.has), case.human.kind,
                                        case.human.target, case.human.grasp, case.requested_s)
                result = run_method(method, request)
                figures: dict[str, Any] | None = None
                if not result.refused and result.trajectory is not None:
                    figures = score_trajectory(*result.trajectory,
                                               truth_joints=case.truth.joints,
                                               requested=case.requested_s, displacement_m=0.0,
                                               ranges=ranges)
                return case, result, figures

            with map_in_threads(workers) as mapper:
                scored[name].extend(mapper(scored_case, cases))
            seconds[name] += time.perf_counter() - method_started
        done = time.perf_counter()
        entry = {"fold": fold, "held_out": list(held_out), "train_actions": len(train_demos),
                 "cases": len(cases), "train_s": trained - started, "evaluate_s": done - trained}
        fold_seconds.append(entry)
        if progress is not None:
            progress(fold, len(plan.folds), entry)
        del model
    rows = [row for name in methods for row in _rows(name, scored[name], teacher, folds)]
    counts = {label: sum(t == label for t in truths.values()) for label in ("recorded",
                                                                            "retargeted")}
    return {"rows": rows, "plan": {"folds": [list(f) for f in plan.folds],
                                   "units": len(plan.units), "grouped": plan.grouped,
                                   "seed": plan.seed, "actions": len(demos)},
            "fold_seconds": fold_seconds, "seconds": seconds, "teacher": teacher,
            "truth": counts}


def _rows(method: str, scored: list[tuple[FoldCase, MethodResult, dict[str, Any] | None]],
          teacher: str,
          folds: int) -> list[dict[str, Any]]:
    groups: dict[tuple[str, str, str, str | None], list[Any]] = {}
    for case, result, figures in scored:
        twin_speed = case.truth.speed if case.set == "cross_speed" else None
        item = (_as_heldout(case), result, figures)
        for speed, twin in (("all", "all" if twin_speed else None),
                            (case.human.speed, twin_speed)):
            groups.setdefault((case.set, case.truth_label, speed, twin), []).append(item)
    order = {name: n for n, name in enumerate(FOLD_SETS)}

    def rank(key: tuple[str, str, str, str | None]) -> tuple[int, bool, bool, int, int]:
        set_name, truth, speed, twin = key
        return (order[set_name], truth != "recorded", speed != "all",
                _SPEED_ORDER.get(speed, 3), _SPEED_ORDER.get(twin or "", 3))

    rows = []
    for key in sorted(groups, key=rank):
        set_name, truth, speed, twin = key
        for row in rows_of(method, groups[key]):
            rows.append({**row, "truth": truth, "teacher": teacher, "speed": speed,
                         "twin_speed": twin, "folds": folds})
    return rows




def format_folds(report: Mapping[str, Any]) -> str:
    """:func:`evaluate_folds`'s rows as one table per (set, truth): a line per method, a column
    per speed class (cross_speed: held-out speed > twin speed) and "all"; each cell "path RMS /
    end error" (mm), "r" the number of refused requests; then each fold's time."""
    rows = list(report["rows"])
    plan = report["plan"]
    lines: list[str] = []
    for set_name in FOLD_SETS:
        for truth in ("recorded", "retargeted"):
            chosen = [r for r in rows if r["set"] == set_name and r["truth"] == truth]
            if not chosen:
                continue
            columns = list(dict.fromkeys(
                r["speed"] if r["twin_speed"] is None or r["speed"] == "all"
                else f"{r['speed']}>{r['twin_speed']}" for r in chosen))
            index = {(r["method"], r["speed"] if r["twin_speed"] is None or r["speed"] == "all"
                      else f"{r['speed']}>{r['twin_speed']}"): r for r in chosen}
            counts = {c: next(r["n"] for k, r in index.items() if k[1] == c) for c in columns}
            what = ("its own" if set_name == "folds" else "its twin's (the same spatial action "
                    "at another speed)")
            lines.append(f"{set_name}: {len(plan['folds'])} folds over {plan['actions']} actions "
                         f"(seed {plan['seed']}), teacher {report['teacher']}, truth {truth}: "
                         f"path RMS / end error (mm) vs {what} robot rows; r: refused "
                         f"(* = default)")
            width = 17
            lines.append(f"{'method':<14}" + "".join(
                f" {f'{c} (n={counts[c]})':>{width}}" for c in columns))
            for method in dict.fromkeys(r["method"] for r in chosen):
                label = method + (" *" if method == DEFAULT_METHOD else "")
                lines.append(f"{label:<14}" + "".join(
                    f" {format_cell(index.get((method, c)), follow=False):>{width}}" for c in columns))
            lines.append("")
    if not any(r["set"] == "cross_speed" for r in rows):
        lines.append("cross_speed: none (the file has no spatial groups: meta 'spatial_groups')")
    for entry in report["fold_seconds"]:
        lines.append(f"fold {entry['fold']}: {len(entry['held_out'])} held out, "
                     f"{entry['train_actions']} trained on, train {entry['train_s']:.1f} s, "
                     f"evaluate {entry['evaluate_s']:.1f} s")
    return "\n".join(lines)
