"""The fleet planner process: assigns the tray's objects to the robot processes and times them.

It runs :mod:`imfo_runtime.fleet.planner` (``assign_objects``, ``reassign``) over what the
robots report, and publishes one :class:`~imfo_runtime.fleet.nodes.messages.FleetAssignment`
per robot on ``<prefix>/<robot>/fleet/assignment`` after every (re)plan, with events on
``<prefix>/fleet/event`` and the whole plan on ``<prefix>/fleet/plan``.

Failures (see ``docs/fleet.md``):

- a robot's liveliness token (``<prefix>/<robot>/alive/fleet_robot``) dropping while it has work
  left: its objects not yet placed, the one in its hand included (dropped, back at a station
  after ``handover`` s), go to the survivors (``fleet.reassign``) and the new assignments are
  published at once (``reassigned`` event with the latency from the drop's arrival);
- a robot (re)joining mid-task: the objects nobody has started are shared out again over all
  live robots (``robot_joined``);
- the planner itself killed: a planner started with the same task id queries every robot's
  status (its copy of the task, its finished steps, the placements it saw), rebuilds the task
  state from them, re-plans from the tray time now and goes on (``planner_resumed``). The robots
  keep working through their assignments meanwhile.

A robot's presence is trusted from its signed heartbeats, not from its liveliness token alone:
a robot whose beats stop for ``HEARTBEAT_TIMEOUT_S`` is lost (``robot_lost``, reason "no
heartbeat") even while some peer still holds its token, and taken back when it beats again.

With the fleet's secret (``--secret-file``) every put and status reply is sealed, and the robots'
progress and heartbeats are taken only when sealed with it and fresh, their status replies only
when they answer the planner's own query (its nonce sealed in the reply); others are counted in
``refused`` and ``stale``, reported in ``task_finished``. Without a secret it refuses to start
unless ``--unsigned`` is given (then a one-line warning says that anyone on the bus can forge
them).

State tracking is in :class:`FleetTaskState` (plain data, no bus); :class:`FleetPlanner` is the
bus shell around it. Run one with ``python -m imfo_runtime.fleet.nodes.planner_process``.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import (
    FLEET_ID,
    HEARTBEAT_TIMEOUT_S,
    FleetEvent,
    FleetHeartbeat,
    FleetProgress,
    FleetWire,
    RobotStatus,
    TrayClock,
    fleet_bus,
    fleet_keys,
    unsigned_warning,
)
from imfo_runtime.fleet.nodes.robot_process import member_secret, wait_for_signal
from imfo_runtime.fleet.nodes.state import FleetTaskSpec, FleetTaskState
from imfo_runtime.runtime.bus import open_session
from imfo_runtime.runtime.keys import DEFAULT_PREFIX
from imfo_runtime.runtime.messages import HEARTBEAT_PERIOD_S

__all__ = ["FleetPlanner", "main"]


class FleetPlanner:
    """The planner on an open session (module docstring).

    Args:
        spec: the task.
        session: an open Zenoh session.
        prefix: key prefix.
        startup_timeout: wall seconds to wait for the spec's robots before starting with those up.
        exit_when_done: :meth:`run` returns once the tray is full.
        secret: the fleet's shared secret: sign everything, take only signed messages
            (None: unsigned both ways).
    """

    def __init__(self, spec: FleetTaskSpec, session: zenoh.Session, *,
                 prefix: str = DEFAULT_PREFIX, startup_timeout: float = 15.0,
                 exit_when_done: bool = True, secret: bytes | None = None) -> None:
        self.keys = fleet_keys(prefix=prefix, robots=spec.robots)
        self.spec = spec
        self.session = session
        self.wire = FleetWire(session, secret, member=FLEET_ID, prefix=prefix)
        self.heartbeat_timeout = HEARTBEAT_TIMEOUT_S
        self._beats: dict[str, float] = {}  # robot -> monotonic time of its last signed beat
        self._silent: set[str] = set()  # robots lost for want of heartbeats
        self._world_times: dict[str, float] = {}  # robot -> its MuJoCo world's tray time
        self.startup_timeout = float(startup_timeout)
        self.exit_when_done = exit_when_done
        self.state: FleetTaskState | None = None
        self.alive: set[str] = set()
        self.floors: dict[str, dict] = {}
        self.result: dict | None = None
        self._inbox: queue.Queue = queue.Queue()
        self._declared = [
            session.declare_subscriber(self.keys.progress_all, self._on_progress),
            session.declare_subscriber(self.keys.heartbeat_all, self._on_heartbeat),
            session.liveliness().declare_subscriber(self.keys.robot_alive_all, self._on_alive,
                                                    history=True),
            session.declare_queryable(self.keys.planner_status, self._on_status),
            session.liveliness().declare_token(self.keys.planner_alive),
        ]

    # -- bus callbacks (Zenoh threads): queued for the planner's thread -------------------------
    def _on_progress(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetProgress, sample)
        # a robot speaks only in its own key space
        if message is not None and message.robot == self.keys.robot_of(str(sample.key_expr)):
            self._inbox.put(("progress", message))

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        message = self.wire.take(FleetHeartbeat, sample)
        if message is not None and message.robot == self.keys.robot_of(str(sample.key_expr)):
            self._beats[message.robot] = time.monotonic()
            if message.tray_time is not None:
                self._world_times[message.robot] = float(message.tray_time)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        robot = self.keys.robot_of(str(sample.key_expr))
        if robot is not None:
            self._inbox.put(("alive", robot, sample.kind == zenoh.SampleKind.PUT, time.time()))

    def _on_status(self, query: zenoh.Query) -> None:
        state = self.state
        detail = state.snapshot() if state is not None else {"task": None}
        detail.update(signed=self.wire.signed, refused=self.wire.refused, stale=self.wire.stale)
        message = FleetEvent(event="status", task_id=self.spec.task_id,
                             plan_seq=state.plan_seq if state else -1,
                             tray_time=state.clock.now() if state else 0.0,
                             wall_time=time.time(), detail=detail)
        self.wire.reply(query, self.keys.planner_status, message)

    # -- bus output -----------------------------------------------------------------------------
    def _put(self, key: str, message) -> None:
        self.wire.put(key, message)

    def _event(self, event: str, **detail) -> None:
        state = self.state
        self._put(self.keys.event, FleetEvent(
            event=event, task_id=self.spec.task_id, plan_seq=state.plan_seq if state else -1,
            tray_time=state.clock.now() if state else 0.0, wall_time=time.time(), detail=detail))

    def _publish_plan(self, reason: str) -> None:
        state = self.state
        for message in state.assignments(sorted(self.alive), reason=reason):
            self._put(self.keys.assignment(message.robot), message)
        self._put(self.keys.plan, FleetEvent(
            event="plan", task_id=state.spec.task_id, plan_seq=state.plan_seq,
            tray_time=state.clock.now(), wall_time=time.time(),
            detail={"reason": reason, **state.plan.to_dict()}))

    def _statuses(self, selector: str, timeout: float = 1.0) -> list[RobotStatus]:
        # each reply must answer this query (its nonce sealed in): a recorded reply, or one
        # an attacker asked for itself, is no proof that the robot is up now
        return [status for key, status in self.wire.query(RobotStatus, selector, timeout=timeout)
                if status.robot == self.keys.robot_of(key)]

    # -- startup --------------------------------------------------------------------------------
    def _drain_alive(self) -> None:
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            if item[0] == "alive":
                (self.alive.add if item[2] else self.alive.discard)(item[1])

    def _start(self, stop: threading.Event) -> bool:
        """Wait for the robots, then resume the task from their statuses or start it."""
        until = time.time() + self.startup_timeout
        next_look = 0.0
        while not stop.is_set() and time.time() < until and not set(self.spec.robots) <= self.alive:
            time.sleep(0.02)
            self._drain_alive()
            if self.alive and time.time() >= next_look:
                # A task under way is resumed with the robots that are up: no waiting for one
                # that is gone.
                next_look = time.time() + 0.25
                if any(s.assignment is not None and s.assignment.task_id == self.spec.task_id
                       for s in self._statuses(self.keys.robot_status_all, timeout=0.5)):
                    break
        statuses = [s for s in self._statuses(self.keys.robot_status_all)
                    if s.robot in self.alive]
        if self.wire.signed:  # a token carries no signature: a member is one that answers signed
            self.alive &= {s.robot for s in statuses}
        if not statuses:
            self._event("task_failed", reason="no fleet robot answered",
                        robots=list(self.spec.robots))
            return False
        self.floors.update({s.robot: s.floors for s in statuses})
        resumed = FleetTaskState.resume(self.spec, statuses, floors=self.floors)
        if resumed is not None:
            self.state = resumed
            self._sync_world_times()
            self.state.replan(sorted(self.alive), reason="planner_resumed")
            self._publish_plan("planner_resumed")
            self._event("planner_resumed", placed=dict(resumed.placed),
                        in_progress={o: list(v) for o, v in resumed.partial.items()})
        else:
            self.state = FleetTaskState(self.spec, TrayClock(time.time() + self.spec.lead,
                                                             self.spec.time_scale),
                                        floors=self.floors)
            self.state.replan(sorted(self.alive), reason="task_started")
            self._publish_plan("task_started")
            self._event("task_started", robots=sorted(self.alive),
                        deadline=self.spec.deadline, objects=list(self.spec.objects),
                        tray_start_wall=self.state.clock.start_wall,
                        time_scale=self.spec.time_scale)
        return True

    # -- the loop -------------------------------------------------------------------------------
    def _check_heartbeats(self) -> None:
        """Lose a robot whose heartbeats stopped (token or not); take back one that beats again."""
        now = time.monotonic()
        for robot in sorted(self.alive):
            last = self._beats.setdefault(robot, now)  # a robot just joined: a period's grace
            if now - last > self.heartbeat_timeout:
                self._silent.add(robot)
                self._handle(("alive", robot, False, time.time()),
                             reason=f"no signed heartbeat for {now - last:.2f} s")
        for robot in sorted(self._silent - self.alive):
            if now - self._beats.get(robot, -1e9) <= 2 * HEARTBEAT_PERIOD_S:
                self._silent.discard(robot)
                self._handle(("alive", robot, True, time.time()))

    def _handle(self, item, *, reason: str = "liveliness token dropped") -> None:
        state = self.state
        if item[0] == "progress":
            message = item[1]
            if message.task_id != state.spec.task_id:
                return
            placed = state.on_progress(message)
            if placed:
                self._event("object_placed", object=message.object, robot=message.robot,
                            at=message.tray_time)
            return
        _, robot, up, wall = item
        if up:
            if robot in self.alive:
                return
            found = self._statuses(self.keys.robot_status(robot), timeout=1.0)
            if not found and self.wire.signed:
                # a liveliness token carries no signature: a member is one that answers signed
                self._event("robot_refused", robot=robot,
                            reason="no signed status reply within 1 s")
                return
            self.alive.add(robot)
            self._beats[robot] = time.monotonic()
            if found:
                self.floors[robot] = found[0].floors
            self._event("robot_joined", robot=robot)
            if robot not in state.working_robots() and state.unstarted():
                self._sync_world_times()
                state.replan(sorted(self.alive), reason="robot_joined")
                self._publish_plan("robot_joined")
            return
        if robot not in self.alive:
            return  # lost already (its heartbeats stopped before its token went)
        self.alive.discard(robot)
        self._sync_world_times()
        moved = state.drop_robot(robot)
        self._event("robot_lost", robot=robot, moved=list(moved), reason=reason)
        if not moved:
            return
        if not self.alive:
            return  # nobody left: the next robot to join gets the work
        try:
            abandoned = state.reassign_from(robot, moved, sorted(self.alive))
        except InputError as exc:
            # No plan for them: the tray ends failed with them named when the rest is placed,
            # not at the caller's timeout.
            why = f"not reassigned after {robot} was lost: {str(exc).splitlines()[0]}"
            state.abandon(robot, moved, why)
            self._event("replan_failed", robot=robot, moved=list(moved), reason=why)
            return
        if abandoned:  # within reach of no survivor (in `sides`, r1 reaches none of r0's)
            self._event("replan_failed", robot=robot, moved=list(abandoned),
                        reason=state.failed[abandoned[0]][1])
            moved = tuple(o for o in moved if o not in abandoned)
            if not moved:
                return
        self._publish_plan("reassigned")
        latency = time.time() - wall
        record = {"robot": robot, "moved": list(moved), "latency_s": latency,
                  "drop_wall": wall, "to": {o: state.plan.handovers.get(o) for o in moved},
                  "feasible": bool(state.plan.feasible),
                  "planned_makespan": float(state.plan.makespan)}
        state.reassigned.append(record)
        self._event("reassigned", **record)

    def run(self, stop: threading.Event) -> dict | None:
        """Start or resume the task; serve until it is done (or ``stop``). Returns the result."""
        if not self._start(stop):
            return None
        while not stop.is_set():
            try:
                item = self._inbox.get(timeout=0.05)
            except queue.Empty:
                item = None
            try:
                if item is not None:
                    self._handle(item)
                self._check_heartbeats()
            except InputError as exc:  # a re-plan found no plan: say so, keep serving
                self._event("replan_failed", reason=str(exc).splitlines()[0])
            if self.result is None and self.state.finished():
                self.result = {**self.state.result(), "signed": self.wire.signed,
                               "refused": self.wire.refused, "stale": self.wire.stale,
                               **self._worlds()}
                self._event("task_finished", **self.result)
                if self.exit_when_done:
                    break
        return self.result

    def _sync_world_times(self) -> None:
        """Give the task state the live MuJoCo robots' world times (a re-plan starts there)."""
        self.state.world_times = {r: t for r, t in self._world_times.items() if r in self.alive}

    def _worlds(self) -> dict:
        """What the live robots' worlds counted, from their status replies: ``plants``,
        ``worlds`` (robot -> contacts, conflicts, lag, each object's outcome there),
        ``arm_contact_episodes`` (the most any world saw: each world sees the same contact of
        two arms), ``conflicts`` (summed over the worlds, by kind) and ``on_slots`` (every
        object on its slot in every live world; None without a MuJoCo world)."""
        # 3 s, not 1: a robot's reply is made on a zenoh thread while its world's thread
        # steps MuJoCo (one GIL), slow on a loaded machine
        statuses = [s for s in self._statuses(self.keys.robot_status_all, timeout=3.0)
                    if s.assignment is not None and s.assignment.task_id == self.spec.task_id]
        worlds = {s.robot: s.world for s in statuses if s.world}
        conflicts: dict[str, int] = {}
        for world in worlds.values():
            for kind, count in world.get("conflicts", {}).items():
                conflicts[kind] = conflicts.get(kind, 0) + int(count)
        compact = {robot: {key: world.get(key) for key in (
            "arm_contact_episodes", "arm_contact_steps", "first_contacts", "conflicts",
            "conflict_log", "lag_s", "speed_x", "states_received", "peers", "authority")}
            | {"on_slot": {o: bool(v.get("on_slot")) for o, v in world.get("objects", {}).items()
                           if o in self.spec.objects}}
            for robot, world in worlds.items()}
        return {"plants": sorted({s.plant for s in statuses}), "worlds": compact,
                "arm_contact_episodes": max((int(w.get("arm_contact_episodes", 0))
                                             for w in worlds.values()), default=0),
                "conflicts": conflicts,
                "on_slots": None if not worlds else all(all(w["on_slot"].values())
                                                         for w in compact.values())}

    def close(self) -> None:
        """Undeclare everything (the liveliness token goes first)."""
        for item in reversed(self._declared):
            try:
                item.undeclare()
            except Exception:  # already closed with the session
                pass


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m imfo_runtime.fleet.nodes.planner_process``: plan one tray, exit when it is full.

    Returns:
        0 when the tray is full; 1 when it was not (stopped, or no robot); 2 for bad input.
    """
    parser = argparse.ArgumentParser(prog="fleet_planner", description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True, help="loopback port to listen on")
    parser.add_argument("--peer", type=int, action="append", default=[])
    parser.add_argument("--robots", required=True, help="comma-separated robot names")
    parser.add_argument("--deadline", type=float, required=True, help="tray deadline (s)")
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--task-id", default="tray")
    parser.add_argument("--objects", default=None, help="comma-separated (default: the tray's)")
    parser.add_argument("--handover", type=float, default=2.0)
    parser.add_argument("--ordered", action="store_true",
                        help="objects land in --objects' order, each robot a contiguous run")
    parser.add_argument("--layout", default="ring",
                        help="the robots' bases: ring, or sides (each its own slots)")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX)
    parser.add_argument("--startup-timeout", type=float, default=15.0)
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
        spec = FleetTaskSpec.build(
            task_id=args.task_id, deadline=args.deadline, time_scale=args.time_scale,
            robots=tuple(r for r in args.robots.split(",") if r),
            objects=None if args.objects is None else tuple(args.objects.split(",")),
            handover=args.handover, ordered=args.ordered, layout=args.layout)
        session = open_session(fleet_bus(args.port, tuple(args.peer)))
        planner = FleetPlanner(spec, session, prefix=args.prefix,
                               startup_timeout=args.startup_timeout, secret=secret)
    except InputError as exc:
        if session is not None:
            session.close()
        print(f"fleet_planner: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    if secret is None:
        print(unsigned_warning("fleet_planner"), file=sys.stderr, flush=True)
    stop = threading.Event()
    wait_for_signal(stop)
    try:
        result = planner.run(stop)
        time.sleep(0.1)  # let the last event leave before the session closes
    finally:
        planner.close()
        session.close()
    print(json.dumps(result), flush=True)
    return 0 if result is not None else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
