"""N JACOs in one MuJoCo model: one work cell per arm, stepped together (thin stateful shell).

:class:`FleetCell` holds the fleet model (:func:`imfo_runtime.fleet.scene.build_fleet_spec`: every
arm at its base pose, one table and tray) and one :class:`ArmCell` per arm. An ``ArmCell`` is
what the executor drives (:func:`imfo_runtime.execution.executor.task_events` takes it where it
takes a :class:`~imfo_runtime.execution.sim.TraySim`): the same attributes, in the arm's own
frame (IK, grasp and place poses are the robot frame's), its own servo on its own actuators.

Stepping together. Each arm's program (its executor) runs in a thread of its own, but only one
runs at a time: :meth:`FleetCell.run` hands a baton to each arm in turn; the arm computes until it
has written its actuator inputs for the next physics step (``ArmCell.step``), hands the baton
back, and the cell makes that ONE ``mj_step`` for all arms. So the arms move concurrently in the
one model (their contacts are MuJoCo's), the run is deterministic (no two programs ever run at
once; the order is fixed), and the executor's code is used as it is. A waiting arm
(:meth:`ArmCell.idle`) keeps its last actuator inputs, i.e. holds its pose.

Per physics step the cell counts arm-arm contacts (:func:`imfo_runtime.fleet.scene.arm_arm_contacts`)
and calls the step watchers (zone bookkeeping, failures) of whoever runs the fleet.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.targets import GRASP_OF_OBJECT, GRIP_STANDOFF
from imfo_runtime.errors import InputError
from imfo_runtime.execution.sim import (
    GraspPlan,
    PlannedSteps,
    passthrough_commands,
    place_grip_pose,
    pregrasp_point,
)
from imfo_runtime.fleet.extras import (
    check_extras,
    fleet_grasp_target,
    object_role,
    shelf_spot,
    tray_slot,
)
from imfo_runtime.fleet.scene import (
    RobotBase,
    arm_arm_contacts,
    arm_geoms,
    arm_indices,
    build_fleet_spec,
    check_bases,
    check_spots,
)
from imfo_runtime.robot import (
    ARM_ACCEL_LIMIT,
    ARM_KP,
    ARM_SPEED_LIMIT,
    CONTINUOUS_JOINTS,
    FINGER_LOWER,
    FINGER_SPEED_LIMIT,
    FINGER_UPPER,
    HOME_Q,
    MOVABLE_OBJECTS,
    SCENE_OBJECTS,
    JacoIndices,
    JacoServo,
    ServoCommand,
    check_arm_configuration,
)

__all__ = ["ArmCell", "ArmStopped", "ContactLog", "FleetCell"]



# -- the lockstep's baton: each arm program runs in a thread of its own; only the one holding
# the baton runs (the cell releases ``go``, the program computes up to its next physics step
# and releases ``back``)
class ArmStopped(BaseException):
    """Raised inside an arm's program when the fleet stops it (a failure, or the run's end).

    A ``BaseException``: the executor's ``except Exception`` handlers must not swallow it.
    """


class _Baton:
    """One arm program's thread and the two semaphores the cell and it hand the baton with."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.go = threading.Semaphore(0)
        self.back = threading.Semaphore(0)
        self.thread: threading.Thread | None = None
        self.done = False
        self.error: BaseException | None = None
        self.stop = False


def _run_program(program, arm, baton: _Baton) -> None:
    """An arm thread: wait for the baton, run the program, hand the baton back at the end."""
    try:
        baton.go.acquire()
        if not baton.stop:
            program(arm)
    except ArmStopped:
        pass
    except BaseException as exc:  # handed to the cell's thread, which raises it
        baton.error = exc
    finally:
        baton.done = True
        baton.back.release()


@dataclass
class ContactLog:
    """Arm-arm contacts seen while stepping: steps in contact, separate episodes, the first ones."""

    steps: int = 0
    episodes: int = 0
    first: tuple = ()
    touching: bool = False

    def update(self, contacts: list, t: float) -> None:
        """Account one physics step's contacts (``fleet.scene.arm_arm_contacts``)."""
        if contacts:
            self.steps += 1
            if not self.touching:
                self.episodes += 1
                if len(self.first) < 5:
                    self.first = (*self.first, (round(t, 3), contacts[0]._asdict()))
        self.touching = bool(contacts)


class ArmCell:
    """One arm of a fleet as the executor's work cell (the TraySim interface, robot frame)."""

    def __init__(self, fleet: FleetCell, base: RobotBase, *, grip_standoff: float,
                 finger_closure: float) -> None:
        self.fleet = fleet
        self.base = base
        self.name = base.name
        self.data = fleet.data
        # The executor looks hand parts up by their one-arm names (the grasp observer's fingers):
        # it gets a model with every id of the fleet model in which this arm's bodies are bare.
        self.model = fleet.named_model(base.name)
        self.indices = arm_indices(fleet.model, base.prefix)
        self.geoms = arm_geoms(fleet.model, base.prefix)
        self.speed_limit = np.asarray(ARM_SPEED_LIMIT, dtype=float)
        self.accel_limit = np.asarray(ARM_ACCEL_LIMIT, dtype=float)
        self.continuous = np.zeros(6, dtype=bool)
        self.continuous[list(CONTINUOUS_JOINTS)] = True
        self.grasp_of_object = {name: GRASP_OF_OBJECT[object_role(name)]
                                for name in (*GRASP_OF_OBJECT, *fleet.extra)}
        self.roles: dict[str, str] = {}
        """Executor name -> the body it means now (``{"cup_2": "cup_3"}``: an extra object runs
        under its role's name); empty: every name is its own body."""
        self.grip_standoff = float(grip_standoff)
        self.finger_closure = float(finger_closure)
        self.dt = float(fleet.model.opt.timestep)
        self._rotation = base.rotation
        self._no_flags = np.zeros(6, dtype=bool)
        self.servo = _arm_servo(fleet.model, self.data, self.indices)
        self._baton: _Baton | None = None
        self.path: np.ndarray | None = None
        """(K, 6) joints the arm is commanded through from now on (None: not known yet)."""
        self.path_k = 0
        """Index in :attr:`path` of the next joints to be commanded (the look-ahead's place)."""
        self.kinematics_data: mujoco.MjData | None = None
        """Scratch state for forward kinematics off the simulation (``zones.hand_points``)."""
        self.before_motion: Callable[[ArmCell, np.ndarray], None] | None = None
        """Called with a motion's (K, 6) joint path before its first command (the fleet's zone
        gate may hold the arm there, at rest)."""

    # -- state (robot frame) ----------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulation time (s), shared by the fleet."""
        return float(self.data.time)

    @property
    def arm_q(self) -> Float[np.ndarray, "6"]:
        """Measured arm joint angles."""
        return self.data.qpos[self.indices.arm_qpos].copy()

    @property
    def arm_qd(self) -> Float[np.ndarray, "6"]:
        """Measured arm joint speeds."""
        return self.data.qvel[self.indices.arm_qvel].copy()

    @property
    def fingers(self) -> Float[np.ndarray, "3"]:
        """Measured finger angles."""
        return self.data.qpos[self.indices.finger_qpos].copy()

    @property
    def grip_position(self) -> Float[np.ndarray, "3"]:
        """Grip-site position in this robot's frame."""
        return self.base.to_robot(self.data.site_xpos[self.indices.grip_site])

    @property
    def grip_rotation(self) -> Float[np.ndarray, "3 3"]:
        """Grip-site orientation in this robot's frame."""
        return self._rotation.T @ self.data.site_xmat[self.indices.grip_site].reshape(3, 3)

    def body_of(self, name: str) -> str:
        """The body an executor name means now (:attr:`roles`)."""
        return self.roles.get(name, name)

    def object_position(self, name: str) -> Float[np.ndarray, "3"]:
        """An object's body origin in the WORLD frame (the executor compares it with the
        world's tray slots); ``name`` as the executor says it (:attr:`roles`)."""
        return self.data.xpos[self.indices.object_bodies[self.body_of(name)]].copy()

    def object_body(self, name: str) -> int:
        """Body id of a scene object (``name`` as the executor says it)."""
        return int(self.indices.object_bodies[self.body_of(name)])

    def displace_object(self, name: str, delta: Float[np.ndarray, "3"]) -> None:
        """Move an object by ``delta`` (m, world frame) at once (a bump), at rest."""
        self.fleet.displace_object(self.body_of(name), delta)

    def tracking_error(self) -> float:
        """Largest |measured - commanded| arm joint angle now (rad)."""
        return float(np.max(np.abs(self.arm_q - self.servo.command.q)))

    # -- motion -----------------------------------------------------------------------------
    def step(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray,
             *, fingers: np.ndarray | float | None):
        """Write this arm's servo inputs, then wait for the fleet's physics step."""
        command = self.servo.apply(q_ref, qd_ref, qdd_ref, fingers=fingers)
        self.idle()
        return command

    def step_planned(self, planned: PlannedSteps, k: int, *,
                     fingers: np.ndarray | float | None) -> None:
        """Physics step ``k`` of pre-computed pass-through commands (as ``TraySim.step_planned``:
        the same actuator inputs as the servo's ``apply``)."""
        previous = self.servo.command
        if fingers is None:
            finger_cmd = previous.fingers
        else:
            target = np.clip(np.broadcast_to(np.asarray(fingers, dtype=float), (3,)),
                             FINGER_LOWER, FINGER_UPPER)
            limit = FINGER_SPEED_LIMIT * self.dt
            finger_cmd = previous.fingers + np.clip(target - previous.fingers, -limit, limit)
        self.path_k = k + 1  # planned and the recorded path come from one plan_steps call
        command = ServoCommand(planned.q[k], planned.qd[k], planned.qdd[k], finger_cmd,
                               planned.step_velocity[k], self._no_flags, self._no_flags)
        offset = self.servo.kv_over_kp * command.qd
        if self.servo.feedforward:
            offset = offset + self.servo.feedforward_torque(command) / ARM_KP
        self.data.ctrl[self.indices.arm_actuators] = command.q + offset
        self.data.ctrl[self.indices.finger_actuators] = command.fingers
        self.servo.command = command
        self.idle()

    def plan_steps(self, q_ref: np.ndarray, qd_ref: np.ndarray,
                   qdd_ref: np.ndarray) -> PlannedSteps:
        """Pass-through commands for a reference starting after the servo's last command
        (``before_motion`` is called with ``q_ref`` first; the path is kept for look-ahead)."""
        q_ref = np.asarray(q_ref, dtype=float)
        self.expect_path(q_ref)
        if self.before_motion is not None:
            self.before_motion(self, q_ref)
        command = self.servo.command
        return passthrough_commands(command.q, command.step_velocity, q_ref, qd_ref, qdd_ref,
                                    dt=self.dt)

    def expect_path(self, q_path: np.ndarray | None) -> None:
        """Record the (K, 6) joints the arm will be commanded through next (None: unknown)."""
        self.path = None if q_path is None else np.asarray(q_path, dtype=float).reshape(-1, 6)
        self.path_k = 0

    def remaining_path(self) -> np.ndarray | None:
        """The recorded path's joints not yet commanded, with the last command first (None:
        no path recorded)."""
        if self.path is None:
            return None
        rest = self.path[min(self.path_k, len(self.path)):]
        return np.vstack([self.servo.command.q[None, :], rest])

    def hold(self, seconds: float, *, fingers: np.ndarray | float | None = None) -> None:
        """Keep the last commanded arm pose for ``seconds`` (fingers to ``fingers`` if given)."""
        q = self.servo.command.q.copy()
        zeros = np.zeros(6)
        for _ in range(int(round(seconds / self.dt))):
            self.step(q, zeros, zeros, fingers=fingers)

    def idle(self) -> None:
        """Let one physics step pass with this arm's actuator inputs as they are.

        Inside :meth:`FleetCell.run` it hands the baton back and waits for the next turn
        (raising :class:`ArmStopped` if the arm was stopped meanwhile); outside a run (a caller
        driving one arm directly) it steps the model itself.
        """
        baton = self._baton
        if baton is None:
            mujoco.mj_step(self.fleet.model, self.data)
            self.fleet.after_step()
            return
        baton.back.release()
        baton.go.acquire()
        if baton.stop:
            raise ArmStopped(self.name)

    # -- scene geometry (robot frame) -------------------------------------------------------
    def grasp_plan(self, name: str, *, grasp_id: int | None = None) -> GraspPlan:
        """The hand pose that grasps ``name`` where it stands now, in this robot's frame."""
        grasp_id = int(self.grasp_of_object[name] if grasp_id is None else grasp_id)
        target = fleet_grasp_target(self.fleet.model, self.data, self.body_of(name), grasp_id,
                                    standoff=self.grip_standoff)
        rotation = self._rotation.T @ target.rotation
        position = self.base.to_robot(target.position)
        return GraspPlan(name, grasp_id, rotation, position, pregrasp_point(position, rotation),
                         np.full(3, self.finger_closure))

    def place_point(self, name: str, *, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        """Grip-site pose (robot frame) that sets the held object on its tray slot.

        As ``TraySim.place_point``: the object's offset in the hand is measured now; the hand
        turns about the vertical by the change of bearing, seen from THIS robot's base, from
        the object to its slot (the demonstrations' ``place_turn`` for the one-arm robot).
        """
        held = self.base.to_robot(self.object_position(name))
        slot = self.base.to_robot(self.fleet.slots[self.body_of(name)])
        turn = float(np.arctan2(slot[1], slot[0]) - np.arctan2(held[1], held[0]))
        turn = (turn + np.pi) % (2.0 * np.pi) - np.pi
        return place_grip_pose(slot=slot, turn=turn, grip_position=self.grip_position,
                               grip_rotation=self.grip_rotation, object_position=held,
                               clearance=clearance)


def _arm_servo(model: mujoco.MjModel, data: mujoco.MjData, indices: JacoIndices) -> JacoServo:
    """The robot area's ``JacoServo`` on one arm of a fleet model (its own, prefixed actuators)."""
    return JacoServo(model, data, feedforward=True, indices=indices)


class FleetCell:
    """The fleet model, its arms and the lockstep that runs their programs (module docstring).

    Args:
        bases: one ``fleet.scene.RobotBase`` per arm.
        object_spots: world (x, y[, yaw]) start spots of the cups and the bowl (default: the
            one-arm scene's); ``reset_objects(spots=...)`` moves them for later trays.
        grip_standoff, finger_closure: as ``TraySim``'s.
        sleep: MuJoCo island sleeping for objects at rest (as ``TraySim``).
        rest: robot -> the arm joints it starts from and parks at (default ``HOME_Q``).
        extra: ``fleet.extras.EXTRA_OBJECTS`` in the model (the tray lengthened, a serving
            shelf they start on); none: the three-object fleet model.
    """

    def __init__(self, bases: Sequence[RobotBase], *, object_spots: dict[str, tuple[float, ...]] | None = None,
                 grip_standoff: float | None = None, finger_closure: float = 1.35,
                 sleep: bool = True, rest: dict[str, np.ndarray] | None = None,
                 extra: Sequence[str] = ()) -> None:
        self.bases = check_bases(bases)
        self.extra = check_extras(extra)
        self.object_spots = {name: (*SCENE_OBJECTS[name].position[:2], SCENE_OBJECTS[name].yaw)
                             for name in MOVABLE_OBJECTS}
        self.object_spots.update({name: shelf_spot(name, self.extra) for name in self.extra})
        self.object_spots.update(check_spots(object_spots))
        self.slots = {name: tray_slot(name) for name in (*MOVABLE_OBJECTS, *self.extra)}
        """World tray slot of every object of the model."""
        self._sleep = sleep
        self.model = self._compile(build_fleet_spec(self.bases, object_spots=self.object_spots,
                                                    extra=self.extra))
        self.data = mujoco.MjData(self.model)
        self._named: dict[str, mujoco.MjModel] = {}
        standoff = float(GRIP_STANDOFF if grip_standoff is None else grip_standoff)
        self.arms = {base.name: ArmCell(self, base, grip_standoff=standoff,
                                        finger_closure=finger_closure) for base in self.bases}
        for name, q in (rest or {}).items():
            if name not in self.arms:
                raise InputError(f"fleet: field 'rest' key {name!r} is not one of "
                                 f"{sorted(self.arms)}")
            self.arms[name].rest_q = check_arm_configuration(q, field=f"rest[{name!r}]")
        for arm in self.arms.values():
            if not hasattr(arm, "rest_q"):
                arm.rest_q = np.asarray(HOME_Q, dtype=float).copy()
        self._owner = np.full(self.model.ngeom, -1, dtype=np.int64)
        for k, arm in enumerate(self.arms.values()):
            self._owner[sorted(arm.geoms)] = k
        self.contacts = ContactLog()
        self.watchers: list[Callable[[FleetCell], None]] = []
        self.action_floors: dict[tuple[str, tuple[str, str] | None, tuple[str, str]], float] = {}
        """(robot, the step before or None at a batch's start, (kind, object)) -> seconds the
        executor needed for it at its fastest, measured (a fitted path the JACO's limits
        stretched); the planner's floors are raised to these (``fleet.plan.robot_work``).
        Kept across :meth:`reset`: the same cell, the same motions."""
        self.reset()

    def _compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        model = spec.compile()
        if self._sleep:
            model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        return model

    def named_model(self, name: str) -> mujoco.MjModel:
        """The fleet model with arm ``name``'s bodies under their one-arm names (same ids)."""
        if name not in self._named:
            model = self._compile(build_fleet_spec(self.bases, object_spots=self.object_spots,
                                                   bare=name, extra=self.extra))
            same = (model.ngeom == self.model.ngeom and model.nbody == self.model.nbody
                    and np.array_equal(model.geom_bodyid, self.model.geom_bodyid)
                    and np.array_equal(model.body_parentid, self.model.body_parentid))
            if not same:
                raise RuntimeError(f"fleet: the bare-named model of {name!r} differs in structure")
            self._named[name] = model
        return self._named[name]

    def serving_spot(self, name: str) -> tuple[float, float, float]:
        """World (x, y, yaw) of ``name``'s place on the serving shelf (``fleet.extras``)."""
        return shelf_spot(name, self.extra)

    # -- state -------------------------------------------------------------------------------
    def reset(self, *, spots: dict[str, tuple[float, ...]] | None = None,
              object_offsets: dict[str, tuple[float, float]] | None = None) -> None:
        """Every arm at its rest pose (servo targets there), fingers open, objects on their
        spots."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        for arm in self.arms.values():
            self.data.qpos[arm.indices.arm_qpos] = arm.rest_q
            self.data.ctrl[arm.indices.arm_actuators] = self.data.qpos[arm.indices.arm_qpos]
            self.data.ctrl[arm.indices.finger_actuators] = self.data.qpos[arm.indices.finger_qpos]
        self.reset_objects(spots=spots, object_offsets=object_offsets)
        for arm in self.arms.values():
            arm.servo = _arm_servo(self.model, self.data, arm.indices)
        self.contacts = ContactLog()

    def reset_objects(self, *, spots: dict[str, tuple[float, ...]] | None = None,
                      object_offsets: dict[str, tuple[float, float]] | None = None) -> None:
        """Put the cups and the bowl at rest on their spots (a new tray's set).

        Args:
            spots: {object: (x, y[, yaw])} (world) replacing the cell's spots from now on.
            object_offsets: planar (dx, dy) added to the spots for this reset only.
        """
        if spots is not None:
            self.object_spots = {**self.object_spots, **check_spots(spots)}
        offsets = object_offsets or {}
        for name, spot in self.object_spots.items():
            self.place_object(name, spot, offset=offsets.get(name, (0.0, 0.0)), forward=False)
        mujoco.mj_forward(self.model, self.data)

    def place_object(self, name: str, spot: tuple[float, ...], *,
                     offset: tuple[float, float] = (0.0, 0.0), forward: bool = True) -> None:
        """Set object ``name`` down at rest at ``spot`` (x, y[, yaw]) + ``offset`` (a handover)."""
        x, y, yaw = check_spots({name: spot})[name]
        indices = next(iter(self.arms.values())).indices
        adr, vadr = indices.object_qpos[name], indices.object_qvel[name]
        self.data.qpos[adr:adr + 3] = [x + offset[0], y + offset[1], 0.0]
        self.data.qpos[adr + 3:adr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        self.data.qvel[vadr:vadr + 6] = 0.0
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def displace_object(self, name: str, delta: Float[np.ndarray, "3"]) -> None:
        """Move an object by ``delta`` (m, world) at once, at rest."""
        indices = next(iter(self.arms.values())).indices
        if name not in indices.object_qpos:
            raise InputError(f"object {name!r} is not one of {sorted(indices.object_qpos)}")
        adr, vadr = indices.object_qpos[name], indices.object_qvel[name]
        self.data.qpos[adr:adr + 3] += np.asarray(delta, dtype=float)
        self.data.qvel[vadr:vadr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    def object_position(self, name: str) -> Float[np.ndarray, "3"]:
        """An object's body origin (world)."""
        return self.data.body(name).xpos.copy()

    # -- stepping -----------------------------------------------------------------------------
    def arm_contacts_now(self) -> list:
        """The arm-arm contacts of the current state (``robot.ArmContact`` list)."""
        count = self.data.ncon
        if count == 0:
            return []
        geoms = self.data.contact.geom[:count]
        a, b = self._owner[geoms[:, 0]], self._owner[geoms[:, 1]]
        if not np.any((a >= 0) & (b >= 0) & (a != b)):
            return []
        return arm_arm_contacts(self.model, self.data,
                                {name: arm.geoms for name, arm in self.arms.items()})

    def after_step(self) -> None:
        """Bookkeeping after each physics step: contacts, then the watchers."""
        self.contacts.update(self.arm_contacts_now(), self.time)
        for watcher in self.watchers:
            watcher(self)

    def run(self, programs: dict[str, Callable[[ArmCell], None]], *,
            until: Callable[[FleetCell], bool] | None = None, max_time: float = 600.0) -> None:
        """Run each arm's program (``program(arm)``) concurrently until all have returned.

        Each round every running program gets the baton in the order of ``programs`` and
        computes up to its next physics step; then the model makes that one step. Arms without
        a program hold their pose. ``until`` (checked after every step) ends the run early;
        every program still running is then stopped (:class:`ArmStopped` inside it).
        ``max_time`` (s of simulated time from now) bounds the run.

        Raises:
            whatever a program raised (other than ArmStopped), after stopping the others.
        """
        batons = {name: _Baton(name) for name in programs}
        for name, program in programs.items():
            baton = batons[name]
            self.arms[name]._baton = baton
            baton.thread = threading.Thread(target=_run_program,
                                            args=(program, self.arms[name], baton),
                                            name=f"fleet-{name}", daemon=True)
            baton.thread.start()
        end = self.time + max_time
        try:
            while True:
                for baton in batons.values():
                    if not baton.done:
                        baton.go.release()
                        baton.back.acquire()
                        if baton.error is not None:
                            raise baton.error
                if all(b.done for b in batons.values()):
                    break
                mujoco.mj_step(self.model, self.data)
                self.after_step()
                if (until is not None and until(self)) or self.time >= end:
                    break
        finally:
            for baton in batons.values():
                if not baton.done:
                    baton.stop = True
                    baton.go.release()
                    baton.back.acquire()
                if baton.thread is not None:
                    baton.thread.join(timeout=5.0)
                self.arms[baton.name]._baton = None

    def stop_arm(self, name: str) -> None:
        """Make arm ``name``'s running program stop at its next physics step (a failure)."""
        baton = self.arms[name]._baton
        if baton is not None:
            baton.stop = True
