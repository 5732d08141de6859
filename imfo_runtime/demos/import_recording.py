"""A motion-capture recording to a demonstration set: place, cut, name, retarget, pace, label.

:func:`import_recording` is what the CLI's import command calls after a reader
(:mod:`imfo_runtime.demos.bvh`, :mod:`imfo_runtime.demos.c3d_reader`) gave an
:class:`~imfo_runtime.demos.recording.ArmRecording`:

1. place it in the JACO base frame (:func:`~imfo_runtime.demos.placement.place_in_robot_frame`);
2. cut it into movements (:func:`~imfo_runtime.demos.segment.segment_actions`), or take the
   whole recording as one action;
3. name each (:func:`~imfo_runtime.demos.segment.label_segment`), unless overridden;
4. smooth the joint centres lightly (Gaussian, ``smoothing`` s) and resample each movement to
   ``frames`` evenly spaced frames: the HAS rows (grasp column: the label's grasp id);
5. make the RAS rows (:func:`~imfo_runtime.demos.human_retarget.retarget_human_action`);
6. slow the whole set by one common factor so that every action is inside the JACO's speed and
   acceleration limits (:func:`~imfo_runtime.demos.human_retarget.common_time_scale`);
7. label speeds relative to the set (tertiles of its durations, or given thresholds);
8. validate every action and build the :class:`~imfo_runtime.demos.schema.DemoSet`.

A movement that ends near no object is imported with target ``unknown`` and no grasp (grasp id
-1; the user may label it by hand). A movement the JACO cannot follow is skipped and listed in
the report with the reason, never silently.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
from scipy.ndimage import gaussian_filter1d

from imfo_runtime.demos.human_retarget import (
    common_time_scale,
    relative_speed_labels,
    retarget_human_action,
)
from imfo_runtime.demos.labels import SpeedThresholds
from imfo_runtime.demos.placement import Calibration, place_in_robot_frame
from imfo_runtime.demos.recording import ArmRecording, check_recording
from imfo_runtime.demos.schema import (
    GRASP_IDS,
    KINDS,
    NO_GRASP,
    SCHEMA_VERSION,
    TARGETS,
    UNKNOWN_TARGET,
    Action,
    DemoSet,
    validate_action,
)
from imfo_runtime.demos.segment import (
    Segment,
    SegmentLabel,
    label_segment,
    segment_actions,
    wrist_speed,
)
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import HAND_TO_GRIP_OFFSET

__all__ = ["ImportResult", "check_label", "import_recording"]

LabelOverride = tuple[str, str, int | None]
"""A hand label ``(kind, target, grasp_id)``; grasp id None (read as -1) only with ``unknown``."""


class ImportResult(NamedTuple):
    """The imported set and what happened to every movement (``report``: JSON-able)."""

    demos: DemoSet
    report: dict[str, Any]


def check_label(where: str, value: object) -> SegmentLabel:
    """A hand label ``(kind, target, grasp_id)`` checked (one-line error naming ``where``).

    An ``unknown`` target takes grasp id -1 (None is read as -1); a known one 0, 1 or 2.
    """
    try:
        # unpacking is the check: anything but a 3-item iterable raises below
        kind, target, grasp_id = cast("tuple[Any, Any, Any]", value)
    except (TypeError, ValueError):
        raise InputError(f"{where} value {value!r} is not (kind, target, grasp_id)") from None
    if target == UNKNOWN_TARGET and grasp_id is None:
        grasp_id = NO_GRASP
    allowed = (NO_GRASP,) if target == UNKNOWN_TARGET else GRASP_IDS
    if kind not in KINDS or target not in TARGETS or isinstance(grasp_id, bool) or \
            grasp_id not in allowed:
        raise InputError(f"{where} value {value!r} is not (kind in {', '.join(KINDS)}; target in "
                         f"{', '.join(TARGETS)}; grasp id 0, 1 or 2, or -1 with target "
                         f"{UNKNOWN_TARGET!r})")
    return SegmentLabel(str(kind), str(target), int(grasp_id), 0.0)


def _override(source: str, index: int, value: object) -> SegmentLabel:
    return check_label(f"{source}: field 'labels' segment {index}", value)


def _overrides(source: str, labels: object, count: int) -> dict[int, SegmentLabel]:
    if labels is None:
        return {}
    items = labels.items() if isinstance(labels, Mapping) else enumerate(labels)  # type: ignore[arg-type]
    chosen: dict[int, SegmentLabel] = {}
    for index, value in items:
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < count:
            raise InputError(f"{source}: field 'labels' index {index!r} is not a segment "
                             f"(0..{count - 1}; {count} found)")
        if value is not None:
            chosen[index] = _override(source, index, value)
    return chosen


def _whole(recording: ArmRecording) -> Segment:
    speed = wrist_speed(recording)
    return Segment(float(recording.times[0]), float(recording.times[-1]), 0,
                   recording.frames - 1, float(speed.max()), 0.0, 0.0)


def _smoothed(recording: ArmRecording, smoothing: float) -> np.ndarray:
    tracks = np.hstack([recording.shoulder, recording.elbow, recording.wrist]).astype(np.float64)
    if smoothing <= 0.0:
        return tracks
    sigma = smoothing / float(np.median(np.diff(recording.times)))
    return gaussian_filter1d(tracks, sigma, axis=0, mode="nearest")


def _has_rows(times: np.ndarray, tracks: np.ndarray, segment: Segment, frames: int,
              grasp_id: int) -> np.ndarray:
    new_times = np.linspace(segment.start, segment.stop, frames)
    columns = [np.interp(new_times, times, tracks[:, c]) for c in range(9)]
    return np.column_stack([*columns, np.full(frames, float(grasp_id)), new_times - segment.start])


def import_recording(
    recording: ArmRecording,
    *,
    calibration: Calibration | None = None,
    segment: bool = True,
    speed_threshold: float | None = None,
    labels: Sequence[LabelOverride | None] | Mapping[int, LabelOverride | None] | None = None,
    thresholds: SpeedThresholds | Mapping[str, float] | None = None,
    first_action_id: int = 0,
    frames: int = 100,
    smoothing: float = 0.05,
    time_scale: float | None = None,
) -> ImportResult:
    """Turn a recording into validated actions (module steps 1-8).

    Args:
        recording: a reader's recording (metres, z up, the file's world frame).
        calibration: where the person sits relative to the JACO; None: the generator's place.
        segment: cut into movements (False: the whole recording is one action).
        time_scale: the slow-down factor to apply (several files imported as one set share the
            largest of their own); None: this recording's own (the smallest that keeps every
            action inside the JACO's speed and acceleration limits). A given factor below that
            is refused.
        speed_threshold: segmentation threshold, fraction of the peak wrist speed; None: 0.15.
        labels: per-segment overrides ``(kind, target, grasp_id)`` (a sequence by segment index,
            ``None`` entries keep the automatic label, or a mapping index -> override).
        thresholds: speed thresholds (s, on the scaled durations); None: the set's tertiles.
        first_action_id: id of the first imported action (the rest follow in order).
        frames: frames per action (>= 2).
        smoothing: Gaussian smoothing (s) of the joint centres before resampling (0: none).

    Returns:
        ``ImportResult(demos, report)``; ``report["segments"]`` has, per movement, its start and
        stop (s), duration before and after scaling, label, max IK error (mm), whether the
        orientation was kept, ``retargeted`` True, its action id, or the reason it was skipped.

    Raises:
        InputError: a bad recording or option, no movement found, or no movement importable.
    """
    check_recording(recording)
    source = recording.source
    for name, value, low in (("first_action_id", first_action_id, 0), ("frames", frames, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise InputError(f"{source}: field '{name}' value {value!r} is not an integer >= {low}")
    if isinstance(smoothing, bool) or not isinstance(smoothing, int | float) or \
            not 0.0 <= smoothing <= 1.0:
        raise InputError(f"{source}: field 'smoothing' value {smoothing!r} is not in [0, 1] s")
    calibration = Calibration() if calibration is None else calibration
    placed = place_in_robot_frame(recording, calibration=calibration)
    fraction = 0.15 if speed_threshold is None else speed_threshold
    segments = segment_actions(placed, speed_threshold=fraction) if segment else (_whole(placed),)
    if not segments:
        raise InputError(f"{source}: field 'wrist' never moves (peak speed "
                         f"{float(wrist_speed(placed).max()):.4f} m/s; no movement found)")
    chosen = _overrides(source, labels, len(segments))
    times = np.asarray(placed.times, np.float64)
    tracks = _smoothed(placed, float(smoothing))

    entries: list[dict[str, Any]] = []
    kept: list[tuple[int, SegmentLabel, np.ndarray, Any]] = []
    for index, seg in enumerate(segments):
        label = chosen.get(index) or label_segment(placed, seg)
        entry: dict[str, Any] = {
            "index": index, **seg.to_dict(), "duration": seg.duration,
            "kind": label.kind, "target": label.target, "grasp_id": label.grasp_id,
            "label_source": "override" if index in chosen else "auto",
            "label_distance": label.distance, "retargeted": True,
        }
        entries.append(entry)
        has = _has_rows(times, tracks, seg, frames, label.grasp_id)
        try:
            result = retarget_human_action(has, kind=label.kind, target=label.target,
                                           grasp_id=label.grasp_id,
                                           label=f"{source} segment {index}")
        except InputError as exc:
            entry.update(status="skipped", reason=str(exc))
            continue
        entry.update(max_ik_error_mm=1e3 * float(result.position_error.max()),
                     orientation_kept=result.orientation_kept, method=result.method,
                     note=result.note)
        kept.append((index, label, has, result))
    if not kept:
        reasons = "; ".join(f"segment {e['index']}: {e['reason']}" for e in entries)
        raise InputError(f"{source}: field 'segments' has no importable movement ({reasons})")

    factor = common_time_scale((has[:, 10], result.joints) for _, _, has, result in kept)
    if time_scale is not None:
        if not isinstance(time_scale, int | float) or not time_scale >= factor:
            raise InputError(f"{source}: field 'time_scale' value {time_scale!r} is below "
                             f"{factor:.4f}, the slow-down this recording needs for the JACO's "
                             "limits")
        factor = float(time_scale)
    durations = [float(has[-1, 10]) * factor for _, _, has, _ in kept]
    speeds = relative_speed_labels(durations, thresholds=thresholds)
    actions: list[Action] = []
    for number, ((index, label, has, result), speed) in enumerate(
            zip(kept, speeds.labels, strict=True)):
        action_id = first_action_id + number
        rows = has.copy()
        rows[:, 10] *= factor
        ras = np.column_stack([result.joints, rows[:, 9], rows[:, 10]])
        actions.append(validate_action(Action(rows, ras, label.kind, label.target, speed,
                                              action_id)))
        entries[index].update(status="imported", action_id=action_id, speed=speed,
                              scaled_duration=float(rows[-1, 10]))
    return _result(recording, calibration, segments, entries, actions, factor, speeds, fraction,
                   segment, frames, smoothing)


def _result(recording: ArmRecording, calibration: Calibration, segments: tuple[Segment, ...],
            entries: list[dict[str, Any]], actions: list[Action], factor: float, speeds: Any,
            fraction: float, segment: bool, frames: int, smoothing: float) -> ImportResult:

    segmentation = {"segmented": bool(segment), "speed_threshold": float(fraction) if segment else None,
                    "threshold_speed": segments[0].threshold, "rest_speed": segments[0].rest_speed}
    ids = [a.action_id for a in actions]
    meta = {
        "schema_version": SCHEMA_VERSION, "source": "import",
        "files": [Path(recording.source).name], "seed": None, "frames": frames,
        "retargeted": ids, "time_scale": float(factor),
        "thresholds": speeds.thresholds.to_dict(), "threshold_method": speeds.method,
        "overrides": {}, "units": recording.units, "up_axis": recording.up_axis,
        "frame_rate": float(recording.frame_rate), "joint_names": dict(recording.joint_names),
        "calibration": calibration.to_dict(), "segmentation": segmentation,
        "smoothing": float(smoothing), "hand_to_grip_offset": HAND_TO_GRIP_OFFSET.tolist(),
        "segments": [{k: v for k, v in e.items() if k != "note"} for e in entries],
    }
    report = {
        "source": recording.source, "time_scale": float(factor),
        "thresholds": speeds.thresholds.to_dict(), "threshold_method": speeds.method,
        "segmentation": segmentation, "imported": len(actions),
        "skipped": sum(e["status"] == "skipped" for e in entries), "segments": entries,
    }
    return ImportResult(DemoSet(tuple(actions), meta), report)
