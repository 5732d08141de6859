"""Robot rows for a recorded human action: IK along the retargeted hand path, then a feasible pace.

A motion-capture recording has the person's arm only (HAS); the JACO's joints (RAS) are made
here, the way the generator makes them (:func:`~imfo_runtime.demos.synth.solve_action_joints`):

1. The grip-site path is the wrist path minus the kinesthetic-teaching offset
   (:func:`~imfo_runtime.robot.human.hand_to_grip`).
2. With a known kind and object the hand keeps the grasp id's orientation, each frame
   warm-started from the one before, the first from the object's IK branch
   (``targets.warm_start``): the generator's own solve. When that cannot hold the orientation
   within :data:`~imfo_runtime.demos.synth.IK_TOLERANCE` (1 mm), or the target is unknown, the
   solve falls back to position-only IK (the arm's redundancy keeps it continuous), and the
   result says so (``orientation_kept`` False). Every path is checked: inside the joint limits,
   no jump between frames (no 2 pi flip), every frame within 1 mm.
3. A person moves 2.4-4.7 times faster than the JACO can (real reaches last 0.9-2 s):
   :func:`feasible_time_scale` gives the slow-down that puts joint speeds and accelerations
   inside ``ARM_SPEED_LIMIT`` / ``ARM_ACCEL_LIMIT``. A set gets one common factor
   (:func:`common_time_scale`, :func:`scale_set_durations`), so the person's own relative speeds
   stay: fast stays faster than slow.
4. Speed classes relative to the set (:func:`relative_speed_labels`): the tertiles of its
   durations (the person's own, before any slow-down) with a band around the median that stays
   normal, or given thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.labels import SpeedThresholds, label_speed, make_thresholds
from imfo_runtime.demos.schema import KINDS, OBJECTS
from imfo_runtime.demos.synth import IK_TOLERANCE, check_joint_path, solve_action_joints
from imfo_runtime.demos.targets import warm_start
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.jaco import ARM_ACCEL_LIMIT, ARM_SPEED_LIMIT
from imfo_runtime.robot.kinematics import grip_path, solve_ik, solve_ik_path

__all__ = [
    "NORMAL_BAND",
    "RetargetResult",
    "SpeedLabels",
    "common_time_scale",
    "feasible_time_scale",
    "relative_speed_labels",
    "retarget_human_action",
    "scale_set_durations",
]

_SCALE_MARGIN = 1e-6  # relative: a scaled path sits just inside the limits, not on them


class RetargetResult(NamedTuple):
    """The JACO's joints along a human action's retargeted hand path.

    Attributes:
        joints: (T, 6) joint angles (rad), inside the limits, without jumps.
        position_error: (T,) grip-site distance (m) from the retargeted hand path.
        orientation_kept: the grasp id's hand orientation was held (False: position-only IK).
        retargeted: always True (the rows were made, not recorded).
        method: "action IK" (the generator's solve) or "position-only IK".
        note: why the fallback was taken ("" when it was not).
    """

    joints: Float[np.ndarray, "T 6"]
    position_error: Float[np.ndarray, " T"]
    orientation_kept: bool
    retargeted: bool = True
    method: str = "action IK"
    note: str = ""


class SpeedLabels(NamedTuple):
    """Speed labels of a set's durations and the thresholds (s) that gave them."""

    labels: tuple[str, ...]
    thresholds: SpeedThresholds
    method: str
    """"tertiles" (of the set's durations) or "given"."""


def _has_rows(has: np.ndarray, label: str) -> tuple[np.ndarray, np.ndarray]:
    rows = np.asarray(has, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 11 or rows.shape[0] < 2 or not np.all(np.isfinite(rows)):
        raise InputError(f"{label}: field 'has' shape {rows.shape} is not finite (T >= 2, 11) "
                         "HAS rows")
    return rows[:, 6:9], rows[:, 10] - rows[0, 10]


def retarget_human_action(
    has: Float[np.ndarray, "T 11"],
    *,
    kind: str,
    target: str,
    grasp_id: int,
    orientation: bool = True,
    label: str = "retarget",
) -> RetargetResult:
    """The JACO's joints for a recorded human action (module steps 1-2).

    Args:
        has: (T, 11) HAS rows in the robot frame (wrist columns 6:9, times column 10).
        kind: "reach", "grasp" or "place".
        target: an object ("cup_1", "cup_2", "bowl"); anything else (e.g. "unknown", "tray")
            has no IK branch or orientation and is solved position-only from the home pose.
        grasp_id: 0 / 1 / 2, the hand orientation held with a known object (-1: no grasp, for
            a target that is not an object).
        orientation: try to hold the grasp's orientation (False: position-only at once).
        label: names the action in errors.

    Returns:
        The :class:`RetargetResult`.

    Raises:
        InputError: the hand path is out of the JACO's reach (IK error above 1 mm even
            position-only), or the joint path breaks a limit or jumps.
    """

    if kind not in KINDS:
        raise InputError(f"{label}: field 'kind' value {kind!r} is not one of {', '.join(KINDS)}")
    if isinstance(grasp_id, bool) or grasp_id not in (-1, 0, 1, 2) or \
            (grasp_id == -1 and target in OBJECTS):
        raise InputError(f"{label}: field 'grasp_id' value {grasp_id!r} is not 0, 1 or 2 "
                         "(-1 only for a target that is not an object)")
    wrist, times = _has_rows(has, label)
    grip = hand_to_grip(wrist)
    known = target in OBJECTS
    note = "" if known else f"target {target!r} has no grasp orientation or IK branch"
    if known and orientation:
        try:
            joints = solve_action_joints(kind=kind, target=target, grasp_id=grasp_id, grip=grip,
                                         times=times, label=label)
            error = np.linalg.norm(grip_path(joints) - grip, axis=1)
            return RetargetResult(joints, error, True)
        except InputError as exc:
            note = f"orientation not kept: {exc}"
    elif known:
        note = "orientation not asked for"
    try:
        start = warm_start(kind, target, grasp_id, grip[0]) if known else None
    except InputError:
        start = None
    if start is None:
        start = solve_ik(grip[0], restarts=8).q
    solved = solve_ik_path(grip, q_init=start)
    worst = int(np.argmax(solved.position_error))
    if solved.position_error[worst] > IK_TOLERANCE:
        raise InputError(f"{label} frame {worst}: grip-site IK error "
                         f"{solved.position_error[worst]:.4f} m is above {IK_TOLERANCE} m even "
                         "position-only (hand path out of the JACO's reach)")
    check_joint_path(solved.q, times, label=label, limit_speed=False)
    return RetargetResult(solved.q, np.asarray(solved.position_error), False,
                          method="position-only IK", note=note)


def feasible_time_scale(
    times: Float[np.ndarray, " T"],
    joints: Float[np.ndarray, "T 6"],
) -> float:
    """The slow-down factor (>= 1) that puts a joint path inside the JACO's speed and
    acceleration limits.

    Speeds scale with 1 / factor and accelerations with 1 / factor^2 (finite differences on
    the scaled times, as ``check_joint_path`` takes them).

    Args:
        times: (T,) seconds, strictly increasing.
        joints: (T, 6) joint angles (rad).

    Returns:
        ``max(1, peak speed / ARM_SPEED_LIMIT, sqrt(peak acceleration / ARM_ACCEL_LIMIT))``
        over the joints, with a 1e-6 relative margin when above 1.
    """

    times = np.asarray(times, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    if times.ndim != 1 or times.size < 3 or np.any(np.diff(times) <= 0) or \
            joints.shape != (times.size, 6) or not np.all(np.isfinite(joints)):
        raise InputError(f"feasible_time_scale: field 'joints' shape {joints.shape} is not "
                         f"({times.size}, 6) finite angles over >= 3 increasing times")
    velocity = np.gradient(joints, times, axis=0)
    acceleration = np.gradient(velocity, times, axis=0)
    speed_ratio = float(np.max(np.abs(velocity).max(axis=0) / ARM_SPEED_LIMIT))
    accel_ratio = float(np.max(np.abs(acceleration).max(axis=0) / ARM_ACCEL_LIMIT))
    factor = max(speed_ratio, math.sqrt(accel_ratio))
    return 1.0 if factor <= 1.0 else factor * (1.0 + _SCALE_MARGIN)


def common_time_scale(paths: Iterable[tuple[np.ndarray, np.ndarray]]) -> float:
    """One factor for a whole set: the smallest that makes every ``(times, joints)`` feasible."""
    return max((feasible_time_scale(t, q) for t, q in paths), default=1.0)


def scale_set_durations(durations: Sequence[float], *, factor: float) -> tuple[float, ...]:
    """Every duration slowed by the same ``factor`` (>= 1), so relative speeds stay."""
    if isinstance(factor, bool) or not isinstance(factor, int | float) or \
            not math.isfinite(factor) or factor < 1.0:
        raise InputError(f"scale_set_durations: field 'factor' value {factor!r} is not a finite "
                         "number >= 1")
    return tuple(float(d) * float(factor) for d in durations)


NORMAL_BAND = 0.15
"""Durations within this fraction of the set's median are ``normal`` whatever the tertiles say
(three movements of 1.00, 1.01 and 1.02 s are one speed, not one of each)."""


def relative_speed_labels(
    durations: Sequence[float],
    *,
    thresholds: SpeedThresholds | Mapping[str, float] | None = None,
    normal_band: float = NORMAL_BAND,
) -> SpeedLabels:
    """Speed classes relative to the set.

    Args:
        durations: the set's durations (s, > 0): the person's own, for a recording.
        thresholds: None: the tertiles of ``durations``, widened so that every duration within
            ``normal_band`` of the median is normal (high below ``min(tertile 1, median x
            (1 - band))``, low from ``max(tertile 2, median x (1 + band))``); else these
            thresholds (``SpeedThresholds`` or ``{"high_below": ..., "low_from": ...}``).
        normal_band: the fraction (0 <= band < 1) around the median that stays normal.

    Returns:
        The :class:`SpeedLabels` (labels in input order, the thresholds used, the method).
    """
    values = np.asarray(list(durations), dtype=np.float64)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise InputError(f"relative_speed_labels: field 'durations' value {values.tolist()} is not "
                         "one or more finite durations > 0 s")
    if isinstance(normal_band, bool) or not isinstance(normal_band, int | float) or \
            not 0.0 <= normal_band < 1.0:
        raise InputError(f"relative_speed_labels: field 'normal_band' value {normal_band!r} is "
                         "not in [0, 1)")
    if thresholds is None:
        low, high = (float(v) for v in np.percentile(values, [100.0 / 3.0, 200.0 / 3.0]))
        median = float(np.median(values))
        low = min(low, median * (1.0 - normal_band))
        high = max(high, median * (1.0 + normal_band))
        limits = make_thresholds(high_below=low, low_from=max(high, low * (1.0 + 1e-9)))
        method = "tertiles"
    else:
        given = thresholds._asdict() if isinstance(thresholds, SpeedThresholds) else dict(thresholds)
        limits = make_thresholds(high_below=given.get("high_below", 7.0),
                                 low_from=given.get("low_from", 14.0))
        method = "given"
    labels = tuple(label_speed(float(d), high_below=limits.high_below, low_from=limits.low_from)
                   for d in values)
    return SpeedLabels(labels, limits, method)
