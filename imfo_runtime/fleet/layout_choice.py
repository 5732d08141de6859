"""Which fleet layout fills a tray soonest, and why it cannot be sooner (issue 25, point 5).

``imfo scenario tray --robots N`` without ``--layout`` asks the planner: each layout of
:data:`~imfo_runtime.fleet.scene.FLEET_LAYOUTS` that takes N robots is set up
(:func:`~imfo_runtime.fleet.plan.fleet_setup`), its fastest tray planned
(:func:`~imfo_runtime.fleet.plan.plan_tray`, ``fastest_makespan``), and the soonest is taken; the
one-robot tray is planned the same way for the ratio. Why it cannot be faster: the busier robot
of the split is the floor (with three objects on two robots one of them always carries two), and
the choice names it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from imfo_runtime.errors import InputError
from imfo_runtime.execution.config import ExecutorConfig
from imfo_runtime.fleet.plan import SOONEST, fleet_setup, plan_tray
from imfo_runtime.fleet.scene import FLEET_LAYOUTS

__all__ = ["LayoutChoice", "choose_layout"]


class LayoutChoice(NamedTuple):
    """The planner's fastest layout for a fleet and what it gains over one robot."""

    layout: str
    fastest: dict[str, float]
    """Layout -> the planner's fastest tray (s), every layout that takes the robots."""
    one_robot: float
    """The one-robot fastest tray (s), planned the same way."""
    assignment: dict[str, tuple[str, ...]]
    """The chosen layout's split: robot -> its objects."""
    refused: dict[str, str]
    """Layout -> why it cannot take this many robots."""

    @property
    def ratio(self) -> float:
        """The chosen layout's fastest tray over one robot's."""
        return self.fastest[self.layout] / self.one_robot

    def describe(self) -> str:
        """One line: the choice, the others, and the floor of the split."""
        others = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in self.fastest.items()
                           if name != self.layout)
        busiest = max(self.assignment.items(), key=lambda item: len(item[1]))
        total = sum(len(o) for o in self.assignment.values())
        text = (f"layout {self.layout} (the planner's fastest tray {self.fastest[self.layout]:.1f}"
                f" s, {self.ratio:.2f} x one robot's {self.one_robot:.1f} s"
                + (f"; {others}" if others else "") + ")")
        if self.ratio > 0.999:
            return text + ": no split of the tray is faster than one robot here"
        return (text + f": it cannot be faster than its busier robot, {busiest[0]} with "
                f"{len(busiest[1])} of {total} objects ({', '.join(busiest[1])})")


def choose_layout(robots: int, *, reproducer: Any, durations: Any, objects: Sequence[str],
                  config: ExecutorConfig = ExecutorConfig()) -> LayoutChoice:
    """Plan the tray in every layout that takes ``robots`` JACOs; return the fastest.

    Args:
        robots: how many JACOs (>= 2).
        reproducer, durations, config: as :func:`~imfo_runtime.fleet.plan.plan_tray`'s.
        objects: the tray's objects.

    Returns:
        The :class:`LayoutChoice` (ties go to the first in ``FLEET_LAYOUTS``).

    Raises:
        InputError: no layout takes ``robots`` robots.
    """
    objects = tuple(objects)
    fastest: dict[str, float] = {}
    splits: dict[str, dict[str, tuple[str, ...]]] = {}
    refused: dict[str, str] = {}
    for layout in FLEET_LAYOUTS:
        try:
            cell, options = fleet_setup(robots, layout, reproducer=reproducer, objects=objects,
                                        durations=durations, config=config)
        except InputError as exc:
            refused[layout] = str(exc)
            continue
        plan = plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer,
                         durations=durations, config=config, **options)
        fastest[layout] = float(plan.fastest_makespan)
        splits[layout] = {r: tuple(o) for r, o in plan.assignment.items()}
    if not fastest:
        raise InputError(f"--robots {robots}: no layout takes that many robots "
                         f"({'; '.join(refused.values())})")
    # one robot on the same tray: the 3-object tray in the one-arm scene, an extra object in
    # the sides cell (its cup_3 slot and shelf)
    cell, options = fleet_setup(1, "sides", reproducer=reproducer, objects=objects,
                                 durations=durations, config=config)
    one = float(plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer,
                          durations=durations, config=config, **options).fastest_makespan)
    best = min(fastest, key=lambda name: fastest[name])
    return LayoutChoice(best, fastest, one, splits[best], refused)
