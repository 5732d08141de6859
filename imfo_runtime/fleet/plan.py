"""What the fleet planner is told about one robot's share of a tray, and the tray's plan.

:func:`robot_work` turns a robot's objects into the planner's :class:`~.fleet.StepTimes`: the
fuzzy durations raised to that JACO's physical floors, and which steps reach into the tray zone
and when the hand leaves it (:func:`zone_steps`). :func:`plan_tray` assigns a tray's objects and
times them (:func:`~imfo_runtime.fleet.planner.assign_objects`).

Zone steps from the hand path (:func:`zone_steps`). Each step's hand path is estimated from its
demonstration (``reproducer.reference_joints``) with its start moved onto where the arm will be
(the previous step's estimated end; a minimum-jerk blend, as the executor's joint blend fits a
reproduction's start), run through the arm's forward kinematics at its base pose: a step whose
grip or wrist site comes within the zone's radius of the tray's axis reaches into the zone (a
place always does). The last step of a zone run that is not a place (a reach setting off from
over the tray) gives the zone back at its estimated exit plus ``exit_margin`` of its duration
(``StepTimes.zone_exit``). Without ``reference_joints`` every reach and place is a zone step
(:func:`into_tray`). At run time the release is geometric (the hand out and its planned path
staying out, :mod:`imfo_runtime.fleet.zones`); the estimate only times the plan.

Orders and the bound (issue 25). With ``permute`` (the ``sides`` layout) the planner tries
every split, every order of each robot's objects that :func:`order_rules` allows and every
landing order, which is also the order the robots take the tray zone in, and keeps the soonest:
the reaches between objects differ by seconds (a reach across IK branches, bowl -> ``cup_1``,
13.3 s; home -> ``cup_1`` 6.7 s). Each step's floor is raised to what the executor measured for
it from the same step before (``FleetCell.action_floors``, filled by a tray run wherever the
JACO's limits stretched a fitted path; ``fleet.scenario.rehearse``), and ``StepTimes.unseen``
says how much of that the executor's own bound cannot see.

Extra objects (``fleet.extras``: ``cup_3``) are planned under their role's name and
named in the plan; objects sharing a station spot are handled far slot first
(:mod:`imfo_runtime.fleet.serving`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from imfo_runtime.execution.config import ExecutorConfig
from imfo_runtime.execution.executor import duration_floors
from imfo_runtime.execution.feasibility import floored_durations, motion_floor
from imfo_runtime.execution.retarget import wrap_offset
from imfo_runtime.execution.task import ActionStep
from imfo_runtime.fleet.cell import ArmCell, FleetCell
from imfo_runtime.fleet.extras import EXTRA_OBJECTS, object_role
from imfo_runtime.fleet.planner import (
    TRAY_ZONE,
    FleetPlan,
    RobotWork,
    StepTimes,
    assign_objects,
    zone_union,
)
from imfo_runtime.fleet.scene import fleet_layout, slot_reach, station_spots
from imfo_runtime.fleet.serving import executor_steps, robot_orders, serving_queue
from imfo_runtime.fleet.zones import CELL_PREFIX, DEFAULT_ZONE_RADIUS, hand_points, tray_cells
from imfo_runtime.formulas import minimum_jerk_phase

__all__ = ["EXIT_MARGIN", "KNOCK_ORDER", "SOONEST", "batch_zones", "fleet_setup", "in_order", "in_sequence",
           "into_tray", "order_rules", "park_estimate", "plan_tray", "reach_start", "ready_poses",
           "robot_work", "sequence_rules", "start_poses", "tray_spots", "zone_cells", "zone_steps"]

SOONEST = 1e-3
"""A deadline below any tray: :func:`plan_tray` asked with it plans the soonest tray (its
``fastest_makespan``); with ``permute`` a deadline the tray's own order meets keeps that."""

EXIT_MARGIN = 0.1
"""Share of a leaving step's duration added to its estimated zone exit."""


def into_tray(steps: Sequence[Any]) -> list[bool]:
    """Which steps reach into the tray zone when the hand path cannot be estimated: every place
    and every reach (a reach after a place sets off over the tray; one from home or from
    another object can cross it). Grasps happen at the robot's own station."""
    return [s.kind in ("place", "reach") for s in steps]


def zone_cells(cell: FleetCell, objects: Sequence[str]) -> dict[str, np.ndarray]:
    """The tray cut into one cell per slot of ``objects`` (:func:`~imfo_runtime.fleet.zones.tray_cells`):
    cell name (``"tray/<object>"``) -> the slot's world (x, y); empty: one cell."""
    return {CELL_PREFIX + name: np.asarray(cell.slots[name], dtype=float)[:2] for name in objects}


def zone_steps(arm: ArmCell, steps: Sequence[Any], *, reproducer: Any,
               q_from: np.ndarray | None = None, radius: float = DEFAULT_ZONE_RADIUS,
               exit_margin: float = EXIT_MARGIN, names: Sequence[str] | None = None,
               cells: Sequence[str] = ()) -> list[tuple[str | None, float]]:
    """Per step: (the zone it reaches into or None, share of it after which the hand has left).

    Args:
        arm: the robot's arm cell (base pose, kinematics).
        steps: the ``ActionStep`` s it will do, in order.
        reproducer: gives ``reference_joints(step)`` (T, 6); without it :func:`into_tray`.
        q_from: joints it starts from (default: its servo's command now).
        radius: the zone's radius about the tray's axis (m).
        exit_margin: share of a leaving step's duration added to its estimated exit.
        names: the object each step acts on (default: the steps' targets).
        cells: objects whose slots cut the tray into cells (:func:`zone_cells`); a step's zone
            is then the cells its hand path enters (a place: its own slot's at least); empty:
            the whole tray, ``TRAY_ZONE``.

    Returns:
        One ``(zone, exit)`` per step; ``exit`` < 1 only on the last step of a zone run that is
        not a place.
    """
    names = [s.target for s in steps] if names is None else list(names)
    slots = zone_cells(arm.fleet, cells)
    whole = zone_union(list(slots)) if slots else TRAY_ZONE
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return [(whole if into else None, 1.0) for into in into_tray(steps)]
    centre = arm.fleet.object_position("tray")[:2]
    q_prev = np.asarray(arm.servo.command.q if q_from is None else q_from, dtype=float)
    inside_per_step, zones = [], []
    for step, name in zip(steps, names, strict=True):
        ref = np.asarray(reference(step), dtype=float)
        delta = wrap_offset(q_prev - ref[0], continuous=arm.continuous)
        weight = minimum_jerk_phase(np.linspace(0.0, 1.0, len(ref)))
        path = ref + (1.0 - weight)[:, None] * delta
        points = hand_points(arm, path)
        xy = points[..., :2] - centre
        inside = np.any(np.einsum("tki,tki->tk", xy, xy) <= radius**2, axis=1)
        inside_per_step.append(inside)
        entered = tray_cells(points.reshape(-1, 3), centre=centre, radius=radius, slots=slots)
        if step.kind == "place":
            entered |= {CELL_PREFIX + name} if slots else {TRAY_ZONE}
        zones.append(zone_union(sorted(entered)) if entered else None)
        q_prev = path[-1]
    out = []
    for k, (step, inside) in enumerate(zip(steps, inside_per_step, strict=True)):
        last_of_run = zones[k] is not None and (k + 1 == len(steps) or zones[k + 1] is None)
        exit_share = 1.0
        if last_of_run and step.kind != "place" and inside.any():
            last_in = int(np.flatnonzero(inside)[-1])
            exit_share = min(1.0, (last_in + 1) / max(len(inside) - 1, 1) + exit_margin)
        out.append((zones[k], exit_share))
    return out


def robot_work(arm: ArmCell, objects: Sequence[str], *, reproducer: Any, durations: Any,
               config: ExecutorConfig = ExecutorConfig(), ready_at: float = 0.0,
               q_from: np.ndarray | None = None, earliest: float = 0.0,
               cells: Sequence[str] = ()) -> RobotWork:
    """What the planner knows of ``arm`` placing ``objects`` (in order) from ``q_from``.

    Args:
        arm: the robot's arm cell (limits, pose).
        objects: the objects it is to place, in order.
        reproducer, durations, config: as :func:`~imfo_runtime.execution.executor.task_events`'s.
        ready_at: tray time it can start (s).
        q_from: joints it starts from (default: its servo's command now).
        earliest: tray time before which none of these objects can be started.
        cells: the objects whose slots cut the tray into cells (:func:`zone_steps`).

    Returns:
        A :class:`RobotWork` of reach/grasp/place steps, zones from :func:`zone_steps`.
    """
    if not objects:
        return RobotWork(arm.name, (), float(ready_at))
    task, names = executor_steps(objects)
    steps = task.steps
    own = duration_floors(reproducer, steps, arm, config, q_from=q_from)
    # what the executor really needed for a step from the same one before (its fitted path
    # from where the arm was, stretched to the limits): the bound from the demonstrations'
    # joints alone is low by up to seconds (a place turned clear of a placed object)
    measured = getattr(arm.fleet, "action_floors", {})
    keys = [(s.kind, n) for s, n in zip(steps, names, strict=True)]
    floors = [max(f, measured.get((arm.name, keys[k - 1] if k else None, keys[k]), 0.0))
              for k, f in enumerate(own)]
    learned = durations.task([s.kind for s in steps])
    remaining = floored_durations(learned, floors)
    # the executor plans with its own bound: the seconds it cannot see, for its deadline
    unseen = [min(float(t.p) for t in mine.values()) - min(float(t.p) for t in its.values())
              for mine, its in zip(remaining, floored_durations(learned, own), strict=True)]
    times = []
    zoned = zone_steps(arm, steps, reproducer=reproducer, q_from=q_from, names=names,
                       cells=cells)
    for step, name, per_speed, (zone, exit_share), hidden in zip(steps, names, remaining, zoned,
                                                                 unseen, strict=True):
        fastest = min(float(t.p) for t in per_speed.values())
        slowest = max(float(t.q) for t in per_speed.values())
        times.append(StepTimes(step.kind, name, per_speed, fastest, slowest, zone,
                               float(earliest), float(exit_share), max(float(hidden), 0.0)))
    return RobotWork(arm.name, tuple(times), float(ready_at))


def batch_zones(plan: FleetPlan, robot: str, steps, names, arm: ArmCell,
                reproducer: Any, cells: Sequence[str] = ()) -> tuple[list[str | None], list[float]]:
    """Per step of a batch (executor steps and the object each acts on): the zone it reaches
    into (None: none) and its ``zone_exit``, as the plan has it (the same estimate,
    :func:`zone_steps` with ``cells``, where the plan does not know the steps).

    Returns:
        ``(zones, exits)``, one entry per step each.
    """
    planned = {(p.kind, p.target): p for p in plan.steps.get(robot, ())}
    keys = [(s.kind, n) for s, n in zip(steps, names, strict=True)]
    if all(k in planned for k in keys):
        chosen = [planned[k] for k in keys]
        return [p.zone for p in chosen], [float(p.zone_exit) for p in chosen]
    estimated = zone_steps(arm, steps, reproducer=reproducer, names=names, cells=cells)
    return [zone for zone, _ in estimated], [exit_share for _, exit_share in estimated]


def plan_tray(cell: FleetCell, objects: Sequence[str], *, deadline: float, reproducer: Any,
              durations: Any, config: ExecutorConfig = ExecutorConfig(),
              robots: Sequence[str] | None = None,
              reach: Mapping[str, frozenset[str]] | None = None,
              landing: Sequence[str] | None = None,
              contiguous: bool = True,
              orders: Mapping[str, Sequence[str]] | None = None,
              permute: bool = False, from_first_reach: bool = False,
              cells: Sequence[str] = ()) -> FleetPlan:
    """Assign ``objects`` to the fleet's robots (each at its rest pose) and time them for
    ``deadline``.

    Args:
        cell: the fleet cell.
        objects: the tray's objects in the order they land (each robot gets a contiguous run).
        deadline: the tray's deadline (s).
        reproducer, durations, config: as :func:`task_events`'s.
        robots: the robots that may take objects (default: every arm of ``cell``).
        reach: robot -> the objects it may take (default: any).
        landing: the order the objects must land on the tray in (default: ``objects``'s;
            empty: any order; each robot still handles its own objects in ``objects``'s order).
        contiguous: each robot gets an unbroken run of ``objects`` (:func:`in_order`; False:
            any subsequence in ``objects``'s order, :func:`in_sequence`).
        orders: robot -> the order it handles objects in (default ``objects``'s;
            :func:`robot_orders`).
        permute: where the plan in ``objects``'s order (``landing``, ``contiguous``,
            ``orders``) misses ``deadline`` or :func:`order_rules`: each robot handles its objects in any order
            :func:`order_rules` allows and they land in any order; the planner takes the
            split, orders and landing (zone) order whose tray is full soonest (ask with
            :data:`SOONEST` for the soonest tray).
        from_first_reach: each robot starts from the demonstrated start of the reach toward
            the first object of the share tried (:func:`reach_start`), not from its rest pose:
            the rule :func:`start_poses` sets the rest poses by (``fleet_setup``).
        cells: objects whose slots cut the tray into cells (:func:`zone_steps`; empty: the
            tray is one zone).

    Returns:
        The :class:`FleetPlan` (:func:`~imfo_runtime.fleet.planner.assign_objects`).
    """
    robots = list(robots if robots is not None else cell.arms)

    def work_for(robot: str, extra: tuple[str, ...]) -> RobotWork:
        start = reach_start(reproducer, extra[0]) if from_first_reach and extra else None
        return robot_work(cell.arms[robot], extra, reproducer=reproducer, durations=durations,
                          config=config,
                          q_from=cell.arms[robot].rest_q if start is None else start,
                          cells=cells)

    park = {r: park_estimate(cell, reproducer, [o for o in objects if reach is None
                                                or o in reach.get(r, frozenset())] or objects,
                             robots=[r]) for r in robots}
    if permute:
        # the tray's own order where it meets the deadline and the order rules (a loose
        # deadline: the order tried at slow speeds), the searched orders where only they do
        rules = order_rules(cell, objects)
        plain = assign_objects(tuple(objects), robots, work_for=work_for,
                               deadline=float(deadline), park_time=park,
                               allowed=sequence_rules(objects, contiguous, orders),
                               landing=tuple(objects if landing is None else landing),
                               reach=reach, orders=orders)
        if plain.feasible and all(rules[r](tuple(o)) for r, o in plain.assignment.items() if o):
            return plain
        return assign_objects(tuple(objects), robots, work_for=work_for,
                              deadline=float(deadline), park_time=park, allowed=rules,
                              reach=reach, permute=True)
    return assign_objects(tuple(objects), robots, work_for=work_for, deadline=float(deadline),
                          park_time=park, allowed=sequence_rules(objects, contiguous, orders),
                          landing=tuple(objects if landing is None else landing), reach=reach,
                          orders=orders)


KNOCK_ORDER = (("cup_2", "bowl"),)
"""Pairs (first, then) a robot that sees both slots where the one-arm robot does places in
this order: its hand holds cup_2 by the handle on the bowl's side of cup_2's slot, so with the
bowl there first it comes down on the bowl's rim (``execution.task.FILL_ORDER``'s reason)."""


def order_rules(cell: FleetCell, objects: Sequence[str]) -> dict[str, Callable[[tuple[str, ...]], bool]]:
    """Per robot, which orders of its objects it may handle them in (``plan_tray(permute=True)``):
    objects sharing a station spot in :func:`robot_orders`' order (far slot first; the later
    waits on the serving shelf), and :data:`KNOCK_ORDER`'s pairs where the robot sees both
    slots as the one-arm robot does (``fleet.scene.slot_reach``)."""
    objects = tuple(objects)
    orders = robot_orders(cell, objects)
    seen = slot_reach(cell.bases, objects=tuple(o for o in objects if o not in EXTRA_OBJECTS))
    rules = {}
    for robot, order in orders.items():
        pairs = [(a, b) for k, a in enumerate(order) for b in order[k + 1:]
                 if object_role(a) == object_role(b)]
        pairs += [(a, b) for a, b in KNOCK_ORDER if {a, b} <= seen[robot]]
        rules[robot] = _precedence(tuple(pairs))
    return rules


def _precedence(pairs: tuple[tuple[str, str], ...]) -> Callable[[tuple[str, ...]], bool]:
    def allowed(sequence: tuple[str, ...]) -> bool:
        if not sequence or len(set(sequence)) != len(sequence):
            return False
        return all(sequence.index(a) < sequence.index(b) for a, b in pairs
                   if a in sequence and b in sequence)

    return allowed


def sequence_rules(objects: Sequence[str], contiguous: bool,
                   orders: Mapping[str, Sequence[str]] | None = None):
    """The sequences each robot may be given: :func:`in_order` (``contiguous``) or
    :func:`in_sequence` of ``objects``, or with ``orders`` of each robot's order (a dict)."""
    rule = in_order if contiguous else in_sequence
    if orders is None:
        return rule(objects)
    return {robot: rule(order) for robot, order in orders.items()}


def in_order(objects: Sequence[str]) -> Callable[[tuple[str, ...]], bool]:
    """The sequences one robot may be given: a contiguous run of ``objects`` (the tray's order),
    so that every reach from one object to the next is one the demonstrations show."""
    order = list(objects)

    def allowed(sequence: tuple[str, ...]) -> bool:
        if not sequence or any(o not in order for o in sequence):
            return False
        first = order.index(sequence[0])
        return tuple(order[first:first + len(sequence)]) == tuple(sequence)

    return allowed


def in_sequence(objects: Sequence[str]) -> Callable[[tuple[str, ...]], bool]:
    """The sequences one robot may be given: any non-empty subsequence of ``objects`` in its
    order (each robot still handles its objects in the tray's order)."""
    rank = {name: k for k, name in enumerate(objects)}

    def allowed(sequence: tuple[str, ...]) -> bool:
        if not sequence or any(o not in rank for o in sequence):
            return False
        ranks = [rank[o] for o in sequence]
        return ranks == sorted(set(ranks))

    return allowed


def park_estimate(cell: FleetCell, reproducer: Any, objects: Sequence[str], *,
                  robots: Sequence[str] | None = None, min_time: float = 1.5,
                  margin: float = 0.8, radius: float = DEFAULT_ZONE_RADIUS,
                  exit_margin: float = EXIT_MARGIN) -> float:
    """Seconds the zone stays held after a robot's last place: the longest, over ``robots``
    and ``objects``, of :func:`park_arm`'s park from the end of the demonstrated place to the
    arm's rest pose, cut at its hand's estimated exit from the zone plus ``exit_margin`` of it
    (the whole park when the hand never leaves); ``min_time`` without
    ``reproducer.reference_joints``."""
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return float(min_time)
    centre = cell.object_position("tray")[:2]
    longest = 0.0
    for robot in (robots if robots is not None else list(cell.arms)):
        arm = cell.arms[robot]
        for name in objects:
            q0 = np.asarray(reference(ActionStep("place", object_role(name))), dtype=float)[-1]
            delta = wrap_offset(arm.rest_q - q0, continuous=arm.continuous)
            seconds = max(float(min_time), motion_floor(
                q0, q0 + delta, speed_limit=arm.speed_limit, accel_limit=arm.accel_limit,
                continuous=arm.continuous, margin=margin))
            grid = np.linspace(0.0, 1.0, 60)
            path = q0 + minimum_jerk_phase(grid)[:, None] * delta
            xy = hand_points(arm, path)[..., :2] - centre
            inside = np.flatnonzero(np.any(np.einsum("tki,tki->tk", xy, xy) <= radius**2,
                                           axis=1))
            share = 0.0 if inside.size == 0 else min(1.0, (inside[-1] + 1) / 59 + exit_margin)
            longest = max(longest, share * seconds)
    return float(longest)


def reach_start(reproducer: Any, name: str) -> np.ndarray | None:
    """The joints the demonstrated reach toward ``name`` (its role's) starts from; None
    without ``reproducer.reference_joints``."""
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return None
    return np.asarray(reference(ActionStep("reach", object_role(name))), dtype=float)[0]


def start_poses(cell: FleetCell, objects: Sequence[str], *, reproducer: Any, durations: Any,
                config: ExecutorConfig = ExecutorConfig(),
                options: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Where each robot waits for a tray: the demonstrated start of the reach toward the first
    object the soonest tray gives it (:func:`plan_tray` ``from_first_reach``: every split is
    timed with each robot starting there), one robot or several alike; a robot given nothing
    keeps its rest pose. Empty without ``reference_joints``.

    Why: a JACO waiting at home starts its first reach with a joint move the demonstrations do
    not show (home -> ``cup_2``'s grasp crosses the tray, 13.2 s; from the demonstrated start
    5.1 s); where it waits between customers is free to choose, as long as every fleet size
    follows the same rule.

    Args:
        cell: the fleet cell (its bases, objects; rest poses unused).
        objects, reproducer, durations, config: as :func:`plan_tray`'s.
        options: :func:`plan_tray`'s layout options (``fleet_setup``'s).

    Returns:
        Robot -> joints (6,), for the robots given an object.
    """
    if getattr(reproducer, "reference_joints", None) is None:
        return {}
    plan = plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer,
                     durations=durations, config=config, from_first_reach=True,
                     **dict(options or {}))
    out = {}
    for robot, share in plan.assignment.items():
        start = reach_start(reproducer, share[0]) if share else None
        if start is not None:
            out[robot] = start
    return out


def ready_poses(reproducer: Any, reach: Mapping[str, frozenset[str]],
                objects: Sequence[str]) -> dict[str, np.ndarray]:
    """Rest poses for the robots that may take only some of ``objects`` (a layout's side
    robots): the demonstrated start of the reach toward the first of theirs (in ``objects``'s
    order), so that their first reach is the demonstration's path instead of a swing from home
    (which crosses the tray). The others keep home. Empty without ``reference_joints``."""
    reference = getattr(reproducer, "reference_joints", None)
    if reference is None:
        return {}
    out = {}
    for robot, able in reach.items():
        mine = [o for o in objects if o in able]
        if mine and len(mine) < len(objects):
            out[robot] = np.asarray(reference(ActionStep("reach", object_role(mine[0]))),
                                    dtype=float)[0]
    return out


def tray_spots(cell: FleetCell, assignment: Mapping[str, Sequence[str]]) -> dict[str, tuple]:
    """World spots of the objects: each at the station of the robot it is assigned to; one that
    waits for another's place (:func:`serving_queue`) on the serving shelf."""
    waits = serving_queue(assignment)
    spots = {}
    for robot, objects in assignment.items():
        station = station_spots(cell.arms[robot].base, objects=tuple(objects))
        spots.update({name: cell.serving_spot(name) if name in waits else station[name]
                      for name in objects})
    return spots


def fleet_setup(robots: int, layout: str, *, reproducer: Any, objects: Sequence[str],
                durations: Any = None, config: ExecutorConfig = ExecutorConfig(),
                ) -> tuple[FleetCell, dict[str, Any]]:
    """A fleet cell of ``robots`` JACOs in ``layout`` and the planner's options for it.

    ``ring``: ``fleet.scene.fleet_bases``, any robot any object, a contiguous run each, the tray's
    landing order (options empty). ``sides``: ``fleet.scene.fleet_layout(n, "sides")``; each robot
    takes only the objects whose slot it sees where the one-arm robot does
    (``fleet.scene.slot_reach``), a side robot rests at the demonstrated start of its reach
    (:func:`ready_poses`); the planner searches each robot's order (within :func:`order_rules`)
    and the landing order, which is the zone's (``permute``).
    With an extra object (``cup_3``) the cell has it (``FleetCell(extra=...)``), a robot takes
    it only where it sees its slot within ``slot_reach``'s ``displaced`` of its role's (ring:
    ``r0`` only), and handles objects in its :func:`robot_orders` order (ring: they land in
    ``r0``'s).

    With ``durations`` (``sides``, ``across``) every robot, ``r0`` of a one-robot fleet too,
    waits at the demonstrated start of the reach toward the first object of the soonest
    tray's share (:func:`start_poses`); without, a side robot rests at the start of the reach
    toward the first object it may take and the others at home (:func:`ready_poses`).

    Args:
        robots: how many JACOs.
        layout: one of ``fleet.scene.FLEET_LAYOUTS``.
        reproducer: for the rest poses (``reference_joints``).
        objects: the tray's objects.
        durations, config: the planner's, for :func:`start_poses` (None: :func:`ready_poses`).

    Returns:
        ``(cell, options)``; pass ``options`` to :func:`plan_tray` and :class:`~imfo_runtime.fleet.tray_run.TrayRun`.
    """
    bases = fleet_layout(robots, layout)
    extra = tuple(o for o in objects if o in EXTRA_OBJECTS)
    if layout == "ring" and not extra:
        return FleetCell(bases), {}
    reach = slot_reach(bases, objects=tuple(objects))
    if layout == "ring":  # any robot the one-arm scene's objects; an extra one where it fits
        reach = {r: able | {o for o in objects if o not in extra} for r, able in reach.items()}
        cell = FleetCell(bases, extra=extra)
        orders = robot_orders(cell, objects)
        return cell, {"reach": reach, "orders": orders, "landing": orders[bases[0].name]}
    cell = FleetCell(bases, rest=ready_poses(reproducer, reach, objects), extra=extra)
    # the tray cut into one cell per slot: each robot works at its own end while the other
    # works at the other end (issue 25), the bowl's middle cell shared
    options = {"reach": reach, "landing": (), "contiguous": False, "permute": True,
               "cells": tuple(objects)}
    if extra:
        options["orders"] = robot_orders(cell, objects)
    if durations is not None:
        rest = start_poses(cell, objects, reproducer=reproducer, durations=durations,
                           config=config, options=options)
        for robot, q in rest.items():
            cell.arms[robot].rest_q = q
        cell.reset()
    return cell, options
