"""Cutting a continuous recording into actions, and naming each action from where it ends.

Segmentation (:func:`segment_actions`) works on the wrist's speed, smoothed by a Gaussian of
``smoothing`` seconds. A movement is a run of frames whose speed is above ``speed_threshold``
times the recording's peak speed (15 % by default); runs separated by less than ``min_gap``
seconds are merged (a dip inside one action), and so are runs whose gap never comes to rest (speed at or
below ``rest_speed``: by default estimated from the recording's quietest frames), runs shorter
than ``min_duration`` are dropped (a twitch), and each kept run is padded outward to the
surrounding speed minima at rest (so the boundaries sit where the movement starts and stops,
not where it crosses the threshold). Every :class:`Segment` carries the threshold used (m/s), so a user
can see it and move it.

Labelling (:func:`label_segment`, in the robot frame after
:func:`~imfo_runtime.demos.placement.place_in_robot_frame`): the grip site at the segment's
end (``hand_to_grip`` of the wrist) is compared with each object's action end points
(:func:`~imfo_runtime.demos.targets.action_endpoints` with the object's grasp id):

- ends near the object's pre-grasp point: a ``reach`` of it;
- ends near its grasp site: a ``grasp`` of it (the short approach from the pre-grasp);
- ends near its tray slot's place point: a ``place`` of it (the object carried is the target,
  as the generator names it).

The nearest of these nine points wins when it is within ``radius`` (5 cm by default, half the
10 cm between an object's pre-grasp and grasp points); otherwise the target is ``"unknown"``
(no grasp: grasp id -1) and the kind is a ``reach``; such a movement is imported as it is (the
user may label it by hand instead).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float
from scipy.ndimage import gaussian_filter1d

from imfo_runtime.demos.recording import ArmRecording, check_recording
from imfo_runtime.demos.schema import KINDS, NO_GRASP, OBJECTS, UNKNOWN_TARGET
from imfo_runtime.demos.targets import GRASP_OF_OBJECT, action_endpoints
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import hand_to_grip

__all__ = [
    "LABEL_RADIUS",
    "MIN_PEAK_SPEED",
    "Segment",
    "SegmentLabel",
    "label_segment",
    "segment_actions",
    "wrist_speed",
]

MIN_PEAK_SPEED = 0.01
"""Wrist peak speed (m/s) below which a recording holds no movement at all."""
LABEL_RADIUS = 0.05
"""Default largest distance (m) from a segment's end grip point to an action end point."""


class Segment(NamedTuple):
    """One movement found in a recording.

    Attributes:
        start, stop: its first and last time (s, the recording's clock).
        start_frame, stop_frame: its first and last frame index (inclusive).
        peak_speed: the smoothed wrist speed's peak inside it (m/s).
        threshold: the speed threshold (m/s) the recording was cut at.
        rest_speed: the speed (m/s) taken as a hand at rest (the padding's end).
    """

    start: float
    stop: float
    start_frame: int
    stop_frame: int
    peak_speed: float
    threshold: float
    rest_speed: float

    @property
    def duration(self) -> float:
        """stop - start (s)."""
        return self.stop - self.start

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for a report or a set's meta)."""
        return {"start": self.start, "stop": self.stop, "start_frame": self.start_frame,
                "stop_frame": self.stop_frame, "peak_speed": self.peak_speed,
                "threshold": self.threshold, "rest_speed": self.rest_speed}


class SegmentLabel(NamedTuple):
    """What a segment does: kind, target (an object or ``"unknown"``), grasp id, and why."""

    kind: str
    target: str
    grasp_id: int
    distance: float
    """Distance (m) from the segment's end grip point to the nearest action end point."""


def _positive(name: str, value: object, *, upper: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or not 0.0 < value < upper:
        bound = "" if upper == math.inf else f" and < {upper:g}"
        raise InputError(f"segment_actions: field '{name}' value {value!r} is not a number > 0"
                         f"{bound}")
    return float(value)


def wrist_speed(recording: ArmRecording, *, smoothing: float = 0.05) -> Float[np.ndarray, " T"]:
    """The wrist's speed (m/s) per frame, positions smoothed by a Gaussian of ``smoothing`` s."""
    check_recording(recording)
    smoothing = _positive("smoothing", smoothing, upper=5.0)
    times = np.asarray(recording.times, np.float64)
    sigma = smoothing / float(np.median(np.diff(times)))
    wrist = gaussian_filter1d(np.asarray(recording.wrist, np.float64), sigma, axis=0, mode="nearest")
    return np.linalg.norm(np.gradient(wrist, times, axis=0), axis=1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def segment_actions(
    recording: ArmRecording,
    *,
    speed_threshold: float = 0.15,
    min_duration: float = 0.3,
    min_gap: float = 0.3,
    smoothing: float = 0.05,
    rest_speed: float | None = None,
) -> tuple[Segment, ...]:
    """Cut a continuous recording into movements at the wrist-speed minima (module docstring).

    Args:
        recording: the recording (any frame; speeds do not depend on it).
        speed_threshold: fraction (0, 1) of the recording's peak wrist speed above which the
            wrist moves.
        min_duration: shortest movement kept (s), measured above the threshold.
        min_gap: runs closer than this (s) are one movement.
        smoothing: Gaussian smoothing of the wrist positions (s, standard deviation).
        rest_speed: speed (m/s) at or below which the hand is at rest: runs whose gap never
            falls to it are one movement, and the padding goes on until the speed is at a
            minimum at or below it. None: estimated as 4 x the recording's 5th percentile
            speed (the noise of a still hand), at most half the threshold.

    Returns:
        The segments in time order (none when the wrist's peak speed is below
        :data:`MIN_PEAK_SPEED`).
    """
    fraction = _positive("speed_threshold", speed_threshold, upper=1.0)
    min_duration = _positive("min_duration", min_duration)
    min_gap = _positive("min_gap", min_gap)
    speed = wrist_speed(recording, smoothing=smoothing)
    times = np.asarray(recording.times, np.float64)
    peak = float(speed.max())
    if peak < MIN_PEAK_SPEED:
        return ()
    threshold = fraction * peak
    if rest_speed is None:
        rest = min(4.0 * float(np.percentile(speed, 5.0)), 0.5 * threshold)
    else:
        rest = _positive("rest_speed", rest_speed, upper=threshold)
    runs: list[list[int]] = []
    for first, last in _runs(speed > threshold):
        if runs and (times[first] - times[runs[-1][1]] < min_gap
                     or speed[runs[-1][1]:first].min() > rest):
            runs[-1][1] = int(last)
        else:
            runs.append([int(first), int(last)])
    runs = [run for run in runs if times[run[1]] - times[run[0]] >= min_duration]
    segments: list[Segment] = []
    for index, (first, last) in enumerate(runs):
        floor = segments[-1].stop_frame if segments else 0
        ceiling = runs[index + 1][0] if index + 1 < len(runs) else len(speed) - 1
        while first > floor and (speed[first - 1] < speed[first] or speed[first] > rest):
            first -= 1
        while last < ceiling and (speed[last + 1] < speed[last] or speed[last] > rest):
            last += 1
        segments.append(Segment(float(times[first]), float(times[last]), int(first), int(last),
                                float(speed[first:last + 1].max()), float(threshold),
                                float(rest)))
    return tuple(segments)


def _end_points() -> list[tuple[str, str, int, np.ndarray]]:

    return [(kind, target, GRASP_OF_OBJECT[target],
             action_endpoints(kind, target, GRASP_OF_OBJECT[target])[1])
            for target in OBJECTS for kind in KINDS]


def label_segment(recording: ArmRecording, segment: Segment, *,
                  radius: float = LABEL_RADIUS) -> SegmentLabel:
    """Kind, target and grasp id of a segment from the scene point nearest its end (module docstring).

    Args:
        recording: the recording in the robot frame (placed).
        segment: one of its segments.
        radius: largest distance (m) from the end grip point to an action end point.

    Returns:
        The :class:`SegmentLabel`; ``target`` ``"unknown"`` (kind "reach", grasp id -1) when no
        end point is within ``radius``.
    """

    radius = _positive("radius", radius)
    if not 0 <= segment.stop_frame < recording.frames:
        raise InputError(f"{recording.source}: field 'stop_frame' value {segment.stop_frame} is "
                         f"not a frame of the recording (0..{recording.frames - 1})")
    grip = hand_to_grip(np.asarray(recording.wrist, np.float64)[segment.stop_frame][None])[0]
    best = min(_end_points(), key=lambda item: float(np.linalg.norm(item[3] - grip)))
    distance = float(np.linalg.norm(best[3] - grip))
    if distance > radius:
        return SegmentLabel("reach", UNKNOWN_TARGET, NO_GRASP, distance)
    return SegmentLabel(best[0], best[1], best[2], distance)
