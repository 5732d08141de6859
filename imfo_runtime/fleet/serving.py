"""The fleet's serving line and the executor's view of extra objects.

An extra object (``fleet.extras``: ``cup_3``, a copy of ``cup_2``) is planned and run
under its role's name: :func:`executor_steps` gives the executor's task (``cup_3``'s reach is the
demonstrated reach to ``cup_2``) and the object each step acts on, which the fleet reports and
the arm cell maps the name to (``ArmCell.roles``). Objects that share a station spot (one role)
are handled far slot first, seen from the robot's base (:func:`robot_orders`: the carried cup
never passes low over one just set down); the later one waits on the serving shelf and is
handed to the spot once the one before it has been placed (:func:`serving_queue`,
:class:`ServingLine`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.execution.task import tray_task
from imfo_runtime.fleet.extras import object_role
from imfo_runtime.fleet.scene import station_spots
from imfo_runtime.robot import SCENE_OBJECTS

__all__ = ["ServingLine", "executor_steps", "robot_orders", "serving_queue"]


def executor_steps(objects: Sequence[str], *, task_id: str = "tray"):
    """The executor's task for ``objects`` (each under its role's name, ``cup_3`` as
    ``cup_2``) and the object each of its steps acts on.

    Args:
        objects: the objects, in the order they are handled.
        task_id: the task's id.

    Returns:
        ``(task, names)``: ``tray_task`` of the roles and one object name per step.
    """
    objects = tuple(objects)
    task = tray_task(tuple(object_role(o) for o in objects), task_id=task_id)
    names = tuple(o for o in objects for _ in range(len(task.steps) // len(objects)))
    return task, names


def robot_orders(cell: Any, objects: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """Per robot, the order it handles ``objects`` in: ``objects``'s, except that objects
    sharing a station spot (one role) take their places in it far slot first (distance from
    the robot's base)."""
    objects = tuple(objects)
    out = {}
    for name, arm in cell.arms.items():
        order = list(objects)
        for role in dict.fromkeys(object_role(o) for o in objects):
            where = [k for k, o in enumerate(objects) if object_role(o) == role]
            if len(where) < 2:
                continue
            far = sorted((objects[k] for k in where),
                         key=lambda o: -float(np.linalg.norm(arm.base.to_robot(cell.slots[o])[:2])))
            for k, o in zip(where, far, strict=True):
                order[k] = o
        out[name] = tuple(order)
    return out


def serving_queue(assignment: Mapping[str, Sequence[str]]) -> dict[str, str]:
    """Object -> the object whose place it waits for before it is handed to its station spot
    (the one before it, in its robot's order, with the same role); objects not listed stand
    at their spots from the start."""
    waits = {}
    for objects in assignment.values():
        last: dict[str, str] = {}
        for name in objects:
            role = object_role(name)
            if role in last:
                waits[name] = last[role]
            last[role] = name
    return waits


class ServingLine:
    """The objects that wait on the serving shelf and the one each waits for (a serving line).

    An object whose station spot is another's (:func:`serving_queue`) waits on the shelf; once
    that other has been placed it is handed to the spot (at rest, with the offset it had on the
    shelf: a start jitter carries over). A hand-over checks that the waiting object was not
    touched on the shelf and that the spot is clear (else a failure line).

    Args:
        cell: the fleet cell, objects where the tray starts.
        assignment: robot -> its objects in its order.
    """

    def __init__(self, cell: Any, assignment: Mapping[str, Sequence[str]]) -> None:
        self.cell = cell
        self.robot_of = {o: r for r, objs in assignment.items() for o in objs}
        self.waits = serving_queue(assignment)
        self.shelf = {}
        for name in self.waits:
            spot = np.asarray(cell.serving_spot(name)[:2])
            here = cell.object_position(name)
            if np.linalg.norm(here[:2] - spot) > 0.02:
                raise InputError(f"fleet: object {name!r} waits for {self.waits[name]!r} but "
                                 f"stands at {here[:2].round(3).tolist()}, not on the serving "
                                 f"shelf {spot.round(3).tolist()} (tray_spots)")
            self.shelf[name] = here.copy()
        self.served: dict[str, float] = {}
        """Object -> tray time it was handed to its spot."""

    def pending(self, name: str) -> bool:
        """Whether ``name`` still waits on the shelf."""
        return name in self.waits

    def wait_for(self, name: str, robot: str, before: Sequence[str]) -> None:
        """Object ``name`` goes to ``robot`` (a hand-over after a drop-out): it waits for the
        last of ``before`` (the robot's objects not yet placed) sharing its spot, or is handed
        now."""
        self.robot_of[name] = robot
        self.waits.pop(name, None)
        same = [o for o in before if object_role(o) == object_role(name) and o != name]
        if same:
            self.waits[name] = same[-1]
            self.shelf.setdefault(name, self.cell.object_position(name))
            return
        self.shelf.pop(name, None)
        base = self.cell.arms[robot].base
        self.cell.place_object(name, station_spots(base, objects=(name,))[name])

    def after_place(self, placed: str, now: float) -> str:
        """Hand every object that waited for ``placed``; returns a failure line or ''."""
        failure = ""
        for name in [o for o, blocker in self.waits.items() if blocker == placed]:
            del self.waits[name]
            start = self.shelf.pop(name)
            here = self.cell.object_position(name)
            if np.linalg.norm(here - start) > 0.01:
                failure = failure or (f"{name} was moved on the serving shelf by "
                                      f"{np.linalg.norm(here - start):.3f} m")
            spot = station_spots(self.cell.arms[self.robot_of[name]].base, objects=(name,))[name]
            radius = SCENE_OBJECTS[object_role(name)].radius
            for other in self.cell.object_spots:
                if other == name:
                    continue
                gap = (np.linalg.norm(self.cell.object_position(other)[:2] - np.asarray(spot[:2]))
                       - radius - SCENE_OBJECTS[object_role(other)].radius)
                if gap < 0.0:
                    failure = failure or f"{name}'s spot is taken by {other}"
            offset = start[:2] - np.asarray(self.cell.serving_spot(name)[:2])
            self.cell.place_object(name, spot, offset=(float(offset[0]), float(offset[1])))
            self.served[name] = float(now)
        return failure
