"""What the executor runs: a task as a sequence of action steps, and a deadline the caller can move.

The paper's task is reach -> grasp -> move/place of one object (Section 3.3). A tray filling is
three such tasks under one deadline, so the planner sees all nine remaining actions at once: a
delay on the first cup is absorbed by the cup after it and by the bowl.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from imfo_runtime.errors import InputError

__all__ = [
    "ACTION_KINDS",
    "OBJECTS",
    "FILL_ORDER",
    "TRAY_ORDER",
    "ActionStep",
    "Deadline",
    "Task",
    "object_task",
    "tray_task",
]

ACTION_KINDS = ("reach", "grasp", "place")
OBJECTS = ("cup_1", "cup_2", "bowl")
TRAY_ORDER = ("bowl", "cup_1", "cup_2")
"""The tray's objects (the fleets' default split and names; the one arm fills in FILL_ORDER)."""
FILL_ORDER = ("cup_2", "bowl", "cup_1")
"""The order one arm fills a tray in (issue 25). The hand holds a cup by its handle, on the
cup's side toward the JACO; on cup_2's slot that side faces the bowl's slot (14 cm centre to
centre, 4 cm wall to wall), so with the bowl placed first the hand, its fingers and cup_2's
handle come down against the bowl's rim (measured: grip site 7 cm from the bowl's axis, hand
3.5-4 cm into it at the goal; 2 of 20 trays with cup_2 off its slot or tilted on the bowl,
seed 0) and no turn of the hand the JACO can reach keeps 2 cm from it. cup_2 first lands on
an empty tray; the bowl after it is held on its far side and set down 8-9 mm from cup_2's
handle; cup_1 last is turned 15 deg clear of the bowl where needed (``place_goal``)."""


@dataclass(frozen=True)
class ActionStep:
    """One primitive action of a task: its kind and the object it acts on."""

    kind: str
    target: str

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise InputError(f"action kind {self.kind!r} is not one of {', '.join(ACTION_KINDS)}")
        if self.target not in OBJECTS:
            raise InputError(f"action target {self.target!r} is not one of {', '.join(OBJECTS)}")


@dataclass(frozen=True)
class Task:
    """A named sequence of action steps run under one deadline."""

    task_id: str
    steps: tuple[ActionStep, ...]

    def __post_init__(self) -> None:
        if not self.steps:
            raise InputError(f"task {self.task_id!r}: steps is empty; give at least one action")


def object_task(target: str, *, task_id: str | None = None) -> Task:
    """The paper's task for one object: reach, grasp, then place it on the tray."""
    steps = tuple(ActionStep(kind, target) for kind in ACTION_KINDS)
    return Task(task_id or f"place_{target}", steps)


def tray_task(objects: Sequence[str] = FILL_ORDER, *, task_id: str = "tray") -> Task:
    """A tray filling: one object task per object, in order, as one task under one deadline."""
    steps = tuple(step for obj in objects for step in object_task(obj).steps)
    return Task(task_id, steps)


class Deadline:
    """The task's deadline (seconds from the task's start), which the caller may change mid-task.

    The executor re-reads ``value`` before planning each action, so a runtime node (or a
    scenario's early customer) can move it while the task runs. Thread-safe for one writer.
    """

    def __init__(self, seconds: float) -> None:
        self._lock = threading.Lock()
        self._value = self._checked(seconds)

    @staticmethod
    def _checked(seconds: float) -> float:
        value = float(seconds)
        if not math.isfinite(value) or value <= 0.0:
            raise InputError(f"deadline {seconds!r} s is not a finite positive number of seconds")
        return value

    @property
    def value(self) -> float:
        """The current deadline in seconds from the task's start."""
        with self._lock:
            return self._value

    def set(self, seconds: float) -> None:
        """Move the deadline; the next action's plan uses it."""
        value = self._checked(seconds)
        with self._lock:
            self._value = value

    def __repr__(self) -> str:
        return f"Deadline({self.value:.3f})"
