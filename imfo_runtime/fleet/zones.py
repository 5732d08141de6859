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

Cells (issue 25). The tray may be cut into one cell per slot (``slots``): a point over the tray
is in the cell of its nearest slot and in every other slot's cell it is less than ``2 * band``
farther from (:func:`tray_cells`), so two hands in cells no robot shares are at least
``2 * band`` apart horizontally. A zone is then a set of cells (``"tray/cup_1+tray/bowl"``,
:func:`~imfo_runtime.fleet.planner.zone_parts`); robots may hold zones with no cell in common
at once, each granted in the plan's order among the reservations that share a cell with it.
Without ``slots`` the tray is one cell, ``"tray"`` (the behaviour before).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.cell import ArmCell
from imfo_runtime.fleet.planner import TRAY_ZONE, ZONE_JOIN, zone_parts, zones_conflict

__all__ = ["CELL_PREFIX", "DEFAULT_CELL_BAND", "DEFAULT_RELEASE_MARGIN", "DEFAULT_ZONE_RADIUS",
           "LOOKAHEAD_STRIDE", "ZoneBoard", "ZoneEvent", "hand_points", "tray_cells"]

DEFAULT_ZONE_RADIUS = 0.25
"""Radius (m) of the zone over the tray: the tray's half diagonal (0.22 m) plus 3 cm."""

DEFAULT_RELEASE_MARGIN = 0.03
"""A holder's hand must be this far (m) outside the radius, now and on the rest of its planned
path, before the zone is given back."""

LOOKAHEAD_STRIDE = 10
"""Every how many physics steps of a planned path the look-ahead checks the hand."""

DEFAULT_CELL_BAND = 0.05
"""Half the least horizontal distance (m) between two hands in cells no robot shares: a JACO
hand is about 8 cm across at the grip site, 10 cm leaves it a 2 cm gap to the other's."""

CELL_PREFIX = "tray/"
"""A tray cell's name is this and its slot's object (``"tray/cup_1"``)."""


def tray_cells(points: Float[np.ndarray, "K 3"], *, centre: Float[np.ndarray, "2"],
               radius: float, slots: Mapping[str, Float[np.ndarray, "2"]],
               band: float = DEFAULT_CELL_BAND, margin: float = 0.0) -> frozenset[str]:
    """The tray cells the points are in (module docstring, "Cells").

    Args:
        points: world points (a hand's grip and wrist sites, or a path of them).
        centre, radius: the tray zone's axis (x, y) and radius (m).
        slots: cell name -> its slot (x, y) (world); empty: the tray is one cell, ``"tray"``.
        band: a point is in every cell whose slot is within ``2 * band`` of its nearest (m).
        margin: grows the radius and the band by this much (m; a release needs the hand out
            of its cells by a margin).

    Returns:
        The cell names (empty when no point is over the tray).
    """
    xy = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2]
    off = xy - np.asarray(centre, dtype=float)[:2]
    near = np.einsum("ij,ij->i", off, off) <= (radius + margin) ** 2
    if not near.any():
        return frozenset()
    if not slots:
        return frozenset({TRAY_ZONE})
    names = list(slots)
    where = np.array([np.asarray(slots[n], dtype=float)[:2] for n in names])
    gaps = np.linalg.norm(xy[near][:, None, :] - where[None, :, :], axis=-1)
    within = gaps <= gaps.min(axis=1, keepdims=True) + 2.0 * (band + margin)
    return frozenset(names[k] for k in np.flatnonzero(within.any(axis=0)))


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
    """Reservations of the tray zone (or of its cells), in the planner's order (module docstring).

    Args:
        centre: (x, y) of the zone's axis (world, m).
        radius: the zone's radius (m, > 0).
        zone: its name (the planner's ``TRAY_ZONE``) when it is one cell.
        slots: cell name -> its slot (x, y), world (empty: the tray is one cell, ``zone``).
        band: the cells' band (:func:`tray_cells`).
    """

    centre: Float[np.ndarray, "2"]
    radius: float = DEFAULT_ZONE_RADIUS
    zone: str = TRAY_ZONE
    release_margin: float = DEFAULT_RELEASE_MARGIN
    order: list[tuple[str, str]] = field(default_factory=list)
    """(robot, zone) reservations still to be taken, in the plan's order."""
    held: dict[str, dict[str, bool]] = field(default_factory=dict)
    """Robot -> the zones it holds -> whether its step there has ended (it is on its way out)."""
    events: list[ZoneEvent] = field(default_factory=list)
    overlap_steps: int = 0
    intrusions: int = 0
    intruders: dict[str, int] = field(default_factory=dict)
    """Robot -> physics steps its hand was in the zone without the reservation."""
    steps: int = 0
    unplanned_enters: int = 0
    """Grants to a robot whose planned path entered the zone on a step the plan did not mark."""
    slots: dict[str, Float[np.ndarray, "2"]] = field(default_factory=dict)
    band: float = DEFAULT_CELL_BAND

    def __post_init__(self) -> None:
        self.centre = np.asarray(self.centre, dtype=float).reshape(-1)[:2]
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"zone: field 'radius' value {self.radius!r} is not a number > 0")
        if not (np.isfinite(self.release_margin) and self.release_margin >= 0):
            raise InputError(f"zone: field 'release_margin' value {self.release_margin!r} is "
                             "not a number >= 0")
        if not (np.isfinite(self.band) and self.band >= 0):
            raise InputError(f"zone: field 'band' value {self.band!r} is not a number >= 0")
        self.slots = {name: np.asarray(xy, dtype=float).reshape(-1)[:2]
                      for name, xy in self.slots.items()}

    @property
    def whole(self) -> str:
        """The zone of every cell (the whole tray)."""
        return ZONE_JOIN.join(sorted(self.slots)) if self.slots else self.zone

    @property
    def holder(self) -> str | None:
        """The first robot holding a zone (None: nobody): the one holder of a one-cell tray."""
        return next(iter(self.held), None)

    def holds(self, robot: str) -> bool:
        """Whether ``robot`` holds any zone."""
        return robot in self.held

    def cells(self, points: Float[np.ndarray, "K 3"], *, margin: float = 0.0) -> frozenset[str]:
        """The cells the points are in (:func:`tray_cells` with this board's geometry)."""
        return tray_cells(points, centre=self.centre, radius=self.radius, slots=self.slots,
                          band=self.band, margin=margin)

    def _held_parts(self, robot: str) -> frozenset[str]:
        return frozenset().union(*(zone_parts(z) for z in self.held.get(robot, {})))

    def held_zone(self, robot: str) -> str | None:
        """Every cell ``robot`` holds, as one zone (None: it holds none)."""
        parts = self._held_parts(robot)
        return ZONE_JOIN.join(sorted(parts)) if parts else None

    def set_order(self, reservations: Sequence[str | tuple[str, str]]) -> None:
        """The reservations still to be taken, in the plan's order (a re-plan replaces them):
        (robot, zone) pairs, or robots (the whole tray)."""
        self.order = [(r, self.whole) if isinstance(r, str) else (str(r[0]), str(r[1]))
                      for r in reservations]

    def try_enter(self, robot: str, t: float, *, zone: str | None = None,
                  unplanned: bool = False) -> bool:
        """Grant ``robot`` ``zone`` (default: the whole tray) if no other robot holds a zone
        sharing a cell with it and, of the reservations still to be taken that share a cell
        with it, the first is ``robot``'s (``unplanned``: free is enough, the order is kept);
        True when it holds it."""
        zone = self.whole if zone is None else zone
        if zone_parts(zone) <= self._held_parts(robot):
            # its hand has not left the cells yet: it takes its turn (left waiting, the turn
            # would hold back every reservation sharing a cell with it)
            if (robot, zone) in self.order:
                self.order.remove((robot, zone))
            return True
        if any(zones_conflict(zone, other) for name, zones in self.held.items()
               if name != robot for other in zones):
            return False
        if unplanned:
            self.unplanned_enters += 1
        else:
            first = next((k for k, (_, z) in enumerate(self.order) if zones_conflict(z, zone)),
                         None)
            if first is None or self.order[first][0] != robot:
                return False
            self.order.pop(first)
        self.held.setdefault(robot, {})[zone] = False
        self.events.append(ZoneEvent(float(t), zone, robot, "enter"))
        return True

    def done(self, robot: str) -> None:
        """``robot``'s zone step has ended: release once its hand has left its zones."""
        for zone in self.held.get(robot, {}):
            self.held[robot][zone] = True

    def drop(self, robot: str, t: float) -> None:
        """Forget ``robot`` (it dropped out): its place in the order; its hold once it is out."""
        self.order = [(r, z) for r, z in self.order if r != robot]
        self.done(robot)

    def inside(self, points: Float[np.ndarray, "K 3"], *, margin: float = 0.0,
               zone: str | None = None) -> bool:
        """Whether any of the (world) points lies in ``zone`` (default: anywhere over the
        tray; its radius and band + ``margin``)."""
        cells = self.cells(points, margin=margin)
        return bool(cells if zone is None else cells & zone_parts(zone))

    def update(self, t: float, hands: dict[str, Float[np.ndarray, "K 3"]], *,
               stays_out: Callable[[str], bool] | None = None) -> None:
        """One physics step: count overlaps and intrusions, release a finished holder that left.

        A finished holder's zone is released once its hand is ``release_margin`` outside the
        zone's cells and ``stays_out(holder)`` (the rest of its planned path stays out too)
        says so.

        Args:
            t: simulation time.
            hands: robot -> the world points of its hand (grip and wrist sites).
            stays_out: robot -> whether its planned path keeps its hand out (default: yes).
        """
        self.steps += 1
        cells = {robot: self.cells(points) for robot, points in hands.items()}
        busy = [c for c in cells.values() if c]
        if any(a & b for k, a in enumerate(busy) for b in busy[k + 1:]):
            self.overlap_steps += 1
        strays = [robot for robot, c in cells.items() if c - self._held_parts(robot)]
        if strays:
            self.intrusions += 1
            for robot in strays:
                self.intruders[robot] = self.intruders.get(robot, 0) + 1
        for robot in list(self.held):
            leaving = [z for z, finished in self.held[robot].items() if finished]
            if not leaving:
                continue
            near = self.cells(hands.get(robot, np.zeros((0, 3))), margin=self.release_margin)
            gone = [z for z in leaving if not near & zone_parts(z)]
            if gone and (stays_out is None or stays_out(robot)):
                for z in gone:
                    del self.held[robot][z]
                    self.events.append(ZoneEvent(float(t), z, robot, "leave"))
                if not self.held[robot]:
                    del self.held[robot]

    def to_dict(self) -> dict:
        """Plain data: counts and the enter/leave log."""
        return {"zone": self.zone, "radius": float(self.radius),
                "centre": [float(v) for v in self.centre], "overlap_steps": self.overlap_steps,
                "intrusions": self.intrusions, "intruders": dict(self.intruders),
                "steps": self.steps, "release_margin": float(self.release_margin),
                "unplanned_enters": self.unplanned_enters,
                "cells": sorted(self.slots), "band": float(self.band),
                "events": [dict(e.__dict__) for e in self.events]}
