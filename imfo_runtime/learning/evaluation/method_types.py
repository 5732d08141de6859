"""What every reproduction method is asked and answers: the protocol's shared request/answer types.

:mod:`.methods` (the harness, methods by name) and :mod:`.baselines` (the no-learning, DMP and
ProMP baselines) both speak these types; they live here so neither has to import the other's
module to name them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

__all__ = ["Method", "MethodRequest", "MethodResult", "Trajectory"]


class MethodRequest(NamedTuple):
    """What every method is given about one test case.

    Attributes:
        has: (T, 11) the human action (joint centres, grasp id, timestamps from 0).
        kind: "reach", "grasp" or "place" (the demonstration's label).
        target: "cup_1", "cup_2", "bowl", or "unknown" (an imported reach toward no object).
        grasp_id: 0 / 1 / 2, or -1 where the action has no grasp.
        duration: the requested execution time (s).
    """

    has: Float[np.ndarray, "T 11"]
    kind: str
    target: str
    grasp_id: int
    duration: float


class Trajectory(NamedTuple):
    """A method's JACO trajectory: (T,) times from 0 and (T, 6) joint angles (rad)."""

    times: Float[np.ndarray, " T"]
    joints: Float[np.ndarray, "T 6"]


class MethodResult(NamedTuple):
    """A method's answer after the harness's feasibility rule.

    Attributes:
        trajectory: the trajectory at the requested duration (also when refused: the one that
            broke the limits), or None when the method raised.
        refused: True when the trajectory breaks the JACO's joint speed or acceleration limits
            or the method itself refused.
        fastest_feasible_s: with a refusal, the shortest duration (s, 0.01 s grid) at which the
            method's trajectory keeps the limits; None when none was found up to 60 s.
        peak_speed_ratio: the trajectory's largest joint speed over its limit.
        reason: the method's own message when it raised, else "".
    """

    trajectory: Trajectory | None
    refused: bool
    fastest_feasible_s: float | None
    peak_speed_ratio: float
    reason: str = ""


Method = Callable[[MethodRequest], Trajectory]
"""A reproduction method: the request in, the trajectory out (no feasibility rule yet)."""
