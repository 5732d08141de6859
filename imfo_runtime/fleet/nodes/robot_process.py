"""A fleet robot process: one JACO in its own key space ``<prefix>/<robot>/...`` on the fleet bus.

The robot takes the planner's :class:`~imfo_runtime.fleet.nodes.messages.FleetAssignment`
(its steps in the plan in force, with the whole task: objects, placements, the tray clock) and
works through it on its own, so it keeps going while the planner is down:

- a step waits for its gate: its planned start if it is the robot's next step or a reach (an
  object begins; a handed-over one is at the station only then), and for a step into a
  shared zone (a place over the tray) its planned ``hold_until`` and a free zone: no other live
  robot has started a zone step that has not yet released the zone (its ``step_finished`` says
  when its hand is out, ``zone_release``). Other robots are followed through their progress
  messages, their liveliness tokens and their signed heartbeats (a dead robot holds nothing:
  one whose beats stopped for ``HEARTBEAT_TIMEOUT_S`` holds no zone, even while some peer
  still holds its token);
- the step's duration is the project's planner's decision
  (:func:`imfo_runtime.timing.plan_next_action`) for the step and the rest of its segment
  against the segment's due time, never under the step's physical floor (``fastest``); the
  segment's last step takes the time left to its due time (within its floor and its slowest
  learned duration), so milestones land on time;
- the plant (``--plant``) is the robot's own MuJoCo world (``mujoco``, ``robot_world``: its
  arm with fingers, the shared table, tray and objects, the other arms mirrored from their
  signed world states on ``<prefix>/<robot>/fleet/world``): the project's executor runs each
  object's reach, grasp and place in it, the planner's decision timing every action against
  the plan's end of the object's place, and the object's outcome measured in the world
  (``execution.outcome``) goes with the place's ``step_finished``. Or it is ``timed`` (for
  tests that need speed; the status says ``plant: "timed"``): a step takes the decided duration
  on the tray clock. ``step_started`` / ``step_finished`` are published on
  ``<prefix>/<robot>/fleet/progress`` either way; the tray clock runs ``time_scale``
  simulated seconds per wall second, and a MuJoCo world never runs ahead of it.

It answers status queries (``<prefix>/<robot>/fleet/status``) with its copy of the task and its
own record of finished steps: what a restarted planner resumes from. A killed robot process
keeps nothing; restarted, it announces ``ready`` and waits for a new assignment.

It sends a signed heartbeat (``<prefix>/<robot>/fleet/heartbeat``) every 50 ms: the planner
trusts the robot's presence from those, not from its liveliness token alone.

With the fleet's secret (``--secret-file``) it seals every put and status reply (a reply seals
the query's nonce) and takes assignments and other robots' progress only when sealed with it
and fresh (others are counted in ``refused`` and ``stale``); a malformed one is answered on
``<prefix>/<robot>/error``. Without a secret it refuses to start unless ``--unsigned`` is
given (then a one-line warning, and it takes anything).

Run one with ``python -m imfo_runtime.fleet.nodes.robot_process --robot r0 --port P --peer Q ...
--secret-file F`` (``--plant mujoco --robots r0,r1 [--layout sides] [--model M]`` for its own
MuJoCo world).
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import (
    HEARTBEAT_TIMEOUT_S,
    FleetAssignment,
    FleetHeartbeat,
    FleetProgress,
    FleetWire,
    FleetWorldState,
    RobotStatus,
    StepOrder,
    TrayClock,
    fleet_bus,
    fleet_keys,
    unsigned_warning,
)
from imfo_runtime.runtime.bus import open_session, read_secret
from imfo_runtime.runtime.keys import DEFAULT_PREFIX
from imfo_runtime.runtime.messages import HEARTBEAT_PERIOD_S
from imfo_runtime.runtime.planner_node import nominal_duration_table
from imfo_runtime.timing import Trapezoid, plan_next_action

__all__ = ["PLANTS", "ExecutorSetup", "FleetRobot", "executor_setup", "main", "member_secret",
           "table_floors", "wait_for_signal", "world_floors"]

PLANTS = ("mujoco", "timed")
"""What a fleet robot steps: its own MuJoCo world, or the timed stand-in (no physics)."""

EXIT_SHARE = 0.3
"""Share of the robot's next step during which a zone stays held after a zone step."""
PARK_TIME = 2.0
"""Zone hold (s) after a robot's last zone step: the arm leaving for its rest pose."""


def table_floors(table, objects: Sequence[str] = ("*",), *, floor_scale: float = 1.0) -> dict:
    """{object: {kind: fastest duration (s)}}: the duration table's fastest class bound x
    ``floor_scale`` (the timed plant's physical floor; a slower arm has ``floor_scale`` > 1).
    Object ``"*"`` stands for every object."""
    if not (floor_scale >= 1.0 and floor_scale < 100.0):
        raise InputError(f"fleet robot: floor_scale value {floor_scale!r} is not in [1, 100)")
    fastest = {kind: min(t.p for t in table.speeds(kind).values()) * floor_scale
               for kind in ("reach", "grasp", "place")}
    return {obj: dict(fastest) for obj in objects}


class ExecutorSetup(NamedTuple):
    """What a MuJoCo fleet robot's executor runs with (``execution.executor.task_events``)."""

    reproducer: Any
    durations: Any
    config: Any
    source: str
    """``"imfo-latent"`` (a trained model) or ``"posture-min-jerk"`` (no model)."""


def executor_setup(model_path: Path | None = None,
                   demos_path: Path | None = None) -> ExecutorSetup:
    """The executor's inputs: the latent model's reproducer and the demonstrations' fuzzy
    durations with ``model_path`` (``execution.latent_setup``; demonstrations: ``demos_path``,
    else the set the model keeps), else the runtime's minimum-jerk posture reproduction
    (``runtime.execution_runner.StraightReproducer``) on the nominal durations.

    Raises:
        InputError: a model that keeps no demonstrations and no ``demos_path``.
    """
    # here, not at the top: MuJoCo, SciPy and JAX load only for a MuJoCo robot
    from imfo_runtime.execution.config import ExecutorConfig

    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    from imfo_runtime.runtime.execution_runner import StraightReproducer

    # other arms move objects in the world while this one acts: the tray's end judges them
    config = dataclasses.replace(ExecutorConfig(), watch_others=False)
    if model_path is None:
        return ExecutorSetup(StraightReproducer(), nominal_duration_table(), config,
                             StraightReproducer.source)
    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    import imfo_runtime

    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    from imfo_runtime.demos.io import load_demos

    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    from imfo_runtime.execution.scenario import latent_setup

    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    from imfo_runtime.learning.model import load_model

    imfo_runtime.enable_float64()
    model = load_model(model_path)
    if demos_path is not None:
        demos = load_demos(demos_path)
    elif model.training is not None:
        demos = model.training.demos
    else:
        raise InputError(f"fleet robot: --model {model_path}: also give --demos (this model "
                         "file keeps no demonstrations)")
    reproducer, durations = latent_setup(model, demos)
    return ExecutorSetup(reproducer, durations, config, "imfo-latent")


def world_floors(arm: Any, setup: ExecutorSetup, objects: Sequence[str]) -> dict:
    """{object: {kind: fastest duration (s)}} of ``arm`` in its world: the executor's physical
    floors (``fleet.plan.robot_work``: joint limits along the reproduced paths from the arm's
    rest pose, in ``objects``' order); also warms the reproducer's caches up."""
    # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
    from imfo_runtime.fleet.plan import robot_work

    work = robot_work(arm, tuple(objects), reproducer=setup.reproducer,
                      durations=setup.durations, config=setup.config)
    floors: dict[str, dict[str, float]] = {}
    for step in work.steps:
        floors.setdefault(step.target, {})[step.kind] = float(step.fastest)
    return floors


class FleetRobot:
    """One fleet robot on an open session (module docstring).

    Args:
        robot: the robot's name (one key chunk, not ``fleet``).
        session: an open Zenoh session.
        prefix: key prefix.
        floor_scale: this arm's floors relative to the duration table's fastest (>= 1).
        secret: the fleet's shared secret: sign everything, take only signed messages
            (None: unsigned both ways).
        plant: one of :data:`PLANTS` (``timed`` by default: the MuJoCo world is asked for).
        robots: the fleet's robots in layout order (``mujoco``: every arm is in the world).
        layout: ``fleet.scene.FLEET_LAYOUTS`` name (``mujoco``).
        setup: the executor's inputs (``mujoco``; default :func:`executor_setup` ()).

    Raises:
        InputError: an unknown plant, or robots that are not the layout's.
    """

    def __init__(self, robot: str, session: zenoh.Session, *, prefix: str = DEFAULT_PREFIX,
                 floor_scale: float = 1.0, secret: bytes | None = None, plant: str = "timed",
                 robots: Sequence[str] = (), layout: str = "ring",
                 setup: ExecutorSetup | None = None) -> None:
        self.keys = fleet_keys(prefix=prefix, robots=(robot,))
        self.robot = robot
        self.session = session
        self.wire = FleetWire(session, secret, member=robot, prefix=prefix)
        if plant not in PLANTS:
            raise InputError(f"fleet robot: plant {plant!r} is not one of {', '.join(PLANTS)}")
        self.plant = plant
        self.world: Any = None
        self.setup = setup
        if plant == "mujoco":
            # here, not at the top: the timed plant never loads MuJoCo
            from imfo_runtime.execution.task import TRAY_ORDER

            # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
            from imfo_runtime.fleet.nodes.robot_world import RobotWorld

            self.setup = setup if setup is not None else executor_setup()
            self.world = RobotWorld(robot, tuple(robots), layout=layout,
                                    publish=self._publish_world,
                                    reproducer=self.setup.reproducer)
            floors = world_floors(self.world.arm, self.setup, TRAY_ORDER)
        self.floors = table_floors(nominal_duration_table(), floor_scale=floor_scale)
        self.assignment: FleetAssignment | None = None
        self.done: list[tuple[str, str, float, float]] = []
        self.current: tuple[str, str, float, float] | None = None
        self.alive: set[str] = set()
        self.beats: dict[str, float] = {}
        """Robot -> monotonic time of its last signed heartbeat seen here."""
        self.zone_use: dict[str, tuple[float, float | None]] = {}
        self.seen_placed: dict[str, tuple[str, float]] = {}
        self.decisions: list[dict] = []
        if plant == "mujoco":
            self.floors = floors
        self.parked = True
        self._failed: dict[str, str] = {}
        """Object -> the reason its step failed in this robot's world (MuJoCo)."""
        self._cond = threading.Condition()
        worlds = ([session.declare_subscriber(self.keys.world_all, self._on_world)]
                  if plant == "mujoco" else [])
        self._declared = worlds + [
            session.declare_subscriber(self.keys.assignment(robot), self._on_assignment),
            session.declare_subscriber(self.keys.progress_all, self._on_progress),
            session.declare_subscriber(self.keys.heartbeat_all, self._on_heartbeat),
            session.liveliness().declare_subscriber(self.keys.robot_alive_all, self._on_alive,
                                                    history=True),
            session.declare_queryable(self.keys.robot_status(robot), self._on_status),
            session.liveliness().declare_token(self.keys.robot_alive(robot)),
        ]

    # -- bus callbacks (Zenoh threads) ---------------------------------------------------------
    def _on_assignment(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetAssignment, sample)
        if message is None or message.robot != self.robot:
            return
        with self._cond:
            old = self.assignment
            if old is None or message.task_id != old.task_id or message.plan_seq > old.plan_seq:
                if old is not None and message.task_id != old.task_id:
                    self.done, self.seen_placed = [], {}
                self.assignment = message
                self._cond.notify_all()

    def _on_progress(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetProgress, sample)
        # a robot speaks only in its own key space
        if message is None or message.robot == self.robot \
                or message.robot != self.keys.robot_of(str(sample.key_expr)):
            return
        with self._cond:
            task = self.assignment.task_id if self.assignment is not None else None
            if message.event == "step_finished" and message.kind == "place" \
                    and message.object is not None and message.task_id == task:
                self.seen_placed[message.object] = (message.robot, float(message.tray_time))
            if message.zone is not None and message.event == "step_started":
                self.zone_use[message.robot] = (float(message.start or 0.0), None)
            elif message.zone is not None and message.event == "step_finished":
                release = message.zone_release if message.zone_release is not None \
                    else message.tray_time
                self.zone_use[message.robot] = (float(message.start or 0.0), float(release))
            self._cond.notify_all()

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetHeartbeat, sample)
        if message is not None and message.robot == self.keys.robot_of(str(sample.key_expr)):
            self.beats[message.robot] = time.monotonic()

    def _on_world(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetWorldState, sample)
        # a robot speaks only in its own key space, of the task this robot works on
        if message is None or message.robot == self.robot \
                or message.robot != self.keys.robot_of(str(sample.key_expr)):
            return
        assignment = self.assignment
        if assignment is not None and message.task_id == assignment.task_id:
            self.world.mirror.add(message)

    def _publish_world(self, state: FleetWorldState) -> None:
        try:
            self.wire.put(self.keys.world(self.robot), state, drop_when_congested=True)
        except Exception:  # the session was closed under us (a kill): the world goes on unseen
            pass

    def _beating(self, robot: str) -> bool:
        """A robot with a token counts as live unless its heartbeats were seen and then stopped
        (none seen yet: live, so a zone step announced before its first beat still holds)."""
        last = self.beats.get(robot)
        return last is None or time.monotonic() - last <= HEARTBEAT_TIMEOUT_S

    def _on_alive(self, sample: zenoh.Sample) -> None:
        robot = self.keys.robot_of(str(sample.key_expr))
        if robot is None:
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(robot)
            else:
                self.alive.discard(robot)
                self.zone_use.pop(robot, None)
            self._cond.notify_all()

    def status(self) -> RobotStatus:
        """This robot's status reply."""
        with self._cond:
            return RobotStatus(robot=self.robot, floors=self.floors, assignment=self.assignment,
                               done=tuple(self.done), current=self.current, plant=self.plant,
                               world={} if self.world is None else self.world.report(),
                               seen_placed=dict(self.seen_placed), failed=dict(self._failed),
                               wall_time=time.time(), signed=self.wire.signed,
                               refused=self.wire.refused, stale=self.wire.stale)

    def _on_status(self, query: zenoh.Query) -> None:
        self.wire.reply(query, self.keys.robot_status(self.robot), self.status())

    def _publish(self, event: str, **fields) -> None:
        message = FleetProgress(robot=self.robot, event=event, wall_time=time.time(), **fields)
        self.wire.put(self.keys.progress(self.robot), message)

    # -- the work loop --------------------------------------------------------------------------
    def _next_step(self) -> tuple[int, StepOrder] | None:
        """(index, step) of the first step of the assignment not yet done (lock held)."""
        if self.assignment is None:
            return None
        finished = {(o, k) for o, k, _, _ in self.done}
        for index, step in enumerate(self.assignment.steps):
            if (step.object, step.kind) not in finished:
                return index, step
        return None

    def _zone_free(self, now: float) -> bool:
        for robot, (_, release) in self.zone_use.items():
            if robot != self.robot and robot in self.alive and self._beating(robot) \
                    and (release is None or now < release):
                return False
        return True

    def _wait_gate(self, assignment: FleetAssignment, step: StepOrder, first: bool,
                   stop: threading.Event) -> bool:
        """Wait for the step's gate; False when the assignment changed (or stop) meanwhile.

        Args:
            first: gate on the planned start too (the robot's next step, or the reach that
                begins an object: a handed-over object stands at the station only then).
        """
        clock = TrayClock(assignment.tray_start_wall, assignment.time_scale)
        gate = max(0.0, step.start if first else 0.0,
                   step.hold_until if step.hold_until is not None else 0.0)
        with self._cond:
            while not stop.is_set():
                if self.assignment is not assignment:
                    return False
                now = clock.now()
                if now >= gate and (step.zone is None or self._zone_free(now)):
                    return True
                wait = (gate - now) / assignment.time_scale if now < gate else 0.01
                self._cond.wait(min(max(wait, 0.001), 0.05))
        return False

    def _decide(self, step: StepOrder, now: float) -> tuple[float, str, bool]:
        def traps(table: dict) -> dict:
            return {speed: Trapezoid(*corners) for speed, corners in table.items()}

        remaining = [traps(step.durations)] + [traps(d) for d in step.segment_durations]
        decision = plan_next_action(remaining=remaining, deadline=max(step.due, 0.0),
                                    elapsed=max(now, 0.0), min_duration=step.fastest)
        duration = max(float(decision.duration), step.fastest)
        if not step.segment:
            # The segment's last step ends at its milestone (a zone hand-off, the robot's
            # last placement): the time left, within what the arm can do and has done.
            slowest = max(corners[3] for corners in step.durations.values())
            duration = min(max(step.due - now, step.fastest), max(slowest, step.fastest))
        return duration, decision.speed, decision.feasible

    def _execute(self, assignment: FleetAssignment, index: int, step: StepOrder,
                 stop: threading.Event) -> None:
        clock = TrayClock(assignment.tray_start_wall, assignment.time_scale)
        start = clock.now()
        duration, speed, feasible = self._decide(step, start)
        ends = start + duration
        with self._cond:
            self.current = (step.object, step.kind, start, ends)
            self.decisions.append({"object": step.object, "kind": step.kind, "start": start,
                                   "duration": duration, "speed": speed, "feasible": feasible,
                                   "due": step.due, "plan_seq": assignment.plan_seq})
        self._publish("step_started", task_id=assignment.task_id, plan_seq=assignment.plan_seq,
                      object=step.object, kind=step.kind, tray_time=start, start=start,
                      ends_at=ends, duration=duration, speed=speed, zone=step.zone)
        while not stop.is_set():
            left = clock.wall_of(ends) - time.time()
            if left <= 0:
                break
            stop.wait(min(left, 0.05))
        if stop.is_set():
            return
        ends = clock.now()  # measured: the step is over when the robot says so, not as planned
        release = None
        if step.zone is not None:
            after = assignment.steps[index + 1] if index + 1 < len(assignment.steps) else None
            release = ends + (EXIT_SHARE * after.fastest if after is not None else PARK_TIME)
        with self._cond:
            self.done.append((step.object, step.kind, start, ends))
            self.current = None
        self._publish("step_finished", task_id=assignment.task_id, plan_seq=assignment.plan_seq,
                      object=step.object, kind=step.kind, tray_time=ends, start=start,
                      ends_at=ends, duration=ends - start, speed=speed, zone=step.zone,
                      zone_release=release)

    def beat(self, stop: threading.Event, *, period_s: float = HEARTBEAT_PERIOD_S) -> None:
        """Send a signed heartbeat every ``period_s`` until ``stop`` (a thread of :meth:`run`);
        a beat Zenoh cannot queue is dropped (the next one follows), a closed session ends it."""
        key = self.keys.heartbeat(self.robot)
        session = self.wire.sealer.session if self.wire.sealer is not None else ""
        while not stop.is_set():
            world = self.world
            message = FleetHeartbeat(robot=self.robot, session=session, period_s=period_s,
                                     wall_time=time.time(),
                                     tray_time=None if world is None or world.clock is None
                                     else float(world.tray_time))
            try:
                self.wire.put(key, message, drop_when_congested=True)
            except Exception:  # the session was closed under us (a kill): no more beats
                return
            stop.wait(period_s)

    def run(self, stop: threading.Event) -> None:
        """Announce ``ready``, beat, then work through assignments until ``stop`` is set."""
        threading.Thread(target=self.beat, args=(stop,), daemon=True,
                         name=f"fleet-{self.robot}-heartbeat").start()
        self._publish("ready")
        if self.world is not None:
            self._run_world(stop)
            return
        while not stop.is_set():
            with self._cond:
                found = self._next_step()
                assignment = self.assignment
                if found is None:
                    self._cond.wait(0.05)
                    continue
            index, step = found
            if self._wait_gate(assignment, step, index == 0 or step.kind == "reach", stop):
                self._execute(assignment, index, step, stop)

    # -- the MuJoCo plant ------------------------------------------------------------------------
    def _all_placed(self, assignment: FleetAssignment) -> bool:
        """Every object of the task known set down (or failed), by this robot or another."""
        done = {o for o, k, _, _ in self.done if k == "place"} | set(self.seen_placed) \
            | set(assignment.placed) | set(self._failed)
        return all(o in done for o in assignment.objects)

    def _run_world(self, stop: threading.Event) -> None:
        """The MuJoCo work loop: set the tray out for each new task, then one executor task per
        object (reach, grasp, place), the world stepping (mirrored, paced) all along until the
        tray is full."""
        # here, not at the top: the timed plant never loads MuJoCo
        from imfo_runtime.fleet.cell import ArmStopped

        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.fleet.tray_run import park_arm

        world = self.world
        world.stop = stop
        task = None
        try:
            while not stop.is_set():
                with self._cond:
                    assignment = self.assignment
                    found = self._next_object()
                    if assignment is None:
                        self._cond.wait(0.05)
                        continue
                if assignment.task_id != task:
                    task = assignment.task_id
                    self._failed = {}
                    world.start_task(task, TrayClock(assignment.tray_start_wall,
                                                     assignment.time_scale),
                                     assignment.assignment)
                    self.parked = True
                if found is None:
                    if not self.parked:  # out of the way, at home
                        park_arm(world.arm)
                        self.parked = True
                    if self._all_placed(assignment):
                        world.publish_state()
                        with self._cond:
                            self._cond.wait(0.05)
                        continue
                    world.idle()  # the others still work: mirror them, count contacts
                    continue
                self._run_object(found, stop)
        except ArmStopped:
            return

    def _next_object(self) -> str | None:
        """The first object of the assignment with a step not yet done and that has not failed
        here (lock held)."""
        if self.assignment is None:
            return None
        finished = {(o, k) for o, k, _, _ in self.done}
        for step in self.assignment.steps:
            if (step.object, step.kind) not in finished and step.object not in self._failed:
                return step.object
        return None

    def _world_gate(self, obj: str, kind: str, *, first: bool) -> tuple[FleetAssignment,
                                                                         StepOrder] | None:
        """Wait, the world stepping, for the gate of step (``obj``, ``kind``) in the assignment
        in force (as :meth:`_wait_gate`); None when no assignment has that step any more."""
        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.fleet.tray_run import park_arm

        world = self.world
        while True:
            with self._cond:
                assignment = self.assignment
                step = None if assignment is None else next(
                    (s for s in assignment.steps if s.object == obj and s.kind == kind), None)
                if assignment is None or step is None:
                    return None
                gate = max(0.0, step.start if first else 0.0,
                           step.hold_until if step.hold_until is not None else 0.0)
                # the world's own tray time, not the clock's: a world that fell behind the
                # clock (a loaded machine) must not enter the zone before the others' releases
                # as its own physics has them
                now = world.tray_time
                if now >= gate and (step.zone is None or self._zone_free(now)):
                    return assignment, step
            if first and not self.parked and gate - now > PARK_TIME / 4:
                park_arm(world.arm)  # not to hold the hand over the tray while it waits
                self.parked = True
                continue
            world.idle()

    def _run_object(self, obj: str, stop: threading.Event) -> None:
        """Reach, grasp and place ``obj`` with the executor in this robot's world, each step
        behind its gate, publishing each step's start and end (module docstring)."""
        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.execution.events import ActionEnded, DecisionMade

        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.execution.executor import task_events

        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.execution.task import Deadline

        # here, not at the top: the timed plant never loads MuJoCo, SciPy or JAX
        from imfo_runtime.fleet.serving import executor_steps

        world, setup = self.world, self.setup
        gated = self._world_gate(obj, "reach", first=True)
        if gated is None:
            return
        assignment, step = gated
        if world.hand_over(obj):
            with self._cond:
                self.decisions.append({"object": obj, "handed_over_at": world.tray_time})
        task, _ = executor_steps((obj,), task_id=f"{assignment.task_id}_{self.robot}_{obj}")
        begin = world.tray_time
        handle = Deadline(self._object_due(assignment, obj, begin) - begin)
        events = task_events(task, reproducer=setup.reproducer, durations=setup.durations,
                             sim=world.arm, deadline=handle, config=setup.config)
        self.parked = False
        started: dict[int, float] = {}
        while not stop.is_set():
            try:
                event = next(events)
            except StopIteration:
                return
            if isinstance(event, DecisionMade) and not event.decision.get("replan"):
                kind = task.steps[event.step].kind
                start = world.tray_time
                started[event.step] = start
                duration = float(event.decision.get("commanded_duration", 0.0))
                if kind == "grasp":
                    world.claim(obj)
                with self._cond:
                    self.current = (obj, kind, start, start + duration)
                    self.decisions.append({"object": obj, "kind": kind, "start": start,
                                           "duration": duration,
                                           "speed": event.decision.get("executed_speed"),
                                           "feasible": event.decision.get("feasible"),
                                           "plan_seq": assignment.plan_seq})
                self._publish("step_started", task_id=assignment.task_id,
                              plan_seq=assignment.plan_seq, object=obj, kind=kind,
                              tray_time=start, start=start, ends_at=start + duration,
                              duration=duration, speed=event.decision.get("executed_speed"),
                              zone=step.zone)
            if not isinstance(event, ActionEnded):
                continue
            kind = task.steps[event.step].kind
            end = world.tray_time
            start = started.get(event.step, end)
            outcome = {}
            if kind == "place" or not event.success:
                world.release(obj)
                outcome = world.outcomes().get(obj, {})
            nxt = task.steps[event.step + 1].kind if event.step + 1 < len(task.steps) else None
            release = None
            if step.zone is not None:
                after = self._step_after(assignment, obj, kind)
                release = end + (EXIT_SHARE * after.fastest if after is not None else PARK_TIME)
            with self._cond:
                self.done.append((obj, kind, start, end))
                self.current = None
                if not event.success:
                    self._failed[obj] = event.reason
            self._publish("step_finished", task_id=assignment.task_id,
                          plan_seq=assignment.plan_seq, object=obj, kind=kind, tray_time=end,
                          start=start, ends_at=end, duration=end - start, zone=step.zone,
                          zone_release=release, reason=event.reason, outcome=outcome)
            if not event.success or nxt is None:
                events.close()
                return
            gated = self._world_gate(obj, nxt, first=False)
            if gated is None:  # the object is no longer this robot's (a re-plan)
                events.close()
                world.release(obj)
                return
            assignment, step = gated
            handle.set(max(self._object_due(assignment, obj, end) - begin, end - begin + 1e-3))

    @staticmethod
    def _object_due(assignment: FleetAssignment, obj: str, now: float) -> float:
        """Tray time the plan in force ends ``obj``'s place (``now`` when it has none)."""
        place = next((s for s in assignment.steps if s.object == obj and s.kind == "place"),
                     None)
        return float(place.end) if place is not None else now

    @staticmethod
    def _step_after(assignment: FleetAssignment, obj: str, kind: str) -> StepOrder | None:
        """The step after (``obj``, ``kind``) in the assignment (None: it is the last)."""
        steps = assignment.steps
        for k, s in enumerate(steps):
            if s.object == obj and s.kind == kind:
                return steps[k + 1] if k + 1 < len(steps) else None
        return None

    def close(self) -> None:
        """Undeclare everything (the liveliness token goes first)."""
        for item in reversed(self._declared):
            try:
                item.undeclare()
            except Exception:  # already closed with the session
                pass


def member_secret(secret_file: Path | None, *, unsigned: bool) -> bytes | None:
    """A fleet member's secret: the file's, or None when ``unsigned`` is asked for.

    Raises:
        InputError: neither or both given, or a bad secret file (one line).
    """
    if secret_file is not None and unsigned:
        raise InputError("--unsigned cannot go with --secret-file: give one of them")
    if secret_file is None and not unsigned:
        raise InputError("--secret-file FILE is required (the fleet's shared secret, >= 16 "
                         "bytes; `imfo fleet` makes one for its members), or --unsigned to "
                         "send and take unsigned messages (any peer could forge them)")
    return None if secret_file is None else read_secret(secret_file)


def wait_for_signal(stop: threading.Event) -> None:
    """Set ``stop`` on SIGTERM / SIGINT (main thread only)."""
    def handler(signum, frame):  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m imfo_runtime.fleet.nodes.robot_process``: one robot process until SIGTERM/SIGINT.

    Returns:
        0 after a stop by signal; 2 for bad input (one line on stderr).
    """
    parser = argparse.ArgumentParser(prog="fleet_robot", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", required=True)
    parser.add_argument("--port", type=int, required=True, help="loopback port to listen on")
    parser.add_argument("--peer", type=int, action="append", default=[],
                        help="another fleet process's port (repeatable)")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX)
    parser.add_argument("--floor-scale", type=float, default=1.0)
    parser.add_argument("--plant", default="timed", help=f"one of {', '.join(PLANTS)}")
    parser.add_argument("--robots", default="",
                        help="the fleet's robots in layout order, comma-separated (mujoco: "
                             "every arm is in this robot's world)")
    parser.add_argument("--layout", default="ring", help="the robots' bases (mujoco)")
    parser.add_argument("--model", type=Path, default=None,
                        help="trained IMFO model for the executor (mujoco; default: the "
                             "minimum-jerk posture reproduction)")
    parser.add_argument("--demos", type=Path, default=None,
                        help="the model's demonstrations (default: the set the model keeps)")
    parser.add_argument("--secret-file", type=Path, default=None, metavar="FILE",
                        help="the fleet's shared secret (>= 16 bytes): sign every message, "
                             "take only signed ones")
    parser.add_argument("--unsigned", action="store_true",
                        help="run without a secret: send and take unsigned messages (any peer "
                             "on the bus could forge them)")
    args = parser.parse_args(argv)
    session = None
    try:
        secret = member_secret(args.secret_file, unsigned=args.unsigned)
        session = open_session(fleet_bus(args.port, tuple(args.peer)))
        if args.plant not in PLANTS:
            raise InputError(f"--plant {args.plant!r}: choose one of {', '.join(PLANTS)}")
        setup = (executor_setup(args.model, args.demos) if args.plant == "mujoco" else None)
        robots = tuple(r for r in args.robots.split(",") if r) or (args.robot,)
        robot = FleetRobot(args.robot, session, prefix=args.prefix, floor_scale=args.floor_scale,
                           secret=secret, plant=args.plant, robots=robots, layout=args.layout,
                           setup=setup)
    except (InputError, msgspec.ValidationError) as exc:
        if session is not None:
            session.close()
        print(f"fleet_robot: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    if secret is None:
        print(unsigned_warning(f"fleet_robot {args.robot}"), file=sys.stderr, flush=True)
    stop = threading.Event()
    wait_for_signal(stop)
    print(f"fleet robot {args.robot} up on tcp/127.0.0.1:{args.port} "
          f"({'signed' if secret is not None else 'unsigned'}), plant {args.plant}", flush=True)
    try:
        robot.run(stop)
    finally:
        robot.close()
        session.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
