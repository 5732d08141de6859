"""One tray filled by a fleet in one MuJoCo model: plan, assign, run every arm, reserve the tray.

:class:`TrayRun` is the in-process fleet. It asks the planner (:mod:`imfo_runtime.fleet.planner`)
which robot places which object and when (:func:`~imfo_runtime.fleet.plan.plan_tray`: each
robot's work from its own pose,
the fuzzy durations raised to the JACO's physical floors), puts each object at the station of the
robot it was given to, and runs every robot's share concurrently in the fleet cell
(:class:`~imfo_runtime.fleet.cell.FleetCell`): each robot is the project's executor
(:func:`~imfo_runtime.execution.executor.task_events`) on its own arm, against its own deadline
handle (the tray time the plan says it is done), so the fuzzy planner times every action.

Shared zone. Before a place (the hand over the tray) a robot waits, holding its pose, until the
:class:`~imfo_runtime.fleet.zones.ZoneBoard` grants it the tray in the plan's order;
the zone is released once its hand has left. After its last place a robot parks at home.
MuJoCo's contacts between the arms are counted every physics step (``FleetCell.contacts``).

Drop-outs. ``drop={robot: k}`` makes a robot drop out once it has placed ``k`` objects (a robot
process lost): it parks, its objects not started are carried to the survivors' stations
(``handover_time`` s) and :func:`~imfo_runtime.fleet.planner.reassign` gives them out; each
survivor's deadline handle is moved to its new planned end.

What a tray run knows is the attributes of its :class:`TrayRun` (its keyword-only settings, fixed
when it is made, and the tray's live state: the zone board, the serving line, each robot's
progress), and what it does per physics step or per arm is one method each (the zone gate
``_gate``, the step watcher ``_watch``, an arm's ``_program`` and ``_run_batch``, the re-plan
``_replan``); :meth:`TrayRun.run` fills the tray once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.config import ExecutorConfig
from imfo_runtime.execution.disturbances import ActionDisturbance
from imfo_runtime.execution.events import ActionEnded, ActionStarted, DecisionMade, Event
from imfo_runtime.execution.executor import TaskResult, task_events
from imfo_runtime.execution.feasibility import motion_floor
from imfo_runtime.execution.outcome import SLOT_TOLERANCE
from imfo_runtime.execution.reproducer import Reproducer
from imfo_runtime.execution.retarget import wrap_offset
from imfo_runtime.execution.task import ActionStep, Deadline
from imfo_runtime.fleet.cell import ArmCell, FleetCell
from imfo_runtime.fleet.plan import (
    batch_zones,
    park_estimate,
    plan_tray,
    robot_work,
    sequence_rules,
    tray_spots,
    zone_cells,
)
from imfo_runtime.fleet.planner import FleetPlan, RobotWork, reassign, zone_parts, zone_union
from imfo_runtime.fleet.serving import ServingLine, executor_steps
from imfo_runtime.fleet.zones import CELL_PREFIX, LOOKAHEAD_STRIDE, ZoneBoard, hand_points
from imfo_runtime.formulas import minimum_jerk_phase, minimum_jerk_rates
from imfo_runtime.robot import FINGER_OPEN, HOME_Q

__all__ = ["SETTLE_TIME", "FleetTrayResult", "TrayRun", "park_arm", "steer_deadline"]

SETTLE_TIME = 1.0
"""Most seconds a park's commands take to come to rest before its zone gate (:func:`park_arm`)."""


def park_arm(arm: ArmCell, *, min_time: float = 1.5, margin: float = 0.8) -> float:
    """Move ``arm`` to its rest pose (``rest_q``; home) along a minimum-jerk joint path inside
    its limits (recorded for the zone's look-ahead; ``arm.before_motion`` sees it first, the
    tray run's zone gate); returns seconds.

    Args:
        arm: the arm (its servo's last command is the start).
        min_time: shortest park (s).
        margin: share of the speed and acceleration limits the path may use.

    Returns:
        The park's duration (s).
    """
    if arm.before_motion is not None:
        # a park that swings over tray cells the robot does not hold waits for them at rest,
        # as any motion the plan did not mark (to the first reach's start it may cross the
        # tray): its commands come to rest first (the park starts from rest anyway)
        for _ in range(int(round(SETTLE_TIME / arm.dt))):
            if np.max(np.abs(arm.servo.command.qd)) <= 1e-3:
                break
            arm.hold(arm.dt)
    q0 = arm.servo.command.q.copy()
    delta = getattr(arm, "rest_q", None)
    if delta is None:
        delta = HOME_Q
    # continuous joints: the short way round
    delta = wrap_offset(delta - q0, continuous=arm.continuous)
    floor = motion_floor(q0, q0 + delta, speed_limit=arm.speed_limit,
                         accel_limit=arm.accel_limit, continuous=arm.continuous, margin=margin)
    seconds = max(float(min_time), floor)
    n = max(int(round(seconds / arm.dt)), 1)
    grid = np.arange(1, n + 1) / n
    shape = minimum_jerk_phase(grid)
    rate, accel = minimum_jerk_rates(grid)
    path = q0 + shape[:, None] * delta
    if arm.before_motion is not None:
        arm.before_motion(arm, path)
    arm.expect_path(path)
    for k in range(1, n + 1):
        arm.path_k = k  # the look-ahead's place on the recorded path
        arm.step(q0 + shape[k - 1] * delta, rate[k - 1] / seconds * delta,
                 accel[k - 1] / seconds**2 * delta, fingers=FINGER_OPEN)
    return seconds


@dataclass
class FleetTrayResult:
    """One fleet tray: its deadline vs real time, what each robot did, zones, contacts."""

    deadline: float
    actual: float
    success: bool
    failure: str
    plans: list[FleetPlan]
    """The first plan, then one per re-plan (drop-out)."""
    results: dict[str, list[TaskResult]]
    """Per robot, its executor results (one per batch of objects it was given)."""
    placed: dict[str, list[str]]
    """Per robot, the objects it set on the tray, in order."""
    reassigned: dict[str, str] = field(default_factory=dict)
    """Object -> robot it was handed over to after a drop-out."""
    dropped: list[str] = field(default_factory=list)
    zone: dict[str, Any] = field(default_factory=dict)
    contact_steps: int = 0
    contact_episodes: int = 0
    timeline: list[dict[str, Any]] = field(default_factory=list)
    """Per action: robot, kind, target, start, end (tray time) as executed."""
    served: dict[str, float] = field(default_factory=dict)
    """Object -> tray time it was handed from the serving shelf to its spot."""
    placement: dict[str, float] = field(default_factory=dict)
    """Object -> distance (m) from its own tray slot when its place ended."""
    final: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Object -> at the tray's end: ``error`` (m from its slot), ``moved`` (m since its place
    ended: knocked by a later motion), ``tilt`` (rad from upright), ``pose`` [x, y, z, qw, qx,
    qy, qz] (world)."""

    @property
    def plan(self) -> FleetPlan:
        """The plan in force at the end."""
        return self.plans[-1]

    def placement_errors(self) -> dict[str, float]:
        """Object -> distance (m) from its tray slot where it was set down (measured when its
        place ended; also for a robot that dropped out after it)."""
        return dict(self.placement)

    @property
    def relative_difference(self) -> float:
        """(actual - deadline) / deadline."""
        return (self.actual - self.deadline) / self.deadline


class _Robot:
    """One robot's progress through its share of the tray (a :class:`TrayRun`'s state)."""

    def __init__(self, name: str, objects: Sequence[str], due: float) -> None:
        self.name = name
        self.queue = list(objects)
        self.due = float(due)
        self.earliest = 0.0
        self.placed: list[str] = []
        self.results: list[TaskResult] = []
        self.handle: Deadline | None = None
        self.task: Any = None
        self.index = 0
        self.batch_start = 0.0
        self.remaining: list[tuple[str, str]] = []  # (kind, target) not yet ended, running first
        self.steps: tuple[tuple[str, str], ...] = ()  # the batch's (kind, object) per step
        self.dropped = False
        self.done = False
        self.idle = False
        self.parked = True


class TrayRun:
    """One tray filled by the fleet in ``cell`` (module docstring); :meth:`run` fills it.

    Args:
        cell: the fleet cell (every arm home; objects are put at their robots' stations).
        objects: the tray's objects.
        deadline: the tray's deadline (s from the start); a :class:`Deadline` may be moved while
            the tray runs: every robot's due time is scaled by new / old (the same slack).
        reproducer, durations, config: as :func:`~imfo_runtime.execution.executor.task_events`'s.
        disturbances: per robot, one ``ActionDisturbance`` per step of its first batch.
        drop: robot -> objects placed after which it drops out (its rest is reassigned).
        handover_time: seconds to carry a dropped robot's objects to a survivor's station.
        emit: receives (robot, event) for every executor event.
        plan: a plan to follow instead of :func:`~imfo_runtime.fleet.plan.plan_tray`'s.
        reset: put the objects at their stations first (False: they already stand there).
        reach, landing, contiguous, orders, permute, cells: as
            :func:`~imfo_runtime.fleet.plan.plan_tray`'s (all but ``permute`` also for a
            re-plan after a drop-out); without ``cells`` the zone board takes the cells the
            plan's zones name (none: the tray is one zone).

    An object that shares its station spot with one before it (``cup_3`` after ``cup_2``)
    waits on the serving shelf and is handed to the spot once that one has been placed
    (:class:`~imfo_runtime.fleet.serving.ServingLine`); its steps run under its role's name
    (:func:`~imfo_runtime.fleet.serving.executor_steps`), the events and results name it.
    Placement errors are measured here, each object against its own slot, when its place ends.

    Raises:
        InputError: ``drop`` names an unknown robot or a negative count.
    """

    def __init__(
        self,
        cell: FleetCell,
        objects: Sequence[str],
        *,
        deadline: Deadline | float,
        reproducer: Reproducer,
        durations: Any,
        config: ExecutorConfig = ExecutorConfig(),
        disturbances: Mapping[str, Sequence[ActionDisturbance]] | None = None,
        drop: Mapping[str, int] | None = None,
        handover_time: float = 3.0,
        emit: Callable[[str, Event], None] | None = None,
        plan: FleetPlan | None = None,
        reset: bool = True,
        reach: Mapping[str, frozenset[str]] | None = None,
        landing: Sequence[str] | None = None,
        contiguous: bool = True,
        orders: Mapping[str, Sequence[str]] | None = None,
        permute: bool = False,
        cells: Sequence[str] = (),
    ) -> None:
        self.cell = cell
        self.cells = tuple(cells)
        self.objects = tuple(objects)
        self.handle = deadline if isinstance(deadline, Deadline) else Deadline(deadline)
        self.reproducer = reproducer
        self.durations = durations
        # other arms move objects in the same world while one acts: the tray's end judges them
        self.config = dataclasses.replace(config, watch_others=False)
        self.disturbances = dict(disturbances or {})
        self.drop = dict(drop or {})
        for name, count in self.drop.items():
            if name not in cell.arms or isinstance(count, bool) or not isinstance(count, int) \
                    or count < 0:
                raise InputError(f"fleet: drop {name!r}: {count!r} is not a robot of "
                                 f"{sorted(cell.arms)} with a whole number >= 0 of objects")
        self.handover_time = float(handover_time)
        self.emit = emit
        self.plan = plan
        self.reset = bool(reset)
        self.reach = reach
        self.landing = landing
        self.contiguous = bool(contiguous)
        self.orders = orders
        self.permute = bool(permute)
        self.result: FleetTrayResult | None = None
        """The tray's result, filled in while :meth:`run` runs (None before)."""

    # -- the run ----------------------------------------------------------------------------------
    def run(self) -> FleetTrayResult:
        """Plan (unless a plan was given), set the objects out and run every arm until the tray
        is full or every robot has stopped.

        Returns:
            A :class:`FleetTrayResult` (tray time = the last object's landing).

        Raises:
            InputError: the run has been made once already (make a new ``TrayRun``), or
                without ``reset`` an object already stands on its tray slot (a re-run).
        """
        if self.result is not None:
            raise InputError("fleet: this TrayRun has filled its tray already; make a new one")
        cell, handle = self.cell, self.handle
        if self.plan is None:
            self.plan = plan_tray(cell, self.objects, deadline=handle.value,
                                  reproducer=self.reproducer, durations=self.durations,
                                  config=self.config, reach=self.reach, landing=self.landing,
                                  contiguous=self.contiguous, orders=self.orders,
                                  permute=self.permute, cells=self.cells)
        plan = self.plan
        self.cells = self.cells or _plan_cells(plan)
        if self.reset:
            cell.reset_objects(spots=tray_spots(cell, plan.assignment))
        else:
            # a re-run (a notebook cell run twice) would find the last run's objects on the
            # tray and place nothing: refuse in one line rather than report a tray never filled
            placed = [o for o in self.objects if o in cell.slots and np.linalg.norm(
                cell.object_position(o)[:2] - cell.slots[o][:2]) <= SLOT_TOLERANCE]
            if placed:
                raise InputError(f"fleet: {', '.join(placed)} already on the tray from an earlier "
                                 "run: reset the cell's objects (or plan the tray again) before "
                                 "running it")
        self.serving = ServingLine(cell, plan.assignment)
        self.landed: dict[str, np.ndarray] = {}
        self.t0, self.told = cell.time, handle.value
        self.park = {r: park_estimate(cell, self.reproducer, self.objects, robots=[r])
                     for r in cell.arms}
        self.zone = ZoneBoard(centre=cell.object_position("tray")[:2],
                              slots=zone_cells(cell, self.cells))
        self.zone.set_order(_zone_order(plan))
        self.robots = {r: _Robot(r, plan.assignment.get(r, ()), _robot_due(plan, r))
                       for r in cell.arms}
        result = FleetTrayResult(handle.value, 0.0, True, "", [plan],
                                 {r: [] for r in self.robots}, {r: [] for r in self.robots})
        self.result = result
        self.sites = {r: (a.indices.grip_site, a.indices.wrist_site) for r, a in cell.arms.items()}
        self.starts: dict[tuple[str, int, int], float] = {}
        contacts0 = (cell.contacts.steps, cell.contacts.episodes)
        self.next_check: dict[str, int] = {}

        cell.watchers.append(self._watch)
        for arm in cell.arms.values():
            arm.before_motion = self._gate
        try:
            cell.run({name: self._program for name in cell.arms},
                     max_time=max(10 * handle.value, 600.0))
        finally:
            cell.watchers.remove(self._watch)
            for arm in cell.arms.values():
                arm.before_motion = None
        result.deadline = handle.value
        result.zone = self.zone.to_dict()
        result.contact_steps = cell.contacts.steps - contacts0[0]
        result.contact_episodes = cell.contacts.episodes - contacts0[1]
        result.served = dict(self.serving.served)
        for name, where in self.landed.items():
            z_axis = cell.data.body(name).xmat.reshape(3, 3)[:, 2]
            result.final[name] = {
                "error": float(np.linalg.norm(cell.object_position(name)[:2]
                                              - cell.slots[name][:2])),
                "moved": float(np.linalg.norm(cell.object_position(name) - where)),
                "tilt": float(np.arccos(np.clip(z_axis[2], -1.0, 1.0))),
                "pose": [float(v) for v in (*cell.object_position(name),
                                            *cell.data.body(name).xquat)]}
        missing = [o for o in self.objects if not any(o in p for p in result.placed.values())]
        if missing and result.success:
            result.success, result.failure = False, f"not placed: {', '.join(missing)}"
        return result

    def _now(self) -> float:
        """Tray time (s since the run started)."""
        return self.cell.time - self.t0

    # -- the shared zone ------------------------------------------------------------------------
    def _stays_out(self, name: str) -> bool:
        """Look-ahead: the rest of ``name``'s recorded path keeps its hand out of the zone it
        holds."""
        zone = self.zone
        if zone.steps < self.next_check.get(name, 0):
            return False
        arm = self.cell.arms[name]
        path = arm.remaining_path()
        if path is None:
            return False
        sample = np.vstack([path[::LOOKAHEAD_STRIDE], path[-1:]])
        out = not zone.inside(hand_points(arm, sample).reshape(-1, 3),
                              margin=zone.release_margin, zone=zone.held_zone(name))
        if not out:  # it comes back in: look again a little later
            self.next_check[name] = zone.steps + 5 * LOOKAHEAD_STRIDE
        return out

    def _gate(self, arm: ArmCell, q_path: np.ndarray) -> None:
        """A motion the plan did not mark as a zone step whose path enters the zone waits, at
        rest, until the zone is free (counted: ``unplanned_enters``)."""
        name, zone = arm.name, self.zone
        if self.robots[name].dropped \
                or np.max(np.abs(arm.servo.command.qd)) > 1e-3:  # moving: it cannot stop here
            return
        sample = np.vstack([q_path[::LOOKAHEAD_STRIDE], q_path[-1:]])
        entered = zone.cells(hand_points(arm, sample).reshape(-1, 3))
        if not entered or entered <= zone_parts(zone.held_zone(name)):
            return
        while not zone.try_enter(name, self._now(), zone=zone_union(sorted(entered)),
                                 unplanned=True):
            arm.idle()
        zone.done(name)  # given back once the path has taken the hand out again

    def _watch(self, _cell: FleetCell) -> None:
        """After each physics step: the zone's bookkeeping; a moved deadline re-steers every
        robot (the same slack for all)."""
        self.zone.update(self._now(),
                         {r: self.cell.data.site_xpos[list(s)] for r, s in self.sites.items()},
                         stays_out=self._stays_out)
        if self.handle.value != self.told:  # the tray's deadline moved
            self.told = self.handle.value
            for robot in self.robots.values():
                if robot.handle is not None and robot.task is not None:
                    self._steer(robot)

    def _steer(self, robot: _Robot) -> None:
        """Set the robot's deadline handle so that its next (or running) step ends when the
        plan says (:func:`steer_deadline`)."""
        plan_now = self.result.plan
        value = steer_deadline(plan_now, robot.name, robot.steps, robot.index, now=self._now(),
                               batch_start=robot.batch_start,
                               ratio=self.handle.value / plan_now.deadline)
        if value is not None:
            robot.handle.set(value)

    # -- a drop-out -------------------------------------------------------------------------------
    def _replan(self, failed: _Robot, now: float) -> None:
        """Give ``failed``'s objects not yet started to the survivors and re-steer them."""
        moved = tuple(failed.queue) + tuple(dict.fromkeys(t for _, t in failed.remaining))
        failed.queue, failed.remaining = [], []
        if not moved:
            return
        robots, result = self.robots, self.result
        live = [r for r in robots.values() if not r.dropped]

        def work_for(name: str, extra: tuple[str, ...]) -> RobotWork:
            robot = robots[name]
            running = list(dict.fromkeys(t for _, t in robot.remaining))
            work = robot_work(self.cell.arms[name], tuple(running + robot.queue) + extra,
                              reproducer=self.reproducer, durations=self.durations,
                              config=self.config, ready_at=now, cells=self.cells)
            # the running object's steps that have already ended are no work left
            return RobotWork(name, work.steps[3 * len(running) - len(robot.remaining):], now)

        landing = self.objects if self.landing is None else self.landing
        new = reassign(result.plan, failed=failed.name, moved=moved, work_for=work_for, now=now,
                       earliest=now + self.handover_time, reach=self.reach,
                       allowed=sequence_rules(self.objects, self.contiguous, self.orders),
                       landing=tuple(landing), park_time=self.park, orders=self.orders)
        result.plans.append(new)
        self.zone.set_order(_zone_order(new, holders=frozenset(self.zone.held)))
        for name, target in new.handovers.items():
            if name in moved:
                result.reassigned[name] = target
                before = [t for _, t in robots[target].remaining] + robots[target].queue
                self.serving.wait_for(name, target, before)
                robots[target].queue.append(name)
                robots[target].earliest = max(robots[target].earliest, now + self.handover_time)
        for robot in live:
            robot.due = _robot_due(new, robot.name, default=robot.due)
            if robot.handle is not None and robot.remaining and robot.task is not None:
                self._steer(robot)

    # -- one arm's program ------------------------------------------------------------------------
    def _program(self, arm: ArmCell) -> None:
        """An arm's whole tray: its batches, parking between them, until every robot is idle."""
        robot = self.robots[arm.name]
        while not robot.dropped:
            if robot.queue:
                robot.idle = False
                if not robot.parked:  # every batch starts from home
                    park_arm(arm)
                while self._now() < robot.earliest:
                    arm.idle()
                self._run_batch(arm, robot)
                continue
            if not robot.parked:  # nothing to do now: out of the way, at home
                park_arm(arm)
                robot.parked = True
            robot.idle = True
            others = [r for r in self.robots.values() if r is not robot and not r.dropped]
            if all(r.idle for r in others):
                break
            arm.idle()
        robot.done = True
        if not robot.parked:
            park_arm(arm)
            robot.parked = True
        self.zone.drop(robot.name, self._now())

    def _run_batch(self, arm: ArmCell, robot: _Robot) -> None:
        """Run the robot's queued objects as one executor task, the zone reserved per plan."""
        cell, zone, result = self.cell, self.zone, self.result
        batch = tuple(robot.queue)
        robot.queue.clear()
        robot.batch_start = self._now()
        task, names = executor_steps(batch, task_id=f"tray_{robot.name}_{len(robot.results)}")
        robot.steps = tuple((s.kind, n) for s, n in zip(task.steps, names, strict=True))
        robot.remaining = list(robot.steps)
        zoned, exits = batch_zones(result.plan, robot.name, task.steps, names, arm,
                                   self.reproducer, self.cells)
        self._ready(arm, task.steps[0], names[0])
        if zoned[0]:  # the batch's first step reaches into the zone already
            while not zone.try_enter(robot.name, self._now(), zone=zoned[0]):
                arm.idle()
            if exits[0] < 1.0:
                zone.done(robot.name)
                arm.expect_path(None)
        # the executor's task starts at its first step: now (the generator runs lazily)
        robot.batch_start = self._now()
        robot.parked = False
        robot.handle = Deadline(max(robot.due - robot.batch_start, 1e-3))
        robot.task, robot.index = task, 0
        self._steer(robot)
        first = not robot.results
        events = task_events(task, reproducer=self.reproducer, durations=self.durations, sim=arm,
                             deadline=robot.handle, config=self.config,
                             disturbances=self.disturbances.get(robot.name, ()) if first else ())
        batch_no = len(robot.results)
        measured: dict[str, float] = {}
        while True:
            try:
                event = next(events)
            except StopIteration as stop:
                arm.roles = {}
                done = dataclasses.replace(stop.value, placement_errors=dict(measured))
                robot.results.append(done)
                result.results[robot.name].append(done)
                if not done.success:
                    result.success = False
                    result.failure = result.failure or f"{robot.name}: {done.failure}"
                    robot.queue.clear()
                robot.remaining = []
                zone.done(robot.name)  # given back once the park has taken the hand out
                arm.expect_path(None)
                park_arm(arm)
                robot.parked = True
                return
            step_no = getattr(event, "step", None)
            if isinstance(step_no, int) and 0 <= step_no < len(names) \
                    and getattr(event, "target", names[step_no]) != names[step_no]:
                event = dataclasses.replace(event, target=names[step_no])  # cup_3, not cup_2
            if self.emit is not None:
                self.emit(robot.name, event)
            now = self._now()
            if isinstance(event, ActionStarted) and \
                    event.commanded_duration > event.requested_duration + 1e-6:
                # the JACO's limits stretched the fitted path: its fastest from here, measured
                k = event.step
                key = (robot.name, robot.steps[k - 1] if k else None, robot.steps[k])
                cell.action_floors[key] = max(cell.action_floors.get(key, 0.0),
                                              float(event.commanded_duration))
            if isinstance(event, DecisionMade) and not event.decision.get("replan"):
                self.starts.setdefault((robot.name, batch_no, event.step), now)
            if not isinstance(event, ActionEnded):
                continue
            kind, target = robot.steps[event.step]
            robot.remaining = robot.remaining[1:]
            nxt = event.step + 1
            if zoned[event.step] and exits[event.step] >= 1.0 and nxt < len(zoned) \
                    and zoned[nxt] != zoned[event.step]:
                zone.done(robot.name)  # the last step of a zone run: give it back
            result.timeline.append(dict(
                robot=robot.name, kind=kind, target=target,
                start=self.starts.get((robot.name, batch_no, event.step), now), end=now))
            if kind == "place":
                measured[target] = float(np.linalg.norm(
                    cell.object_position(target)[:2] - cell.slots[target][:2]))
                result.placement[target] = measured[target]
                self.landed[target] = cell.object_position(target)
                robot.placed.append(target)
                result.placed[robot.name].append(target)
                result.actual = max(result.actual, now)
                failure = self.serving.after_place(target, now)
                if failure and result.success:
                    result.success, result.failure = False, f"{robot.name}: {failure}"
                if self.drop.get(robot.name) == len(robot.placed):
                    events.close()
                    arm.roles = {}
                    robot.dropped = True
                    result.dropped.append(robot.name)
                    self._replan(robot, now)
                    park_arm(arm)
                    robot.parked = True
                    zone.drop(robot.name, self._now())
                    return
            if nxt < len(task.steps):
                self._ready(arm, task.steps[nxt], names[nxt])
            if nxt < len(zoned) and zoned[nxt] and zoned[nxt] != zoned[event.step]:
                # a run into another zone: asked for even with the hand still in the last
                # one (that one is given back once the hand has left it)
                while not zone.try_enter(robot.name, self._now(), zone=zoned[nxt]):
                    arm.idle()
            if nxt < len(zoned) and zoned[nxt] and exits[nxt] < 1.0:
                # a step that sets off from over the tray: the zone is given back as soon as
                # its hand (and the rest of its path) is out, not at its end
                zone.done(robot.name)
                arm.expect_path(None)
            if nxt < len(task.steps):
                robot.index = nxt
                self._steer(robot)

    def _ready(self, arm: ArmCell, step: ActionStep, name: str) -> None:
        """Before a step: the executor's name means ``name``'s body; an object still on the
        serving shelf is waited for, holding the pose."""
        arm.roles = {} if step.target == name else {step.target: name}
        while self.serving.pending(name):
            arm.idle()


def steer_deadline(plan: FleetPlan, robot: str, steps: Sequence[tuple[str, str]], index: int, *,
                   now: float, batch_start: float, ratio: float = 1.0) -> float | None:
    """The deadline (s from the batch's start) to give ``robot``'s executor before its step
    ``index`` so that the step's segment ends at its planned due and the steps after the
    segment have their planned durations, less what the executor's own bound does not see of
    them (:attr:`~imfo_runtime.fleet.planner.PlannedStep.unseen`: it would spend it early).

    Args:
        plan: the plan in force.
        robot: the robot.
        steps: its batch's (kind, object) per step.
        index: the step about to run (or running).
        now: tray time (s).
        batch_start: tray time the batch's executor task started.
        ratio: the tray's deadline now over the plan's (a moved deadline: the same slack).

    Returns:
        Seconds (>= 1 ms), or None when the plan does not know the step.
    """
    planned = {(p.kind, p.target): p for p in plan.steps.get(robot, ())}
    mine = planned.get(tuple(steps[index]))
    if mine is None:
        return None
    # the segment's own later steps are inside its due already (counting them again gave a
    # multi-step segment's first action seconds the plan did not have: it ran slower)
    rest = sum(planned[k].end - planned[k].start - planned[k].unseen
               for k in map(tuple, steps[index + 1:])
               if k in planned and planned[k].segment_end != mine.segment_end)
    target = max(ratio * mine.due - now, 1e-3)
    return max(now - batch_start + target + ratio * rest, 1e-3)


def _zone_order(plan: FleetPlan, *, holders: frozenset[str] = frozenset()
                ) -> list[tuple[str, str]]:
    """The (robot, zone) reservations in the order the plan has them taken; a run under way by
    one of ``holders`` (its reservation from its step 0, the running one) holds its zone
    already and is left out."""
    return [(u.robot, u.zone) for u in sorted(plan.reservations, key=lambda u: (u.start, u.robot))
            if not (u.robot in holders and u.step == 0)]


def _plan_cells(plan: FleetPlan) -> tuple[str, ...]:
    """The objects whose tray cells the plan's zones name (none: the tray is one zone)."""
    parts = frozenset().union(*(zone_parts(s.zone) for steps in plan.steps.values()
                                for s in steps))
    return tuple(sorted(p[len(CELL_PREFIX):] for p in parts if p.startswith(CELL_PREFIX)))


def _robot_due(plan: FleetPlan, robot: str, *, default: float | None = None) -> float:
    steps = plan.steps.get(robot, ())
    if steps:
        return float(steps[-1].end)
    return float(plan.deadline if default is None else default)
