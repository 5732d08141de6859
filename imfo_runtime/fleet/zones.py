"""The live shared-zone reservation of a fleet: one robot's hand over the tray at a time.

The planner (:mod:`imfo_runtime.fleet.planner`) decides the ORDER in which robots use each
zone; a :class:`ZoneBoard` enforces it while the arms move. A robot asks before its zone step
(:meth:`ZoneBoard.try_enter`) and is let in only when the zone is free and it is the next robot
in the plan's order; once its hand is on the way out (:meth:`ZoneBoard.done`: at the start of a
reach that sets off over the tray, or of the park after its last place) the zone is released at
the first physics step its hand is ``release_margin`` outside the zone and its planned path (the
arm's recorded joint path, through forward kinematics, :func:`hand_points`) stays out: geometry
and a look-ahead, not a timer.

The zone is a vertical cylinder over the tray (centre and radius); a hand is in it when its grip
site or its wrist site is within the radius horizontally. Every physics step the board also
counts the steps on which two robots' hands are in one zone at once (``overlap_steps``, 0 by
design) and those on which a robot without the reservation has a hand in it (``intrusions``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.cell import ArmCell
from imfo_runtime.fleet.planner import TRAY_ZONE

__all__ = ["DEFAULT_RELEASE_MARGIN", "DEFAULT_ZONE_RADIUS", "LOOKAHEAD_STRIDE", "ZoneBoard",
           "ZoneEvent", "hand_points"]

DEFAULT_ZONE_RADIUS = 0.25
"""Radius (m) of the zone over the tray: the tray's half diagonal (0.22 m) plus 3 cm."""

DEFAULT_RELEASE_MARGIN = 0.03
"""A holder's hand must be this far (m) outside the radius, now and on the rest of its planned
path, before the zone is given back."""

LOOKAHEAD_STRIDE = 10
"""Every how many physics steps of a planned path the look-ahead checks the hand."""


def hand_points(arm: ArmCell, q_path: Float[np.ndarray, "T 6"]) -> Float[np.ndarray, "T 2 3"]:
    """World grip and wrist site positions of ``arm`` (a fleet ``ArmCell``) along ``q_path``.

    Forward kinematics on a scratch copy of the fleet model's data (the simulation is untouched).
    """
    scratch = arm.kinematics_data
    if scratch is None:
        scratch = mujoco.MjData(arm.fleet.model)
        arm.kinematics_data = scratch
    q_path = np.asarray(q_path, dtype=float).reshape(-1, 6)
    sites = [arm.indices.grip_site, arm.indices.wrist_site]
    out = np.empty((len(q_path), 2, 3))
    for k, q in enumerate(q_path):
        scratch.qpos[arm.indices.arm_qpos] = q
        mujoco.mj_kinematics(arm.fleet.model, scratch)
        out[k] = scratch.site_xpos[sites]
    return out


@dataclass(frozen=True)
class ZoneEvent:
    """A robot entering (its reservation granted) or leaving (released) a zone, at time ``t``."""

    t: float
    zone: str
    robot: str
    what: str
    """"enter" or "leave"."""


@dataclass
class ZoneBoard:
    """Reservations of one zone, in the planner's order (module docstring).

    Args:
        centre: (x, y) of the zone's axis (world, m).
        radius: the zone's radius (m, > 0).
        zone: its name (the planner's ``TRAY_ZONE``).
    """

    centre: Float[np.ndarray, "2"]
    radius: float = DEFAULT_ZONE_RADIUS
    zone: str = TRAY_ZONE
    release_margin: float = DEFAULT_RELEASE_MARGIN
    order: list[str] = field(default_factory=list)
    holder: str | None = None
    finished: bool = False
    events: list[ZoneEvent] = field(default_factory=list)
    overlap_steps: int = 0
    intrusions: int = 0
    intruders: dict[str, int] = field(default_factory=dict)
    """Robot -> physics steps its hand was in the zone without the reservation."""
    steps: int = 0
    unplanned_enters: int = 0
    """Grants to a robot whose planned path entered the zone on a step the plan did not mark."""

    def __post_init__(self) -> None:
        self.centre = np.asarray(self.centre, dtype=float).reshape(-1)[:2]
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"zone: field 'radius' value {self.radius!r} is not a number > 0")
        if not (np.isfinite(self.release_margin) and self.release_margin >= 0):
            raise InputError(f"zone: field 'release_margin' value {self.release_margin!r} is "
                             "not a number >= 0")

    def set_order(self, robots: Sequence[str]) -> None:
        """The robots still to use the zone, in the plan's order (a re-plan replaces it)."""
        self.order = list(robots)

    def try_enter(self, robot: str, t: float, *, unplanned: bool = False) -> bool:
        """Grant ``robot`` the zone if it is free and ``robot`` is next (``unplanned``: free is
        enough, its place in the order is kept); True when it holds it."""
        if self.holder == robot:
            return True
        if self.holder is not None:
            return False
        if unplanned:
            self.unplanned_enters += 1
        elif not self.order or self.order[0] != robot:
            return False
        else:
            self.order.pop(0)
        self.holder, self.finished = robot, False
        self.events.append(ZoneEvent(float(t), self.zone, robot, "enter"))
        return True

    def done(self, robot: str) -> None:
        """``robot``'s zone step has ended: release once its hand has left the zone."""
        if self.holder == robot:
            self.finished = True

    def drop(self, robot: str, t: float) -> None:
        """Forget ``robot`` (it dropped out): its place in the order; its hold once it is out."""
        self.order = [r for r in self.order if r != robot]
        self.done(robot)

    def inside(self, points: Float[np.ndarray, "K 3"], *, margin: float = 0.0) -> bool:
        """Whether any of the (world) points lies in the zone (its radius + ``margin``)."""
        xy = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2] - self.centre
        return bool(np.any(np.einsum("ij,ij->i", xy, xy) <= (self.radius + margin) ** 2))

    def update(self, t: float, hands: dict[str, Float[np.ndarray, "K 3"]], *,
               stays_out: Callable[[str], bool] | None = None) -> None:
        """One physics step: count overlaps and intrusions, release a finished holder that left.

        A finished holder is released once its hand is ``release_margin`` outside the radius
        and ``stays_out(holder)`` (the rest of its planned path stays out too) says so.

        Args:
            t: simulation time.
            hands: robot -> the world points of its hand (grip and wrist sites).
            stays_out: robot -> whether its planned path keeps its hand out (default: yes).
        """
        self.steps += 1
        inside = {robot for robot, points in hands.items() if self.inside(points)}
        if len(inside) >= 2:
            self.overlap_steps += 1
        if inside - {self.holder}:
            self.intrusions += 1
            for robot in inside - {self.holder}:
                self.intruders[robot] = self.intruders.get(robot, 0) + 1
        if self.holder is not None and self.finished and self.holder not in inside \
                and not self.inside(hands.get(self.holder, np.zeros((0, 3))),
                                    margin=self.release_margin) \
                and (stays_out is None or stays_out(self.holder)):
            self.events.append(ZoneEvent(float(t), self.zone, self.holder, "leave"))
            self.holder, self.finished = None, False

    def to_dict(self) -> dict:
        """Plain data: counts and the enter/leave log."""
        return {"zone": self.zone, "radius": float(self.radius),
                "centre": [float(v) for v in self.centre], "overlap_steps": self.overlap_steps,
                "intrusions": self.intrusions, "intruders": dict(self.intruders),
                "steps": self.steps, "release_margin": float(self.release_margin),
                "unplanned_enters": self.unplanned_enters,
                "events": [dict(e.__dict__) for e in self.events]}
