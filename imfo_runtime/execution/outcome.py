"""Success measured from the world's state (issue 25, point 2): where the objects really are.

An action's tracking error says how well the arm followed its command, not whether the cup is on
the tray. The verdicts here read the objects' poses in the simulated world:

- ``grasp_missed``: the fingers did not close on the object (the grasp's own check);
- ``object_dropped``: it was held, then left the hand before it was released;
- ``not_on_tray``: after its place the object's base is more than :data:`SLOT_TOLERANCE` from
  its slot, or not on the tray's surface (more than :data:`HEIGHT_TOLERANCE` above or below:
  a cup set down on top of another is not on the tray), or it is not upright (tilted more than
  :data:`UPRIGHT_TILT` from the vertical);
- ``knocked:<name>``: an object the action was not acting on moved more than
  :data:`KNOCK_DISTANCE` or tipped more than :data:`UPRIGHT_TILT` during it.

A failure string starts with its reason code (``"knocked:cup_1: moved 4.2 cm ..."``);
:func:`reason_of` gives the code back.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

__all__ = [
    "GRASP_MISSED",
    "HEIGHT_TOLERANCE",
    "KNOCK_DISTANCE",
    "NOT_ON_TRAY",
    "OBJECT_DROPPED",
    "REPEATABLE_REASONS",
    "SLOT_TOLERANCE",
    "UPRIGHT_TILT",
    "ObjectOutcome",
    "knocked_objects",
    "object_outcomes",
    "object_poses",
    "reason_of",
    "tilt_of",
]

GRASP_MISSED = "grasp_missed"
OBJECT_DROPPED = "object_dropped"
NOT_ON_TRAY = "not_on_tray"
REPEATABLE_REASONS = (GRASP_MISSED, OBJECT_DROPPED)
"""Failures after which the paper drops the repetition and fills the tray again."""
SLOT_TOLERANCE = 0.03
"""An object is on its slot when its base's centre is within this (m, horizontal) of it."""
HEIGHT_TOLERANCE = 0.015
"""... and standing on the tray's surface: its base within this (m) of the slot's height."""
UPRIGHT_TILT = 0.2
"""... and upright when its axis is within this (rad, ~11 deg) of the vertical."""
KNOCK_DISTANCE = 0.01
"""An object not acted on that moves more than this (m) during an action was knocked."""


def reason_of(failure: str) -> str:
    """The reason code a failure string starts with ("" for no failure)."""
    if not failure:
        return ""
    code = failure.split(" ", 1)[0].rstrip(":")
    return code


def tilt_of(quaternion: Float[np.ndarray, "4"]) -> float:
    """Angle (rad) between a body's z axis and the vertical, from its (w, x, y, z) quaternion."""
    w, x, y, _z = (float(v) for v in quaternion)
    norm = float(np.dot(quaternion, quaternion))
    cos_tilt = 1.0 - 2.0 * (x * x + y * y) / norm
    return float(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))


def object_poses(sim: Any) -> dict[str, Float[np.ndarray, "7"]]:
    """Every movable object's free-joint pose now: name -> [x, y, z, qw, qx, qy, qz] (world)."""
    qpos = sim.data.qpos
    return {name: np.array(qpos[adr:adr + 7], dtype=float)
            for name, adr in sim.indices.object_qpos.items()}


def knocked_objects(before: Mapping[str, np.ndarray], after: Mapping[str, np.ndarray], *,
                    acting_on: str) -> dict[str, tuple[float, float]]:
    """Objects other than ``acting_on`` that moved or tipped between two sets of poses.

    Returns:
        name -> (metres moved, radians tipped), for those over :data:`KNOCK_DISTANCE` or
        :data:`UPRIGHT_TILT` more than they were.
    """
    out = {}
    for name, pose in after.items():
        if name == acting_on or name not in before:
            continue
        moved = float(np.linalg.norm(pose[:3] - before[name][:3]))
        tipped = tilt_of(pose[3:]) - tilt_of(before[name][3:])
        if moved > KNOCK_DISTANCE or tipped > UPRIGHT_TILT:
            out[name] = (moved, tipped)
    return out


class ObjectOutcome(NamedTuple):
    """Where one object ended: its pose, its distance to its tray slot, upright or not."""

    position: Float[np.ndarray, "3"]
    quaternion: Float[np.ndarray, "4"]
    slot_distance: float
    """Horizontal distance (m) of its base's centre from its tray slot."""
    tilt: float
    """Rad from upright."""
    rise: float
    """Height (m) of its base above the slot's (the tray's surface)."""

    @property
    def on_slot(self) -> bool:
        """Within :data:`SLOT_TOLERANCE` of its slot, on the tray's surface (within
        :data:`HEIGHT_TOLERANCE`) and upright (<= :data:`UPRIGHT_TILT`)."""
        return (self.slot_distance <= SLOT_TOLERANCE and abs(self.rise) <= HEIGHT_TOLERANCE
                and self.tilt <= UPRIGHT_TILT)

    def to_dict(self) -> dict[str, Any]:
        """Plain data: pose [x, y, z, qw, qx, qy, qz], slot distance, tilt, rise, on_slot."""
        return {"pose": [float(v) for v in (*self.position, *self.quaternion)],
                "slot_distance": float(self.slot_distance), "tilt": float(self.tilt),
                "rise": float(self.rise), "on_slot": bool(self.on_slot)}


def object_outcomes(poses: Mapping[str, np.ndarray],
                    slots: Mapping[str, np.ndarray]) -> dict[str, ObjectOutcome]:
    """Each object's outcome against its slot (objects without a slot are left out)."""
    out = {}
    for name, pose in poses.items():
        if name not in slots:
            continue
        slot = np.asarray(slots[name], dtype=float)
        out[name] = ObjectOutcome(np.asarray(pose[:3], dtype=float),
                                  np.asarray(pose[3:7], dtype=float),
                                  float(np.linalg.norm(pose[:2] - slot[:2])), tilt_of(pose[3:7]),
                                  float(pose[2] - slot[2]))
    return out
