"""Plain-data events the executor hands to its ``emit`` callback (it never publishes itself).

Every event is a frozen dataclass with a ``kind`` tag and ``to_dict()`` returning JSON-ready
builtins (lists, floats, strings), so the runtime can publish it on Zenoh unchanged and a test can
compare it. Times are simulation seconds: ``t`` is the simulation clock, ``task_time`` the time since
the task started (what the planner's ``elapsed`` is made of).

These are the executor's own events, not the runtime's wire messages: the runtime's
``runtime.messages.JacoState`` / ``LatentTrajectory`` (msgspec structs on Zenoh, robot-frame
fields such as ``q_target`` and ``track_id``) are other types with other fields, so the events here
carry other names (:class:`JacoSampled`, :class:`LatentReproduced`); their ``kind`` tags
(``jaco_state``, ``latent``) and ``to_dict()`` output are unchanged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "ActionEnded",
    "ActionStarted",
    "DecisionMade",
    "DisturbanceApplied",
    "Event",
    "GraspChecked",
    "JacoSampled",
    "LatentReproduced",
    "Retimed",
    "TaskDone",
    "TrayDone",
    "to_builtin",
]


def to_builtin(value: Any) -> Any:
    """Turn numpy arrays/scalars, tuples and nested dataclasses into JSON-ready builtins."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_builtin(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(value, "to_dict") and callable(value.to_dict):
        return to_builtin(value.to_dict())
    if isinstance(value, dict):
        return {str(k): to_builtin(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_builtin(v) for v in value]
    return value


@dataclass(frozen=True)
class _EventBase:
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with the event's ``kind`` and every field."""
        return to_builtin(self)


@dataclass(frozen=True)
class DecisionMade(_EventBase):
    """The planner's choice for the next action (its full decision record in ``decision``)."""

    task_id: str
    step: int
    action: str
    target: str
    t: float
    deadline: float
    elapsed: float
    decision: dict[str, Any]
    kind: str = "decision"


@dataclass(frozen=True)
class LatentReproduced(_EventBase):
    """The reproduced action's latent paths (HLS and RLS, ``(T, 2)`` as lists) and confidence."""

    task_id: str
    step: int
    action: str
    target: str
    times: list[float]
    hls: list[list[float]]
    rls: list[list[float]]
    variance: list[float]
    requested_duration: float
    achieved_duration: float
    kind: str = "latent"


@dataclass(frozen=True)
class ActionStarted(_EventBase):
    """An action begins: its requested duration, speed class and the one it will really run."""

    task_id: str
    step: int
    action: str
    target: str
    t: float
    requested_duration: float
    commanded_duration: float
    speed: str
    kind: str = "action_start"


@dataclass(frozen=True)
class ActionEnded(_EventBase):
    """An action finished: how long it really took, the tracking error at its end, and whether
    it succeeded as the world shows it (``reason``: ``grasp_missed``, ``object_dropped``,
    ``not_on_tray``, ``knocked:<name>``, then the details; :mod:`imfo_runtime.execution.outcome`)."""

    task_id: str
    step: int
    action: str
    target: str
    t: float
    requested_duration: float
    actual_duration: float
    final_error: float
    success: bool = True
    reason: str = ""
    kind: str = "action_end"


@dataclass(frozen=True)
class Retimed(_EventBase):
    """The rest of a running action was re-timed because the deadline or the speed moved.

    Times: ``t`` the simulation clock at the switch; ``switch_time``, ``old_finish``,
    ``requested_finish`` (the re-made decision's), ``new_finish`` (what is now planned) and
    ``fastest_feasible_s`` (the fastest feasible finish, when ``feasible`` is False; else None)
    in seconds from the task's start. ``report`` is the retimer's
    (:class:`imfo_runtime.execution.retiming.RetimeReport` as plain data): progress at the
    switch, junction jumps, peak speed / acceleration ratios against the limits.
    """

    task_id: str
    step: int
    action: str
    target: str
    t: float
    switch_time: float
    old_finish: float
    requested_finish: float
    new_finish: float
    feasible: bool
    fastest_feasible_s: float | None
    reason: str
    previous_deadline: float
    deadline: float
    speed: str | None
    speed_scale: float
    shape: str
    """Where the rest's shape came from: "latent" (the reproducer at the new speed) or
    "stretch" (the old trajectory, time-stretched)."""
    report: dict[str, Any]
    kind: str = "retimed"


@dataclass(frozen=True)
class GraspChecked(_EventBase):
    """The simulated observer's verdict: fingers touching, lift of the object with the hand."""

    task_id: str
    step: int
    target: str
    t: float
    success: bool
    fingers_in_contact: int
    lifted_by: float
    hand_distance: float
    reason: str
    kind: str = "grasp"


@dataclass(frozen=True)
class DisturbanceApplied(_EventBase):
    """A seeded disturbance hit the execution (late object, long action, bump, early customer)."""

    task_id: str
    step: int
    t: float
    disturbance: str
    amount: float
    kind: str = "disturbance"


@dataclass(frozen=True)
class JacoSampled(_EventBase):
    """A periodic sample of the JACO: arm joints, fingers, their reference, grip-site position,
    and the pose of every movable object of the scene at the same physics step.

    ``objects``: object name (``cup_1``, ``cup_2``, ``bowl``) -> ``[x, y, z, qw, qx, qy, qz]``,
    its free joint's pose (m, unit quaternion) in the scene's world frame; empty when the
    simulation has no movable objects.
    """

    t: float
    q: list[float]
    qd: list[float]
    q_ref: list[float]
    fingers: list[float]
    grip_pos: list[float]
    objects: dict[str, list[float]] = field(default_factory=dict)
    kind: str = "jaco_state"


@dataclass(frozen=True)
class TaskDone(_EventBase):
    """A task ended: deadline vs actual time, and its success as the world shows it.

    ``failure`` is the first reason (code first: ``grasp_missed``, ``object_dropped``,
    ``not_on_tray``, ``knocked:<name>``), ``reason`` that code alone, ``reasons`` every one;
    ``objects``: object -> {pose [x, y, z, qw, qx, qy, qz], slot_distance (m from its tray
    slot), tilt (rad), on_slot} at the task's end.
    """

    task_id: str
    t: float
    success: bool
    deadline: float
    actual_time: float
    lateness: float
    speeds: list[str]
    requested: list[float]
    actual: list[float]
    feasible: bool
    failure: str = ""
    reason: str = ""
    reasons: list[str] = field(default_factory=list)
    objects: dict[str, dict[str, Any]] = field(default_factory=dict)
    kind: str = "task_done"


@dataclass(frozen=True)
class TrayDone(_EventBase):
    """One tray repetition of the scenario finished (kept, or dropped for a failed grasp)."""

    rep: int
    attempt: int
    t: float
    kept: bool
    commanded_time: float
    actual_time: float
    relative_difference: float
    retries: int
    extra: dict[str, Any] = field(default_factory=dict)
    kind: str = "tray_done"


Event = (
    DecisionMade
    | LatentReproduced
    | ActionStarted
    | ActionEnded
    | GraspChecked
    | DisturbanceApplied
    | Retimed
    | JacoSampled
    | TaskDone
    | TrayDone
)
