"""What the fleet planner knows of one tray, as plain data (no bus): the fleet planner process's
state, rebuilt from the robots' statuses when a planner restarts.

Objects move through: unstarted -> in progress with one robot (some of reach / grasp / place
done, or one under way) -> placed. A robot that drops out loses the object in its hand: it goes
back to unstarted, at a station ``handover`` s later (``earliest``). Every (re)plan calls
:mod:`imfo_runtime.fleet.planner` with each live robot's remaining work: the rest of its
object in progress (from the end of the step under way), then the objects given to it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import time
from dataclasses import dataclass, field

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import (
    STEP_KINDS,
    FleetAssignment,
    FleetProgress,
    RobotStatus,
    StepOrder,
    TrayClock,
    fleet_keys,
)
from imfo_runtime.fleet.planner import TRAY_ZONE, RobotWork, StepTimes, assign_objects, reassign
from imfo_runtime.runtime.planner_node import nominal_duration_table

__all__ = ["FleetTaskSpec", "FleetTaskState"]

EXIT_SHARE = 0.3
PARK_TIME = 2.0


@dataclass(frozen=True)
class FleetTaskSpec:
    """One tray for the fleet: its id, deadline (tray s), objects, the robots expected."""

    task_id: str
    deadline: float
    objects: tuple[str, ...]
    robots: tuple[str, ...]
    time_scale: float = 10.0
    handover: float = 2.0
    lead: float = 0.3
    """Wall seconds between publishing the first plan and the tray's start."""
    ordered: bool = False
    """The objects land in ``objects``' order, each robot a contiguous run of them (as the
    in-process MuJoCo fleet plans the ring: a later place must not reach over an earlier one's
    slot out of turn); False: any split and order (the timed plant)."""
    layout: str = "ring"
    """The robots' bases (``fleet.scene.FLEET_LAYOUTS``). ``sides``: a robot takes only the
    objects whose slots it sees as the one-arm robot does (``fleet.scene.slot_reach``), in any
    landing order (``fleet.plan.fleet_setup``'s rules), a lost robot's too."""

    @classmethod
    def build(cls, *, task_id: str = "tray", deadline: float, robots: tuple[str, ...],
              objects: tuple[str, ...] | None = None, time_scale: float = 10.0,
              handover: float = 2.0, ordered: bool = False,
              layout: str = "ring") -> FleetTaskSpec:
        """Check every field.

        Raises:
            InputError: one line naming the field, its value and what is allowed.
        """
        # here, not at the top: the execution package loads MuJoCo and SciPy (~2 s), which the
        # fleet's processes need only once they plan
        from imfo_runtime.execution.task import TRAY_ORDER

        objects = TRAY_ORDER if objects is None else tuple(objects)
        fleet_keys(robots=tuple(robots))
        if not isinstance(task_id, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", task_id):
            raise InputError(f"fleet: field 'task_id' value {task_id!r} is not 1-64 letters, "
                             "digits, '_', '-', '.'")
        if not robots:
            raise InputError("fleet: field 'robots' is empty; give at least one robot name")
        for name, value, low, high in (("deadline", deadline, 0.0, 3600.0),
                                       ("time_scale", time_scale, 0.0, 1000.0),
                                       ("handover", handover, -1e-12, 600.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not low < value <= high:
                raise InputError(f"fleet: field {name!r} value {value!r} is not a number in "
                                 f"({max(low, 0.0):g}, {high:g}]")
        unknown = [o for o in objects if o not in TRAY_ORDER]
        if unknown or not objects or len(set(objects)) != len(objects):
            raise InputError(f"fleet: field 'objects' value {list(objects)!r}: give distinct "
                             f"names out of {list(TRAY_ORDER)}")
        if layout not in ("ring", "sides") or (layout == "sides" and len(robots) > 2):
            raise InputError(f"fleet: field 'layout' value {layout!r}: give 'ring', or 'sides' "
                             "with at most 2 robots")
        return cls(task_id, float(deadline), objects, tuple(robots), float(time_scale),
                   float(handover), ordered=bool(ordered), layout=layout)


@dataclass
class FleetTaskState:
    """The task as the planner tracks it (module docstring)."""

    spec: FleetTaskSpec
    clock: TrayClock
    floors: dict[str, dict] = field(default_factory=dict)
    plan_seq: int = 0
    plan: object | None = None
    placed: dict[str, tuple[str, float]] = field(default_factory=dict)
    partial: dict[str, tuple[str, tuple[str, ...]]] = field(default_factory=dict)
    """Object in progress -> (robot, kinds finished)."""
    ongoing: dict[str, tuple[str, str, float, float]] = field(default_factory=dict)
    """Robot -> (object, kind, start, ends_at) of its step under way."""
    earliest: dict[str, float] = field(default_factory=dict)
    zone_log: list[tuple[str, float, float]] = field(default_factory=list)
    reassigned: list[dict] = field(default_factory=list)
    resumed: int = 0
    zone_free: dict[str, float] = field(default_factory=dict)
    failed: dict[str, tuple[str, str]] = field(default_factory=dict)
    """Object -> (robot, reason) of a step that failed in that robot's world (MuJoCo)."""
    outcomes: dict[str, dict] = field(default_factory=dict)
    """Object -> its outcome where its place ended, in the placing robot's world (MuJoCo)."""
    world_times: dict[str, float] = field(default_factory=dict)
    """Robot -> its MuJoCo world's latest tray time (heartbeats): a re-plan starts from the
    slowest live world's time when that is behind the clock."""

    def now(self) -> float:
        """Tray time a (re)plan starts from: the clock's, or the slowest MuJoCo world's when it
        fell behind (its steps are gated on its own time)."""
        return min([self.clock.now(), *self.world_times.values()])

    # -- durations ------------------------------------------------------------------------------
    def _floor(self, robot: str, obj: str, kind: str) -> float:
        floors = self.floors.get(robot, {})
        return float(floors.get(obj, floors.get("*", {})).get(kind, 0.0))

    def _durations(self, robot: str, obj: str, kind: str) -> dict:
        # here, not at the top: keeps MuJoCo and SciPy off the processes' start-up (see build)
        from imfo_runtime.execution.feasibility import raise_to_floor

        table = nominal_duration_table().speeds(kind)
        return raise_to_floor(table, self._floor(robot, obj, kind))

    def _steps(self, robot: str, obj: str, kinds: tuple[str, ...]):
        out = []
        for kind in kinds:
            per_speed = self._durations(robot, obj, kind)
            fastest = max(min(t.p for t in per_speed.values()), self._floor(robot, obj, kind))
            slowest = max(t.q for t in per_speed.values())
            out.append(StepTimes(kind, obj, per_speed, fastest, slowest,
                                 TRAY_ZONE if kind == "place" else None,
                                 self.earliest.get(obj, 0.0) if kind == "reach" else 0.0))
        return out

    # -- bookkeeping ------------------------------------------------------------------------------
    def in_progress(self, robot: str) -> list[str]:
        """Objects ``robot`` has started and not placed, in the task's order."""
        return [o for o in self.spec.objects if o in self.partial and self.partial[o][0] == robot]

    def unstarted(self) -> list[str]:
        """Objects neither placed nor in progress, in the task's order."""
        return [o for o in self.spec.objects if o not in self.placed and o not in self.partial
                and o not in self.failed]

    def working_robots(self) -> set[str]:
        """Robots with steps in the plan in force."""
        return {r for r, steps in (self.plan.steps.items() if self.plan else ()) if steps}

    def finished(self) -> bool:
        """Every object placed (or failed: it will not be)."""
        return all(o in self.placed or o in self.failed for o in self.spec.objects)

    def work(self, robot: str, objects: tuple[str, ...], now: float):
        """``robot``'s remaining work: the rest of its object(s) in progress, then ``objects``."""
        steps, ready = [], now
        current = self.ongoing.get(robot)
        if current is not None:
            ready = max(now, current[3])
        for obj in self.in_progress(robot):
            finished = set(self.partial[obj][1])
            if current is not None and current[0] == obj:
                finished.add(current[1])
            steps += self._steps(robot, obj, tuple(k for k in STEP_KINDS if k not in finished))
        for obj in objects:
            steps += self._steps(robot, obj, STEP_KINDS)
        return RobotWork(robot, tuple(steps), ready)

    def on_progress(self, message: FleetProgress) -> bool:
        """Account a robot's progress; True when it placed an object."""
        robot, obj, kind = message.robot, message.object, message.kind
        if obj is None or obj not in self.spec.objects or obj in self.placed:
            return False
        if message.event == "step_started":
            self.ongoing[robot] = (obj, kind, float(message.start or message.tray_time),
                                   float(message.ends_at or message.tray_time))
            self.partial.setdefault(obj, (robot, ()))
            return False
        if message.event != "step_finished":
            return False
        if self.ongoing.get(robot, ("",))[0] == obj:
            self.ongoing.pop(robot, None)
        if message.zone is not None and message.zone_release is not None:
            self.zone_log.append((robot, float(message.start or 0.0), float(message.zone_release)))
        if message.outcome:
            self.outcomes[obj] = dict(message.outcome)
        if message.reason:
            self.failed[obj] = (robot, message.reason)
            self.partial.pop(obj, None)
            return False
        if kind == "place":
            self.placed[obj] = (robot, float(message.tray_time))
            self.partial.pop(obj, None)
            return True
        owner, kinds = self.partial.get(obj, (robot, ()))
        self.partial[obj] = (robot, tuple(dict.fromkeys(kinds + (kind,))))
        return False

    def drop_robot(self, robot: str) -> tuple[str, ...]:
        """Forget a robot that dropped out; return its objects not placed (to hand over)."""
        now = self.now()
        current = self.ongoing.pop(robot, None)
        if current is not None and current[1] == "place":
            self.zone_free = {"tray": now + PARK_TIME}
        mine = self.plan.assignment.get(robot, ()) if self.plan is not None else ()
        moved = [o for o in self.spec.objects if o not in self.placed
                 and (o in mine or self.partial.get(o, ("",))[0] == robot)]
        for obj in moved:
            self.partial.pop(obj, None)
            self.earliest[obj] = now + self.spec.handover
        return tuple(moved)

    # -- planning ------------------------------------------------------------------------------
    def _options(self, now: float) -> dict:
        free = {z: t for z, t in self.zone_free.items() if t > now}
        ring = self.spec.layout == "ring"
        landing = self.spec.objects if self.spec.ordered and ring else ()
        options = dict(zone_free=free, exit_share=EXIT_SHARE, park_time=PARK_TIME,
                       landing=landing)
        if not ring:
            # here, not at the top: fleet.scene loads MuJoCo (see build)
            from imfo_runtime.fleet.scene import fleet_layout, slot_reach

            bases = fleet_layout(len(self.spec.robots), self.spec.layout)
            options["reach"] = slot_reach(bases, objects=self.spec.objects)
        return options

    def _allowed(self):
        """The sequences one robot may be given (``fleet.plan.in_order`` for an ordered ring,
        ``in_sequence`` for ``sides``; None: any)."""
        # here, not at the top: fleet.plan loads MuJoCo (see build)
        from imfo_runtime.fleet.plan import in_order, in_sequence

        if self.spec.layout != "ring":
            return in_sequence(self.spec.objects)
        return in_order(self.spec.objects) if self.spec.ordered else None

    def replan(self, robots: list[str], *, reason: str) -> None:
        """Share the unstarted objects out over ``robots`` (``fleet.assign_objects``)."""
        now = max(self.now(), 0.0)
        robots = [r for r in robots if r in self.floors]
        if not robots:
            raise InputError(f"fleet: no live robot to plan for ({reason})")
        plan = assign_objects(self.unstarted(), robots, deadline=self.spec.deadline, now=now,
                              work_for=lambda r, extra: self.work(r, extra, now),
                              allowed=self._allowed(), **self._options(now))
        kept = {r: tuple(self.in_progress(r)) + tuple(plan.assignment.get(r, ())) for r in robots}
        plan.assignment.clear()
        plan.assignment.update(kept)
        self.plan, self.plan_seq = plan, self.plan_seq + 1

    def abandon(self, robot: str, objects: tuple[str, ...], reason: str) -> None:
        """Give up ``objects`` (a lost robot's, that no survivor can take): each is failed with
        ``reason``, so the tray ends when the rest is placed instead of waiting for them."""
        for obj in objects:
            if obj not in self.placed:
                self.failed[obj] = (robot, reason)
                self.partial.pop(obj, None)

    def reassign_from(self, failed: str, moved: tuple[str, ...], robots: list[str]
                      ) -> tuple[str, ...]:
        """Give ``moved`` (the dropped-out robot's) to the survivors (``fleet.reassign``).

        An object no survivor reaches (``sides``: r1 reaches none of r0's) is abandoned
        (:meth:`abandon`), the rest reassigned.

        Returns:
            The objects abandoned.

        Raises:
            InputError: no survivor, or no plan for the reachable rest.
        """
        now = max(self.now(), 0.0)
        survivors = [r for r in robots if r in self.floors and r != failed]
        base = self.plan
        if base is None or not survivors:
            raise InputError(f"fleet: robot {failed!r} dropped out and no robot is left")
        options = self._options(now)
        reach = options.get("reach")
        unreachable = tuple(o for o in moved if reach is not None
                            and not any(o in reach.get(r, frozenset()) for r in survivors))
        if unreachable:
            self.abandon(failed, unreachable, f"not reassigned after {failed} was lost: within "
                                              f"reach of none of the robots left {survivors}")
            moved = tuple(o for o in moved if o not in unreachable)
            if not moved:
                return unreachable
        # reassign() plans over the plan's robots: make it the survivors, own objects first.
        own = {r: tuple(o for o in base.assignment.get(r, ()) if o not in self.placed
                        and o not in moved and o not in self.in_progress(r)) for r in survivors}
        base = dataclasses.replace(base, steps={r: base.steps.get(r, ())
                                                for r in survivors + [failed]})

        def work_for(robot: str, extra: tuple[str, ...]):
            return self.work(robot, own[robot] + tuple(extra), now)

        try:
            plan = reassign(base, failed=failed, moved=moved, work_for=work_for, now=now,
                            earliest=now + self.spec.handover, **options)
        except InputError:
            # the landing order cannot hold (an object of the lost robot was to land before
            # one a survivor has in hand): the handed-over objects land where they can
            options["landing"] = ()
            plan = reassign(base, failed=failed, moved=moved, work_for=work_for, now=now,
                            earliest=now + self.spec.handover, **options)
        plan.assignment.pop(failed, None)
        plan.assignment.update({r: tuple(self.in_progress(r)) + own[r] + tuple(
            o for o in moved if plan.handovers.get(o) == r) for r in survivors})
        self.plan, self.plan_seq = plan, self.plan_seq + 1
        return unreachable

    def assignments(self, robots: list[str], *, reason: str) -> list[FleetAssignment]:
        """One assignment per live robot for the plan in force."""
        out = []
        for robot in robots:
            planned = self.plan.steps.get(robot, ())
            orders = []
            for ps in planned:
                seg = planned[ps.index + 1:ps.segment_end]
                orders.append(StepOrder(
                    object=ps.target, kind=ps.kind, start=ps.start, end=ps.end, due=ps.due,
                    segment=tuple(s.kind for s in seg),
                    durations=_plain(self._durations(robot, ps.target, ps.kind)),
                    segment_durations=tuple(_plain(self._durations(robot, s.target, s.kind))
                                            for s in seg),
                    fastest=self._steps(robot, ps.target, (ps.kind,))[0].fastest,
                    hold_until=ps.hold_until, zone=ps.zone))
            out.append(FleetAssignment(
                task_id=self.spec.task_id, plan_seq=self.plan_seq, robot=robot,
                tray_start_wall=self.clock.start_wall, time_scale=self.clock.scale,
                deadline=self.spec.deadline, objects=self.spec.objects,
                assignment={r: tuple(o) for r, o in self.plan.assignment.items()},
                placed=dict(self.placed), steps=tuple(orders), reason=reason,
                sent_wall=time.time()))
        return out

    # -- restart ----------------------------------------------------------------------------------
    @classmethod
    def resume(cls, spec: FleetTaskSpec, statuses: list[RobotStatus], *,
               floors: dict) -> FleetTaskState | None:
        """The task state from the robots' statuses, or None when none of them has task
        ``spec.task_id``. The latest plan's clock and deadline win over ``spec``'s."""
        mine = [s for s in statuses if s.assignment is not None
                and s.assignment.task_id == spec.task_id]
        if not mine:
            return None
        latest = max((s.assignment for s in mine), key=lambda a: a.plan_seq)
        spec = FleetTaskSpec(spec.task_id, latest.deadline, tuple(latest.objects), spec.robots,
                             latest.time_scale, spec.handover, spec.lead, spec.ordered,
                             spec.layout)
        state = cls(spec, TrayClock(latest.tray_start_wall, latest.time_scale), floors=floors,
                    plan_seq=latest.plan_seq, resumed=1)
        for status in mine:
            state.placed.update({o: (r, float(t)) for o, (r, t) in status.assignment.placed.items()})
            state.placed.update({o: (r, float(t)) for o, (r, t) in status.seen_placed.items()})
        for status in mine:
            for obj, kind, start, end in status.done:
                if kind == "place":
                    state.placed[obj] = (status.robot, float(end))
                    state.zone_log.append((status.robot, float(start), float(end)))
            for obj, kinds in itertools.groupby(status.done, key=lambda d: d[0]):
                if obj not in state.placed:
                    state.partial[obj] = (status.robot, tuple(k for _, k, _, _ in kinds))
            if status.current is not None and status.current[0] not in state.placed:
                obj, kind, start, end = status.current
                state.ongoing[status.robot] = (obj, kind, float(start), float(end))
                state.partial.setdefault(obj, (status.robot, ()))
                if kind == "place":
                    state.zone_free = {"tray": float(end) + PARK_TIME}
        # what the killed planner had been told: failures, and each placed object's outcome as
        # the world of the robot that placed it measures it now
        worlds = {s.robot: s.world for s in mine}
        for status in mine:
            for obj, why in status.failed.items():
                if obj in spec.objects and obj not in state.placed:
                    state.failed[obj] = (status.robot, str(why))
                    state.partial.pop(obj, None)
        for obj, (robot, _) in state.placed.items():
            outcome = worlds.get(robot, {}).get("objects", {}).get(obj)
            if outcome:
                state.outcomes[obj] = dict(outcome)
        return state

    def result(self) -> dict:
        """The finished tray: makespan against the deadline, who placed what, the failures."""
        makespan = max((t for _, t in self.placed.values()), default=float("nan"))
        overlaps = sum(1 for a, b in itertools.combinations(self.zone_log, 2)
                       if a[0] != b[0] and a[1] < b[2] - 1e-9 and b[1] < a[2] - 1e-9)
        error = (makespan - self.spec.deadline) / self.spec.deadline
        return {"task_id": self.spec.task_id, "deadline": self.spec.deadline,
                "makespan": makespan, "error_pct": 100.0 * error,
                "within_5pct": abs(error) <= 0.05,
                "success": not self.failed and all(
                    self.outcomes.get(o, {}).get("on_slot", True) for o in self.spec.objects),
                "placed": {o: [r, t] for o, (r, t) in self.placed.items()},
                "failed": {o: [r, why] for o, (r, why) in self.failed.items()},
                "outcomes": dict(self.outcomes),
                "reassigned": list(self.reassigned), "plan_seq": self.plan_seq,
                "resumed": self.resumed, "zone_overlaps": overlaps,
                "time_scale": self.spec.time_scale}

    def snapshot(self) -> dict:
        """Plain data for the planner's status reply."""
        return {"task": self.spec.task_id, "deadline": self.spec.deadline,
                "tray_time": self.clock.now(), "plan_seq": self.plan_seq,
                "placed": {o: list(v) for o, v in self.placed.items()},
                "partial": {o: [r, list(k)] for o, (r, k) in self.partial.items()},
                "ongoing": {r: list(v) for r, v in self.ongoing.items()},
                "reassigned": list(self.reassigned)}


def _plain(per_speed: dict) -> dict[str, tuple[float, float, float, float]]:
    return {s: (float(t.p), float(t.m), float(t.n), float(t.q)) for s, t in per_speed.items()}
