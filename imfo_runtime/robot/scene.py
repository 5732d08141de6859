"""The tray-filling scene: table, tray, two cups with handles and a bowl, at poses the JACO reaches.

Frame: the world frame is the JACO base frame; the robot stands on the table top, which is the plane
z = 0. The JACO faces -y (Kinova's convention), so the objects lie at y < 0: the cups and the bowl in
a row in front of the robot, the tray to its left (x < 0) with one slot per object.

Objects (body origin = centre of the object's base, resting on z = 0):
- ``cup_1``, ``cup_2``: mugs, a cylinder (radius 4 cm, 10 cm high, 0.25 kg) with a box handle on
  the side facing the robot (+y), so that a hand coming from the robot meets the handle; the
  paper's grasp ids (handle grasped left / centre / right) are approach directions to it
  (``kinematics.GRASP_POSES``).
- ``bowl``: a short wide cylinder (radius 6 cm, 5 cm high, 0.2 kg), approximated as solid.
- ``tray``: a fixed plate (40 x 30 cm) with a low rim; ``TRAY_SLOTS`` are the place positions.
- ``table``: a fixed slab whose top is z = 0.
The cups and the bowl have free joints so the execution code can grasp and move them. Friction 1.0
(sliding) with torsional friction, like a rubber-tipped finger on ceramic.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError

__all__ = [
    "MOVABLE_OBJECTS",
    "SCENE_OBJECTS",
    "TABLE_TOP_Z",
    "TRAY_SLOTS",
    "ObjectPose",
    "SceneObject",
    "add_scene",
    "object_pose",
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
HANDLE_OFFSET = CUP_RADIUS + 0.022
HANDLE_HALF = (0.008, 0.02, 0.03)
BOWL_RADIUS = 0.06
BOWL_HEIGHT = 0.05
TRAY_HALF = (0.20, 0.15, 0.006)

SCENE_OBJECTS: dict[str, SceneObject] = {
    "table": SceneObject("table", np.array([0.0, -0.3, 0.0]), 0.0, False, 0.0, 0.8, 0.04, 0.0),
    "tray": SceneObject("tray", np.array([-0.42, -0.34, 0.0]), 0.0, False, 0.0, 0.2, 0.012, 0.0),
    "cup_1": SceneObject(
        "cup_1", np.array([0.30, -0.42, 0.0]), 0.0, True, 0.25, CUP_RADIUS, CUP_HEIGHT, 0.05
    ),
    "cup_2": SceneObject(
        "cup_2", np.array([0.10, -0.50, 0.0]), 0.0, True, 0.25, CUP_RADIUS, CUP_HEIGHT, 0.05
    ),
    "bowl": SceneObject(
        "bowl", np.array([-0.12, -0.48, 0.0]), 0.0, True, 0.2, BOWL_RADIUS, BOWL_HEIGHT, 0.03
    ),
}
MOVABLE_OBJECTS: tuple[str, ...] = ("cup_1", "cup_2", "bowl")

TRAY_SLOTS: dict[str, Float[np.ndarray, "3"]] = {
    "cup_1": SCENE_OBJECTS["tray"].position + np.array([0.10, 0.07, 2 * TRAY_HALF[2]]),
    "cup_2": SCENE_OBJECTS["tray"].position + np.array([-0.10, 0.07, 2 * TRAY_HALF[2]]),
    "bowl": SCENE_OBJECTS["tray"].position + np.array([0.0, -0.06, 2 * TRAY_HALF[2]]),
}
"""Where each object's base goes on the tray (the place target)."""

_FRICTION = [1.0, 0.01, 0.001]
_CERAMIC = [0.92, 0.9, 0.85, 1.0]


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def _add_box(body: mujoco.MjsBody, name: str, half: tuple[float, ...], pos, rgba, **extra):
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(half),
        pos=list(pos),
        rgba=rgba,
        **extra,
    )


def _add_cup(world: mujoco.MjsBody, item: SceneObject, rgba: list[float]) -> None:
    body = world.add_body(name=item.name, pos=item.position.tolist(), quat=_yaw_quat(item.yaw))
    body.add_freejoint(name=f"{item.name}_free")
    # Masses: 4/5 in the cylinder, 1/5 in the handle (density would give a solid, far heavier cup).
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
    _add_box(
        body,
        f"{item.name}_handle",
        HANDLE_HALF,
        [0.0, HANDLE_OFFSET, item.grasp_height],
        rgba,
        mass=0.2 * item.mass,
        friction=_FRICTION,
        condim=4,
    )


def _add_bowl(world: mujoco.MjsBody, item: SceneObject) -> None:
    body = world.add_body(name=item.name, pos=item.position.tolist(), quat=_yaw_quat(item.yaw))
    body.add_freejoint(name=f"{item.name}_free")
    body.add_geom(
        name=f"{item.name}_body",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[item.radius, item.height / 2, 0.0],
        pos=[0.0, 0.0, item.height / 2],
        mass=item.mass,
        rgba=[0.85, 0.55, 0.25, 1.0],
        friction=_FRICTION,
        condim=4,
    )


def add_scene(spec: mujoco.MjSpec) -> None:
    """Add the table, tray, cups and bowl to ``spec`` (in place), as documented in this module."""
    world = spec.worldbody
    table = SCENE_OBJECTS["table"]
    slab = world.add_body(name="table", pos=[table.position[0], table.position[1], 0.0])
    _add_box(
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
    _add_box(plate, "tray_plate", TRAY_HALF, [0.0, 0.0, TRAY_HALF[2]], grey, friction=_FRICTION)
    rim_h = 0.01
    for i, (half, pos) in enumerate(
        [
            ((TRAY_HALF[0], 0.005, rim_h), (0.0, TRAY_HALF[1], rim_h)),
            ((TRAY_HALF[0], 0.005, rim_h), (0.0, -TRAY_HALF[1], rim_h)),
            ((0.005, TRAY_HALF[1], rim_h), (TRAY_HALF[0], 0.0, rim_h)),
            ((0.005, TRAY_HALF[1], rim_h), (-TRAY_HALF[0], 0.0, rim_h)),
        ]
    ):
        _add_box(plate, f"tray_rim_{i}", half, pos, grey)
    _add_cup(world, SCENE_OBJECTS["cup_1"], _CERAMIC)
    _add_cup(world, SCENE_OBJECTS["cup_2"], [0.55, 0.7, 0.9, 1.0])
    _add_bowl(world, SCENE_OBJECTS["bowl"])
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
