"""The tray-filling scenario with a fleet: the one-arm scenario's queue, N JACOs per tray.

Customers arrive as in :func:`imfo_runtime.execution.run_tray_scenario` (same seeded gaps, same
early customer, the deadline ``C_max`` from the queue), and each tray is filled by
:class:`imfo_runtime.fleet.tray_run.TrayRun` in one :class:`FleetCell`. An early customer
moves the tray's deadline once ``announce_after_step`` actions have ended (any robot's): every
robot's due time is scaled by the same ratio (the same slack). The one-arm scenario's drawn
disturbances (rate noise, late objects, bumps) are not applied to a fleet (its per-action
draws are per single arm); ``ScenarioConfig.disturbances`` is ignored here, said in the report.

The report is the one-arm scenario's (:class:`~imfo_runtime.execution.scenario.ScenarioReport`:
the same keys) plus ``robots``, ``arm_contacts`` (MuJoCo contact episodes between two arms),
``arm_contact_steps``, ``reassigned`` (objects handed from a dropped robot to another),
``zone_overlap_steps`` and ``zone_intrusions``; each tray adds ``assignment``, ``arm_contacts``,
``reassigned``, ``zone``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.config import ExecutorConfig
from imfo_runtime.execution.events import ActionEnded
from imfo_runtime.execution.outcome import (
    HEIGHT_TOLERANCE,
    KNOCK_DISTANCE,
    SLOT_TOLERANCE,
    UPRIGHT_TILT,
)
from imfo_runtime.execution.scenario import (
    ScenarioConfig,
    ScenarioReport,
    TrayRecord,
    customer_gaps,
)
from imfo_runtime.execution.task import Deadline
from imfo_runtime.fleet.cell import FleetCell
from imfo_runtime.fleet.plan import SOONEST, fleet_setup, plan_tray
from imfo_runtime.fleet.tray_run import TrayRun
from imfo_runtime.timing import init_queue, task_deadline, update_queue

__all__ = ["FleetScenarioReport", "FleetTrayRecord", "knocked_at_end", "rehearse",
           "run_fleet_scenario"]


@dataclass(frozen=True)
class FleetTrayRecord(TrayRecord):
    """A :class:`TrayRecord` of a fleet tray, with who did what and the arms' contacts."""

    assignment: dict[str, list[str]]
    arm_contacts: int
    arm_contact_steps: int
    reassigned: dict[str, str]
    zone: dict[str, Any]


@dataclass(frozen=True)
class FleetScenarioReport(ScenarioReport):
    """A :class:`ScenarioReport` with the fleet's counts."""

    robots: int = 1
    rehearsals: int = 0
    """Trays run before the first customer's to measure the executor's fastest per action
    (:func:`rehearse`; not in ``trays``, their simulated time not in ``sim_time_s``)."""

    def to_dict(self) -> dict[str, Any]:
        """The one-arm report's keys plus ``robots``, ``arm_contacts``, ``reassigned``, ..."""
        out = super().to_dict()
        trays = [t for t in self.trays if isinstance(t, FleetTrayRecord)]
        out.update(
            robots=int(self.robots),
            arm_contacts=sum(t.arm_contacts for t in trays),
            arm_contact_steps=sum(t.arm_contact_steps for t in trays),
            reassigned=sum(len(t.reassigned) for t in trays),
            zone_overlap_steps=sum(int(t.zone.get("overlap_steps", 0)) for t in trays),
            zone_intrusions=sum(int(t.zone.get("intrusions", 0)) for t in trays),
            disturbances_applied=False,
            rehearsals=int(self.rehearsals),
        )
        return out


def run_fleet_scenario(
    *,
    reps: int,
    seed: int,
    reproducer: Any,
    durations: Any,
    robots: int = 2,
    config: ScenarioConfig = ScenarioConfig(),
    executor_config: ExecutorConfig = ExecutorConfig(),
    drop: Mapping[int, Mapping[str, int]] | None = None,
    bases: Sequence[Any] | None = None,
    layout: str = "ring",
    objects: Sequence[str] | None = None,
    rehearsals: int = 3,
) -> FleetScenarioReport:
    """Fill ``reps`` trays with ``robots`` JACOs for the seeded queue of customers.

    Args:
        reps: successful trays wanted (a failed grasp repeats the tray, as the one-arm scenario).
        seed: seeds the queue (gaps, the early customer).
        reproducer, durations: as the one-arm scenario's.
        robots: JACOs in the default layout (``fleet.scene.fleet_bases``); ignored with ``bases``.
        config: the queue (``disturbances`` are not applied to a fleet).
        executor_config: how actions are executed.
        drop: tray -> {robot: objects placed before it drops out} (its rest is reassigned).
        bases: explicit ``fleet.scene.RobotBase`` poses (any robot any object; ``layout`` unused).
        layout: ``fleet.scene.FLEET_LAYOUTS`` name (``fleet.plan.fleet_setup``); ``sides``: a drop-out's
            objects go only to a robot that sees their slots right.
        objects: the tray's objects (default ``config.objects``); e.g.
            ``fleet.extras.tray_objects(4)``: the 4-object tray with ``cup_3``.
        rehearsals: most trays run first at the planner's fastest (:func:`rehearse`) so that
            its bound, and the deadline rule ``1.02 x`` it, is what the JACO can do.

    Returns:
        A :class:`FleetScenarioReport`.

    Raises:
        InputError: ``reps`` < 1, or a tray kept failing ``max_retries`` times.
    """
    if isinstance(reps, bool) or int(reps) != reps or reps < 1:
        raise InputError(f"reps {reps!r} is not a whole number >= 1")
    reps = int(reps)
    objects = tuple(config.objects if objects is None else objects)
    if bases is not None:
        cell, options = FleetCell(tuple(bases)), {}
    else:
        cell, options = fleet_setup(robots, layout, reproducer=reproducer, objects=objects,
                                     durations=durations, config=executor_config)
    rng = np.random.default_rng(seed)
    gaps, early_index, advance = customer_gaps(config, reps, rng)
    rehearsed = rehearse(cell, objects, reproducer=reproducer, durations=durations,
                         config=executor_config, options=options, rounds=rehearsals)
    fastest = plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer, durations=durations,
                        config=executor_config, **options).fastest_makespan
    min_deadline = 1.02 * fastest
    queue = init_queue()
    trays: list[TrayRecord] = []
    wall0, sim_time = time.perf_counter(), 0.0
    for rep in range(reps):
        requested, carried = gaps[rep], queue.carried_latency
        c_max = task_deadline(queue, requested=requested, min_deadline=min_deadline)
        early_by = advance if rep == early_index else 0.0
        retries, dropped, failures, knocked = 0, 0.0, [], []
        while True:
            deadline = Deadline(c_max)
            ended, labels = [0], []

            def emit(_robot, event, deadline=deadline, ended=ended, labels=labels,
                     early_by=early_by):
                if isinstance(event, ActionEnded):
                    ended[0] += 1
                    if early_by > 0 and ended[0] == config.announce_after_step + 1:
                        deadline.set(max(deadline.value - early_by, min_deadline))
                        labels.append(f"early customer: {early_by:.2f} s")

            cell.reset()
            start = cell.time
            result = TrayRun(cell, objects, deadline=deadline, reproducer=reproducer,
                             durations=durations, config=executor_config, emit=emit,
                             drop=(drop or {}).get(rep), **options).run()
            sim_time += cell.time - start
            knocked += [o for o in knocked_at_end(result.final) if o not in knocked]
            if result.success:
                break
            retries += 1
            dropped += result.actual
            failures.append(result.failure)
            if retries > config.max_retries:
                raise InputError(f"tray {rep}: failed {retries} times ({result.failure})")
        trays.append(_record(rep, requested, carried, c_max, result, retries, labels, early_by,
                             dropped, failures, knocked, cell.slots))
        queue = update_queue(queue, requested=requested - early_by, actual=result.actual,
                             max_credit=config.max_credit, min_deadline=min_deadline)
    return FleetScenarioReport(seed=int(seed), policy=executor_config.duration_policy,
                               trays=tuple(trays), runtime_s=time.perf_counter() - wall0,
                               sim_time_s=sim_time, robots=len(cell.arms),
                               rehearsals=rehearsed)


def rehearse(cell: FleetCell, objects: Sequence[str], *, reproducer: Any, durations: Any,
             config: ExecutorConfig, options: Mapping[str, Any], rounds: int = 3) -> int:
    """Fill the tray at the planner's fastest until its bound holds: each run records, per
    action, the seconds the executor needed where the JACO's limits stretched its fitted path
    (``FleetCell.action_floors``), and the next plan is made with them (its split and order
    may change with them); stops when a run measured nothing new.

    Args:
        cell: the fleet cell (its objects reset for each run; its floors kept).
        objects, reproducer, durations, config: as :func:`run_fleet_scenario`'s.
        options: ``fleet.plan.fleet_setup``'s options for the cell.
        rounds: most runs (0: none).

    Returns:
        How many trays were run.
    """
    for k in range(int(rounds)):
        before = dict(cell.action_floors)
        fastest = plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer,
                            durations=durations, config=config, **options).fastest_makespan
        cell.reset()
        TrayRun(cell, objects, deadline=fastest, reproducer=reproducer, durations=durations,
                config=config, **options).run()
        if all(abs(v - before.get(key, 0.0)) <= 0.05 for key, v in cell.action_floors.items()):
            return k + 1
    return int(rounds)


def knocked_at_end(final: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Objects a fleet tray's later motions moved (> ``KNOCK_DISTANCE`` after their place
    ended) or tipped (> ``UPRIGHT_TILT``), from :attr:`FleetTrayResult.final`."""
    return sorted(name for name, f in final.items()
                  if f["moved"] > KNOCK_DISTANCE or f["tilt"] > UPRIGHT_TILT)


def _outcomes(final: Mapping[str, Mapping[str, Any]],
              cell_slots: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """The one-arm report's per-object outcome from a fleet tray's end measurements."""
    out = {}
    for name, f in final.items():
        pose = list(f.get("pose", []))
        rise = float(pose[2] - cell_slots[name][2]) if pose and name in cell_slots else 0.0
        out[name] = {"pose": pose, "slot_distance": float(f["error"]), "tilt": float(f["tilt"]),
                     "rise": rise,
                     "on_slot": bool(f["error"] <= SLOT_TOLERANCE and f["tilt"] <= UPRIGHT_TILT
                                     and abs(rise) <= HEIGHT_TOLERANCE)}
    return out


def _record(rep, requested, carried, c_max, result, retries, labels, early_by, dropped,
            failures, knocked, slots) -> FleetTrayRecord:
    actions = [a for results in result.results.values() for r in results for a in r.actions]
    errors = result.placement_errors()
    return FleetTrayRecord(
        rep=rep, requested=float(requested), carried_latency=float(carried),
        initial_deadline=float(c_max), commanded=float(result.deadline),
        actual=float(result.actual), relative_difference=float(result.relative_difference),
        grasp_retries=int(retries), speeds=[a.speed for a in actions],
        action_requested=[float(a.requested_duration) for a in actions],
        action_commanded=[float(a.commanded_duration) for a in actions],
        action_actual=[float(a.actual_duration) for a in actions],
        feasible=bool(result.plans[0].feasible and all(a.feasible for a in actions)),
        disturbances=list(labels), early_by=float(early_by), placement_errors=errors,
        dropped_time=float(dropped), failures=list(failures), knocked=list(knocked),
        objects=_outcomes(result.final, slots), failure="" if result.success else result.failure,
        assignment={r: list(o) for r, o in result.plans[0].assignment.items()},
        arm_contacts=int(result.contact_episodes), arm_contact_steps=int(result.contact_steps),
        reassigned=dict(result.reassigned), zone=dict(result.zone))
