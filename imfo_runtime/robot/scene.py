"""The tray-filling scene: table, tray, two cups and a bowl with handles, at poses the JACO reaches.

Frame: the world frame is the JACO base frame; the robot stands on the table top, which is the plane
z = 0. The JACO faces -y (Kinova's convention), so the objects lie at y < 0: the cups and the bowl in
a row about 0.6 m in front of the robot, the tray to its front left (x < 0), one slot per object.

Objects (body origin = centre of the object's base, resting on z = 0):
- ``cup_1``, ``cup_2``: mugs, a cylinder (radius 4 cm, 10 cm high, 0.25 kg) with a box handle
  (1.6 x 4 x 6 cm) on the side facing the robot (local +y), its centre 6 cm up and
  ``HANDLE_OFFSET`` (6.2 cm) from the axis; the paper's grasp ids (handle grasped left / centre /
  right) are approach directions to it (``grasps.py``).
- ``bowl``: a deep bowl (radius 6 cm, 9 cm high, 0.2 kg) with the same handle, 2.2 cm off its wall.
  The vessels are solid cylinders (contact geometry only; nothing is poured).
- ``tray``: a fixed plate (36 x 26 cm) with a low rim; ``TRAY_SLOTS`` are the place positions.
- ``table``: a fixed slab whose top is z = 0.
The cups and the bowl have free joints so the execution code can grasp and move them. Friction 1.0
(sliding), torsional friction 0.01 (0.05 on the handles, see ``_HANDLE_FRICTION``). Distances were
chosen from the JACO's reach: hand poses with a horizontal approach closer than ~0.5 m to the
base axis are out of reach, so the handles sit 0.5-0.6 m out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError

__all__ = [
    "MOVABLE_OBJECTS",
    "SCENE_OBJECTS",
    "HANDLE_GAP",
    "HANDLE_HALF",
    "HANDLE_OFFSET",
    "TABLE_TOP_Z",
    "TRAY_SLOTS",
    "yaw_quat",
    "ObjectPose",
    "SceneObject",
    "add_box",
    "add_handled_vessel",
    "add_scene",
    "handle_position",
    "object_pose",
    "yaw_quat",
]

TABLE_TOP_Z = 0.0


class SceneObject(NamedTuple):
    """One object of the scene: where it starts and the dimensions a grasp needs (m, kg)."""

    name: str
    position: Float[np.ndarray, "3"]
    """Start position of the body origin (centre of the object's base)."""
    yaw: float
    """Start rotation about z (rad)."""
    movable: bool
    mass: float
    radius: float
    """Radius of the cup / bowl body (half the width for the tray and table)."""
    height: float
    grasp_height: float
    """Height above the base where the hand grasps (the handle's centre for the cups)."""


class ObjectPose(NamedTuple):
    """Position and orientation of an object's body frame in the world (= JACO base) frame."""

    position: Float[np.ndarray, "3"]
    rotation: Float[np.ndarray, "3 3"]


CUP_RADIUS = 0.04
CUP_HEIGHT = 0.10
BOWL_RADIUS = 0.06
BOWL_HEIGHT = 0.09
HANDLE_HALF = (0.008, 0.02, 0.03)
"""Half sizes of the box handle (m): 1.6 cm thick (tangential), 4 cm deep (radial), 6 cm tall."""
HANDLE_GAP = 0.022
"""Handle centre beyond the object's wall (m): the handle spans the wall to 4.4 cm out."""
HANDLE_OFFSET = CUP_RADIUS + HANDLE_GAP
"""Handle centre from a cup's axis (m), along the object's local +y (toward the robot)."""
TRAY_HALF = (0.18, 0.13, 0.006)

SCENE_OBJECTS: dict[str, SceneObject] = {
    "table": SceneObject("table", np.array([0.0, -0.35, 0.0]), 0.0, False, 0.0, 0.8, 0.04, 0.0),
    "tray": SceneObject("tray", np.array([-0.40, -0.40, 0.0]), 0.0, False, 0.0, 0.18, 0.012, 0.0),
    "cup_1": SceneObject(
        "cup_1", np.array([0.28, -0.58, 0.0]), 0.0, True, 0.25, CUP_RADIUS, CUP_HEIGHT, 0.06
    ),
    "cup_2": SceneObject(
        "cup_2", np.array([0.06, -0.60, 0.0]), 0.0, True, 0.25, CUP_RADIUS, CUP_HEIGHT, 0.06
    ),
    "bowl": SceneObject(
        "bowl", np.array([-0.14, -0.60, 0.0]), 0.0, True, 0.2, BOWL_RADIUS, BOWL_HEIGHT, 0.06
    ),
}
MOVABLE_OBJECTS: tuple[str, ...] = ("cup_1", "cup_2", "bowl")

TRAY_SLOTS: dict[str, Float[np.ndarray, "3"]] = {
    "cup_1": SCENE_OBJECTS["tray"].position + np.array([0.10, -0.06, 2 * TRAY_HALF[2]]),
    "cup_2": SCENE_OBJECTS["tray"].position + np.array([-0.10, -0.06, 2 * TRAY_HALF[2]]),
    "bowl": SCENE_OBJECTS["tray"].position + np.array([0.0, 0.04, 2 * TRAY_HALF[2]]),
}
"""Where each object's base goes on the tray (the place target; objects keep their yaw)."""

_FRICTION = [1.0, 0.01, 0.001]
# The real handle is a loop the fingers pass through; the box handle has none, so a high torsional
# friction (5 cm, i.e. a finger pad gripping over the handle's depth) keeps the held object from
# pivoting about the finger contacts (with 0.01 a carried cup tilts ~10 deg; with 0.05, ~1.6 deg).
_HANDLE_FRICTION = [1.0, 0.05, 0.001]
_CERAMIC = [0.92, 0.9, 0.85, 1.0]


def yaw_quat(yaw: float) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a turn by ``yaw`` (rad) about the vertical."""
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def add_box(body: mujoco.MjsBody, name: str, half: tuple[float, ...], pos: Sequence[float],
            rgba: Sequence[float], **extra: Any) -> mujoco.MjsGeom:
    """Add a box geom to ``body``.

    Args:
        body: the body it belongs to.
        name: the geom's name.
        half: its half sizes (m).
        pos: its centre in ``body``'s frame (m).
        rgba: its colour.
        **extra: further ``MjsGeom`` fields (mass, friction, condim).

    Returns:
        The new geom.
    """
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(half),
        pos=list(pos),
        rgba=rgba,
        **extra,
    )


def add_handled_vessel(world: mujoco.MjsBody, item: SceneObject, rgba: list[float]) -> None:
    """A cylinder vessel with a box handle on its local +y side, on a free joint."""
    body = world.add_body(name=item.name, pos=item.position.tolist(), quat=yaw_quat(item.yaw))
    body.add_freejoint(name=f"{item.name}_free")
    # 4/5 of the mass in the body, 1/5 in the handle (density would make a solid, far heavier cup).
    body.add_geom(
        name=f"{item.name}_body",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[item.radius, item.height / 2, 0.0],
        pos=[0.0, 0.0, item.height / 2],
        mass=0.8 * item.mass,
        rgba=rgba,
        friction=_FRICTION,
        condim=4,
    )
    add_box(
        body,
        f"{item.name}_handle",
        HANDLE_HALF,
        [0.0, item.radius + HANDLE_GAP, item.grasp_height],
        rgba,
        mass=0.2 * item.mass,
        friction=_HANDLE_FRICTION,
        condim=4,
    )


def add_scene(spec: mujoco.MjSpec) -> None:
    """Add the table, tray, cups and bowl to ``spec`` (in place), as documented in this module."""
    world = spec.worldbody
    table = SCENE_OBJECTS["table"]
    slab = world.add_body(name="table", pos=[table.position[0], table.position[1], 0.0])
    add_box(
        slab,
        "table_top",
        (table.radius, 0.55, table.height / 2),
        [0.0, 0.0, -table.height / 2],
        [0.55, 0.4, 0.28, 1.0],
        friction=_FRICTION,
    )
    tray = SCENE_OBJECTS["tray"]
    plate = world.add_body(name="tray", pos=tray.position.tolist())
    grey = [0.3, 0.35, 0.4, 1.0]
    add_box(plate, "tray_plate", TRAY_HALF, [0.0, 0.0, TRAY_HALF[2]], grey, friction=_FRICTION)
    rim_h = 0.01
    for i, (half, pos) in enumerate(
        [
            ((TRAY_HALF[0], 0.005, rim_h), (0.0, TRAY_HALF[1], rim_h)),
            ((TRAY_HALF[0], 0.005, rim_h), (0.0, -TRAY_HALF[1], rim_h)),
            ((0.005, TRAY_HALF[1], rim_h), (TRAY_HALF[0], 0.0, rim_h)),
            ((0.005, TRAY_HALF[1], rim_h), (-TRAY_HALF[0], 0.0, rim_h)),
        ]
    ):
        add_box(plate, f"tray_rim_{i}", half, pos, grey)
    add_handled_vessel(world, SCENE_OBJECTS["cup_1"], _CERAMIC)
    add_handled_vessel(world, SCENE_OBJECTS["cup_2"], [0.55, 0.7, 0.9, 1.0])
    add_handled_vessel(world, SCENE_OBJECTS["bowl"], [0.85, 0.55, 0.25, 1.0])
    spec.worldbody.add_light(name="top_light", pos=[0.0, -0.3, 2.0], dir=[0.0, 0.0, -1.0])


def object_pose(
    name: str,
    *,
    model: mujoco.MjModel | None = None,
    data: mujoco.MjData | None = None,
) -> ObjectPose:
    """Pose of a scene object: its start pose, or its current one when ``model`` and ``data`` given.

    Args:
        name: one of ``SCENE_OBJECTS`` (table, tray, cup_1, cup_2, bowl).
        model, data: a scene model and its state (after ``mj_kinematics`` / ``mj_forward``).

    Returns:
        ``ObjectPose(position (3,), rotation (3, 3))`` of the body frame (centre of its base).
    """
    if name not in SCENE_OBJECTS:
        raise InputError(f"object: {name!r} is not one of {sorted(SCENE_OBJECTS)}")
    if (model is None) != (data is None):
        raise InputError("object_pose: give both model and data, or neither")
    if data is not None:
        body = data.body(name)
        return ObjectPose(body.xpos.copy(), body.xmat.reshape(3, 3).copy())
    item = SCENE_OBJECTS[name]
    c, s = np.cos(item.yaw), np.sin(item.yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return ObjectPose(item.position.copy(), rotation)


def handle_position(
    name: str,
    *,
    model: mujoco.MjModel | None = None,
    data: mujoco.MjData | None = None,
) -> Float[np.ndarray, "3"]:
    """World position of the centre of an object's handle (start pose, or current with data).

    Args:
        name: "cup_1", "cup_2" or "bowl".
        model, data: a scene model and its state, for the current position.
    """
    if name not in MOVABLE_OBJECTS:
        raise InputError(f"object: {name!r} has no handle; one of {list(MOVABLE_OBJECTS)}")
    pose = object_pose(name, model=model, data=data)
    item = SCENE_OBJECTS[name]
    local = np.array([0.0, item.radius + HANDLE_GAP, item.grasp_height])
    return pose.position + pose.rotation @ local

