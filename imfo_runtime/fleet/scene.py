"""A fleet on the tray scene: N JACOs on the one table sharing the tray (``robot.scene``'s parts).

Base poses (:class:`RobotBase`), the default layouts (:func:`fleet_bases`, :func:`fleet_layout`),
each robot's station and the slots it sees right (:func:`station_spots`, :func:`slot_reach`), the
fleet model (:func:`build_fleet_spec`), one arm's indices and geoms in it, and the contacts
between two arms (:func:`arm_arm_contacts`).

A fleet model may hold extra objects (``build_fleet_spec(extra=...)``: ``cup_3``, a copy of
``cup_2`` on a slot of its own, :mod:`imfo_runtime.fleet.extras`).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.extras import (
    EXTRA_OBJECTS,
    add_extras,
    check_extras,
    object_role,
    tray_slot,
)
from imfo_runtime.robot import jaco
from imfo_runtime.robot.jaco import (
    ARM_ACTUATOR_NAMES,
    ARM_JOINT_NAMES,
    FINGER_ACTUATOR_NAMES,
    FINGER_JOINT_NAMES,
    FINGER_OPEN,
    GRIP_SITE,
    HOME_Q,
    PINCH_SITE,
    WRIST_SITE,
    JacoIndices,
    build_jaco_spec,
    object_addresses,
)
from imfo_runtime.robot.scene import MOVABLE_OBJECTS, SCENE_OBJECTS, TRAY_SLOTS, add_scene, yaw_quat

__all__ = ["ACROSS_SLOT", "FLEET_LAYOUTS", "MAX_DEFAULT_FLEET", "SIDES_SLOT", "ArmContact", "RobotBase",
           "arm_arm_contacts", "arm_geoms", "arm_indices", "build_fleet_spec", "check_bases",
           "check_spots", "fleet_bases", "fleet_layout", "slot_reach", "station_spots"]


class RobotBase(NamedTuple):
    """Where one JACO of a fleet stands: its name (model prefix ``<name>/``, key space) and pose.

    The base stands on the table top (z = 0); ``yaw`` turns it about the vertical (rad). Robot
    frame = world frame moved by (x, y) and turned by ``yaw``; the one-arm scene's robot is
    ``RobotBase("r0")`` at the origin.
    """

    name: str
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    @property
    def prefix(self) -> str:
        """Prefix of this arm's joints, actuators, sites and bodies in a fleet model."""
        return f"{self.name}/"

    @property
    def position(self) -> Float[np.ndarray, "3"]:
        """Base origin in the world (m)."""
        return np.array([self.x, self.y, 0.0])

    @property
    def rotation(self) -> Float[np.ndarray, "3 3"]:
        """Base orientation in the world (columns: the robot frame's axes)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_world(self, points: Float[np.ndarray, "... 3"]) -> Float[np.ndarray, "... 3"]:
        """Points given in this robot's frame, in the world frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.position

    def to_robot(self, points: Float[np.ndarray, "... 3"]) -> Float[np.ndarray, "... 3"]:
        """World points in this robot's frame."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation


MAX_DEFAULT_FLEET = 3
"""Most robots :func:`fleet_bases` lays out (more need explicit bases)."""


def fleet_bases(count: int) -> tuple[RobotBase, ...]:
    """The default fleet: ``count`` JACOs around the one tray, ``r0`` where the one-arm robot is.

    Robot k stands where the one-arm robot would, turned by 2 pi k / count about the tray's
    centre: each sees the tray exactly where the one-arm robot does (front left), and its
    station (:func:`station_spots`) where the one-arm robot's objects are. Two robots face each
    other across the tray's diagonal, 1.13 m apart; their work areas meet only over the tray.
    """
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_DEFAULT_FLEET:
        raise InputError(f"fleet: robots {count!r} is not a whole number in "
                         f"[1, {MAX_DEFAULT_FLEET}] (more robots need explicit bases)")
    centre = SCENE_OBJECTS["tray"].position
    bases = []
    for k in range(count):
        yaw = 2.0 * np.pi * k / count
        c, s = np.cos(yaw), np.sin(yaw)
        x = centre[0] + c * -centre[0] - s * -centre[1]
        y = centre[1] + s * -centre[0] + c * -centre[1]
        bases.append(RobotBase(f"r{k}", round(float(x), 12), round(float(y), 12),
                               round(float((yaw + np.pi) % (2 * np.pi) - np.pi), 12)))
    return tuple(bases)


FLEET_LAYOUTS = ("ring", "sides", "across")
"""Fleet layouts :func:`fleet_layout` knows: ``ring`` (:func:`fleet_bases`), ``sides`` and
``across``."""

SIDES_SLOT = "cup_2"
"""In the ``sides`` layout, the object whose tray slot robot ``r1`` works on (the west end)."""

ACROSS_SLOT = "cup_1"
"""In the ``across`` layout, the object whose tray slot robot ``r1`` works on (the east end):
``r0`` keeps ``cup_2`` and the bowl, the pair whose reach from one to the other is short
(``cup_2``'s slot -> the bowl 7.0 s, against 13.6 s from ``cup_1``'s)."""


def fleet_layout(count: int, layout: str = "ring") -> tuple[RobotBase, ...]:
    """The bases of ``count`` JACOs in the named layout.

    ``ring``: :func:`fleet_bases`. ``sides`` (1 or 2 robots): ``r0`` where the one-arm robot is;
    ``r1`` turned by pi about the tray slot of :data:`SIDES_SLOT`, so it sees that slot exactly
    where the one-arm robot does (its demonstrated place works unchanged) and comes to it from
    the tray's far (west) end, while ``r0`` comes to the other two slots from the east; each
    arm's station (:func:`station_spots`) is on its own side of the tray. The other two slots
    are not where ``r1``'s demonstrations put them (:func:`slot_reach`). ``across`` (1 or 2
    robots): the same with :data:`ACROSS_SLOT`'s slot as the pivot: ``r1`` stands south of the
    tray, 1.10 m from ``r0``, and works on its east end.

    Args:
        count: robots (``ring``: 1..:data:`MAX_DEFAULT_FLEET`; ``sides``, ``across``: 1 or 2).
        layout: one of :data:`FLEET_LAYOUTS`.

    Returns:
        The robots' bases, ``r0`` first.
    """
    if layout not in FLEET_LAYOUTS:
        raise InputError(f"fleet: field 'layout' value {layout!r} is not one of "
                         f"{list(FLEET_LAYOUTS)}")
    if layout == "ring":
        return fleet_bases(count)
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 2:
        raise InputError(f"fleet: robots {count!r} is not 1 or 2 (layout {layout!r})")
    pivot = TRAY_SLOTS[SIDES_SLOT if layout == "sides" else ACROSS_SLOT][:2]
    bases = [RobotBase("r0")]
    if count == 2:  # r0's pose turned by pi about the slot: base = 2 * pivot - r0's origin
        bases.append(RobotBase("r1", round(float(2 * pivot[0]), 12),
                               round(float(2 * pivot[1]), 12), round(float(np.pi), 12)))
    return tuple(bases)


def slot_reach(bases: tuple[RobotBase, ...] | list[RobotBase], *,
               tolerance: float = 0.01, objects: tuple[str, ...] | list[str] = MOVABLE_OBJECTS,
               displaced: float = 0.12) -> dict[str, frozenset[str]]:
    """Robot -> the objects whose tray slot it sees within ``tolerance`` (m) of where the one-arm
    robot sees it (the demonstrated place fits without a change of shape); an extra object
    (:data:`EXTRA_OBJECTS`) within ``displaced`` (m) of where the one-arm robot sees its role's
    slot (a displaced place: the reproduction's warp follows a 10 cm displacement, issue 13).

    Args:
        bases: the fleet's bases.
        tolerance: for the one-arm scene's objects (m).
        objects: the objects to judge (default: the one-arm scene's three).
        displaced: for the extra objects (m).
    """
    out = {}
    for base in check_bases(bases):
        able = set()
        for name in objects:
            role = object_role(name)
            seen = base.to_robot(tray_slot(name))[:2] - TRAY_SLOTS[role][:2]
            if np.linalg.norm(seen) <= (tolerance if name == role else displaced):
                able.add(name)
        out[base.name] = frozenset(able)
    return out


def station_spots(base: RobotBase, *, objects: tuple[str, ...] | list[str] = MOVABLE_OBJECTS
                  ) -> dict[str, tuple[float, float, float]]:
    """World (x, y, yaw) of each object's spot at ``base``'s station: the one-arm scene's
    spots carried into this robot's frame (handles toward the robot); an extra object's is its
    role's (it is handed there once that spot is free)."""
    spots = {}
    for name in objects:
        item = SCENE_OBJECTS[object_role(name)]
        x, y, _ = base.to_world(item.position)
        spots[name] = (float(x), float(y), float(item.yaw + base.yaw))
    return spots


_ROBOT_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyz0123456789_")


def check_bases(bases: tuple[RobotBase, ...] | list[RobotBase]) -> tuple[RobotBase, ...]:
    """``bases`` as a tuple if there is at least one, names are distinct ``[a-z0-9_]+`` and poses
    finite; else ``InputError`` naming the field and value."""
    bases = tuple(bases)
    if not bases:
        raise InputError("fleet: field 'bases' is empty; give at least one RobotBase")
    seen: set[str] = set()
    for i, base in enumerate(bases):
        if not isinstance(base, RobotBase):
            raise InputError(f"fleet: bases[{i}] value {base!r} is not a RobotBase")
        if not base.name or not set(base.name) <= _ROBOT_NAME_CHARS:
            raise InputError(f"fleet: bases[{i}] field 'name' value {base.name!r} is not "
                             "lower-case letters, digits or '_'")
        if base.name in seen:
            raise InputError(f"fleet: bases[{i}] field 'name' value {base.name!r} is used twice")
        seen.add(base.name)
        for field in ("x", "y", "yaw"):
            value = getattr(base, field)
            if not isinstance(value, int | float) or not np.isfinite(value):
                raise InputError(f"fleet: bases[{i}] field {field!r} value {value!r} is not a "
                                 "finite number")
    return bases


def build_fleet_spec(
    bases: tuple[RobotBase, ...] | list[RobotBase],
    *,
    object_spots: dict[str, tuple[float, ...]] | None = None,
    bare: str | None = None,
    extra: tuple[str, ...] | list[str] = (),
) -> mujoco.MjSpec:
    """N JACOs (arm + hand + servos, from ``jaco.build_jaco_spec``) on the one tray scene.

    Each arm is attached at its base pose with the prefix ``<name>/`` (``r0/joint_1``,
    ``r1/hand/gripsite``, ``r0/act_joint_1``, ...); the scene (table, tray, cups, bowl) is the
    one-arm scene's, with the movable objects moved to ``object_spots`` where given. Arms of
    different robots collide with each other (MuJoCo contacts; :func:`arm_arm_contacts`).

    Args:
        bases: one :class:`RobotBase` per arm.
        object_spots: world (x, y) or (x, y, yaw) of the cups' and bowl's start spots
            (default: the one-arm scene's; yaw 0: handle toward +y).
        bare: the name of one arm whose BODIES keep their one-arm names (``hand/b_finger_1``,
            not ``r1/hand/b_finger_1``); every id is the same as without it, so code that looks
            one arm's links up by their one-arm names (the grasp observer) can use the model.
        extra: :data:`EXTRA_OBJECTS` to add (the tray lengthened, the serving shelf; they
            start on the shelf unless ``object_spots`` says otherwise); none: unchanged.

    Returns:
        A spec with one keyframe ``home``: every arm at ``HOME_Q``, fingers open, objects at
        their spots.
    """
    bases = check_bases(bases)
    extra = check_extras(extra)
    spots = check_spots(object_spots)
    missing = sorted(set(spots) - set(MOVABLE_OBJECTS) - set(extra))
    if missing:
        raise InputError(f"fleet: field 'object_spots' names {missing} not in field 'extra' "
                         f"value {list(extra)}")
    spec = mujoco.MjSpec()
    spec.modelname = "jaco_fleet"
    # as the one-arm model (jaco.build_jaco_spec): implicit servo damping, 2 ms steps
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    for base in bases:
        frame = spec.worldbody.add_frame(pos=base.position.tolist(), quat=yaw_quat(base.yaw))
        spec.attach(build_jaco_spec(scene=False), prefix=base.prefix, frame=frame)
    add_scene(spec)
    if extra:
        add_extras(spec, extra)
    _widen_table(spec, bases)
    for name, (x, y, yaw) in spots.items():
        spec.body(name).pos = [x, y, 0.0]
        spec.body(name).quat = yaw_quat(yaw)
    for key in list(spec.keys):
        spec.delete(key)
    if bare is not None:
        _strip_body_prefix(spec, f"{bare}/")
    spec.add_key(name="home", qpos=_fleet_home_qpos(spec.compile(), bases).tolist())
    return spec


def _widen_table(spec: mujoco.MjSpec, bases: tuple[RobotBase, ...]) -> None:
    """Stretch the table so each base has the one-arm table's margins around it."""
    table = SCENE_OBJECTS["table"]
    xs, ys = [b.x for b in bases], [b.y for b in bases]
    top = spec.geom("table_top")
    half_x, half_y = float(top.size[0]), float(top.size[1])
    spec.body("table").pos = [table.position[0] + (min(xs) + max(xs)) / 2,
                              table.position[1] + (min(ys) + max(ys)) / 2, 0.0]
    top.size = [half_x + (max(xs) - min(xs)) / 2, half_y + (max(ys) - min(ys)) / 2,
                float(top.size[2])]


def _strip_body_prefix(spec: mujoco.MjSpec, prefix: str) -> None:
    """Rename one arm's bodies to their one-arm names (and the contact exclusions naming them)."""
    renamed = {}
    for body in spec.bodies:
        if body.name.startswith(prefix):
            renamed[body.name] = body.name[len(prefix):]
            body.name = renamed[body.name]
    for exclude in spec.excludes:
        exclude.bodyname1 = renamed.get(exclude.bodyname1, exclude.bodyname1)
        exclude.bodyname2 = renamed.get(exclude.bodyname2, exclude.bodyname2)


def check_spots(object_spots: dict[str, tuple[float, ...]] | None) -> dict[str, tuple]:
    """Object start spots as ``{name: (x, y, yaw)}`` (a missing yaw is 0); else ``InputError``.
    Names: the movable objects and :data:`EXTRA_OBJECTS`."""
    spots: dict[str, tuple] = {}
    for name, spot in (object_spots or {}).items():
        if name not in MOVABLE_OBJECTS and name not in EXTRA_OBJECTS:
            raise InputError(f"fleet: field 'object_spots' key {name!r} is not one of "
                             f"{list(MOVABLE_OBJECTS) + list(EXTRA_OBJECTS)}")
        try:
            values = np.asarray(spot, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            values = np.full(1, np.nan)
        if values.shape not in ((2,), (3,)) or not np.all(np.isfinite(values)):
            raise InputError(f"fleet: object_spots[{name!r}] value {spot!r} is not a finite "
                             "(x, y) or (x, y, yaw) in metres and radians")
        spots[name] = (float(values[0]), float(values[1]),
                       float(values[2]) if values.size == 3 else 0.0)
    return spots


def _fleet_home_qpos(model: mujoco.MjModel, bases: tuple[RobotBase, ...]) -> np.ndarray:
    qpos = model.qpos0.copy()
    for base in bases:
        for name, value in zip(ARM_JOINT_NAMES, HOME_Q, strict=True):
            qpos[model.joint(base.prefix + name).qposadr[0]] = value
        for name, value in zip(FINGER_JOINT_NAMES, FINGER_OPEN, strict=True):
            qpos[model.joint(base.prefix + name).qposadr[0]] = value
    return qpos


def arm_indices(model: mujoco.MjModel, prefix: str):
    """``jaco.JacoIndices`` of the arm named ``prefix`` (e.g. "r1/") in a fleet model.

    The object addresses are the scene's (shared by every arm).
    """
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + ARM_JOINT_NAMES[0]) < 0:
        raise InputError(f"fleet: prefix {prefix!r} names no arm of model {model.names[:16]!r}")

    def joints(names: tuple[str, ...], field: str) -> np.ndarray:
        return np.array([int(getattr(model.joint(prefix + n), field)[0]) for n in names],
                        dtype=np.int64)

    def actuators(names: tuple[str, ...]) -> np.ndarray:
        return np.array([model.actuator(prefix + n).id for n in names], dtype=np.int64)

    bodies, qpos, qvel = _object_addresses(model)
    fields = dict(
        arm_qpos=joints(ARM_JOINT_NAMES, "qposadr"), arm_qvel=joints(ARM_JOINT_NAMES, "dofadr"),
        finger_qpos=joints(FINGER_JOINT_NAMES, "qposadr"),
        finger_qvel=joints(FINGER_JOINT_NAMES, "dofadr"),
        arm_actuators=actuators(ARM_ACTUATOR_NAMES),
        finger_actuators=actuators(FINGER_ACTUATOR_NAMES),
        grip_site=int(model.site(prefix + GRIP_SITE).id),
        pinch_site=int(model.site(prefix + PINCH_SITE).id),
        wrist_site=int(model.site(prefix + WRIST_SITE).id),
        object_bodies=bodies, object_qpos=qpos, object_qvel=qvel)
    if "kinova_ee_site" in JacoIndices._fields:
        fields["kinova_ee_site"] = int(model.site(prefix + jaco.KINOVA_EE_SITE).id)
    return JacoIndices(**fields)


def _object_addresses(model: mujoco.MjModel):
    """``jaco.object_addresses`` plus the extra objects the model has."""
    bodies, qpos, qvel = object_addresses(model)
    for name in EXTRA_OBJECTS:
        body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body_id >= 0:
            joint_id = int(model.body_jntadr[body_id])
            bodies[name] = body_id
            qpos[name] = int(model.jnt_qposadr[joint_id])
            qvel[name] = int(model.jnt_dofadr[joint_id])
    return bodies, qpos, qvel


def arm_geoms(model: mujoco.MjModel, prefix: str) -> frozenset[int]:
    """Geom ids of every body of the arm named ``prefix`` (links, hand, fingers)."""
    return frozenset(int(g) for g in range(model.ngeom)
                     if model.body(int(model.geom_bodyid[g])).name.startswith(prefix))


class ArmContact(NamedTuple):
    """One MuJoCo contact between two arms of a fleet."""

    arm_a: str
    arm_b: str
    body_a: str
    body_b: str
    distance: float
    """Signed distance (m; < 0: penetrating)."""


def arm_arm_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    arms: dict[str, frozenset[int]],
    *,
    margin: float = 0.0,
) -> list[ArmContact]:
    """The contacts in ``data`` (after a step or ``mj_forward``) between geoms of two arms.

    Args:
        arms: arm name -> its geom ids (:func:`arm_geoms`).
        margin: count contacts up to this distance apart (m); 0: touching or penetrating.
    """
    owner = {g: name for name, geoms in arms.items() for g in geoms}
    found = []
    for k in range(data.ncon):
        contact = data.contact[k]
        a, b = owner.get(int(contact.geom1)), owner.get(int(contact.geom2))
        if a is None or b is None or a == b or contact.dist > margin:
            continue
        found.append(ArmContact(
            a, b, model.body(int(model.geom_bodyid[contact.geom1])).name,
            model.body(int(model.geom_bodyid[contact.geom2])).name, float(contact.dist)))
    return found
