"""Where the demonstrated actions go: grip-site end points, hand orientations, JACO branches.

All in the robot frame (= JACO base frame = world frame of the scene), from the scene's object
poses (``imfo_runtime.robot.scene``) and the paper's grasp poses (``kinematics.grasp_orientation``):

- grasp point and hand orientation: the robot area's ``grasps.grasp_target`` (the handle's centre,
  facing the robot, minus ``GRIP_STANDOFF`` along the grasp's approach axis, tilted 15 deg down);
- pre-grasp point: :data:`PREGRASP_BACK` back along the approach axis and :data:`PREGRASP_UP` up;
- rest point :data:`REST_GRIP`: where every reach starts, the hand already turned to the grasp's
  orientation (the demonstrator pre-shapes the hand before the recording starts);
- place point: the object's tray slot plus the object-to-grip offset, turned about the vertical by
  the change of bearing (seen from the base) from the object to its slot: the hand turns with the
  arm while carrying the upright object (:func:`place_pose`). Carrying a cup to the tray with a
  fixed hand orientation would need 6-30 s at the JACO's joint speed limits, too slow for the
  paper's high speed; with the turn every place fits in about 4.5 s.

The JACO reaches the low, near-base grasps on a few IK branches only. :data:`GRASP_ANCHORS` fixes,
per object, the configuration at the grasp (found once by a search over IK solutions from 40
seeded starts for the one whose straight reach and place chains need the lowest joint speeds while
keeping >= 0.5 rad from the joint_2 / joint_3 limits; continuous joints within pi of home); :func:`warm_start` walks from it along straight paths
(backwards for the reach and grasp) so that every action of an object lands on that branch.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.schema import KINDS, OBJECTS
from imfo_runtime.errors import InputError
from imfo_runtime.formulas import wrap_angle
from imfo_runtime.robot.grasps import GRIP_STANDOFF, grasp_target
from imfo_runtime.robot.kinematics import solve_ik, solve_ik_path
from imfo_runtime.robot.scene import SCENE_OBJECTS, TRAY_SLOTS

__all__ = [
    "GRASP_ANCHORS",
    "GRASP_OF_OBJECT",
    "GRIP_STANDOFF",
    "place_pose",
    "PREGRASP_BACK",
    "PREGRASP_UP",
    "REST_GRIP",
    "MAX_TARGET_OFFSET",
    "action_endpoints",
    "check_target_offset",
    "action_rotations",
    "grasp_site",
    "place_turn",
    "warm_start",
]

PREGRASP_BACK = 0.06
PREGRASP_UP = 0.08
REST_GRIP: Float[np.ndarray, "3"] = np.array([0.10, -0.45, 0.30])
"""Grip-site position where every reach starts (m): above the table in front of the robot."""
GRASP_OF_OBJECT: dict[str, int] = {"cup_1": 1, "cup_2": 0, "bowl": 2}
"""Grasp id (paper Fig. 2) used for each object; all three ids occur."""
GRASP_ANCHORS: dict[str, Float[np.ndarray, "6"]] = {
    "cup_1": np.array([3.82, 4.37, 1.41, 5.74, -1.41, 0.56]),
    "cup_2": np.array([1.92, 1.91, 5.03, 6.79, 1.54, 2.67]),
    "bowl": np.array([7.64, 1.90, 5.19, 2.86, 4.59, 0.40]),
}
"""Approximate JACO joint angles (rad) at each object's grasp (refined by IK; module docstring)."""

_STRAIGHT_FRAMES = 25
MAX_TARGET_OFFSET = 0.5
"""Longest target displacement (m) :func:`action_endpoints` accepts."""


def _check(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(f"targets: field '{name}' value {value!r} is not one of {', '.join(allowed)}")


def grasp_site(target: str, grasp_id: int) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]]:
    """Grip-site position and hand orientation that grasp ``target`` at its start pose.

    The robot area's ``grasps.grasp_target`` (handle centre minus ``GRIP_STANDOFF`` along the
    approach axis, which is tilted 15 deg down).
    """

    _check("target", target, OBJECTS)
    pose = grasp_target(target, grasp_id)
    return pose.position, pose.rotation


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def place_turn(target: str) -> float:
    """The hand's turn about the vertical (rad) while carrying ``target`` to its tray slot."""

    _check("target", target, OBJECTS)
    start, slot = SCENE_OBJECTS[target].position, TRAY_SLOTS[target]
    turn = math.atan2(slot[1], slot[0]) - math.atan2(start[1], start[0])
    return wrap_angle(turn)


def check_target_offset(target_offset: object) -> Float[np.ndarray, "3"]:
    """A target displacement as a (3,) array (m); None is no displacement.

    Raises:
        InputError: not three finite numbers, or longer than :data:`MAX_TARGET_OFFSET`.
    """
    if target_offset is None:
        return np.zeros(3)
    try:
        offset = np.asarray(target_offset, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        offset = np.full(1, np.nan)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)) or \
            float(np.linalg.norm(offset)) > MAX_TARGET_OFFSET:
        raise InputError(f"targets: field 'target_offset' value {target_offset!r} is not three "
                         f"finite numbers (m) at most {MAX_TARGET_OFFSET} m long")
    return offset


def action_endpoints(kind: str, target: str, grasp_id: int, *,
                     target_offset: object = None,
                     pick_offset: object = None) -> tuple[np.ndarray, np.ndarray]:
    """Grip-site start and end points (3,) of an action (module docstring).

    Args:
        kind, target, grasp_id: the action.
        target_offset: displacement (m) of the action's target from the demonstrated scene:
            of the object for a reach or a grasp (both of a grasp's points move), of the place
            point for a place (the object is set down displaced). None: the demonstrated scene.
        pick_offset: a place only: displacement (m) of the spot the object was picked up from
            (the place starts there). None: where it was demonstrated.

    Raises:
        InputError: a bad offset, or ``pick_offset`` given for a reach or a grasp.
    """
    _check("kind", kind, KINDS)
    offset = check_target_offset(target_offset)
    picked = _pick_offset(kind, pick_offset)
    grip, rotation = grasp_site(target, grasp_id)
    pregrasp = grip - PREGRASP_BACK * rotation[:, 2] + np.array([0.0, 0.0, PREGRASP_UP])
    if kind == "reach":
        return REST_GRIP.copy(), pregrasp + offset
    if kind == "grasp":
        return pregrasp + offset, grip + offset
    return grip + picked, place_pose(target, grasp_id)[0] + offset


def _pick_offset(kind: str, pick_offset: object) -> np.ndarray:
    if pick_offset is None:
        return np.zeros(3)
    if kind != "place":
        raise InputError(f"targets: field 'pick_offset' is for a place, not a {kind} (a reach or "
                         "grasp moves with 'target_offset')")
    return check_target_offset(pick_offset)


def place_pose(target: str, grasp_id: int) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]]:
    """Grip-site position and hand orientation at the end of a demonstrated place.

    The object's tray slot plus the object-to-grip offset, both turned about the vertical by
    :func:`place_turn` (the object lands on its slot turned by the same angle).
    """

    grip, rotation = grasp_site(target, grasp_id)
    turn = _yaw(place_turn(target))
    offset = grip - SCENE_OBJECTS[target].position
    return TRAY_SLOTS[target] + turn @ offset, turn @ rotation


def action_rotations(kind: str, target: str, grasp_id: int,
                     turn_progress: Float[np.ndarray, " T"]) -> Float[np.ndarray, "T 3 3"]:
    """The hand orientation of every frame: the grasp's, turned during a place by its progress (0..1)."""
    rotation = grasp_site(target, grasp_id)[1]
    progress = np.asarray(turn_progress, dtype=np.float64)
    if kind != "place":
        return np.broadcast_to(rotation, (len(progress), 3, 3)).copy()
    turn = place_turn(target)
    return np.stack([_yaw(turn * float(p)) @ rotation for p in progress])


@lru_cache(maxsize=16)
def _anchor(target: str, grasp_id: int) -> tuple[float, ...]:

    grip, rotation = grasp_site(target, grasp_id)
    start = GRASP_ANCHORS[target]
    result = solve_ik(grip, target_rot=rotation, q_init=start, restarts=0)
    if not result.converged:
        raise InputError(f"targets: the JACO cannot grasp {target!r} with grasp id {grasp_id} near "
                         f"its anchor configuration (IK error {result.position_error:.4f} m)")
    return tuple(float(v) for v in result.q)


def _walk(q: np.ndarray, start: np.ndarray, end: np.ndarray, rotation: np.ndarray) -> np.ndarray:

    weights = np.linspace(0.0, 1.0, _STRAIGHT_FRAMES)[:, None]
    return solve_ik_path(start + weights * (end - start), target_rot=rotation, q_init=q).q[-1]


def warm_start(kind: str, target: str, grasp_id: int, start: Float[np.ndarray, "3"], *,
               target_offset: object = None, pick_offset: object = None) -> np.ndarray:
    """JACO joint angles at an action's first grip point ``start``, on the object's branch.

    Walks from the grasp anchor along straight lines: to the displaced grasp (a reach or grasp
    with ``target_offset``), back to the pre-grasp (grasp), on to ``start`` (reach); a place
    starts at the anchor itself, walked to ``pick_offset`` when the object was picked up
    displaced. Each call is deterministic.
    """
    _check("kind", kind, KINDS)
    rotation = grasp_site(target, grasp_id)[1]
    q = np.array(_anchor(target, grasp_id))
    if kind == "place":
        picked = _pick_offset(kind, pick_offset)
        if np.any(picked != 0.0):
            grip = grasp_site(target, grasp_id)[0]
            q = _walk(q, grip, grip + picked, rotation)
        return q
    offset = check_target_offset(target_offset)
    grip = grasp_site(target, grasp_id)[0]
    if np.any(offset != 0.0):
        q = _walk(q, grip, grip + offset, rotation)
        grip = grip + offset
    pregrasp = action_endpoints("grasp", target, grasp_id, target_offset=offset)[0]
    q = _walk(q, grip, pregrasp, rotation)
    if kind == "grasp":
        return _walk(q, pregrasp, np.asarray(start, dtype=np.float64), rotation)
    q = _walk(q, pregrasp, REST_GRIP, rotation)
    return _walk(q, REST_GRIP, np.asarray(start, dtype=np.float64), rotation)
