"""The paper's three grasp poses (Fig. 2) and the grip-site targets that grasp / place an object.

Hand frame. In the grip-site frame, +z is the approach axis (palm -> fingertips), +x points to
finger 1 (the "thumb") and -x to fingers 2 and 3, which sit side by side along y. A handle (a
vertical bar) is grasped with the approach axis tilted ``GRASP_PITCH`` (15 deg) below horizontal
and y as close to vertical as that allows, so the thumb and the two fingers close around the
handle horizontally.

Grasp ids (handle grasped left / centre / right = 0 / 1 / 2): the approach direction to the
handle, turned about the vertical by ``yaw_offset`` = +35 deg, 0, -35 deg relative to straight at
the handle ("left" comes from the robot's left: counter-clockwise seen from above). All three
close the fingers with the servo target ``finger_closure`` (1.35 rad, fully closed); on a handle
the fingers stop at about 1.2-1.3 rad and squeeze with the finger torque limit.

Every handle in the scene faces the robot along the object's local +y, so the straight approach
points along the object's local -y (world -y at the start pose). ``grasp_target`` puts the grip
site ``GRIP_STANDOFF`` (3 cm) short of the handle's centre along the approach axis: with the
standard finger closure this holds and lifts every object of the scene (checked in MuJoCo, see
tests/robot/test_scene.py).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.scene import SCENE_OBJECTS, TRAY_SLOTS, handle_position, object_pose

__all__ = [
    "GRASP_PITCH",
    "GRASP_POSES",
    "GRIP_STANDOFF",
    "GraspPose",
    "GripTarget",
    "approach_yaw_to",
    "grasp_fingers",
    "grasp_orientation",
    "grasp_target",
    "place_target",
]

GRASP_PITCH = float(np.deg2rad(15.0))
"""Default downward tilt of the approach axis in a grasp (rad)."""
GRIP_STANDOFF = 0.03
"""Grip site to the handle's centre along the approach axis (m) when grasped."""


class GraspPose(NamedTuple):
    """One of the paper's three grasp configurations (Fig. 2)."""

    grasp_id: int
    name: str
    yaw_offset: float
    """Turn of the approach direction about the vertical, relative to straight at the handle (rad)."""
    finger_closure: Float[np.ndarray, "3"]
    """Finger servo targets (rad) that close the hand on a handle."""


GRASP_POSES: tuple[GraspPose, ...] = (
    GraspPose(0, "handle grasped left", float(np.deg2rad(35.0)), np.full(3, 1.35)),
    GraspPose(1, "handle grasped centre", 0.0, np.full(3, 1.35)),
    GraspPose(2, "handle grasped right", float(np.deg2rad(-35.0)), np.full(3, 1.35)),
)


class GripTarget(NamedTuple):
    """Where the grip site must be (world frame) and how the fingers close."""

    position: Float[np.ndarray, "3"]
    rotation: Float[np.ndarray, "3 3"]
    fingers: Float[np.ndarray, "3"]


def _grasp(grasp_id: int) -> GraspPose:
    if isinstance(grasp_id, bool) or int(grasp_id) != grasp_id or not 0 <= int(grasp_id) <= 2:
        raise InputError(f"grasp_id: {grasp_id!r} is not one of 0, 1, 2")
    return GRASP_POSES[int(grasp_id)]


def grasp_orientation(
    grasp_id: int, *, approach_yaw: float = -np.pi / 2, pitch: float = GRASP_PITCH
) -> Float[np.ndarray, "3 3"]:
    """World orientation of the grip site for a grasp: approach axis tilted ``pitch`` down.

    Args:
        grasp_id: 0 (left), 1 (centre), 2 (right).
        approach_yaw: direction (rad, about world z) of a straight approach to the handle; the
            default -pi/2 (world -y) is the approach to every handle of the scene at its start
            pose (the robot faces -y, the handles face the robot).
        pitch: downward tilt of the approach axis (rad). The default 15 deg, natural for a mug
            handle, also keeps the JACO's bent wrist away from the poses it cannot reach
            (a horizontal, straight-out hand close to the base).

    Returns:
        (3, 3) rotation whose columns are the site's x, y, z axes in the world frame.
    """
    if not -np.pi / 2 < pitch < np.pi / 2:
        raise InputError(f"pitch: {pitch} is not in (-pi/2, pi/2) rad")
    yaw = float(approach_yaw) + _grasp(grasp_id).yaw_offset
    z_axis = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    up = np.array([0.0, 0.0, 1.0])
    y_axis = up - z_axis * float(up @ z_axis)
    y_axis /= np.linalg.norm(y_axis)
    return np.column_stack([np.cross(y_axis, z_axis), y_axis, z_axis])


def approach_yaw_to(point: Float[np.ndarray, "3"]) -> float:
    """Yaw (rad) of the horizontal direction from the JACO base axis toward ``point``."""
    values = np.asarray(point, dtype=np.float64)
    return float(np.arctan2(values[1], values[0]))


def grasp_fingers(grasp_id: int) -> Float[np.ndarray, "3"]:
    """Finger closure (rad, servo targets) of a grasp id."""
    return _grasp(grasp_id).finger_closure.copy()


def _handle_yaw(rotation: np.ndarray) -> float:
    # Straight approach = the object's local -y, projected on the table plane.
    direction = -rotation[:, 1]
    return float(np.arctan2(direction[1], direction[0]))


def grasp_target(
    name: str,
    grasp_id: int,
    *,
    model: mujoco.MjModel | None = None,
    data: mujoco.MjData | None = None,
    standoff: float = GRIP_STANDOFF,
) -> GripTarget:
    """Grip-site pose that grasps an object's handle with ``grasp_id``.

    Args:
        name: "cup_1", "cup_2" or "bowl".
        grasp_id: 0 / 1 / 2 (left / centre / right).
        model, data: use the object's current pose (default: its start pose).
        standoff: grip site to handle centre along the approach axis (m).

    Returns:
        ``GripTarget(position, rotation, fingers)``; the pre-grasp is ``position - d * rotation[:, 2]``.
    """
    pose = object_pose(name, model=model, data=data)
    handle = handle_position(name, model=model, data=data)
    rotation = grasp_orientation(grasp_id, approach_yaw=_handle_yaw(pose.rotation))
    return GripTarget(handle - standoff * rotation[:, 2], rotation, grasp_fingers(grasp_id))


def place_target(
    name: str,
    grasp_id: int,
    *,
    clearance: float = 0.0,
    standoff: float = GRIP_STANDOFF,
    model: mujoco.MjModel | None = None,
    data: mujoco.MjData | None = None,
) -> GripTarget:
    """Grip-site pose that sets an object, held as by ``grasp_target``, on its tray slot.

    Args:
        name: "cup_1", "cup_2" or "bowl".
        grasp_id: the grasp it is held with.
        clearance: lift of the whole pose (m), for a release from just above the tray.
        standoff: as in ``grasp_target`` (used without ``data``).
        model, data: the live scene with the object in the hand: the object's measured offset
            from the grip site replaces the nominal one, so a grasp that slipped by a few
            millimetres (typical: 5-10 mm) still lands the object on its slot.

    Returns:
        ``GripTarget``; the object keeps its start yaw.
    """
    if name not in TRAY_SLOTS:
        raise InputError(f"object: {name!r} has no tray slot; one of {sorted(TRAY_SLOTS)}")
    if (model is None) != (data is None):
        raise InputError("place_target: give both model and data, or neither")
    start = grasp_target(name, grasp_id, standoff=standoff)
    landing = TRAY_SLOTS[name] + np.array([0.0, 0.0, clearance])
    if data is None:
        offset = SCENE_OBJECTS[name].position - start.position
    else:
        site = data.site("hand/gripsite")
        in_hand = site.xmat.reshape(3, 3).T @ (data.body(name).xpos - site.xpos)
        offset = start.rotation @ in_hand
    return GripTarget(landing - offset, start.rotation, start.fingers)
