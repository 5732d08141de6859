"""Fleet-only extra objects: copies of a demonstrated object on tray slots of their own.

``cup_3`` (:data:`EXTRA_OBJECTS`, the 4th object of :func:`tray_objects` ``(4)``) is a copy of
``cup_2`` (same shape, mass and handle) handled as ``cup_2`` (:func:`object_role`: its grasp and
demonstrations). Its slot (:func:`tray_slot`) is 11 cm west of ``cup_2``'s, on a tray made
:data:`TRAY_EXTENSION` longer to the west; the reproduction's warp follows such a displaced
target (issue 13). An object that waits for its station spot (a serving line: ``cup_3`` and
``cup_2`` share one) stands on a serving shelf out of every arm's reach (:func:`shelf_spot`,
:data:`SERVING_SPOT`). A fleet model without extras, and the one-arm scene, are unchanged.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.grasps import GripTarget, grasp_fingers, grasp_orientation, grasp_target
from imfo_runtime.robot.scene import (
    HANDLE_GAP,
    MOVABLE_OBJECTS,
    SCENE_OBJECTS,
    TRAY_HALF,
    TRAY_SLOTS,
    SceneObject,
    add_box,
    add_handled_vessel,
)

__all__ = ["EXTRA_OBJECTS", "SERVING_SPOT", "TRAY_EXTENSION", "ExtraObject", "add_extras",
           "check_extras", "fleet_grasp_target", "object_role", "shelf_spot", "tray_objects",
           "tray_slot"]


class ExtraObject(NamedTuple):
    """A fleet-only object: a copy of a demonstrated one (``role``) on a tray slot of its own."""

    name: str
    role: str
    """The demonstrated object it is a copy of and handled as (shape, grasp, demonstrations)."""
    slot: Float[np.ndarray, "3"]
    """Where its base goes on the tray (world)."""
    rgba: tuple[float, float, float, float]


TRAY_EXTENSION = 0.10
"""How much longer (m) the tray is to the west (-x) in a fleet model with extra objects."""

SERVING_SPOT = (1.0, -0.35, 0.0)
"""World (x, y, yaw) where an extra object waits before it is handed to its robot's station:
a shelf east of the table, 1.0 m or more from every default base (a JACO reaches 0.9 m)."""

_TRAY = SCENE_OBJECTS["tray"].position
EXTRA_OBJECTS: dict[str, ExtraObject] = {
    # 11 cm west of cup_2's slot (3 cm between the cups), 2.5 cm inside the lengthened tray's
    # west rim: r0 sees it 11 cm beyond cup_2's slot (0.76 m out), the sides layout's r1 (r0
    # turned by pi about cup_2's slot) 11 cm short of it (0.60 m out).
    "cup_3": ExtraObject("cup_3", "cup_2", _TRAY + np.array([-0.21, -0.06, 2 * TRAY_HALF[2]]),
                         (0.6, 0.85, 0.55, 1.0)),
}
"""The fleet's extra objects (one: ``cup_3``, a copy of ``cup_2`` handled as ``cup_2``)."""

_TRAY_OBJECTS = {3: ("bowl", "cup_1", "cup_2"), 4: ("bowl", "cup_1", "cup_2", "cup_3")}


def tray_objects(count: int = 3) -> tuple[str, ...]:
    """The objects of a tray of ``count`` (3: the one-arm scene's, in ``TRAY_ORDER``; 4: and
    ``cup_3``, last: it is handed where ``cup_2`` stood)."""
    if isinstance(count, bool) or count not in _TRAY_OBJECTS:
        raise InputError(f"fleet: field 'objects' value {count!r} is not one of "
                         f"{sorted(_TRAY_OBJECTS)}")
    return _TRAY_OBJECTS[count]


def object_role(name: str) -> str:
    """The demonstrated object ``name`` is handled as (itself, for the one-arm scene's)."""
    if name in MOVABLE_OBJECTS:
        return name
    if name in EXTRA_OBJECTS:
        return EXTRA_OBJECTS[name].role
    raise InputError(f"fleet: object {name!r} is not one of "
                     f"{list(MOVABLE_OBJECTS) + list(EXTRA_OBJECTS)}")


def tray_slot(name: str) -> Float[np.ndarray, "3"]:
    """World tray slot of a movable or extra object (``TRAY_SLOTS``' for the former)."""
    object_role(name)
    slot = TRAY_SLOTS[name] if name in TRAY_SLOTS else EXTRA_OBJECTS[name].slot
    return np.asarray(slot, dtype=float).copy()


def add_extras(spec: mujoco.MjSpec, extra: tuple[str, ...]) -> None:
    """Lengthen the tray to the west, add the serving shelf and each extra object on it."""
    plate = spec.geom("tray_plate")
    half_x, shift = TRAY_HALF[0] + TRAY_EXTENSION / 2, -TRAY_EXTENSION / 2
    plate.size = [half_x, plate.size[1], plate.size[2]]
    plate.pos = [shift, plate.pos[1], plate.pos[2]]
    for k in (0, 1):  # the long rims
        rim = spec.geom(f"tray_rim_{k}")
        rim.size = [half_x, rim.size[1], rim.size[2]]
        rim.pos = [shift, rim.pos[1], rim.pos[2]]
    west = spec.geom("tray_rim_3")
    west.pos = [-TRAY_HALF[0] - TRAY_EXTENSION, west.pos[1], west.pos[2]]
    names = MOVABLE_OBJECTS + extra
    shelf = spec.worldbody.add_body(name="serving_shelf", pos=[SERVING_SPOT[0], SERVING_SPOT[1],
                                                               0.0])
    add_box(shelf, "serving_shelf_top", (0.06 * len(names) + 0.02, 0.08, 0.02),
             [0.06 * (len(names) - 1), 0.0, -0.02], [0.5, 0.5, 0.5, 1.0],
             friction=[1.0, 0.01, 0.001])
    for name in extra:
        extra_object = EXTRA_OBJECTS[name]
        like = SCENE_OBJECTS[extra_object.role]
        x, y, yaw = shelf_spot(name, extra)
        add_handled_vessel(spec.worldbody, SceneObject(name, np.array([x, y, 0.0]), yaw, True,
                                                        like.mass, like.radius, like.height,
                                                        like.grasp_height),
                            list(extra_object.rgba))


def shelf_spot(name: str, extra: tuple[str, ...]) -> tuple[float, float, float]:
    """World (x, y, yaw) of ``name``'s place on the serving shelf (one per object, 12 cm
    apart along +x from :data:`SERVING_SPOT`) in a model with ``extra``."""
    names = MOVABLE_OBJECTS + tuple(extra)
    if not extra:
        raise InputError("fleet: a model without extra objects has no serving shelf")
    if name not in names:
        raise InputError(f"fleet: object {name!r} is not one of {list(names)}")
    return (SERVING_SPOT[0] + 0.12 * names.index(name), SERVING_SPOT[1], SERVING_SPOT[2])


def check_extras(extra) -> tuple[str, ...]:
    """``extra`` as a tuple of distinct :data:`EXTRA_OBJECTS` names; else ``InputError``."""
    names = tuple(extra or ())
    for name in names:
        if name not in EXTRA_OBJECTS:
            raise InputError(f"fleet: field 'extra' value {name!r} is not one of "
                             f"{sorted(EXTRA_OBJECTS)}")
    if len(set(names)) != len(names):
        raise InputError(f"fleet: field 'extra' value {list(names)!r} names an object twice")
    return names


def fleet_grasp_target(model: mujoco.MjModel, data: mujoco.MjData, body: str, grasp_id: int, *,
                       standoff: float):
    """``grasps.grasp_target`` of a movable object where it stands now; for an extra object the
    same with its role's handle (a copy of it).

    Args:
        model, data: the fleet model and its state.
        body: the object's body name.
        grasp_id: 0 / 1 / 2.
        standoff: grip site to handle centre along the approach axis (m).

    Returns:
        ``grasps.GripTarget`` in the world frame.
    """
    if body in MOVABLE_OBJECTS:
        return grasp_target(body, grasp_id, model=model, data=data, standoff=standoff)
    item = SCENE_OBJECTS[object_role(body)]
    frame = data.body(body)
    rotation_obj = frame.xmat.reshape(3, 3)
    handle = frame.xpos + rotation_obj @ np.array([0.0, item.radius + HANDLE_GAP,
                                                   item.grasp_height])
    approach = -rotation_obj[:, 1]  # straight approach: the object's local -y, on the table
    rotation = grasp_orientation(grasp_id, approach_yaw=float(np.arctan2(approach[1],
                                                                           approach[0])))
    return GripTarget(handle - standoff * rotation[:, 2], rotation, grasp_fingers(grasp_id))
