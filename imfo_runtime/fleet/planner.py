"""The fleet planner: which robot places which object, and when, so one tray meets one deadline.

Pure functions over plain data (no MuJoCo, no bus): the simulation
(:class:`imfo_runtime.fleet.tray_run.TrayRun`) and the planner's process
(:mod:`imfo_runtime.fleet.nodes.planner_process`) call them and act on the answers; what they are
told about each robot is built by :mod:`imfo_runtime.fleet.plan`.

Inputs. Per robot a :class:`RobotWork`: the steps it still has to do (:class:`StepTimes`: the
fuzzy durations per speed class of the project's planner, already raised to what that robot's
JACO can physically do from where it will be, and the fastest duration), the time it can start
the next one, and which shared zone each step reaches into (the tray for a place).

Shared zones. A zone (the region over the tray; any region two robots' reach envelopes share)
is used by one robot at a time: a run of consecutive steps that reach into it (a place, and the
reach that starts over the tray after it) holds the zone's reservation from its start until
the hand has left: ``zone_exit`` of the run's last step when that is < 1 (the hand path's exit,
:mod:`imfo_runtime.fleet.plan`), else ``exit_share`` of the robot's next step
(:func:`zone_runs`);
another robot's step into the zone starts only after that. Reservations are given in the order
the robots ask for them (the earlier request first; ties: the order of the robots), so the
schedule's zone intervals never overlap (:func:`zone_overlaps` checks a plan). A zone may be
made of parts (``"tray/cup_1+tray/bowl"``, :func:`zone_parts`; the tray cut into one cell per
slot, :mod:`imfo_runtime.fleet.zones`): a run holds the union of its steps' parts, and two
zones exclude each other only when they share a part (:func:`zones_conflict`), so two robots
may work at the two ends of the tray at once. ``"tray"`` is one part: the whole tray.

Timing (:func:`plan_fleet`). The fastest schedule (every step at its fastest, reservations
honoured, waits where a zone is taken) gives the earliest the tray can be full. Every duration
is then stretched by one common factor (each within its learned slowest duration) until the
last object lands at the deadline: all robots work at the same slack, and the reservations are
re-resolved at the stretched durations; a deadline beyond even the slowest durations delays
every robot's start (``start_delay``). An impossible deadline keeps the fastest schedule,
``feasible`` False. The plan gives each step its *milestones*: a zone step may start at its
planned start (``hold_until``) and is due at its planned end; a step before a zone step is due
when that zone step starts (a wait ahead is spent moving slower, not standing); the others are
due at the robot's planned end. At run time each robot asks
:func:`imfo_runtime.timing.plan_next_action` for its next action against that due time
(:func:`segment`), so the fuzzy durations, GMIR and the planner's rule decide every duration.

Assignment (:func:`assign_objects`, :func:`reassign`): every way of giving each object to a
robot that can reach it is scheduled at the fastest (:func:`schedule_fleet`); the one whose tray
is full soonest wins (ties: fewer objects away from the first robot, then the enumeration order).
A robot handles its objects in the scenario's order; with ``permute`` every order of each
robot's objects its rule allows and every landing order (the zone's order) are tried too, the
soonest kept (:func:`assign_objects`). :func:`reassign` gives a dropped-out robot's
objects not yet started to the survivors the same way, appended after each survivor's own.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from imfo_runtime.errors import InputError

__all__ = [
    "TRAY_ZONE",
    "FleetPlan",
    "PlannedStep",
    "RobotWork",
    "SequenceFn",
    "SequenceRules",
    "StepTimes",
    "WorkFn",
    "ZoneUse",
    "assign_objects",
    "plan_fleet",
    "reassign",
    "schedule_fleet",
    "segment",
    "zone_overlaps",
    "zone_parts",
    "zone_runs",
    "zone_union",
    "zones_conflict",
]

TRAY_ZONE = "tray"
"""The zone over the shared tray; every place reaches into it."""

ZONE_JOIN = "+"
"""Joins the parts of a zone made of several (``"tray/bowl+tray/cup_1"``)."""


def zone_parts(zone: str | None) -> frozenset[str]:
    """The parts a zone is made of: ``"a+b"`` of ``a`` and ``b``, a plain name of itself,
    None of none."""
    return frozenset() if zone is None else frozenset(zone.split(ZONE_JOIN))


def zone_union(zones: Sequence[str | None]) -> str | None:
    """The zone made of every part of ``zones`` (its canonical name), None when they have none."""
    parts = sorted(frozenset().union(*(zone_parts(z) for z in zones)))
    return ZONE_JOIN.join(parts) if parts else None


def zones_conflict(a: str | None, b: str | None) -> bool:
    """Whether two zones exclude each other: they share a part (one robot's hand at a time in
    a part; two robots may hold zones with no part in common at once)."""
    return bool(zone_parts(a) & zone_parts(b))


@dataclass(frozen=True)
class StepTimes:
    """What the planner knows of one step of one robot."""

    kind: str
    target: str
    durations: Mapping[str, Any]
    """{speed class: Trapezoid} (s), raised to the robot's physical floor for this step."""
    fastest: float
    """Shortest duration (s) the robot can do it in."""
    slowest: float
    """Longest learned duration (s)."""
    zone: str | None = None
    """The shared zone this step reaches into (None: only the robot's own area)."""
    earliest: float = 0.0
    """Tray time (s) before which it cannot start (an object still being handed over)."""
    zone_exit: float = 1.0
    """Share of this step after which the hand has left ``zone`` for good (1: it stays in to
    the end; as the last step of a zone run, < 1 gives the zone back inside the step, e.g. a
    reach that sets off over the tray)."""
    unseen: float = 0.0
    """Seconds of ``fastest`` the executor's own bound does not know of (measured where the
    JACO's limits stretched its fitted path, ``FleetCell.action_floors``)."""


@dataclass(frozen=True)
class RobotWork:
    """One robot's remaining steps, next first, and when it can start the next."""

    robot: str
    steps: tuple[StepTimes, ...]
    ready_at: float = 0.0


@dataclass(frozen=True)
class ZoneUse:
    """One reservation: ``robot`` holds ``zone`` over [start, end) (tray time, s)."""

    zone: str
    robot: str
    step: int
    start: float
    end: float


@dataclass(frozen=True)
class PlannedStep:
    """One step in the plan: planned start / end, its milestones, the wait before it."""

    robot: str
    index: int
    kind: str
    target: str
    start: float
    end: float
    wait: float
    """Seconds the fastest-first schedule stands still before it (a zone taken)."""
    zone: str | None
    hold_until: float | None
    """A zone step may not start before this (tray time); None: no zone."""
    due: float
    """When the segment this step belongs to should end (tray time, s)."""
    segment_end: int
    """Index (exclusive) of the last step of this step's segment."""
    zone_exit: float = 1.0
    """As :attr:`StepTimes.zone_exit`."""
    unseen: float = 0.0
    """As :attr:`StepTimes.unseen`."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class FleetPlan:
    """Who does what when: per-robot planned steps, the zone reservations, the verdict."""

    deadline: float
    now: float
    assignment: dict[str, tuple[str, ...]]
    """Objects per robot, in the order it handles them (including those already started)."""
    steps: dict[str, tuple[PlannedStep, ...]]
    """Per robot, its remaining steps, next first."""
    reservations: tuple[ZoneUse, ...]
    fastest_makespan: float
    """Earliest tray time the last object can land."""
    makespan: float
    """Planned tray time of the last landing (the deadline when feasible)."""
    scale: float
    """Common stretch of the fastest durations (1: as fast as possible)."""
    feasible: bool
    handovers: dict[str, str] = field(default_factory=dict)
    """Object -> robot it was moved to by :func:`reassign`."""
    start_delay: float = 0.0
    """Seconds every robot waits before its first step: the deadline lies beyond even the
    slowest learned schedule (0 otherwise)."""

    def planned(self, robot: str, index: int) -> PlannedStep:
        """Robot ``robot``'s step ``index`` (counted in this plan's remaining steps)."""
        return self.steps[robot][index]

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready)."""
        return {
            "deadline": self.deadline, "now": self.now,
            "assignment": {r: list(o) for r, o in self.assignment.items()},
            "steps": {r: [s.to_dict() for s in steps] for r, steps in self.steps.items()},
            "reservations": [dict(u.__dict__) for u in self.reservations],
            "fastest_makespan": self.fastest_makespan, "makespan": self.makespan,
            "scale": self.scale, "feasible": self.feasible, "handovers": dict(self.handovers),
            "start_delay": self.start_delay,
        }


def _duration(step: StepTimes, scale: float) -> float:
    return min(max(step.fastest * scale, step.fastest), max(step.slowest, step.fastest))


def schedule_fleet(
    work: Sequence[RobotWork],
    *,
    scale: float = 1.0,
    zone_free: Mapping[str, float] | None = None,
    exit_share: float = 0.3,
    park_time: float | Mapping[str, float] = 2.0,
    landing: Sequence[str] = (),
) -> tuple[dict[str, list[tuple[float, float, float]]], list[ZoneUse]]:
    """List-schedule every robot's steps at ``scale`` x their fastest durations, zones honoured.

    Args:
        work: the robots' remaining steps.
        scale: common stretch (>= 1) of the fastest durations (each clipped to its slowest).
        zone_free: zone -> tray time it is free (held now by someone); missing: free.
        exit_share: share of the robot's next step during which a zone stays held.
        park_time: seconds a robot's last zone run holds the zone after it (its arm leaving
            for its rest pose); a mapping gives it per robot (missing: 0).
        landing: the order objects must land on the tray in (a zone run that places one starts
            after the places of those before it still to do); empty: any order.

    Returns:
        ({robot: [(start, end, wait) per step]}, reservations in the order given).
    """
    free: dict[str, tuple[float, str | None]] = {z: (float(t), None)
                                                 for z, t in (zone_free or {}).items()}
    cursor = {w.robot: (float(w.ready_at), 0) for w in work}
    steps = {w.robot: w.steps for w in work}
    times: dict[str, list[tuple[float, float, float]]] = {w.robot: [] for w in work}
    uses: list[ZoneUse] = []
    order = [w.robot for w in work]
    landing = list(landing)
    to_place = {s.target for w in work for s in w.steps if s.kind == "place"}
    landed: dict[str, float] = {}

    def not_before(robot: str) -> float | None:
        """Earliest start of ``robot``'s next step by the landing order; None: not yet known."""
        index = cursor[robot][1]
        step = steps[robot][index]
        if step.zone is None or _continues_run(steps[robot], index) or step.kind != "place" \
                or step.target not in landing:
            return -math.inf
        before = [o for o in landing[:landing.index(step.target)] if o in to_place]
        if any(o not in landed for o in before):
            return None
        return max((landed[o] for o in before), default=-math.inf)

    while True:
        pending = []
        for k, r in enumerate(order):
            if cursor[r][1] < len(steps[r]) and (bound := not_before(r)) is not None:
                pending.append((max(cursor[r][0], steps[r][cursor[r][1]].earliest, bound), k, r))
        if not pending:
            if any(cursor[r][1] < len(steps[r]) for r in order):
                raise InputError(f"fleet: no robot can go on in the landing order {landing}")
            break
        ready, _, robot = min(pending)
        index = cursor[robot][1]
        step = steps[robot][index]
        duration = _duration(step, scale)
        start = ready
        if step.zone is not None and not _continues_run(steps[robot], index):
            # a run of consecutive steps into one zone holds it from its start to its end
            # plus ``exit_share`` of the step after it (the hand leaving); it waits for the
            # other robots' zones that share a part with it (its own earlier hold is the same
            # hand: a run into a larger zone right after a place grows its hold)
            claim = step.zone
            start = max([ready] + [t for z, (t, owner) in free.items()
                                   if owner != robot and zones_conflict(z, claim)])
            last = index
            while last + 1 < len(steps[robot]) and _continues_run(steps[robot], last + 1):
                last += 1
            run = sum(_duration(s, scale) for s in steps[robot][index:last + 1])
            after = steps[robot][last + 1] if last + 1 < len(steps[robot]) else None
            leaving = steps[robot][last]
            if leaving.zone_exit < 1.0:  # the hand leaves inside the run's last step
                hold = -(1.0 - max(leaving.zone_exit, 0.0)) * _duration(leaving, scale)
            else:
                park = park_time.get(robot, 0.0) if isinstance(park_time, Mapping) else park_time
                hold = exit_share * _duration(after, scale) if after is not None else park
            free[claim] = (max(free.get(claim, (-math.inf, None))[0], start + run + hold), robot)
            uses.append(ZoneUse(claim, robot, index, start, start + run + hold))
        end = start + duration
        if step.kind == "place":
            landed[step.target] = end
        times[robot].append((start, end, start - cursor[robot][0]))
        cursor[robot] = (end, index + 1)
    return times, uses


def _continues_run(steps: Sequence[StepTimes], index: int) -> bool:
    """Whether step ``index`` reaches into the same zone as the step before it (one hold)."""
    return index > 0 and steps[index].zone is not None and steps[index - 1].zone == steps[index].zone


def zone_runs(steps: Sequence[StepTimes]) -> list[tuple[int, int]]:
    """(first, last exclusive) of each run of consecutive steps into one zone: each run is one
    reservation (asked for before its first step, given back after its last; a run into
    another zone right after it is asked for while the hand is still in the first)."""
    runs = []
    for i, step in enumerate(steps):
        if step.zone is None:
            continue
        if _continues_run(steps, i):
            runs[-1] = (runs[-1][0], i + 1)
        else:
            runs.append((i, i + 1))
    return runs


def _makespan(times: Mapping[str, list[tuple[float, float, float]]], now: float) -> float:
    return max([now] + [t[-1][1] for t in times.values() if t])


def plan_fleet(
    work: Sequence[RobotWork],
    *,
    deadline: float,
    now: float = 0.0,
    assignment: Mapping[str, Sequence[str]] | None = None,
    zone_free: Mapping[str, float] | None = None,
    exit_share: float = 0.3,
    park_time: float | Mapping[str, float] = 2.0,
    handovers: Mapping[str, str] | None = None,
    landing: Sequence[str] = (),
) -> FleetPlan:
    """Time every robot's remaining steps so the last object lands at ``deadline`` (module doc).

    Args:
        work: per robot its remaining steps and when it can start (tray time, s).
        deadline: the tray's deadline (tray time, s from the tray's start).
        now: tray time of the plan.
        assignment: objects per robot for the record (default: from ``work``).
        zone_free, exit_share, park_time, landing: as :func:`schedule_fleet`.
        handovers: object -> robot, for the record (:func:`reassign`).

    Returns:
        A :class:`FleetPlan`; ``feasible`` False when even the fastest schedule is late.
    """
    if not math.isfinite(deadline) or deadline <= 0:
        raise InputError(f"fleet: deadline {deadline!r} is not a finite number of seconds > 0")
    options = dict(zone_free=zone_free, exit_share=exit_share, park_time=park_time,
                   landing=tuple(landing))
    fastest_times, _ = schedule_fleet(work, scale=1.0, **options)
    fastest = _makespan(fastest_times, now)
    scale = 1.0
    if fastest < deadline:
        # The makespan grows with the stretch (each duration does, up to its slowest):
        # bisect for the stretch that lands the last object at the deadline.
        top = max(max((s.slowest / max(s.fastest, 1e-9) for w in work for s in w.steps),
                      default=1.0), 1.0)
        if _makespan(schedule_fleet(work, scale=top, **options)[0], now) <= deadline:
            scale = top
        else:
            low, high = 1.0, top
            for _ in range(50):
                mid = 0.5 * (low + high)
                if _makespan(schedule_fleet(work, scale=mid, **options)[0], now) <= deadline:
                    low = mid
                else:
                    high = mid
            scale = low
    times, uses = schedule_fleet(work, scale=scale, **options)
    makespan = _makespan(times, now)
    delay = 0.0
    if makespan < deadline - 1e-9 and any(w.steps for w in work):
        # Even the slowest learned durations finish early: every robot starts later instead.
        delay = deadline - makespan
        work = [RobotWork(w.robot, w.steps, w.ready_at + delay) for w in work]
        times, uses = schedule_fleet(work, scale=scale, **options)
        makespan = _makespan(times, now)
    planned = {w.robot: _milestones(w, times[w.robot]) for w in work}
    if assignment is None:
        assignment = {w.robot: tuple(dict.fromkeys(s.target for s in w.steps)) for w in work}
    return FleetPlan(
        deadline=float(deadline), now=float(now),
        assignment={r: tuple(o) for r, o in assignment.items()}, steps=planned,
        reservations=tuple(uses), fastest_makespan=fastest, makespan=makespan, scale=scale,
        feasible=fastest <= deadline + 1e-9, handovers=dict(handovers or {}),
        start_delay=float(delay))


def _milestones(work: RobotWork, times: list[tuple[float, float, float]]) -> tuple[PlannedStep, ...]:
    count = len(work.steps)
    end_of_robot = times[-1][1] if times else work.ready_at
    out = []
    for i, (step, (start, end, wait)) in enumerate(zip(work.steps, times, strict=True)):
        if step.zone is not None:
            due, seg_end, hold = end, i + 1, start
        else:
            nxt = next((j for j in range(i + 1, count) if work.steps[j].zone is not None), count)
            due = times[nxt][0] if nxt < count else end_of_robot
            seg_end, hold = nxt, None
        out.append(PlannedStep(work.robot, i, step.kind, step.target, start, end, wait,
                               step.zone, hold, due, seg_end, float(step.zone_exit),
                               float(step.unseen)))
    return tuple(out)


def segment(plan: FleetPlan, robot: str, index: int) -> tuple[int, int, float]:
    """(first, last exclusive, due) of the segment of ``robot``'s step ``index``: the steps
    :func:`imfo_runtime.timing.plan_next_action` is asked about together, and their due time."""
    step = plan.planned(robot, index)
    return index, step.segment_end, step.due


def zone_overlaps(plan: FleetPlan) -> list[tuple[ZoneUse, ZoneUse]]:
    """Pairs of reservations of zones sharing a part by two robots that overlap in time
    (none, by design)."""
    found = []
    for a, b in itertools.combinations(plan.reservations, 2):
        if zones_conflict(a.zone, b.zone) and a.robot != b.robot and a.start < b.end - 1e-9 \
                and b.start < a.end - 1e-9:
            found.append((a, b))
    return found


# -- assignment ---------------------------------------------------------------------------------
WorkFn = Callable[[str, tuple[str, ...]], RobotWork]
"""(robot, objects added to it, in order) -> that robot's remaining work with them appended."""


SequenceFn = Callable[[tuple[str, ...]], bool]
"""Whether one robot may handle these objects one after the other (in this order)."""

SequenceRules = SequenceFn | Mapping[str, SequenceFn]
"""One rule for every robot, or one per robot."""


def _sequence_allowed(allowed: SequenceRules | None, robot: str, objs: tuple[str, ...]) -> bool:
    """Whether ``allowed`` (one rule for every robot, a rule per robot, or None) lets ``robot``
    handle ``objs`` in that order."""
    if allowed is None:
        return True
    rule = allowed.get(robot) if isinstance(allowed, Mapping) else allowed
    return rule is None or rule(objs)


def _robots_in_reach(moved: Sequence[str], robots: Sequence[str],
                     reach: Mapping[str, frozenset[str]] | None) -> list[list[str]]:
    """Per object of ``moved``, the robots that reach it (all of them without ``reach``).

    Raises:
        InputError: an object within reach of none.
    """
    choices = []
    for name in moved:
        able = [r for r in robots if reach is None or name in reach.get(r, frozenset())]
        if not able:
            raise InputError(f"fleet: object {name!r} is within reach of none of the robots "
                             f"{list(robots)}")
        choices.append(able)
    return choices


def _best_split(moved: Sequence[str], robots: Sequence[str], *, work_for: WorkFn,
                reach: Mapping[str, frozenset[str]] | None, now: float,
                options: Mapping[str, Any], earliest: float = 0.0,
                allowed: SequenceRules | None = None,
                orders: Mapping[str, Sequence[str]] | None = None):
    """The split of ``moved`` over ``robots`` whose fastest schedule ends soonest (each
    robot's share in its order of ``orders``, default ``moved``'s)."""
    rank = {r: {o: k for k, o in enumerate((orders or {}).get(r, moved))} for r in robots}
    for r in robots:
        missing = [o for o in moved if o not in rank[r]]
        if missing:
            raise InputError(f"fleet: field 'orders' value for robot {r!r} lacks {missing}")

    choices = _robots_in_reach(moved, robots, reach)
    best = None
    for combo in itertools.product(*choices):
        extra = {r: tuple(sorted((o for o, who in zip(moved, combo, strict=True) if who == r),
                                 key=rank[r].__getitem__)) for r in robots}
        if not all(_sequence_allowed(allowed, r, objs) for r, objs in extra.items() if objs):
            continue
        work = [_not_before(work_for(r, extra[r]), extra[r], earliest) for r in robots]
        times, _ = schedule_fleet(work, **options)
        # ties: fewer objects away from the first robot, then the enumeration order
        key = (round(_makespan(times, now), 9), sum(1 for who in combo if who != robots[0]))
        if best is None or key < best[0]:
            best = (key, extra, work)
    if best is None:
        raise InputError(f"fleet: no split of the objects {list(moved)} over the robots "
                         f"{list(robots)} gives every robot a sequence it can do")
    return best[1], best[2]


def _best_landing(moved: Sequence[str], robots: Sequence[str], *, work_for: WorkFn,
                  reach: Mapping[str, frozenset[str]] | None, now: float,
                  options: Mapping[str, Any], earliest: float = 0.0,
                  allowed: SequenceRules | None = None):
    """Every split of ``moved`` over ``robots`` and every order the objects may land in
    (each robot handles its share in that order, if ``allowed``; the zone is taken in it), or
    with each robot in that order landing in any (zones granted as they are asked for): the
    one whose fastest schedule ends soonest (ties: fewer objects away from the first robot,
    then the enumeration order). Returns ``(split, work, landing)``."""

    choices = _robots_in_reach(moved, robots, reach)
    cache: dict[tuple[str, tuple[str, ...]], RobotWork] = {}

    def work_of(robot: str, objs: tuple[str, ...]) -> RobotWork:
        if (robot, objs) not in cache:  # a robot's work is the same in every landing order
            cache[robot, objs] = _not_before(work_for(robot, objs), objs, earliest)
        return cache[robot, objs]

    best = None
    rest = {k: v for k, v in options.items() if k != "landing"}
    for combo in itertools.product(*choices):
        owner = dict(zip(moved, combo, strict=True))
        away = sum(1 for who in combo if who != robots[0])
        for order in itertools.permutations(moved):
            extra = {r: tuple(o for o in order if owner[o] == r) for r in robots}
            if not all(_sequence_allowed(allowed, r, objs) for r, objs in extra.items() if objs):
                continue
            work = [work_of(r, extra[r]) for r in robots]
            # landing in this order, or in any (zones with no part in common may be used at
            # once: a landing order would make their places wait for each other)
            for landing in (order, ()):
                times, _ = schedule_fleet(work, landing=landing, **rest)
                key = (round(_makespan(times, now), 9), away)
                if best is None or key < best[0]:
                    best = (key, extra, work, landing)
    if best is None:
        raise InputError(f"fleet: no split of the objects {list(moved)} over the robots "
                         f"{list(robots)} gives every robot a sequence it can do")
    return best[1], best[2], best[3]


def _not_before(work: RobotWork, objects: tuple[str, ...], earliest: float) -> RobotWork:
    if earliest <= 0.0 or not objects:
        return work
    steps = tuple(StepTimes(s.kind, s.target, s.durations, s.fastest, s.slowest, s.zone,
                            max(s.earliest, earliest), s.zone_exit, s.unseen)
                  if s.target in objects else s
                  for s in work.steps)
    return RobotWork(work.robot, steps, work.ready_at)


def assign_objects(
    objects: Sequence[str],
    robots: Sequence[str],
    *,
    work_for: WorkFn,
    deadline: float,
    reach: Mapping[str, frozenset[str]] | None = None,
    now: float = 0.0,
    zone_free: Mapping[str, float] | None = None,
    exit_share: float = 0.3,
    park_time: float | Mapping[str, float] = 2.0,
    allowed: SequenceRules | None = None,
    landing: Sequence[str] = (),
    orders: Mapping[str, Sequence[str]] | None = None,
    permute: bool = False,
) -> FleetPlan:
    """Give each object to a robot and time everything (module docstring).

    Args:
        objects: the objects to place, in the scenario's order (each robot keeps it).
        robots: the robots that may take them, in a fixed order (ties go to the earlier).
        work_for: a robot's work when given these objects (durations from its pose).
        deadline, now, zone_free, exit_share, park_time, landing: as :func:`plan_fleet`.
        reach: robot -> the objects it can take (default: every object).
        allowed: whether a robot can handle a sequence of objects (default: any); one rule,
            or robot -> its rule.
        orders: robot -> the order it handles objects in (default ``objects``'s).
        permute: each robot's objects in any order ``allowed`` takes, landing in any order
            (``orders`` and ``landing`` unused): the split, orders and landing order (the
            zone's order) whose tray is full soonest (:func:`_best_landing`).

    Returns:
        The :class:`FleetPlan` of the split whose tray is full soonest.

    Raises:
        InputError: no robots, an object no robot can reach, or no allowed split.
    """
    if not robots:
        raise InputError("fleet: field 'robots' is empty; give at least one robot")
    options = dict(zone_free=zone_free, exit_share=exit_share, park_time=park_time,
                   landing=tuple(landing))
    if permute:
        extra, work, chosen = _best_landing(objects, robots, work_for=work_for, reach=reach,
                                            now=now, options=options, allowed=allowed)
        options["landing"] = tuple(chosen)
    else:
        extra, work = _best_split(objects, robots, work_for=work_for, reach=reach, now=now,
                                  options=options, allowed=allowed, orders=orders)
    return plan_fleet(work, deadline=deadline, now=now, assignment=extra, **options)


def reassign(
    plan: FleetPlan,
    *,
    failed: str,
    moved: Sequence[str],
    work_for: WorkFn,
    now: float,
    earliest: float,
    reach: Mapping[str, frozenset[str]] | None = None,
    zone_free: Mapping[str, float] | None = None,
    exit_share: float = 0.3,
    park_time: float | Mapping[str, float] = 2.0,
    allowed: SequenceRules | None = None,
    landing: Sequence[str] = (),
    orders: Mapping[str, Sequence[str]] | None = None,
) -> FleetPlan:
    """The plan after robot ``failed`` dropped out: ``moved`` (its objects not started) go to
    the survivors, each after a survivor's own objects, where the tray is full soonest.

    Args:
        plan: the plan in force.
        failed: the robot that dropped out.
        moved: its objects to hand over, in the scenario's order.
        work_for: a survivor's remaining work with the given objects appended.
        now: tray time of the re-plan.
        earliest: tray time a handed-over object stands at its new robot's station (its reach
            cannot start before).
        reach, zone_free, exit_share, park_time, allowed, orders: as :func:`assign_objects`
            (``allowed`` judges the objects handed to one survivor, a batch of their own, in
            its order of ``orders``).

    Returns:
        A plan over the survivors; ``handovers`` maps each moved object to its new robot.

    Raises:
        InputError: no survivor, or a moved object within reach of none.
    """
    survivors = [r for r in plan.steps if r != failed]
    if not survivors:
        raise InputError(f"fleet: robot {failed!r} dropped out and no robot is left")
    options = dict(zone_free=zone_free, exit_share=exit_share, park_time=park_time,
                   landing=tuple(landing))
    extra, work = _best_split(tuple(moved), survivors, work_for=work_for, reach=reach, now=now,
                              options=options, earliest=earliest, allowed=allowed, orders=orders)
    assignment = {r: tuple(plan.assignment.get(r, ())) + extra[r] for r in survivors}
    assignment[failed] = tuple(o for o in plan.assignment.get(failed, ()) if o not in moved)
    handovers = {o: r for r, objs in extra.items() for o in objs}
    return plan_fleet(work, deadline=plan.deadline, now=now, assignment=assignment,
                      handovers={**plan.handovers, **handovers}, **options)
