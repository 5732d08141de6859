"""The tray-filling service scenario (paper Sec. 4.2): a queue of customers, one tray each.

Customers arrive about every ``period`` (2.0 min): customer ``k``'s gap ``D_k`` is drawn around it
(seeded), and one customer (seeded) arrives early, which is announced while their tray is being
filled (the deadline moves mid-task). Each tray gets the bowl and the two cups placed from the
table by :func:`imfo_runtime.execution.executor.task_events`, the nine actions planned against
the tray's deadline ``C_max``, which the timing area's queue helper derives from ``D_k`` and the
latency carried from earlier trays (late: faster; early: slower, within ``max_credit``).

Disturbances (seeded, :mod:`imfo_runtime.execution.disturbances`): rate noise on every action,
objects a few millimetres off their places, an object handed late, an action that runs long,
a bump that makes a grasp fail. A failed grasp drops the repetition: the tray is reset and filled
again with the same deadline (as in the paper: "cases where grasp failures were encountered were
dropped out and the experiment was repeated"), counted in ``grasp_retries``.

Displaced objects (``ScenarioConfig.displace`` = R m, ``imfo scenario tray --displace R``): each
object's start spot on the table is moved R m in a direction drawn from the scenario seed (its own
stream: the queue and the disturbances stay those of the undisplaced run), the scene puts the
objects there for every tray, and the reproducer is given the human demonstrations toward the
displaced objects (reach and grasp synthesized toward them; the tray stays, so the demonstrated
place is kept), see :mod:`imfo_runtime.execution.placement`. R = 0 is the plain scenario.

Per repetition the report compares the commanded filling time (the tray's final deadline) with
the real one; the summary counts those within 10 % (the paper: 17 of 20) and 5 %.

Success is measured from the world (issue 25; :mod:`imfo_runtime.execution.outcome`): each tray
records where its objects ended (pose, distance to the slot, tilt) and the objects knocked in any
of its attempts; it counts within 5 % only if it is on time *and* every object stands on its slot
(<= 3 cm, on the tray's surface, upright) and none was knocked (``time_within_5pct``: on time
alone). A missed grasp or a dropped object repeats the tray as before; a knocked object or one
set down off its slot does not (the tray is kept, failed, with its reason in ``failure``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.disturbances import (
    ActionDisturbance,
    DisturbanceConfig,
    draw_action_disturbances,
    draw_object_offsets,
)
from imfo_runtime.execution.events import ActionEnded, Event, TaskDone, TrayDone
from imfo_runtime.execution.executor import (
    ExecutorConfig,
    TaskResult,
    duration_floors,
    task_events,
)
from imfo_runtime.execution.placement import Placements, check_displace, draw_placements
from imfo_runtime.execution.reproducer import LatentReproducer
from imfo_runtime.execution.sim import TraySim
from imfo_runtime.execution.task import FILL_ORDER, ActionStep, Deadline, tray_task
from imfo_runtime.timing.durations import DurationTable
from imfo_runtime.timing.latency import init_queue, task_deadline, update_queue

__all__ = [
    "ScenarioConfig",
    "ScenarioReport",
    "TrayRecord",
    "customer_gaps",
    "format_report",
    "latent_setup",
    "run_tray_scenario",
]


@dataclass(frozen=True)
class ScenarioConfig:
    """The serving queue and its disturbances (seconds)."""

    period: float = 120.0
    """Mean customer arrival period (the paper's 2.0 min)."""
    request_spread: float = 0.08
    """Standard deviation of the customers' gaps, as a share of ``period``."""
    request_limits: tuple[float, float] = (0.8, 1.2)
    """Gaps are kept within these shares of ``period``."""
    objects: tuple[str, ...] = FILL_ORDER
    """Order in which the tray is filled (``execution.task.FILL_ORDER``: cup_2, bowl, cup_1)."""
    early_customer: bool = True
    """One customer (not the first) arrives early; their tray's deadline moves mid-task."""
    announce_after_step: int = 2
    """The early arrival is noticed when this action of the tray has ended."""
    max_credit: float = 30.0
    """Most earliness carried forward as slack (s)."""
    max_retries: int = 5
    """Failed grasps tolerated per tray before the scenario gives up."""
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    injected: tuple[tuple[int, int, int, ActionDisturbance], ...] = ()
    """Disturbances forced on top of the drawn ones: (rep, attempt, step, disturbance)."""
    displace: float = 0.0
    """Metres each object's start spot is moved (seeded direction); 0: the demonstrated spots."""


@dataclass(frozen=True)
class TrayRecord:
    """One successful tray filling: commanded vs actual, speeds, retries, what disturbed it."""

    rep: int
    requested: float
    carried_latency: float
    initial_deadline: float
    commanded: float
    actual: float
    relative_difference: float
    grasp_retries: int
    speeds: list[str]
    action_requested: list[float]
    """Per action, the duration the planner (and the fill policy) asked for."""
    action_commanded: list[float]
    """Per action, the duration it was run at (longer where the JACO's limits required it)."""
    action_actual: list[float]
    feasible: bool
    disturbances: list[str]
    early_by: float
    placement_errors: dict[str, float]
    dropped_time: float
    failures: list[str]
    """Why each dropped repetition of this tray failed (and what disturbed it)."""

    knocked: list[str]
    """Objects knocked (moved or tipped by an action on another) in any attempt of this tray."""
    objects: dict[str, dict[str, Any]]
    """The tray's objects -> at its end: pose, slot_distance (m), tilt, rise, on_slot."""
    failure: str
    """Why the kept attempt failed as the world shows it ("": it did not; ``outcome`` codes)."""

    @property
    def on_slot(self) -> bool:
        """Every object ended on its slot (<= 3 cm) and upright (``execution.outcome``)."""
        return all(bool(o["on_slot"]) for o in self.objects.values())

    @property
    def time_within_5pct(self) -> bool:
        """|actual - commanded| <= 5 % of commanded (timing alone)."""
        return abs(self.relative_difference) <= 0.05

    @property
    def within_5pct(self) -> bool:
        """Within 5 % of the commanded time *and* every object on its slot, upright, none
        knocked: a tray filled in time with a cup on the floor is not a tray filled."""
        return self.time_within_5pct and self.on_slot and not self.knocked

    @property
    def within_10pct(self) -> bool:
        """|actual - commanded| <= 10 % of commanded (the paper's criterion)."""
        return abs(self.relative_difference) <= 0.10

    def to_dict(self) -> dict[str, Any]:
        """Plain data (with the two criteria)."""
        out = dict(self.__dict__)
        out.update(within_5pct=self.within_5pct, within_10pct=self.within_10pct,
                   time_within_5pct=self.time_within_5pct, on_slot=self.on_slot)
        return out


@dataclass(frozen=True)
class ScenarioReport:
    """All trays of one run and its summary."""

    seed: int
    policy: str
    trays: tuple[TrayRecord, ...]
    runtime_s: float
    sim_time_s: float
    placements: Placements | None = None
    """Where the objects were moved (``ScenarioConfig.displace`` > 0), else None."""

    @property
    def reps(self) -> int:
        """Successful tray fillings."""
        return len(self.trays)

    @property
    def within_10pct(self) -> int:
        """Trays within 10 % of the commanded time."""
        return sum(t.within_10pct for t in self.trays)

    @property
    def within_5pct(self) -> int:
        """Trays within 5 % of the commanded time with every object on its slot, none knocked."""
        return sum(t.within_5pct for t in self.trays)

    @property
    def knocked(self) -> int:
        """Objects knocked, over every tray and attempt."""
        return sum(len(t.knocked) for t in self.trays)

    @property
    def off_slot(self) -> int:
        """Trays that ended with an object off its slot or tipped over."""
        return sum(not t.on_slot for t in self.trays)

    @property
    def grasp_retries(self) -> int:
        """Repetitions dropped for a failed grasp."""
        return sum(t.grasp_retries for t in self.trays)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: counts, the per-repetition records and a summary.

        Deterministic for a seed (the wall-clock ``runtime_s`` is left out; it is an attribute).
        A displaced run adds ``displacement`` {displace, object_offsets {object: [dx, dy]},
        draws}; without displacement the keys are those of the plain scenario.
        """
        diffs = np.array([t.relative_difference for t in self.trays]) if self.trays else np.zeros(1)
        out = {
            "reps": self.reps,
            "within_10pct": self.within_10pct,
            "within_5pct": self.within_5pct,
            "grasp_retries": self.grasp_retries,
            "knocked": self.knocked,
            "off_slot_trays": self.off_slot,
            "time_within_5pct": sum(t.time_within_5pct for t in self.trays),
            "seed": self.seed,
            "policy": self.policy,
            "summary": {
                "mean_abs_relative_difference": float(np.mean(np.abs(diffs))),
                "max_abs_relative_difference": float(np.max(np.abs(diffs))),
                "max_slot_distance_m": float(max(
                    (o["slot_distance"] for t in self.trays for o in t.objects.values()),
                    default=0.0)),
                "mean_commanded_s": float(np.mean([t.commanded for t in self.trays] or [0.0])),
                "mean_actual_s": float(np.mean([t.actual for t in self.trays] or [0.0])),
                "infeasible_trays": sum(not t.feasible for t in self.trays),
                "sim_time_s": self.sim_time_s,
                "paper_within_10pct": 17,
            },
            "trays": [t.to_dict() for t in self.trays],
        }
        if self.placements is not None:
            out["displacement"] = self.placements.to_dict()
        return out


def latent_setup(model: Any, demos: Any) -> tuple[Any, Any]:
    """The scenario's default inputs: the latent model as reproducer, fuzzy durations from demos.

    Returns:
        ``(LatentReproducer(model, demos), DurationTable.from_actions(demos))``.
    """

    return LatentReproducer(model, demos), DurationTable.from_actions(demos)


def _displaced_reproducer(reproducer: Any, placements: Placements) -> Any:
    """``reproducer`` answering the displaced objects' steps from the demonstrations toward them."""
    swap = getattr(reproducer, "with_human_actions", None)
    if swap is None:
        raise InputError(f"scenario: field 'displace' value {placements.displace!r}: the "
                         f"reproducer {type(reproducer).__name__} has no with_human_actions(), so "
                         "it cannot be shown the demonstrations toward the displaced objects")
    return swap(placements.human_actions)


def _reference_of(reproducer: Any):
    """(kind, object) -> (duration, speed) of the reproducer's demonstration, if it says."""
    reference = getattr(reproducer, "reference_action", None)
    if reference is None:
        return None

    def of(kind: str, target: str) -> tuple[float, str]:
        action = reference(ActionStep(kind, target))
        return float(action.duration), str(action.speed)

    return of


def _fastest_tray(durations: Any, reproducer: Any, task: Any, sim: TraySim,
                  executor_config: ExecutorConfig) -> float:
    """The fastest the tray can be filled from here: learned fastest or physical floor, per step."""
    floors = duration_floors(reproducer, task.steps, sim, executor_config)
    return float(sum(max(min(t.p for t in durations.speeds(step.kind).values()), floor)
                     for step, floor in zip(task.steps, floors, strict=True)))


def customer_gaps(config: ScenarioConfig, reps: int,
                  rng: np.random.Generator) -> tuple[list[float], int, float]:
    """The seeded customer queue: request gaps, the early customer and its advance.

    Args:
        config: the queue's settings (``period``, ``request_spread``, ``request_limits``,
            ``early_customer``, ``disturbances.early_customer_advance``).
        reps: customers (trays).
        rng: the scenario's generator (drawn from in this order: gaps, early index, advance).

    Returns:
        ``(gaps, early_index, advance)``: one gap (s) per tray, the tray whose customer comes
        early (-1: none), and by how many seconds.
    """
    lo, hi = config.request_limits
    gaps = config.period * np.clip(1.0 + config.request_spread * rng.normal(size=reps), lo, hi)
    early_index = int(rng.integers(1, reps)) if (config.early_customer and reps > 1) else -1
    advance = float(rng.uniform(*config.disturbances.early_customer_advance))
    return [float(g) for g in gaps], early_index, advance


def run_tray_scenario(
    *,
    reps: int,
    seed: int,
    reproducer: Callable[..., Any],
    durations: Any,
    config: ScenarioConfig = ScenarioConfig(),
    executor_config: ExecutorConfig = ExecutorConfig(),
    sim: TraySim | None = None,
    emit: Callable[[Event], None] | None = None,
    pacer: Callable[[float], None] | None = None,
) -> ScenarioReport:
    """Fill ``reps`` trays for a queue of customers; return the per-tray report.

    Args:
        reps: successful tray fillings wanted (failed grasps are repeated, not counted).
        seed: seeds the queue and every disturbance (same seed, same report).
        reproducer: (step, duration) -> trajectory; the scenario CLI passes the latent model's
            :class:`imfo_runtime.execution.LatentReproducer`.
        durations: the planner's :class:`imfo_runtime.timing.DurationTable` (from the demos).
        config: the queue and its disturbances.
        executor_config: how actions are executed (duration policy, grasp thresholds, ...).
        sim: the work cell (a fresh :class:`TraySim` by default).
            With ``config.displace`` > 0 the objects are put at their displaced spots in it, and
            ``reproducer`` must have ``with_human_actions`` (it is given the demonstrations
            toward them; :class:`~imfo_runtime.execution.LatentReproducer` has).
        emit: receives every event (decisions, latents, states, grasps, tray results); each
            :class:`~imfo_runtime.execution.events.JacoSampled` carries the arm and the pose of
            every object (``objects``), so a tray's states replay the whole scene (the objects
            put back on the table at each attempt's start, then carried to the tray).
        pacer: called with the simulation time every state period (``--realtime``).

    Raises:
        InputError: ``reps`` < 1, a tray kept failing its grasps ``max_retries`` times, a
            ``displace`` outside [0, 0.5] m or one no seeded direction makes workable.
    """

    if isinstance(reps, bool) or int(reps) != reps or reps < 1:
        raise InputError(f"reps {reps!r} is not a whole number >= 1")
    reps = int(reps)
    placements = None
    if check_displace(config.displace) > 0.0:
        placements = draw_placements(config.displace, objects=config.objects, seed=seed,
                                     reference=_reference_of(reproducer))
        reproducer = _displaced_reproducer(reproducer, placements)
    rng = np.random.default_rng(seed)
    sim = sim if sim is not None else TraySim()
    sim.reset()
    task = tray_task(config.objects)
    gaps, early_index, advance = customer_gaps(config, reps, rng)
    queue = init_queue()
    trays: list[TrayRecord] = []
    wall0, sim_time = time.perf_counter(), 0.0
    for rep in range(reps):
        requested = gaps[rep]
        carried = queue.carried_latency
        # A queue far behind asks at most the fastest this tray can physically be filled.
        min_deadline = 1.02 * _fastest_tray(durations, reproducer, task, sim, executor_config)
        c_max = task_deadline(queue, requested=requested, min_deadline=min_deadline)
        early_by = advance if rep == early_index else 0.0
        retries, dropped, failures, knocked = 0, 0.0, [], []
        while True:
            attempt = _run_attempt(task, sim, rng, config, executor_config, reproducer, durations,
                                   c_max=c_max, early_by=early_by, min_deadline=min_deadline,
                                   emit=emit, pacer=pacer, rep=rep, attempt=retries,
                                   placements=placements)
            result, labels = attempt
            sim_time += result.actual_time
            knocked += [name for name in result.knocked if name not in knocked]
            if result.success or not result.repeatable:
                # A tray with an object knocked or off its slot is kept as it ended (and not
                # counted within 5 %); only a missed grasp or a drop is filled again.
                break
            retries += 1
            dropped += result.actual_time
            failures.append(f"{result.failure} [{'; '.join(labels) or 'no disturbance'}]")
            if retries > config.max_retries:
                raise InputError(f"tray {rep}: grasp failed {retries} times ({result.failure})")
            sim.reset()
        record = _record(rep, requested, carried, result, retries, labels, early_by, dropped,
                         failures, knocked, config.objects)
        trays.append(record)
        if emit is not None:
            emit(TrayDone(rep, retries, sim.time, True, record.commanded, record.actual,
                          record.relative_difference, retries,
                          {"speeds": record.speeds, "disturbances": record.disturbances,
                           "failure": record.failure, "knocked": record.knocked,
                           "on_slot": record.on_slot}))
        queue = update_queue(queue, requested=requested - early_by, actual=result.actual_time,
                             max_credit=config.max_credit, min_deadline=min_deadline)
    return ScenarioReport(seed=int(seed), policy=executor_config.duration_policy,
                          trays=tuple(trays), runtime_s=time.perf_counter() - wall0,
                          sim_time_s=sim_time, placements=placements)


def _run_attempt(task, sim, rng, config, executor_config, reproducer, durations, *, c_max,
                 early_by, min_deadline, emit, pacer, rep, attempt,
                 placements=None) -> tuple[TaskResult, list[str]]:
    """One filling of one tray (objects reset to the table first, at their displaced spots)."""
    disturbances = draw_action_disturbances(config.disturbances,
                                            kinds=tuple(s.kind for s in task.steps), rng=rng)
    offsets = draw_object_offsets(config.disturbances, objects=tuple(config.objects), rng=rng)
    if placements is not None:
        for name, (dx, dy) in placements.offsets.items():
            noise = offsets.get(name, (0.0, 0.0))
            offsets[name] = (dx + noise[0], dy + noise[1])
    forced = {step: d for r, a, step, d in config.injected if (r, a) == (rep, attempt)}
    disturbances = tuple(forced.get(i, d) for i, d in enumerate(disturbances))
    sim.reset_objects(object_offsets=offsets, settle=0.0)
    deadline = Deadline(c_max)
    labels = [f"{task.steps[i].kind} {task.steps[i].target}: {name} {amount:.2f}"
              for i, d in enumerate(disturbances) for name, amount in d.labels]
    events = task_events(task, reproducer=reproducer, durations=durations, sim=sim,
                         deadline=deadline, disturbances=disturbances, config=executor_config,
                         pacer=pacer)
    while True:
        try:
            event = next(events)
        except StopIteration as stop:
            result = stop.value
            break
        if emit is not None:
            emit(event)
        if (early_by > 0 and isinstance(event, ActionEnded)
                and event.step == config.announce_after_step):
            # The early customer is seen arriving: the tray is due ``early_by`` s sooner.
            deadline.set(max(deadline.value - early_by, min_deadline))
            labels.append(f"early customer: {early_by:.2f} s")
        if isinstance(event, TaskDone) and not event.success and emit is not None:
            emit(TrayDone(rep, attempt, sim.time, False, event.deadline, event.actual_time,
                          event.actual_time / event.deadline - 1.0, attempt,
                          {"failure": event.failure}))
    return result, labels


def _record(rep, requested, carried, result: TaskResult, retries, labels, early_by, dropped,
            failures, knocked, objects):
    commanded = result.deadline
    return TrayRecord(
        rep=rep, requested=float(requested), carried_latency=float(carried),
        initial_deadline=float(result.initial_deadline), commanded=float(commanded),
        actual=float(result.actual_time),
        relative_difference=float((result.actual_time - commanded) / commanded),
        grasp_retries=int(retries), speeds=[a.speed for a in result.actions],
        action_requested=[float(a.requested_duration) for a in result.actions],
        action_commanded=[float(a.commanded_duration) for a in result.actions],
        action_actual=[float(a.actual_duration) for a in result.actions],
        feasible=bool(result.feasible), disturbances=list(labels), early_by=float(early_by),
        placement_errors={k: float(v) for k, v in result.placement_errors.items()},
        dropped_time=float(dropped), failures=list(failures), knocked=list(knocked),
        objects={name: result.objects[name] for name in objects if name in result.objects},
        failure="" if result.success else result.failure)


def format_report(report: ScenarioReport) -> str:
    """A summary table: one row per tray, then the counts next to the paper's."""
    lines = [
        f"Tray-filling scenario: seed {report.seed}, policy {report.policy!r}, "
        f"{report.reps} successful repetitions",
        f"{'rep':>3} {'requested':>9} {'commanded':>9} {'actual':>8} {'diff %':>7} "
        f"{'retries':>7} {'slot mm':>7} {'ok':>3}  speeds (reach/grasp/place per object)  "
        "disturbances",
    ]
    for t in report.trays:
        speeds = " ".join(s[0].upper() for s in t.speeds)
        worst = max((o["slot_distance"] for o in t.objects.values()), default=0.0)
        lines.append(
            f"{t.rep:>3} {t.requested:>9.1f} {t.commanded:>9.1f} {t.actual:>8.1f} "
            f"{100 * t.relative_difference:>+7.2f} {t.grasp_retries:>7} {1000 * worst:>7.1f} "
            f"{'yes' if t.within_5pct else 'NO':>3}  {speeds:<37} "
            f"{'; '.join(t.disturbances) or '-'}")
    data = report.to_dict()
    lines += [
        "",
        f"within 10%: {report.within_10pct} / {report.reps}   (paper: 17 / 20)",
        f"within  5%: {report.within_5pct} / {report.reps}   (goal: all; on time and every "
        f"object on its slot, upright, none knocked; on time alone: "
        f"{data['time_within_5pct']})",
        f"knocked objects {report.knocked}, trays with an object off its slot "
        f"{report.off_slot}, worst slot distance "
        f"{1000 * data['summary']['max_slot_distance_m']:.1f} mm",
        f"mean |diff| {100 * data['summary']['mean_abs_relative_difference']:.2f} %, "
        f"max |diff| {100 * data['summary']['max_abs_relative_difference']:.2f} %, "
        f"grasp retries {report.grasp_retries}",
    ]
    if report.placements is not None:
        moved = ", ".join(f"{name} ({dx:+.3f}, {dy:+.3f})"
                          for name, (dx, dy) in report.placements.offsets.items())
        lines.append(f"objects displaced {report.placements.displace:.3f} m (dx, dy m): {moved}")
    for t in report.trays:
        lines += [f"dropped repetition of tray {t.rep}: {why}" for why in t.failures]
        if t.failure:
            lines.append(f"tray {t.rep} failed: {t.failure}")
    lines += [
        f"simulated {report.sim_time_s:.0f} s in {report.runtime_s:.1f} s wall "
        f"({report.sim_time_s / max(report.runtime_s, 1e-9):.1f}x real time)",
    ]
    return "\n".join(lines)
