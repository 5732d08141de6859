"""Pair a human recording with a robot joint log by time: demonstrations with recorded robot rows.

For kinesthetic teaching recorded twice (the person by motion capture, the JACO by its joint log),
:func:`pair_demos` puts each human action's frames on the robot log's clock and takes the robot
rows from the log:

1. **Human clock.** Each action's frames happened at ``start + t / time_scale`` on the recording's
   clock: ``start`` from the set's meta ``segments`` (what ``import_recording`` writes; a CLI import
   of one file keeps it under ``imports[0]``), ``time_scale`` the import's slow-down (1 if none).
2. **Clock offset** (robot clock = human clock + offset): given, or estimated by maximising the
   Pearson correlation of the human wrist speed with the robot's grip-site speed (forward
   kinematics of the log, sampled at the human frames and differentiated like the wrist) over
   every action's frames: a grid over every offset that keeps all
   actions inside the log, refined by a bounded scalar search to 1 us.
3. **Coverage.** Every action's interval must lie inside the log with no gap longer than
   :data:`GAP_PERIODS` median sample periods; else one line naming the action and the uncovered
   interval.
4. **Resampling.** The six joints are interpolated linearly at each frame's robot time (error at
   most ``h^2 / 8 max|q''|`` for sample spacing ``h``: 2.5e-5 rad at 100 Hz and 2 rad/s^2).
5. **Limits.** Every resampled frame inside the JACO's joint limits, else one line.

The paired action keeps the human action's HAS, time column, labels and id; its RAS is the
log's joints + the action's grasp id + the same time column. The meta records the log, the
offset and how it was found, and the paired ids (``paired``); they leave ``retargeted``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float
from scipy.optimize import minimize_scalar

from imfo_runtime.demos.robot_log import RobotLog
from imfo_runtime.demos.schema import HAS_GRASP, Action, DemoSet, validate_action
from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_JOINT_NAMES, ARM_LOWER, ARM_SPEED_LIMIT, ARM_UPPER
from imfo_runtime.robot.kinematics import grip_path

__all__ = [
    "GAP_PERIODS",
    "MIN_CORRELATION",
    "HumanClock",
    "OffsetEstimate",
    "PairResult",
    "estimate_offset",
    "human_clock",
    "offset_correlation",
    "pair_demos",
    "robot_grip_path",
]

GAP_PERIODS = 5.0
"""A log gap longer than this many median sample periods inside an action leaves it uncovered."""
MIN_CORRELATION = 0.5
"""Below this best correlation the estimated offset is refused (the two recordings do not match)."""
_COARSE_CANDIDATES = 4000  # grid size cap: a long log is searched coarse first, then fine


class HumanClock(NamedTuple):
    """When each human action happened on its recording's clock.

    Attributes:
        starts: action id -> the recording time (s) of its first frame.
        time_scale: the import's slow-down (frame time t happened at ``start + t / time_scale``).
        source: which meta gave the starts ("segments" or "imports").
    """

    starts: Mapping[int, float]
    time_scale: float
    source: str

    def frame_times(self, action: Action) -> Float[np.ndarray, " T"]:
        """The recording times (s) of an action's frames."""
        return self.starts[action.action_id] + action.times / self.time_scale


class OffsetEstimate(NamedTuple):
    """The clock offset (s; robot clock = human clock + offset) and its correlation."""

    offset: float
    correlation: float
    window: tuple[float, float]


class PairResult(NamedTuple):
    """The paired set and what was done (``report``: JSON-able)."""

    demos: DemoSet
    offset: float
    correlation: float | None
    report: dict[str, Any]


def human_clock(demos: DemoSet, *, where: str = "HUMAN") -> HumanClock:
    """Each action's start on the recording clock, from the set's meta.

    Args:
        demos: a set imported from one recording (meta ``segments`` with ``action_id`` and
            ``start``, at top level or in the only entry of ``imports``; ``time_scale`` beside).
        where: the file, for error messages.

    Raises:
        InputError: no recording clock in the meta, actions from several recordings, or an
            action without a start.
    """
    meta: Mapping[str, Any] = demos.meta
    source = "segments"
    imports = meta.get("imports")
    if "segments" not in meta and isinstance(imports, list) and imports:
        owners = [entry for entry in imports if isinstance(entry, Mapping) and any(
            isinstance(s, Mapping) and s.get("action_id") in demos.action_ids
            for s in entry.get("segments", []))]
        if len(owners) > 1:
            files = ", ".join(str(entry.get("files", ["?"])[0]) for entry in owners)
            raise InputError(f"{where}: field 'imports' holds actions of {len(owners)} "
                             f"recordings ({files}); pair takes one recording (import each "
                             "file on its own)")
        meta, source = (owners[0] if owners else {}), "imports"
    segments = meta.get("segments")
    if not isinstance(segments, list):
        raise InputError(f"{where}: field 'segments' is missing from the meta: no recording "
                         "clock (each action's start time); import the recording with "
                         "`imfo demos import`")
    starts: dict[int, float] = {}
    for entry in segments:
        if isinstance(entry, Mapping) and isinstance(entry.get("action_id"), int):
            start = entry.get("start")
            if isinstance(start, bool) or not isinstance(start, int | float) \
                    or not np.isfinite(start):
                raise InputError(f"{where}: field 'segments' start {start!r} of action "
                                 f"{entry['action_id']} is not a number of seconds")
            starts[int(entry["action_id"])] = float(start)
    for action in demos:
        if action.action_id not in starts:
            raise InputError(f"{where}: action {action.action_id} has no start time in field "
                             "'segments' (the recording clock)")
    scale = meta.get("time_scale", 1.0)
    if scale is None:
        scale = 1.0
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        raise InputError(f"{where}: field 'time_scale' value {scale!r} is not a number > 0")
    return HumanClock(starts, float(scale), source)


def robot_grip_path(log: RobotLog) -> Float[np.ndarray, "N 3"]:
    """The grip site's positions (m, JACO base frame) along the log (forward kinematics)."""
    return grip_path(log.joints)


def _speed(path: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Speed along the frame axis (the one before the coordinates), central differences."""
    return np.linalg.norm(np.gradient(path, times, axis=-2), axis=-1)


def _human_signal(demos: DemoSet, clock: HumanClock) -> tuple[list[np.ndarray], np.ndarray]:
    times = [clock.frame_times(action) for action in demos]
    speeds = [_speed(action.hand_path, at) for action, at in zip(demos, times, strict=True)]
    return times, np.concatenate(speeds)


def offset_correlation(
    offsets: Float[np.ndarray, " C"],
    frame_times: Sequence[Float[np.ndarray, " _T"]],  # "_": each action its own frame count
    human_speed: Float[np.ndarray, " P"],
    log_times: Float[np.ndarray, " N"],
    grip: Float[np.ndarray, "N 3"],
) -> Float[np.ndarray, " C"]:
    """Pearson correlation of the human wrist speed with the robot's grip speed, per offset.

    The robot's grip path is sampled at the human frames' times + offset and differentiated on
    those frames exactly as the wrist path is, so at the true offset of a kinesthetic pair (wrist
    = grip + a constant) the two speeds are the same numbers.

    Args:
        offsets: candidate offsets (s; robot clock = human clock + offset).
        frame_times: each action's frame times on the human clock (s).
        human_speed: the wrist speed at those frames, actions concatenated (P frames).
        log_times: the robot log's times (s).
        grip: the robot's grip positions at those times (m).

    Returns:
        One correlation per offset (0 where the robot's speed is constant).
    """
    centred = human_speed - human_speed.mean()
    norm = float(np.linalg.norm(centred))
    out = np.empty(len(offsets))
    chunk = max(1, 1_000_000 // max(len(human_speed), 1))
    for begin in range(0, len(offsets), chunk):
        shift = np.asarray(offsets[begin:begin + chunk], dtype=np.float64)[:, None]
        parts = []
        for at in frame_times:
            sampled = np.stack([np.interp(at[None, :] + shift, log_times, grip[:, c])
                                for c in range(3)], axis=-1)
            parts.append(_speed(sampled, at))
        robot = np.concatenate(parts, axis=1)
        robot -= robot.mean(axis=1, keepdims=True)
        scale = np.linalg.norm(robot, axis=1) * norm
        out[begin:begin + chunk] = np.divide(robot @ centred, scale, out=np.zeros(len(scale)),
                                             where=scale > 0)
    return out


def estimate_offset(demos: DemoSet, clock: HumanClock, log: RobotLog, *,
                    where: str = "robot log") -> OffsetEstimate:
    """The clock offset that best lines the human wrist speed up with the robot's grip speed.

    The search covers every offset that keeps all actions inside the log (a grid, then a
    bounded scalar refinement to 1 us).

    Raises:
        InputError: the log is shorter than the human actions' span, the human wrist never
            moves, or the best correlation is below :data:`MIN_CORRELATION`.
    """
    frame_times, speed = _human_signal(demos, clock)
    times = np.concatenate(frame_times)
    if float(np.ptp(speed)) == 0.0:
        raise InputError(f"{where}: --offset auto: the human wrist speed is constant; give "
                         "--offset S")
    low = float(log.times[0] - times.min())
    high = float(log.times[-1] - times.max())
    if high < low:
        raise InputError(
            f"{where}: --offset auto: the log runs {log.times[-1] - log.times[0]:.3f} s "
            f"({log.times[0]:.3f}..{log.times[-1]:.3f} s) but the human actions span "
            f"{times.max() - times.min():.3f} s ({times.min():.3f}..{times.max():.3f} s): no "
            "offset puts them all inside it")
    grip = robot_grip_path(log)
    period = float(np.median(np.diff(log.times)))

    def score(values: np.ndarray) -> np.ndarray:
        return offset_correlation(values, frame_times, speed, log.times, grip)

    step = max(period, (high - low) / _COARSE_CANDIDATES)
    grid = np.append(np.arange(low, high, step), high)
    best = float(grid[int(np.argmax(score(grid)))])
    if step > period:
        fine = np.arange(max(low, best - 2 * step), min(high, best + 2 * step), period)
        if len(fine):
            best = float(fine[int(np.argmax(score(fine)))])
            step = period
    bounds = (max(low, best - step), min(high, best + step))
    if bounds[1] > bounds[0]:
        found = minimize_scalar(lambda x: -float(score(np.array([x]))[0]), bounds=bounds,
                                method="bounded", options={"xatol": 1e-6})
        if -float(found.fun) >= float(score(np.array([best]))[0]):
            best = float(found.x)
    correlation = float(score(np.array([best]))[0])
    if correlation < MIN_CORRELATION:
        raise InputError(f"{where}: --offset auto: the best clock offset {best:.4f} s matches the "
                         f"human wrist speed with correlation {correlation:.3f} only (below "
                         f"{MIN_CORRELATION}): the recordings do not look alike; check the files "
                         "or give --offset S")
    return OffsetEstimate(best, correlation, (low, high))


def _describe(action: Action) -> str:
    return f"action {action.action_id} ({action.kind} {action.target})"


def _check_coverage(action: Action, at: np.ndarray, log: RobotLog, offset: float, where: str,
                    max_gap: float) -> None:
    first, last = float(at[0]), float(at[-1])
    log_first, log_last = float(log.times[0]), float(log.times[-1])
    context = (f"robot clock = human clock + offset {offset:.4f} s; the log runs "
               f"{log_first:.3f}..{log_last:.3f} s")
    if first < log_first or last > log_last:
        lo, hi = (first, min(last, log_first)) if first < log_first else (max(first, log_last), last)
        raise InputError(f"{_describe(action)}: {where} does not cover {lo:.3f}..{hi:.3f} s of it "
                         f"({context})")
    inside = np.searchsorted(log.times, [first, last])
    span = log.times[max(inside[0] - 1, 0):min(inside[1] + 1, len(log.times))]
    gaps = np.diff(span)
    if len(gaps) and float(gaps.max()) > max_gap:
        k = int(np.argmax(gaps))
        raise InputError(f"{_describe(action)}: {where} does not cover {span[k]:.3f}..{span[k + 1]:.3f} "
                         f"s of it (no sample for {gaps[k]:.3f} s, more than {GAP_PERIODS:g} "
                         f"sample periods; {context})")


def _check_limits(action: Action, joints: np.ndarray, at: np.ndarray, where: str) -> None:
    bad = (joints < ARM_LOWER) | (joints > ARM_UPPER)
    if np.any(bad):
        frame, j = (int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"{_describe(action)}: {where} {ARM_JOINT_NAMES[j]} value "
                         f"{joints[frame, j]:.6g} rad at {at[frame]:.3f} s (robot clock, frame "
                         f"{frame}) is outside the JACO limits [{ARM_LOWER[j]:.6g}, "
                         f"{ARM_UPPER[j]:.6g}]")


def pair_demos(human: DemoSet, log: RobotLog, *, offset: float | None = None,
               where: str | None = None) -> PairResult:
    """Every action of ``human`` with its robot rows taken from ``log`` (module docstring).

    Args:
        human: actions imported from one recording (see :func:`human_clock`).
        log: the robot's joint log.
        offset: robot clock minus human clock (s); None: estimated (:func:`estimate_offset`).
        where: how the log is named in messages (default ``robot log '<source>'``).

    Returns:
        ``PairResult(demos, offset, correlation, report)``; the correlation is None for a given
        offset.

    Raises:
        InputError: no recording clock, an action the log does not cover, a joint outside the
            limits, or an offset that cannot be estimated (one line each).
    """
    where = where or f"robot log '{log.source}'"
    if len(human) == 0:
        raise InputError("HUMAN: holds no action to pair")
    clock = human_clock(human)
    correlation: float | None = None
    method = "given"
    if offset is None:
        estimate = estimate_offset(human, clock, log, where=where)
        offset, correlation, method = estimate.offset, estimate.correlation, "auto"
    elif not np.isfinite(offset):
        raise InputError(f"--offset: value {offset!r} is not a finite number of seconds")
    else:
        frame_times, speed = _human_signal(human, clock)
        correlation = float(offset_correlation(np.array([offset]), frame_times, speed,
                                               log.times, robot_grip_path(log))[0])
    max_gap = GAP_PERIODS * float(np.median(np.diff(log.times)))
    actions: list[Action] = []
    rows: list[dict[str, Any]] = []
    for action in human:
        at = clock.frame_times(action) + offset
        _check_coverage(action, at, log, offset, where, max_gap)
        joints = np.column_stack([np.interp(at, log.times, log.joints[:, j]) for j in range(6)])
        _check_limits(action, joints, at, where)
        ras = np.column_stack([joints, action.has[:, HAS_GRASP], action.times])
        paired = validate_action(Action(action.has, ras, action.kind, action.target,
                                        action.speed, action.action_id))
        actions.append(paired)
        speed_ratio = np.abs(np.gradient(joints, action.times, axis=0)) / ARM_SPEED_LIMIT
        rows.append({"action_id": action.action_id, "kind": action.kind,
                     "target": action.target, "speed": action.speed,
                     "robot_start_s": float(at[0]), "robot_stop_s": float(at[-1]),
                     "log_samples": int(np.count_nonzero((log.times >= at[0])
                                                         & (log.times <= at[-1]))),
                     "peak_speed_ratio": float(speed_ratio.max())})
    ids = [a.action_id for a in actions]
    retargeted = [int(i) for i in human.meta.get("retargeted", []) if int(i) not in ids]
    record = {"file": log.source, "topic": log.topic or None, "columns": list(log.columns),
              "ignored": list(log.ignored), "samples": len(log.times),
              "offset_s": float(offset), "offset_method": method, "correlation": correlation,
              "clock": clock.source, "time_scale": clock.time_scale,
              "resampling": "linear", "max_gap_s": max_gap}
    demos = human.replace_actions(actions, robot_log=record, paired=ids, retargeted=retargeted)
    report = {**record, "actions": rows}
    return PairResult(demos, float(offset), correlation, report)
