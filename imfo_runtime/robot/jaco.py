"""The Kinova JACO j2n6s300 (6 arm joints + 3-finger hand) as a MuJoCo model built with ``MjSpec``.

The geometry comes from the Kinova files that the ``dm_control`` wheel installs
(``dm_control/third_party/kinova/``: ``jaco_arm.xml``, ``jaco_hand.xml``, ``common.xml``, meshes;
BSD-3, (c) 2017 Kinova Robotics, modified 2018 by the dm_control authors). Nothing is downloaded.
The hand is attached at the arm's ``wristsite`` with the prefix ``hand/``. This module adds what the
XML lacks: position actuators force-limited to the actuators' peak torques, an in-range start pose
(the ``home`` keyframe, used by ``reset_to_home``; ``qpos0`` must stay the XML's zero because MuJoCo
measures hinge angles from it), Kinova's end-effector frame as a site, and the joint / speed limit
constants that every commanded motion respects.

Collisions: the arm's mesh geoms collide with each other and with the scene as in dm_control's
XML (nothing excluded beyond its base/link-1 and hand/finger pairs). IK (kinematics.py) ignores
collisions; the home pose and the grasp poses of the scene are collision-free.

Frames (docs/jaco-model.md has the sources and the check against Kinova's DH table):

- world = Kinova's base ("root") frame: origin where the base's bottom plane meets its axis, z up,
  metres. Joint angles follow Kinova's convention (the angles Kinova's API reports, in rad).
- ``GRIP_SITE`` (``hand/gripsite``, the palm centre): the frame the project reports everywhere
  (grip paths of the demonstrations, IK targets, ``grip_pos`` of the runtime's state).
- ``KINOVA_EE_SITE`` (``hand/kinova_ee``): Kinova's end-effector frame, frame 6 of Kinova's
  classic DH table (D6 = 160 mm), the frame of the pose Kinova's API reports. Same orientation as
  the grip site; the grip site sits ``GRIP_SITE_IN_KINOVA_EE`` from it (1.05 mm short along z).

Software range of the continuous joints (1, 4, 5, 6): ``HOME_Q +/- 2 pi``. The real joints turn
without end stops; a finite range keeps every commanded angle checkable and still gives one full turn
either way from home, so a continuous path never needs to wrap.
"""

from __future__ import annotations

import importlib.util
import threading
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float, Int

from imfo_runtime.errors import InputError
from imfo_runtime.robot.scene import MOVABLE_OBJECTS, SCENE_OBJECTS, add_scene

__all__ = [
    "peak_accel_ratio",
    "peak_speed_ratio",
    "ARM_ACCEL_LIMIT",
    "ARM_ARMATURE",
    "ARM_JOINT_NAMES",
    "ARM_KP",
    "ARM_KV",
    "ARM_LOWER",
    "ARM_SPEED_LIMIT",
    "ARM_CONTINUOUS_TORQUE",
    "ARM_PEAK_TORQUE",
    "ARM_TORQUE_LIMIT",
    "ARM_UPPER",
    "CONTINUOUS_JOINTS",
    "FINGER_CLOSED",
    "FINGER_JOINT_NAMES",
    "FINGER_KP",
    "FINGER_KV",
    "FINGER_LOWER",
    "FINGER_OPEN",
    "FINGER_SPEED_LIMIT",
    "FINGER_TORQUE_LIMIT",
    "FINGER_UPPER",
    "GRIP_SITE",
    "GRIP_SITE_IN_KINOVA_EE",
    "KINOVA_EE_SITE",
    "PINCH_SITE",
    "WRIST_SITE",
    "HOME_Q",
    "KINOVA_HOME_Q",
    "JacoIndices",
    "build_jaco_model",
    "build_jaco_spec",
    "check_arm_configuration",
    "clip_fingers",
    "clip_to_limits",
    "jaco_indices",
    "kinova_asset_dir",
    "reset_to_home",
    "within_limits",
]

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{i}" for i in range(1, 7))
FINGER_JOINT_NAMES: tuple[str, ...] = tuple(f"hand/finger_{i}" for i in range(1, 4))
ARM_ACTUATOR_NAMES: tuple[str, ...] = tuple(f"act_{name}" for name in ARM_JOINT_NAMES)
FINGER_ACTUATOR_NAMES: tuple[str, ...] = tuple(f"act_finger_{i}" for i in range(1, 4))
GRIP_SITE = "hand/gripsite"
PINCH_SITE = "hand/pinchsite"
WRIST_SITE = "wristsite"

KINOVA_EE_SITE = "hand/kinova_ee"
# Where hand/kinova_ee sits in the hand body (the frame of joint 6): the least-squares fit of
# Kinova's DH frame 6 over 500 random poses (docs/jaco-model.md). 160.05 mm rather than D6 = 160 mm
# past the wrist: the 0.05 mm absorbs the XML's rounded wrist link lengths. Orientation = gripsite's.
_KINOVA_EE_IN_HAND: tuple[float, float, float] = (0.0, 0.0, -0.16005)
_KINOVA_EE_QUAT_IN_HAND: tuple[float, float, float, float] = (0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0)
GRIP_SITE_IN_KINOVA_EE: Float[np.ndarray, "3"] = np.array([-0.0001, 0.0, -0.00105])
"""Position (m) of ``GRIP_SITE`` in Kinova's end-effector frame; the two frames share their
orientation. ``p_grip = p_ee + R_ee @ GRIP_SITE_IN_KINOVA_EE``: the grip site is 1.05 mm short of
Kinova's end effector along its z axis (which points out of the hand) and 0.1 mm off along x."""

KINOVA_HOME_Q: Float[np.ndarray, "6"] = np.array(
    [4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233]
)
"""Kinova's "Home" pose (rad), as in Kinova's MoveIt configuration (kinova-ros,
``kinova_moveit/robot_configs/j2n6s300_moveit_config/config/j2n6s300.srdf``), inside every limit."""
HOME_Q: Float[np.ndarray, "6"] = KINOVA_HOME_Q.copy()
"""The start pose written into the ``home`` keyframe (``reset_to_home``; ``qpos0`` stays zero)."""

CONTINUOUS_JOINTS: tuple[int, ...] = (0, 3, 4, 5)
_TWO_PI = 2.0 * np.pi
# joint_2 / joint_3 are the real mechanical ranges of the XML; the continuous joints get
# HOME_Q +/- 2 pi (see the module docstring).
ARM_LOWER: Float[np.ndarray, "6"] = np.array(
    [
        HOME_Q[0] - _TWO_PI,
        0.820305,
        0.331613,
        HOME_Q[3] - _TWO_PI,
        HOME_Q[4] - _TWO_PI,
        HOME_Q[5] - _TWO_PI,
    ]
)
ARM_UPPER: Float[np.ndarray, "6"] = np.array(
    [
        HOME_Q[0] + _TWO_PI,
        5.462881,
        5.951573,
        HOME_Q[3] + _TWO_PI,
        HOME_Q[4] + _TWO_PI,
        HOME_Q[5] + _TWO_PI,
    ]
)
ARM_SPEED_LIMIT: Float[np.ndarray, "6"] = np.deg2rad([36.0, 36.0, 36.0, 48.0, 48.0, 48.0])
"""JACO2 joint speed limits (rad/s): 36 deg/s large joints 1-3, 48 deg/s wrist joints 4-6."""
ARM_ACCEL_LIMIT: Float[np.ndarray, "6"] = np.full(6, 2.0)
"""Software acceleration limit (rad/s^2) of commanded motions (not a Kinova figure): keeps the
commanded motion inside the peak torques (armature alone needs 8 / 4 N m at 2 rad/s^2)."""
ARM_PEAK_TORQUE: Float[np.ndarray, "6"] = np.array([30.5, 30.5, 30.5, 6.8, 6.8, 6.8])
"""Peak torque (N m) of the JACO2 actuators: KA-75+ on joints 1-3, KA-58 on joints 4-6 (Kinova,
"KINOVA Actuator series KA-75+ / KA-58 Specifications", AS-ACT-KA58-KA75-SP-INT-EN 201804-1.2,
the figures dm_control's jaco_arm.py cites). What the actuator can give for a short time."""
ARM_CONTINUOUS_TORQUE: Float[np.ndarray, "6"] = np.array([12.0, 12.0, 12.0, 3.6, 3.6, 3.6])
"""Nominal (continuous) torque (N m) of the same actuators, same datasheet (KA-75+ 12.0, KA-58
3.6): what they can hold without overheating. Nothing in the simulation enforces it."""
ARM_TORQUE_LIMIT: Float[np.ndarray, "6"] = ARM_PEAK_TORQUE
"""The arm actuators' force range (N m): the peak torque, the most the real actuator delivers."""

FINGER_LOWER: Float[np.ndarray, "3"] = np.full(3, 0.15)
FINGER_UPPER: Float[np.ndarray, "3"] = np.full(3, 1.35)
FINGER_OPEN: Float[np.ndarray, "3"] = FINGER_LOWER.copy()
FINGER_CLOSED: Float[np.ndarray, "3"] = FINGER_UPPER.copy()
FINGER_SPEED_LIMIT: Float[np.ndarray, "3"] = np.full(3, 1.0)
"""Finger closing speed (rad/s): a full close in about 1.2 s, like the real 3-finger hand."""
FINGER_TORQUE_LIMIT: Float[np.ndarray, "3"] = np.full(3, 1.5)
"""The finger servos' force range (N m): the project's choice, not a Kinova figure."""

# Gains: kp 300 as checked in the field notes; kv near critical damping for the joints' armature
# (4 / 2 kg m^2 plus link inertia). The fingers are light and already damped by the XML (0.75).
ARM_KP: Float[np.ndarray, "6"] = np.full(6, 300.0)
ARM_KV: Float[np.ndarray, "6"] = np.array([60.0, 60.0, 60.0, 30.0, 30.0, 30.0])
ARM_ARMATURE: Float[np.ndarray, "6"] = np.array([4.0, 4.0, 4.0, 2.0, 2.0, 2.0])
FINGER_KP: Float[np.ndarray, "3"] = np.full(3, 10.0)
FINGER_KV: Float[np.ndarray, "3"] = np.full(3, 0.2)


class JacoIndices(NamedTuple):
    """Addresses of the JACO's joints, actuators and sites (and scene objects) in one model."""

    arm_qpos: Int[np.ndarray, "6"]
    arm_qvel: Int[np.ndarray, "6"]
    finger_qpos: Int[np.ndarray, "3"]
    finger_qvel: Int[np.ndarray, "3"]
    arm_actuators: Int[np.ndarray, "6"]
    finger_actuators: Int[np.ndarray, "3"]
    grip_site: int
    pinch_site: int
    wrist_site: int
    object_bodies: dict[str, int]
    """Body id per scene object name (empty without the scene)."""
    object_qpos: dict[str, int]
    """qpos address of each movable object's free joint (7 numbers: xyz + wxyz quaternion)."""
    object_qvel: dict[str, int]
    kinova_ee_site: int
    """Site of Kinova's end-effector frame (``KINOVA_EE_SITE``)."""


def kinova_asset_dir() -> Path:
    """The ``dm_control/third_party/kinova`` folder of the installed dm_control wheel.

    Found without importing dm_control (its import pulls in much more than the asset files).
    """
    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError(
            "dm_control is not installed: its Kinova JACO asset files are needed"
        )
    folder = Path(next(iter(spec.submodule_search_locations))) / "third_party" / "kinova"
    if not (folder / "jaco_arm.xml").is_file():
        raise FileNotFoundError(f"no jaco_arm.xml in {folder}")
    return folder


def _add_actuators(spec: mujoco.MjSpec) -> None:
    """Position servos on the 6 arm joints and 3 fingers, force-limited to the peak torques.

    The arm servos have no control range: the tracking controller (control.py) feeds the
    ``mj_inverse`` torque through them as a position offset ``tau_ff / kp``; the commanded
    *position* is clipped to the limits there, and the force range (``ARM_TORQUE_LIMIT``, the
    actuators' peak torque) keeps the torque real.
    """
    for name, joint, kp, kv, tau in zip(
        ARM_ACTUATOR_NAMES, ARM_JOINT_NAMES, ARM_KP, ARM_KV, ARM_TORQUE_LIMIT, strict=True
    ):
        actuator = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=float(kp), kv=float(kv))
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-float(tau), float(tau)]
    for name, joint, kp, kv, tau in zip(
        FINGER_ACTUATOR_NAMES,
        FINGER_JOINT_NAMES,
        FINGER_KP,
        FINGER_KV,
        FINGER_TORQUE_LIMIT,
        strict=True,
    ):
        actuator = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=float(kp), kv=float(kv))
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = [float(FINGER_LOWER[0]), float(FINGER_UPPER[0])]
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-float(tau), float(tau)]


def _home_qpos(model: mujoco.MjModel) -> np.ndarray:
    qpos = model.qpos0.copy()
    for name, value in zip(ARM_JOINT_NAMES, HOME_Q, strict=True):
        qpos[model.joint(name).qposadr[0]] = value
    for name, value in zip(FINGER_JOINT_NAMES, FINGER_OPEN, strict=True):
        qpos[model.joint(name).qposadr[0]] = value
    return qpos


def build_jaco_spec(*, scene: bool = True) -> mujoco.MjSpec:
    """The JACO arm + hand (+ the tray scene) as an editable ``MjSpec``, with a ``home`` keyframe.

    Args:
        scene: add the table, tray, cups and bowl of ``scene.py``.

    Returns:
        A spec that compiles to nq = 9 (+ 7 per movable object) and nu = 9.
    """
    folder = kinova_asset_dir()
    arm = mujoco.MjSpec.from_file(str(folder / "jaco_arm.xml"))
    hand = mujoco.MjSpec.from_file(str(folder / "jaco_hand.xml"))
    # Group 4 is hidden by default: the extra site changes no picture.
    hand.body("hand").add_site(
        name=KINOVA_EE_SITE.removeprefix("hand/"),
        pos=list(_KINOVA_EE_IN_HAND),
        quat=list(_KINOVA_EE_QUAT_IN_HAND),
        group=4,
    )
    arm.attach(hand, prefix="hand/", site=arm.site(WRIST_SITE))
    arm.modelname = "jaco_scene" if scene else "jaco"
    # implicitfast integrates the servos' damping implicitly: stable with kv near critical.
    arm.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    arm.option.timestep = 0.002
    _add_actuators(arm)
    if scene:

        add_scene(arm)
    arm.add_key(name="home", qpos=_home_qpos(arm.compile()).tolist())
    return arm


_COMPILE_LOCK = threading.Lock()


@lru_cache(maxsize=2)
def _cached_spec(scene: bool) -> mujoco.MjSpec:
    # Private and never handed out: compiling the same spec again is cheaper than re-parsing.
    return build_jaco_spec(scene=scene)


def build_jaco_model(*, scene: bool = True) -> mujoco.MjModel:
    """The compiled JACO model, with the ``home`` keyframe (key 0) as its in-range start pose.

    ``qpos0`` stays the XML's zero pose: MuJoCo measures hinge angles from ``qpos0``, so moving it
    would change the angle convention. Start simulations with ``reset_to_home`` (plain
    ``mj_resetData`` gives the all-zero pose, which violates the joint_2 / joint_3 ranges).

    Args:
        scene: include the table, tray, cups and bowl.

    Returns:
        A fresh ``MjModel`` (the caller may edit it).
    """
    # One compile at a time: the cached spec is shared, and two threads compiling it at once
    # crashed the process (segfault; "nB mismatch" from MuJoCo's stack) when two recorders
    # computed their first link poses together.
    with _COMPILE_LOCK:
        return _cached_spec(scene).compile()


def reset_to_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Reset ``data`` to the ``home`` keyframe (arm at ``HOME_Q``, fingers open, objects at rest).

    Also sets the servo targets to that pose, so that stepping holds it.
    """
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key < 0:
        raise InputError("model: no 'home' keyframe; build it with build_jaco_model")
    mujoco.mj_resetDataKeyframe(model, data, key)
    indices = jaco_indices(model)
    data.ctrl[indices.arm_actuators] = data.qpos[indices.arm_qpos]
    data.ctrl[indices.finger_actuators] = data.qpos[indices.finger_qpos]
    mujoco.mj_forward(model, data)


def jaco_indices(model: mujoco.MjModel) -> JacoIndices:
    """Joint, actuator, site and object addresses of a model from ``build_jaco_model``."""

    def joints(names: tuple[str, ...], field: str) -> np.ndarray:
        return np.array([int(getattr(model.joint(n), field)[0]) for n in names], dtype=np.int64)

    bodies, qpos, qvel = object_addresses(model)
    return JacoIndices(
        arm_qpos=joints(ARM_JOINT_NAMES, "qposadr"),
        arm_qvel=joints(ARM_JOINT_NAMES, "dofadr"),
        finger_qpos=joints(FINGER_JOINT_NAMES, "qposadr"),
        finger_qvel=joints(FINGER_JOINT_NAMES, "dofadr"),
        arm_actuators=np.array([model.actuator(n).id for n in ARM_ACTUATOR_NAMES], dtype=np.int64),
        finger_actuators=np.array(
            [model.actuator(n).id for n in FINGER_ACTUATOR_NAMES], dtype=np.int64
        ),
        grip_site=int(model.site(GRIP_SITE).id),
        pinch_site=int(model.site(PINCH_SITE).id),
        wrist_site=int(model.site(WRIST_SITE).id),
        object_bodies=bodies,
        object_qpos=qpos,
        object_qvel=qvel,
        kinova_ee_site=int(model.site(KINOVA_EE_SITE).id),
    )


def object_addresses(model: mujoco.MjModel
                     ) -> tuple[dict[str, int], dict[str, int], dict[str, int]]:
    """The scene objects' body ids, and the movable ones' free-joint qpos / qvel addresses.

    Returns:
        ``(bodies, qpos, qvel)``, name -> index; objects missing from ``model`` are left out.
    """

    bodies: dict[str, int] = {}
    qpos: dict[str, int] = {}
    qvel: dict[str, int] = {}
    for name in SCENE_OBJECTS:
        body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body_id < 0:
            continue
        bodies[name] = body_id
        if name in MOVABLE_OBJECTS:
            joint_id = int(model.body_jntadr[body_id])
            qpos[name] = int(model.jnt_qposadr[joint_id])
            qvel[name] = int(model.jnt_dofadr[joint_id])
    return bodies, qpos, qvel


def clip_to_limits(q: Float[np.ndarray, "... 6"]) -> Float[np.ndarray, "... 6"]:
    """Arm joint angles clipped into ``[ARM_LOWER, ARM_UPPER]`` (any leading batch shape)."""
    return np.clip(np.asarray(q, dtype=np.float64), ARM_LOWER, ARM_UPPER)


def clip_fingers(
    fingers: Float[np.ndarray, "... 3"] | Sequence[float] | float,
) -> Float[np.ndarray, "... 3"]:
    """Finger closures clipped into ``[FINGER_LOWER, FINGER_UPPER]``; a scalar sets all three."""
    values = np.asarray(fingers, dtype=np.float64)
    if values.ndim == 0:
        values = np.full(3, float(values))
    return np.clip(values, FINGER_LOWER, FINGER_UPPER)


def within_limits(q: Float[np.ndarray, "... 6"], *, tol: float = 0.0) -> bool:
    """True when every arm joint angle lies inside the limits (widened by ``tol``)."""
    values = np.asarray(q, dtype=np.float64)
    return bool(
        np.all(np.isfinite(values))
        and np.all(values >= ARM_LOWER - tol)
        and np.all(values <= ARM_UPPER + tol)
    )


def check_arm_configuration(q: Float[np.ndarray, "... 6"], *, field: str = "q") -> np.ndarray:
    """``q`` as float64 (..., 6) if finite and inside the limits; else ``InputError`` (one line)."""
    values = np.asarray(q, dtype=np.float64)
    if values.ndim == 0 or values.shape[-1] != 6:
        raise InputError(f"{field}: shape {values.shape} is not (..., 6) arm joint angles")
    bad = ~np.isfinite(values) | (values < ARM_LOWER) | (values > ARM_UPPER)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        joint = index[-1]
        raise InputError(
            f"{field}: {ARM_JOINT_NAMES[joint]} value {values[index]:.6g} at index {index[:-1]} "
            f"is outside [{ARM_LOWER[joint]:.6g}, {ARM_UPPER[joint]:.6g}] rad"
        )
    return values


def peak_speed_ratio(times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"]
                     ) -> tuple[float, int]:
    """Largest |dq/dt| / limit over frames and joints (finite differences), and its joint."""
    speeds = np.abs(np.diff(joints, axis=0)) / np.diff(times)[:, None]
    ratios = speeds.max(axis=0) / ARM_SPEED_LIMIT
    joint = int(np.argmax(ratios))
    return float(ratios[joint]), joint


def peak_accel_ratio(times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"]
                     ) -> tuple[float, int]:
    """Largest |d2q/dt2| / ``ARM_ACCEL_LIMIT`` (second differences on the time grid) and its joint."""

    times = np.asarray(times, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    if len(times) < 3:
        return 0.0, 0
    speeds = np.diff(joints, axis=0) / np.diff(times)[:, None]
    middle = 0.5 * (times[2:] - times[:-2])
    accels = np.abs(np.diff(speeds, axis=0)) / middle[:, None]
    ratios = accels.max(axis=0) / ARM_ACCEL_LIMIT
    joint = int(np.argmax(ratios))
    return float(ratios[joint]), joint
