"""Held-out sets that differ from training in what a method claims to handle, with ground truth.

Every set is built from the novel actions of :func:`~.table_one.novel_actions` (synthesis seeds
in [2^31, 2^32), never a training seed: :func:`~imfo_runtime.demos.synth.generate_demos` draws
below 2^31 - 1), one per (kind, object):

- ``same``: the novel actions at their own low / normal / high durations, targets where they
  were demonstrated (today's Table I actions; 27 cases);
- ``displaced``: the normal-speed action with its target (the object; for a place, the place
  point) moved ``r`` in each of ``directions`` horizontal directions, for each ``r`` of
  ``displacements``; the human moves there (``synthesize_action(target_offset=...)``);
- ``durations``: the normal-speed action requested at each of ``durations`` (s), inside and
  outside the demonstrated bands (about 5-18.5 s);
- ``combined``: displaced and requested at a new duration (every pair of the two grids).

The ground truth of a case is the generator's JACO execution of the same (kind, object, seed,
placement) at the requested duration: the demonstrations' own IK along the grip path whose shape
the generator gives that duration, departed from by the ``teacher``'s rule (the model's training
teacher, :mod:`imfo_runtime.demos.teachers`; "retarget": plain retargeting). It is used to
score, never given to a method. A truth faster than the JACO's speed limits is kept
(``check_speed=False``) and flagged: a method should refuse it. A placement the JACO cannot reach (IK error above 1 mm) is dropped and reported.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from imfo_runtime.demos.schema import Action
from imfo_runtime.demos.synth import synthesize_action
from imfo_runtime.demos.teachers import check_teacher
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.table_one import novel_actions
from imfo_runtime.robot.jaco import ARM_SPEED_LIMIT

__all__ = [
    "DEFAULT_DIRECTIONS",
    "DEFAULT_DISPLACEMENTS",
    "DEFAULT_DURATIONS",
    "SET_NAMES",
    "HeldOutCase",
    "HeldOutSets",
    "build_heldout_sets",
    "cases_from_demos",
    "horizontal_offsets",
]

SET_NAMES = ("same", "displaced", "durations", "combined")
DEFAULT_DISPLACEMENTS = (0.05, 0.1, 0.2)
"""Target displacements (m) of the ``displaced`` and ``combined`` sets."""
DEFAULT_DURATIONS = (4.0, 6.0, 10.0, 16.0, 20.0, 24.0)
"""Requested durations (s) of the ``durations`` and ``combined`` sets."""
DEFAULT_DIRECTIONS = 8
"""Horizontal directions per displacement (evenly spaced, the first along +x)."""


class HeldOutCase(NamedTuple):
    """One test case: the human action a method is given and the JACO's ground truth.

    Attributes:
        set: one of :data:`SET_NAMES`.
        kind, target, grasp_id: the action's labels (given to the methods).
        seed: the synthesis seed (the action's spatial variation).
        speed: the speed class of the human action ("low", "normal", "high").
        direction: index of the displacement direction (-1 without displacement).
        offset: (3,) the target's displacement (m; never given to a method).
        displacement_m: its length (m).
        duration_s: the requested duration (s); None: the human action's own.
        human: the human action (its HAS is what a method sees).
        truth: the JACO's execution at the requested duration and placement.
        truth_peak_speed_ratio: the truth's largest joint speed over its limit (> 1: the JACO
            cannot do it; a method should refuse).
    """

    set: str
    kind: str
    target: str
    grasp_id: int
    seed: int
    speed: str
    direction: int
    offset: np.ndarray
    displacement_m: float
    duration_s: float | None
    human: Action
    truth: Action
    truth_peak_speed_ratio: float

    @property
    def requested_duration(self) -> float:
        """The duration a method is asked for (s)."""
        return self.human.duration if self.duration_s is None else float(self.duration_s)


class HeldOutSets(NamedTuple):
    """The cases of the requested sets and the placements dropped as out of the JACO's reach."""

    cases: tuple[HeldOutCase, ...]
    dropped: tuple[dict[str, Any], ...]


def horizontal_offsets(radius: float, directions: int) -> np.ndarray:
    """(directions, 3) horizontal displacements of length ``radius`` (m), the first along +x."""
    angles = 2.0 * np.pi * np.arange(directions) / directions
    return np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(directions)], 1)


def _check_grid(name: str, values: tuple[float, ...], low: float, high: float,
                unit: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    for value in values:
        if not np.isfinite(value) or not low <= value <= high:
            raise InputError(f"{name}: value {value:g} is not in [{low:g}, {high:g}] {unit}")
    return values


def _peak_ratio(action: Action) -> float:
    # central differences, as the generator's own speed check (synth.check_joint_path)

    speed = np.abs(np.gradient(action.joints, action.times, axis=0)).max(axis=0)
    return float((speed / ARM_SPEED_LIMIT).max())


def build_heldout_sets(
    *,
    seed: int,
    sets: tuple[str, ...] = SET_NAMES,
    displacements: tuple[float, ...] = DEFAULT_DISPLACEMENTS,
    durations: tuple[float, ...] = DEFAULT_DURATIONS,
    directions: int = DEFAULT_DIRECTIONS,
    pairs: tuple[tuple[str, str], ...] | None = None,
    frames: int = 100,
    teacher: str = "retarget",
) -> HeldOutSets:
    """The held-out cases of ``sets`` (module docstring), seeded by ``seed``.

    Args:
        seed: the evaluation seed (the novel actions' seeds and durations derive from it).
        sets: which of :data:`SET_NAMES` to build.
        displacements: target displacements (m, each in (0, 0.5]).
        durations: requested durations (s, each in [1, 60]).
        directions: horizontal directions per displacement (>= 1).
        pairs: (kind, object) pairs (default all nine).
        frames: frames per action.
        teacher: the correspondence the truths' robot rows follow (``IMFOModel.teacher``:
            the model's training teacher); the human actions do not depend on it.

    Returns:
        :class:`HeldOutSets`, cases in the order set, action, displacement, direction, duration.

    Raises:
        InputError: an unknown set, grid value or teacher.
    """

    check_teacher(teacher)
    for name in sets:
        if name not in SET_NAMES:
            raise InputError(f"sets: value {name!r} is not one of {', '.join(SET_NAMES)}")
    displacements = _check_grid("displacements", displacements, 1e-3, 0.5, "m")
    durations = _check_grid("durations", durations, 1.0, 60.0, "s")
    if isinstance(directions, bool) or not isinstance(directions, int) or directions < 1:
        raise InputError(f"directions: value {directions!r} is not an integer >= 1")
    cases: list[HeldOutCase] = []
    dropped: list[dict[str, Any]] = []

    def make(entry: dict[str, Any], human: Action, *, set_name: str, direction: int, offset: np.ndarray,
             duration: float | None) -> None:
        kind, target = entry["kind"], entry["target"]
        try:
            truth = human if duration is None else synthesize_action(
                kind=kind, target=target, duration=duration, seed=entry["seed"], frames=frames,
                target_offset=offset, check_speed=False, teacher=teacher)
        except InputError as exc:
            dropped.append({"set": set_name, "kind": kind, "target": target,
                            "displacement_m": float(np.linalg.norm(offset)),
                            "direction": direction, "duration_s": duration, "reason": str(exc)})
            return
        cases.append(HeldOutCase(set_name, kind, target, human.grasp, entry["seed"], human.speed,
                                 direction, offset, float(np.linalg.norm(offset)), duration, human,
                                 truth, _peak_ratio(truth)))

    zero = np.zeros(3)
    for entry in novel_actions(seed=seed, pairs=pairs, frames=frames, teacher=teacher):
        if "same" in sets:
            for speed in ("low", "normal", "high"):
                make(entry, entry[speed], set_name="same", direction=-1, offset=zero,
                     duration=None)
        normal = entry["normal"]
        if "durations" in sets:
            for duration in durations:
                make(entry, normal, set_name="durations", direction=-1, offset=zero,
                     duration=duration)
        if not {"displaced", "combined"} & set(sets):
            continue
        for radius in displacements:
            for direction, offset in enumerate(horizontal_offsets(radius, directions)):
                try:
                    human = synthesize_action(kind=entry["kind"], target=entry["target"],
                                              duration=normal.duration, seed=entry["seed"],
                                              frames=frames, target_offset=offset,
                                              speed="normal", teacher=teacher)
                except InputError as exc:
                    lost = [("displaced", None)] * ("displaced" in sets) + [
                        ("combined", d) for d in durations if "combined" in sets]
                    dropped.extend({"set": set_name, "kind": entry["kind"],
                                    "target": entry["target"], "displacement_m": radius,
                                    "direction": direction, "duration_s": duration,
                                    "reason": str(exc)} for set_name, duration in lost)
                    continue
                if "displaced" in sets:
                    make(entry, human, set_name="displaced", direction=direction, offset=offset,
                         duration=None)
                if "combined" in sets:
                    for duration in durations:
                        make(entry, human, set_name="combined", direction=direction,
                             offset=offset, duration=duration)
    order = {name: index for index, name in enumerate(SET_NAMES)}
    cases.sort(key=lambda c: order[c.set])  # stable: within a set, the build order
    return HeldOutSets(tuple(cases), tuple(dropped))


def cases_from_demos(demos: Iterable[Action], *, set_name: str = "demos") -> list[HeldOutCase]:
    """Held-out demonstrations (e.g. imported recordings) as cases at their own duration.

    The truth of each is its own robot rows: recorded ones, or for human-only demonstrations the
    retargeted ones (``demos.meta["retargeted"]`` lists them) — then ``retarget`` matches it by
    construction and the figures say how far each method is from the human's own path.

    Raises:
        InputError: an empty set.
    """
    actions = tuple(demos)
    if not actions:
        raise InputError("demos: the held-out set holds no action")
    zero = np.zeros(3)
    return [HeldOutCase(set_name, a.kind, a.target, a.grasp, int(a.action_id), a.speed, -1, zero,
                        0.0, None, a, a, _peak_ratio(a)) for a in actions]
