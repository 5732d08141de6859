"""Assignment of a tray's objects to a fleet's robots (re-exported by :mod:`.fleet`).

Every way of giving each object to a robot that can reach it is scheduled at the fastest
(:func:`~imfo_runtime.execution.fleet.schedule_fleet`); the one whose tray is full soonest wins
(ties: fewer objects away from the first robot, then the enumeration order). A robot handles its
objects in the scenario's order. :func:`reassign` gives a dropped-out robot's objects not yet
started to the survivors the same way, appended after each survivor's own.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from imfo_runtime.errors import InputError
from imfo_runtime.execution.fleet import (
    FleetPlan,
    RobotWork,
    StepTimes,
    _makespan,
    plan_fleet,
    schedule_fleet,
)

__all__ = ["SequenceFn", "SequenceRules", "WorkFn", "assign_objects", "reassign"]


WorkFn = Callable[[str, tuple[str, ...]], RobotWork]
"""(robot, objects added to it, in order) -> that robot's remaining work with them appended."""


SequenceFn = Callable[[tuple[str, ...]], bool]
"""Whether one robot may handle these objects one after the other (in this order)."""

SequenceRules = SequenceFn | Mapping[str, SequenceFn]
"""One rule for every robot, or one per robot."""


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

    def may(robot: str, objs: tuple[str, ...]) -> bool:
        if allowed is None:
            return True
        rule = allowed.get(robot) if isinstance(allowed, Mapping) else allowed
        return rule is None or rule(objs)

    choices = []
    for name in moved:
        able = [r for r in robots if reach is None or name in reach.get(r, frozenset())]
        if not able:
            raise InputError(f"fleet: object {name!r} is within reach of none of the robots "
                             f"{list(robots)}")
        choices.append(able)
    best = None
    for combo in itertools.product(*choices):
        extra = {r: tuple(sorted((o for o, who in zip(moved, combo, strict=True) if who == r),
                                 key=rank[r].__getitem__)) for r in robots}
        if not all(may(r, objs) for r, objs in extra.items() if objs):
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


def _not_before(work: RobotWork, objects: tuple[str, ...], earliest: float) -> RobotWork:
    if earliest <= 0.0 or not objects:
        return work
    steps = tuple(StepTimes(s.kind, s.target, s.durations, s.fastest, s.slowest, s.zone,
                            max(s.earliest, earliest), s.zone_exit) if s.target in objects else s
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

    Returns:
        The :class:`FleetPlan` of the split whose tray is full soonest.

    Raises:
        InputError: no robots, an object no robot can reach, or no allowed split.
    """
    if not robots:
        raise InputError("fleet: field 'robots' is empty; give at least one robot")
    options = dict(zone_free=zone_free, exit_share=exit_share, park_time=park_time,
                   landing=tuple(landing))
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
