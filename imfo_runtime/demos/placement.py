"""Placing a motion-capture recording in the JACO base frame: the person seated where the generator's is.

A recording (:class:`~imfo_runtime.demos.recording.ArmRecording`) is in the file's own world
frame, where the person may walk and turn. Placement takes that out with a *body frame* per frame
(origin at the pelvis, x along the shoulder line from the left to the right shoulder, projected
horizontally, z up, y = z x x the horizontal facing direction), expresses every joint centre in
it, and then puts the body where the :class:`Calibration` says the person sits relative to the
robot: by default where the generator's demonstrator sits (:func:`~imfo_runtime.robot.human.
anthropometric_arm`): the right shoulder at (-0.15, -0.75, 0.40) m, facing +y (toward the JACO,
which faces -y; the person's right is then +x, as in ``HumanArm.right``).

Only heading (yaw) and position are removed; the trunk's lean and the arm's motion relative to
the pelvis stay, as do the right shoulder's motion relative to the pelvis.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.recording import ARM_ROLES, ArmRecording, check_recording
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import anthropometric_arm

__all__ = ["Calibration", "body_frame", "default_calibration", "place_in_robot_frame"]

_UP = np.array([0.0, 0.0, 1.0])


class Calibration(NamedTuple):
    """Where the person sits relative to the JACO (robot frame = JACO base frame, m).

    Attributes:
        shoulder: (3,) where the right shoulder's mean position lands; default the generator's
            resting shoulder ``anthropometric_arm().shoulder`` (-0.15, -0.75, 0.40).
        forward: (3,) the person's facing direction in the robot frame (made horizontal and
            unit); default +y, the generator's demonstrator facing the JACO.
        height_offset: extra height (m) added to ``shoulder[2]`` (e.g. a taller chair).
    """

    shoulder: Float[np.ndarray, "3"] = anthropometric_arm().shoulder
    forward: Float[np.ndarray, "3"] = anthropometric_arm().forward
    height_offset: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for a set's meta)."""
        return {"shoulder": [float(v) for v in self.shoulder],
                "forward": [float(v) for v in self.forward],
                "height_offset": float(self.height_offset)}


def default_calibration() -> Calibration:
    """The generator's placement: :class:`Calibration` with its defaults."""
    return Calibration()


def _checked(calibration: Calibration) -> tuple[np.ndarray, np.ndarray, float]:
    shoulder = np.asarray(calibration.shoulder, dtype=np.float64)
    if shoulder.shape != (3,) or not np.all(np.isfinite(shoulder)):
        raise InputError(f"calibration: field 'shoulder' value {np.asarray(shoulder).tolist()} is "
                         "not a finite (3,) position (m)")
    forward = np.asarray(calibration.forward, dtype=np.float64)
    if forward.shape != (3,) or not np.all(np.isfinite(forward)) or \
            float(np.hypot(forward[0], forward[1])) < 1e-9:
        raise InputError(f"calibration: field 'forward' value {np.asarray(forward).tolist()} is "
                         "not a finite (3,) direction with a horizontal part")
    height = calibration.height_offset
    if isinstance(height, bool) or not isinstance(height, int | float) or not np.isfinite(height) \
            or abs(height) > 1.0:
        raise InputError(f"calibration: field 'height_offset' value {height!r} is not a finite "
                         "offset within 1 m")
    forward = np.array([forward[0], forward[1], 0.0]) / float(np.hypot(forward[0], forward[1]))
    return shoulder, forward, float(height)


def body_frame(recording: ArmRecording) -> tuple[Float[np.ndarray, "T 3"], Float[np.ndarray, "T 3 3"]]:
    """The person's body frame in every frame of the recording's world frame.

    Args:
        recording: the recording (checked).

    Returns:
        ``(origins, rotations)``: (T, 3) the pelvis, and (T, 3, 3) rotations whose columns are
        the body axes in the world: x from the left to the right shoulder (horizontal), y the
        facing direction (z x x), z up. A world point p is ``R.T @ (p - origin)`` in the body.

    Raises:
        InputError: a frame whose shoulder line is vertical (no horizontal part).
    """
    check_recording(recording)
    line = np.asarray(recording.shoulder, np.float64) - np.asarray(recording.left_shoulder, np.float64)
    line[:, 2] = 0.0
    length = np.linalg.norm(line, axis=1)
    bad = length < 1e-6
    if np.any(bad):
        raise InputError(f"{recording.source}: field 'left_shoulder' frame {int(np.argmax(bad))}: "
                         "the shoulder line has no horizontal part (need the shoulders apart)")
    x_axis = line / length[:, None]
    z_axis = np.broadcast_to(_UP, x_axis.shape)
    y_axis = np.cross(z_axis, x_axis)
    rotations = np.stack([x_axis, y_axis, z_axis], axis=2)
    return np.asarray(recording.pelvis, np.float64).copy(), rotations


def place_in_robot_frame(recording: ArmRecording, *,
                         calibration: Calibration | None = None) -> ArmRecording:
    """The recording with walking and turning removed, placed in the JACO base frame.

    Each frame is expressed in its body frame (:func:`body_frame`), turned so that the body's
    facing (+y) is ``calibration.forward`` and its x the person's right, then shifted once for
    the whole recording so that the right shoulder's mean position lands on
    ``calibration.shoulder`` (+ ``height_offset`` up).

    Args:
        recording: the recording (metres, z up, the file's world frame).
        calibration: where the person sits; None: :class:`Calibration` ().

    Returns:
        An :class:`ArmRecording` in the robot frame; times, source, units, up axis, frame rate
        and joint names carried over.
    """
    shoulder, forward, height = _checked(Calibration() if calibration is None else calibration)
    origins, rotations = body_frame(recording)
    right = np.cross(forward, _UP)
    to_robot = np.stack([right, forward, _UP], axis=1)  # body axes -> robot axes
    local = {role: np.einsum("tji,tj->ti", rotations,
                             np.asarray(getattr(recording, role), np.float64) - origins)
             for role in ARM_ROLES}
    turned = {role: values @ to_robot.T for role, values in local.items()}
    shift = shoulder + np.array([0.0, 0.0, height]) - turned["shoulder"].mean(axis=0)
    placed = {role: values + shift for role, values in turned.items()}
    return recording._replace(times=np.asarray(recording.times, np.float64).copy(), **placed)
