"""A fleet robot process's own MuJoCo world: its arm, the shared table, tray and objects, and the
other arms mirrored from their signed world states (thin stateful shell over ``fleet.cell``).

The world is the fleet model (:class:`~imfo_runtime.fleet.cell.FleetCell`: every arm of the
layout at its base, one table and tray, the objects); only this robot's arm is actuated, by the
project's executor (:func:`~imfo_runtime.execution.executor.task_events` on its
:class:`~imfo_runtime.fleet.cell.ArmCell`). After every physics step (:meth:`RobotWorld.tick`,
a watcher of the cell):

- **the other arms** are set, joints and fingers, to their robots' states interpolated at this
  world's tray time (``mirror.MirrorBook``); kinematic: MuJoCo moves nothing of them, but their
  geoms collide with this arm and the objects, and arm-arm contacts are counted
  (``FleetCell.contacts``);
- **the objects** follow their authority (``mirror.object_authority``): one held by another
  robot is set to the pose in that robot's hand; one set down by another robot is put where
  that robot's world has it when it changes hands (a release); one this robot holds is
  simulated here (the grasp is MuJoCo's) and published;
- **conflicts** are counted: ``double_claim`` (this robot takes an object another live robot
  holds, or sees another take one it holds), ``knocked_here`` (an object whose authority is
  another robot moved more than ``execution.outcome.KNOCK_DISTANCE`` in this world: put back,
  unless this robot's own arm touches it, which makes this robot its authority: ``adopted``);
- **the world is paced** to the tray clock: it never runs ahead of ``TrayClock.now()``; how
  far it fell behind is kept (``lag``);
- **its state is published** every ``publish_period`` tray seconds (``FleetWorldState``: arm,
  held objects, the objects it set down or moved last).

Nothing here touches the bus itself: publishing is the ``publish`` callable given.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.execution.outcome import KNOCK_DISTANCE, object_outcomes, tilt_of
from imfo_runtime.execution.task import TRAY_ORDER
from imfo_runtime.fleet.cell import ArmCell, ArmStopped, FleetCell
from imfo_runtime.fleet.nodes.messages import FleetWorldState, ObjectReport, TrayClock
from imfo_runtime.fleet.nodes.mirror import Authority, MirrorBook, object_authority
from imfo_runtime.fleet.plan import fleet_setup, tray_spots
from imfo_runtime.fleet.scene import fleet_layout, station_spots

__all__ = ["CONFLICT_KINDS", "RobotWorld"]

CONFLICT_KINDS = ("double_claim", "knocked_here", "adopted")
MIRROR_STEPS = 5
"""Physics steps between two updates of the mirrored arms and objects (10 ms of simulated
time: the peers publish every 40 ms; the update costs about twice a physics step)."""
KNOCK_CHECK_STEPS = 10
"""Physics steps between two knock checks (20 ms of simulated time)."""
PACE_SLACK = 0.02
"""Tray seconds the world may run ahead of the tray clock before it sleeps."""


class RobotWorld:
    """One robot's MuJoCo world in a fleet process (module docstring).

    Args:
        robot: this robot's name (one of ``robots``).
        robots: every robot of the fleet, in layout order (``r0`` .. ``r<n-1>``).
        layout: ``fleet.scene.FLEET_LAYOUTS`` name of their bases.
        publish: called with each :class:`FleetWorldState` to send.
        publish_period: tray seconds between two states sent.
        reproducer: the executor's reproducer (``sides``: the side robot's rest pose).

    Raises:
        InputError: ``robot`` not in ``robots``, or ``robots`` not the layout's names.
    """

    def __init__(self, robot: str, robots: Sequence[str], *, layout: str = "ring",
                 publish: Callable[[FleetWorldState], None] | None = None,
                 publish_period: float = 0.04, reproducer: Any = None) -> None:
        bases = fleet_layout(len(robots), layout)
        names = tuple(b.name for b in bases)
        if tuple(robots) != names:
            raise InputError(f"fleet robot: robots {list(robots)!r}: the MuJoCo plant lays out "
                             f"{list(names)} ({layout!r} layout); name the robots so")
        if robot not in names:
            raise InputError(f"fleet robot: robot {robot!r} is not one of {list(names)}")
        self.robot = robot
        # the in-process fleet's cell for the layout: a side robot rests at the start of its
        # demonstrated reach (``fleet.plan.ready_poses``, from the reproducer)
        self.cell: FleetCell = fleet_setup(len(robots), layout, reproducer=reproducer,
                                           objects=TRAY_ORDER)[0]
        self.arm: ArmCell = self.cell.arms[robot]
        self.mirror = MirrorBook(robot)
        self.publish = publish
        self.publish_period = float(publish_period)
        self.clock: TrayClock | None = None
        self.task_id: str | None = None
        self.offset = 0.0
        """``data.time`` at tray time 0 (the world's tray time is ``data.time - offset``)."""
        self.stop = threading.Event()
        self.lag = 0.0
        """Most tray seconds the world fell behind the tray clock (a slow machine)."""
        self.steps = 0
        self.conflicts = dict.fromkeys(CONFLICT_KINDS, 0)
        self.conflict_log: list[dict[str, Any]] = []
        self.mine: dict[str, ObjectReport] = {}
        """Objects this robot is the authority for."""
        self.baseline: dict[str, ObjectReport] = {}
        """The tray's set-out (every object at its robot's station; authority "")."""
        self._claims: set[tuple[str, str]] = set()
        self._next_publish = 0.0
        self._run_start = self._last_step = (time.perf_counter(), 0.0)
        self.slept = 0.0
        """Wall seconds the world waited for the tray clock (it was ahead)."""
        self._lock = threading.Lock()
        model = self.cell.model
        self._my_geoms = np.zeros(model.ngeom, dtype=bool)
        self._my_geoms[sorted(self.arm.geoms)] = True
        self._object_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        self.objects = tuple(self.arm.indices.object_qpos)
        for k, name in enumerate(self.objects):
            body = self.arm.indices.object_bodies[name]
            self._object_of_geom[model.geom_bodyid == body] = k
        self.cell.watchers.append(self._after_step)

    # -- the task -----------------------------------------------------------------------------
    def start_task(self, task_id: str, clock: TrayClock,
                   assignment: Mapping[str, Sequence[str]]) -> None:
        """Set the tray out for ``task_id`` (each object at the station of the robot it is
        assigned to: every process sets out the same) and wait for the tray clock's start."""
        self.cell.reset(spots=tray_spots(self.cell, {r: tuple(o) for r, o in assignment.items()
                                                     if r in self.cell.arms}))
        self.task_id, self.clock = task_id, clock
        self.mine, self._claims = {}, set()
        self.mirror.forget()
        self.baseline = {name: ObjectReport(self.pose(name), False, float("-inf"))
                         for name in self.objects}
        while not self.stop.is_set() and clock.now() < 0.0:
            time.sleep(min(0.01, -clock.now() / clock.scale))
        self.offset = self.cell.time - max(clock.now(), 0.0)
        self._next_publish = self.tray_time
        self._run_start = self._last_step = (time.perf_counter(), self.cell.time)
        self.slept = 0.0

    @property
    def tray_time(self) -> float:
        """This world's time on the tray clock (s)."""
        return self.cell.time - self.offset

    def pose(self, name: str) -> tuple[float, float, float, float, float, float, float]:
        """Object ``name``'s pose in this world (x, y, z, qw, qx, qy, qz)."""
        adr = self.arm.indices.object_qpos[name]
        values = self.cell.data.qpos[adr:adr + 7]
        return (float(values[0]), float(values[1]), float(values[2]), float(values[3]),
                float(values[4]), float(values[5]), float(values[6]))

    def station_spot(self, name: str) -> tuple[float, float, float]:
        """World (x, y, yaw) of ``name``'s spot at this robot's station."""
        return station_spots(self.arm.base, objects=(name,))[name]

    # -- authority ------------------------------------------------------------------------------
    def authorities(self) -> dict[str, Authority]:
        """Each object's authority now (``mirror.object_authority`` over the peers' latest
        reports, this robot's own and the set-out)."""
        latest = self.mirror.latest()
        reports: dict[str, Mapping[str, ObjectReport]] = {
            robot: state.objects for robot, state in latest.items()}
        with self._lock:
            reports[self.robot] = dict(self.mine)
        reports[""] = self.baseline
        fresh = set(self.mirror.fresh()) | {self.robot, ""}
        return object_authority(reports, fresh=frozenset(fresh))

    def claim(self, name: str) -> None:
        """This robot takes ``name`` in its hand (a grasp starts): it simulates it from now on;
        another live robot holding it is a ``double_claim``."""
        for robot, state in self.mirror.latest().items():
            report = state.objects.get(name)
            if report is not None and report.held and robot in self.mirror.fresh():
                self._conflict("double_claim", name, robot=robot)
        with self._lock:
            self.mine[name] = ObjectReport(self.pose(name), True, self.tray_time)

    def release(self, name: str) -> None:
        """This robot set ``name`` down (its place ended): its pose here is the agreed one."""
        with self._lock:
            self.mine[name] = ObjectReport(self.pose(name), False, self.tray_time)

    def hand_over(self, name: str) -> bool:
        """Bring ``name`` to this robot's station (a handover: it was given to this robot after
        another dropped out) unless it stands there already; returns True when it was moved."""
        spot = self.station_spot(name)
        if np.linalg.norm(np.asarray(self.pose(name)[:2]) - spot[:2]) <= 0.01:
            return False
        self.cell.place_object(name, spot)
        with self._lock:
            self.mine[name] = ObjectReport(self.pose(name), False, self.tray_time)
        return True

    def _conflict(self, kind: str, name: str, **detail: Any) -> None:
        self.conflicts[kind] += 1
        if len(self.conflict_log) < 20:
            self.conflict_log.append({"kind": kind, "object": name,
                                      "tray_time": round(self.tray_time, 3), **detail})

    # -- stepping -----------------------------------------------------------------------------
    def idle(self) -> None:
        """One physics step with this arm holding its commanded pose."""
        self.arm.idle()

    def _after_step(self, _cell: FleetCell) -> None:
        """The cell's watcher: mirror, check, publish, pace (module docstring)."""
        if self.stop.is_set():
            raise ArmStopped(self.robot)
        self.steps += 1
        now = self.tray_time
        if self.steps % MIRROR_STEPS == 0:
            self._mirror_arms(now)
            authority = self.authorities()
            self._follow_objects(authority, now)
            if self.steps % KNOCK_CHECK_STEPS == 0:
                self._check_knocks(authority)
        if now >= self._next_publish:
            self._next_publish = now + self.publish_period
            self.publish_state()
        self._pace(now)
        self._last_step = (time.perf_counter(), self.cell.time)

    def _mirror_arms(self, now: float) -> None:
        data = self.cell.data
        for robot in self.mirror.peers():
            arm = self.cell.arms.get(robot)
            seen = self.mirror.arm_at(robot, now)
            if arm is None or seen is None:
                continue
            ids = arm.indices
            data.qpos[ids.arm_qpos] = seen.q
            data.qvel[ids.arm_qvel] = seen.qd
            data.qpos[ids.finger_qpos] = seen.fingers
            data.qvel[ids.finger_qvel] = 0.0
            data.ctrl[ids.arm_actuators] = seen.q
            data.ctrl[ids.finger_actuators] = seen.fingers

    def _set_pose(self, name: str, pose: Float[np.ndarray, "7"] | Sequence[float]) -> None:
        ids = self.arm.indices
        adr, vadr = ids.object_qpos[name], ids.object_qvel[name]
        self.cell.data.qpos[adr:adr + 7] = pose
        self.cell.data.qvel[vadr:vadr + 6] = 0.0

    def _follow_objects(self, authority: Mapping[str, Authority], now: float) -> None:
        mine = self.mine
        for name, who in authority.items():
            if who.robot in (self.robot, "") or who.orphan or who.report is None:
                continue
            if name in mine and mine[name].held:
                self._conflict_once(name, who.robot)
                continue
            if who.report.held:
                seen = self.mirror.arm_at(who.robot, now)
                if seen is not None and name in seen.held:
                    self._set_pose(name, seen.held[name])
                continue
            # set down by another robot: its pose is the agreed one (taken once, at the change)
            if name in mine:
                with self._lock:
                    mine.pop(name, None)
            key = (name, f"{who.robot}@{who.report.since:.6f}")
            if key not in self._claims:
                self._claims.add(key)
                self._set_pose(name, who.report.pose)

    def _conflict_once(self, name: str, robot: str) -> None:
        key = (name, f"double:{robot}")
        if key not in self._claims:
            self._claims.add(key)
            self._conflict("double_claim", name, robot=robot)

    def _touching_my_arm(self) -> set[str]:
        data = self.cell.data
        count = data.ncon
        if count == 0:
            return set()
        geoms = data.contact.geom[:count]
        out = set()
        for a, b in geoms:
            for mine, other in ((a, b), (b, a)):
                if self._my_geoms[mine] and self._object_of_geom[other] >= 0:
                    out.add(self.objects[self._object_of_geom[other]])
        return out

    def _check_knocks(self, authority: Mapping[str, Authority]) -> None:
        touching: set[str] | None = None
        for name, who in authority.items():
            if who.robot == self.robot or who.orphan or who.report is None or who.report.held:
                continue
            here = np.asarray(self.pose(name))
            agreed = np.asarray(who.report.pose)
            moved = float(np.linalg.norm(here[:3] - agreed[:3]))
            if moved <= KNOCK_DISTANCE:
                continue
            self._conflict("knocked_here", name, authority=who.robot or "set-out",
                           moved=round(moved, 4), tilt=round(tilt_of(here[3:]), 3))
            if touching is None:
                touching = self._touching_my_arm()
            if name in touching:  # this arm moved it: this world is its authority now
                self._conflict("adopted", name, authority=who.robot or "set-out")
                with self._lock:
                    self.mine[name] = ObjectReport(self.pose(name), False, self.tray_time)
            else:  # a mirrored arm or object moved it here, not in its authority's world
                self._set_pose(name, agreed)

    def _pace(self, now: float) -> None:
        clock = self.clock
        if clock is None:
            return
        ahead = now - clock.now()
        if ahead > PACE_SLACK:
            time.sleep(ahead / clock.scale)
            self.slept += ahead / clock.scale
        elif -ahead > self.lag:
            self.lag = -ahead

    def publish_state(self) -> None:
        """Send this world's state now (``publish``), the objects it is the authority for
        re-read (a held object where the hand has it, one set down where it rests)."""
        if self.publish is None or self.task_id is None:
            return
        with self._lock:
            for name, report in list(self.mine.items()):
                self.mine[name] = ObjectReport(self.pose(name), report.held, report.since)
            objects = dict(self.mine)
        arm = self.arm
        q, qd, fingers = arm.arm_q, arm.arm_qd, arm.fingers
        self.publish(FleetWorldState(
            robot=self.robot, task_id=self.task_id, tray_time=self.tray_time,
            q=tuple(float(v) for v in q), qd=tuple(float(v) for v in qd),  # type: ignore[arg-type]
            fingers=tuple(float(v) for v in fingers),  # type: ignore[arg-type]
            objects=objects, wall_time=time.time()))

    # -- reports -----------------------------------------------------------------------------
    def outcomes(self) -> dict[str, dict[str, Any]]:
        """Each object's outcome in this world (``execution.outcome.object_outcomes`` against
        the fleet's tray slots), as plain data."""
        poses = {name: np.asarray(self.pose(name)) for name in self.objects}
        return {name: o.to_dict() for name, o in object_outcomes(poses, self.cell.slots).items()}

    def speed(self) -> float:
        """Simulated seconds per wall second this world stepped at from its task's start to its
        last physics step, its waits for the tray clock left out (how fast it could run: the
        time scale it keeps up with)."""
        (wall0, sim0), (wall1, sim1) = self._run_start, self._last_step
        busy = wall1 - wall0 - self.slept
        return (sim1 - sim0) / busy if busy > 0 else 0.0

    def report(self) -> dict[str, Any]:
        """What this world counted: contacts, conflicts, peers mirrored, lag, speed, outcomes."""
        contacts = self.cell.contacts
        fresh = self.mirror.fresh()
        return {"plant": "mujoco", "tray_time": self.tray_time, "physics_steps": self.steps,
                "arm_contact_episodes": int(contacts.episodes),
                "arm_contact_steps": int(contacts.steps),
                "first_contacts": [list(c) for c in contacts.first],
                "conflicts": dict(self.conflicts), "conflict_log": list(self.conflict_log),
                "peers": {r: {"fresh": r in fresh} for r in self.mirror.peers()},
                "states_received": self.mirror.received, "lag_s": float(self.lag),
                "speed_x": float(self.speed()),
                "authority": {n: a.robot for n, a in self.authorities().items()},
                "objects": self.outcomes()}
