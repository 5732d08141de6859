"""Where the hand stands when it sets an object down: turned clear of what is on the tray already.

A place's goal (:func:`imfo_runtime.execution.sim.place_grip_pose`) turns the hand about the
vertical by the demonstrations' turn, and the object, upright in the hand, turns with it. The
demonstrations placed one object at a time on an empty tray; on a filled tray that turn can put
the hand where a neighbour already stands (issue 25: ``cup_2``'s handle, and with it the hand
and fingers that hold it, faces the bowl 14 cm away, the grip site 7 cm from the bowl's axis, so
the descent and the release rub the bowl's rim and a cup now and then lands tilted on it).
A path's clearance (:mod:`imfo_runtime.learning.reproduction.clearance`) cannot help there: the
end of a path is its goal.

An object's turn on its slot is free (a cup is on its slot whichever way its handle points), so
the goal is turned further about the vertical through the object's final position: each
candidate turn is solved by IK and measured (hand, fingers closed and open, the wrist and what
it carries, :class:`~imfo_runtime.execution.scene_clearance.SceneClearance`) against every object
in the scene other than the target. The demonstrated goal is kept when it keeps the margin;
otherwise the smallest extra turn that keeps it, else the clearest one, unless every goal goes
through a neighbour and no turn is 2 cm less deep (then the demonstrated one).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.execution.scene_clearance import SceneClearance
from imfo_runtime.robot import FINGER_OPEN, solve_ik

__all__ = ["PLACE_TURNS", "PlaceGoal", "place_goals", "turned_goal"]

PLACE_TURNS: tuple[float, ...] = tuple(np.radians(np.arange(-90.0, 91.0, 15.0)))
"""Extra turns (rad) about the vertical tried for a place's goal (0: the demonstrated one)."""
_WORTH_TURNING = 0.02
"""Where every goal goes through a neighbour, a turn is taken only this much (m) less deep than
the demonstrated goal (cup_2 beside the bowl: 3.5-4 cm through as demonstrated, 0-3 mm turned)."""
_RELEASE_SHARES = np.linspace(0.0, 1.0, 5)
"""How far open the fingers are (0: as they hold, 1: open) where a goal's release is measured."""


class PlaceGoal(NamedTuple):
    """A place's goal and how clear of the other objects it stands."""

    position: Float[np.ndarray, "3"]
    rotation: Float[np.ndarray, "3 3"]
    turn: float
    """Extra turn (rad) about the vertical from the demonstrated goal."""
    distance: float
    """Smallest distance (m) from the hand (fingers closed or open), the wrist and the held
    object at the goal to any other object (capped at the measure's reach)."""


def turned_goal(position: Float[np.ndarray, "3"], rotation: Float[np.ndarray, "3 3"], *,
                about: Float[np.ndarray, "3"], turn: float
                ) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]]:
    """A grip pose turned ``turn`` rad about the vertical through ``about``.

    Args:
        position: grip-site position of the goal (m).
        rotation: its orientation.
        about: a point of the axis (the held object's final position: it stays there).
        turn: radians, counter-clockwise seen from above.

    Returns:
        (position, rotation) turned.
    """
    c, s = np.cos(turn), np.sin(turn)
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.asarray(about, dtype=float)
    return centre + yaw @ (np.asarray(position, dtype=float) - centre), yaw @ rotation


def place_goals(
    clearance: SceneClearance,
    goal: tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]],
    *,
    about: Float[np.ndarray, "3"],
    q_init: Float[np.ndarray, "6"],
    margin: float,
    turns: tuple[float, ...] = PLACE_TURNS,
    ik_tolerance: float = 0.005,
) -> list[PlaceGoal]:
    """A place's goals in the order to try them: the demonstrated one if it is clear, else the
    turned ones that keep ``margin`` (smallest extra turn first), then the rest, clearest first;
    where all go through a neighbour and no turn is 2 cm less deep, the demonstrated one first.

    Args:
        clearance: distances of this arm, holding the target, to the scene's other objects.
        goal: the demonstrated goal (grip position, rotation) from ``place_point``.
        about: where the held object ends (its slot, raised by the release clearance).
        q_init: IK warm start (the reproduction's last frame: the demonstrated branch).
        margin: distance (m) the goal should keep.
        turns: extra turns tried (0, the demonstrated goal, is always tried first).
        ik_tolerance: largest IK position error (m) of a reachable candidate.

    Returns:
        The reachable candidates in that order (the demonstrated goal alone when it keeps
        ``margin``; it is listed, unmeasured with distance -inf, when the JACO cannot reach it).
    """
    first = _measured(clearance, goal, about=about, turn=0.0, q_init=q_init,
                      ik_tolerance=ik_tolerance)
    if first is not None and first.distance >= margin:
        return [first]
    found = [first if first is not None else PlaceGoal(goal[0], goal[1], 0.0, -np.inf)]
    for turn in turns:
        if turn == 0.0:
            continue
        candidate = _measured(clearance, goal, about=about, turn=float(turn), q_init=q_init,
                              ik_tolerance=ik_tolerance)
        if candidate is not None:
            found.append(candidate)
    ordered = sorted(found, key=lambda g: _preference(g, margin))
    demonstrated = found[0]
    if ordered[0].distance < 0.0 and ordered[0].distance - demonstrated.distance < _WORTH_TURNING:
        # every goal goes through a neighbour, and a turn only a little less deep: keep the
        # demonstrated place (the fleet's cup_2 between the bowl and cup_3: the clearest turn,
        # 1.1 cm less deep, knocked cup_3 in 3 of 3 trays where the demonstrated one knocked
        # the bowl in 1 of 3)
        ordered = [demonstrated] + [g for g in ordered if g is not demonstrated]
    return ordered


def _preference(goal: PlaceGoal, margin: float) -> tuple[float, ...]:
    """Sort key of a candidate goal: those keeping ``margin`` by the least extra turn; then
    the others clearest first (a millimetre counting: the held object's own distance is the
    same at every turn, so ties keep the least turn)."""
    if goal.distance >= margin:
        return (0.0, abs(goal.turn), goal.turn)
    return (1.0, -np.floor(goal.distance * 1000.0), abs(goal.turn), goal.turn)


def _measured(clearance: SceneClearance, goal, *, about, turn: float, q_init,
              ik_tolerance: float) -> PlaceGoal | None:
    """A turned goal with its distance, or None when the JACO cannot reach it."""
    position, rotation = turned_goal(goal[0], goal[1], about=about, turn=turn)
    solved = solve_ik(position, target_rot=rotation, q_init=q_init)
    if not solved.converged or solved.position_error > ik_tolerance:
        return None
    q = solved.q[None]
    # the finger tips sweep arcs as they open: both ends clear is not the whole release
    closed = clearance.fingers
    distance = min(float(clearance.distances(q, fingers=closed + share * (FINGER_OPEN - closed))[0])
                   for share in _RELEASE_SHARES)
    return PlaceGoal(position, rotation, float(turn), distance)
