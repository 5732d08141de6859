"""The fastest feasible duration: the one search every caller uses (pure Python).

A reproduction, a baseline's trajectory or a live remainder is *feasible* at a duration when its
joint speeds and accelerations stay within the JACO's limits. Speeds scale about as 1 / duration
and accelerations as 1 / duration^2, but not exactly (the speed shape changes with the speed
class, a remainder's blend window with its length), so a single rescaling from the first answer
can land anywhere above the fastest: walking upward from a guess stops at the first feasible
duration it meets, which may be well above the fastest one (a 4.0 s answer for a motion feasible
at 3.4 s). :func:`fastest_feasible` therefore

1. brackets: from the guess (on the grid of ``resolution``) it steps down by ``growth`` while the
   duration stays feasible, or up while it does not, until one infeasible and one feasible
   duration are found (or ``lower`` is feasible, or ``upper`` is not);
2. bisects on the grid between them until they are one ``resolution`` apart,

and returns the feasible end: a duration it tested, with the one ``resolution`` faster tested
and refused. Where feasibility is not monotone in duration the answer is a boundary between a
refused and a feasible duration, the fastest one above the bracket's refused end.
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["SEARCH_RESOLUTION", "fastest_feasible"]

SEARCH_RESOLUTION = 0.01
"""Default precision (s) of the fastest-feasible search."""


def fastest_feasible(feasible: Callable[[float], bool], *, guess: float, lower: float,
                     upper: float, resolution: float = SEARCH_RESOLUTION,
                     growth: float = 1.25) -> float | None:
    """The shortest duration in [``lower``, ``upper``] on the ``resolution`` grid that is feasible.

    Args:
        feasible: duration (s) -> whether the motion at that duration keeps the limits (it is
            called only with durations in [``lower``, ``upper``], each at most once).
        guess: where to start (s), e.g. the requested duration times the limit ratio; clipped
            to the bounds.
        lower: the shortest duration allowed (s); returned when it is itself feasible.
        upper: the longest duration allowed (s).
        resolution: grid (s) of the answer: the answer is feasible, the one ``resolution``
            below it was found infeasible (unless the answer is ``lower``).
        growth: bracketing step factor (> 1).

    Returns:
        The fastest feasible duration (s), or None when ``upper`` is not feasible either.

    Raises:
        ValueError: non-positive ``resolution``, ``growth`` <= 1, or ``lower`` > ``upper``.
    """
    if not resolution > 0 or not growth > 1 or not 0 <= lower <= upper:
        raise ValueError(f"fastest_feasible: resolution {resolution!r} must be > 0, growth "
                         f"{growth!r} > 1 and 0 <= lower {lower!r} <= upper {upper!r}")
    # integer steps of the grid, so that every answer is a duration that was actually tested
    low_k, high_k = math.ceil(lower / resolution - 1e-9), math.floor(upper / resolution + 1e-9)
    if low_k > high_k:
        return None
    memo: dict[int, bool] = {}

    def ok(k: int) -> bool:
        if k not in memo:
            memo[k] = bool(feasible(round(k * resolution, 10)))
        return memo[k]

    k = min(max(math.ceil(float(guess) / resolution - 1e-9), low_k), high_k)
    if ok(k):
        good = k
        bad = None
        while bad is None:
            if good == low_k:
                return round(low_k * resolution, 10)
            step = max(low_k, min(good - 1, math.floor(good / growth)))
            if ok(step):
                good = step
            else:
                bad = step
    else:
        bad = k
        good_or_none: int | None = None
        while good_or_none is None:
            if bad == high_k:
                return None
            step = min(high_k, max(bad + 1, math.ceil(bad * growth)))
            if ok(step):
                good_or_none = step
            else:
                bad = step
        good = good_or_none
    while good - bad > 1:
        middle = (good + bad) // 2
        if ok(middle):
            good = middle
        else:
            bad = middle
    return round(good * resolution, 10)
