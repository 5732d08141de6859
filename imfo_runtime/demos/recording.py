"""A person's right arm through a motion-capture recording: what every importer gives.

The readers (:mod:`imfo_runtime.demos.bvh`, :mod:`imfo_runtime.demos.c3d_reader`) turn a file into
an :class:`ArmRecording`: joint-centre tracks in metres, z up, in the recording's own world frame
(the person may walk and turn in it). Placement (:mod:`imfo_runtime.demos.placement`) moves it
into the JACO base frame; segmentation (:mod:`imfo_runtime.demos.segment`) cuts it into actions;
retargeting (:mod:`imfo_runtime.demos.human_retarget`) makes the robot rows where none were
recorded; :mod:`imfo_runtime.demos.import_recording` runs the whole way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.units import parse_units
from imfo_runtime.errors import InputError

__all__ = ["ARM_ROLES", "ArmRecording", "check_recording"]

ARM_ROLES = ("shoulder", "elbow", "wrist", "pelvis", "left_shoulder")
"""Joint roles a reader maps file joints (or markers) to: the right arm's shoulder, elbow and
wrist centres (HAS), and the pelvis and left shoulder that fix the body frame."""


class ArmRecording(NamedTuple):
    """Right-arm joint centres through a recording (metres, z up, the file's world frame).

    Attributes:
        times: (T,) seconds from 0, strictly increasing.
        shoulder, elbow, wrist: (T, 3) the right arm's joint centres (HAS's nine columns).
        pelvis: (T, 3) the body's root (walking and turning are taken out relative to it).
        left_shoulder: (T, 3) the other shoulder (with ``shoulder`` it gives the trunk's facing).
        source: the file it came from (named in every error).
        units: the file's length unit as read or detected: "m", "cm", "mm", "in", "cmu"
            (CMU's 1/0.45 inch) or metres per file unit as text
            (:func:`~imfo_runtime.demos.units.parse_units`).
        up_axis: the file's vertical axis before conversion: "y" or "z".
        frame_rate: frames per second of the file.
        joint_names: role -> the file's joint (or marker) name used for it.
    """

    times: Float[np.ndarray, " T"]
    shoulder: Float[np.ndarray, "T 3"]
    elbow: Float[np.ndarray, "T 3"]
    wrist: Float[np.ndarray, "T 3"]
    pelvis: Float[np.ndarray, "T 3"]
    left_shoulder: Float[np.ndarray, "T 3"]
    source: str
    units: str
    up_axis: str
    frame_rate: float
    joint_names: dict[str, str]

    @property
    def frames(self) -> int:
        """Number of frames T."""
        return int(len(self.times))


def check_recording(recording: ArmRecording) -> ArmRecording:
    """Validate shapes, finiteness and timing; return the recording unchanged.

    Raises:
        InputError: naming the file, the field and the first bad frame.
    """
    times = np.asarray(recording.times, dtype=np.float64)
    source = recording.source
    if times.ndim != 1 or times.size < 2:
        raise InputError(f"{source}: field 'times' has {times.size} frames (need at least 2)")
    steps = np.diff(times)
    if not np.all(np.isfinite(times)) or np.any(steps <= 0):
        frame = int(np.argmax(~np.isfinite(steps) | (steps <= 0))) + 1
        raise InputError(f"{source}: field 'times' frame {frame} is not after the one before")
    for role in ARM_ROLES:
        track = np.asarray(getattr(recording, role), dtype=np.float64)
        if track.shape != (times.size, 3):
            raise InputError(f"{source}: field '{role}' has shape {track.shape}, "
                             f"expected ({times.size}, 3)")
        bad = ~np.all(np.isfinite(track), axis=1)
        if np.any(bad):
            raise InputError(f"{source}: field '{role}' frame {int(np.argmax(bad))} is not finite "
                             "(a gap in the recording)")
    parse_units(recording.units, source=f"{source}: field 'units'")
    if recording.up_axis not in ("y", "z"):
        raise InputError(f"{source}: field 'up_axis' value {recording.up_axis!r} is not y or z")
    return recording
