"""Errors of the timing package (kept here so that ``timing`` imports nothing of the project).

Both are ``ValueError`` subclasses, so the CLI and the runtime treat them as bad input; every
message is one line naming the field, the value and what is allowed.
"""

from __future__ import annotations

import math

__all__ = ["EmptyFuzzyError", "TimingError", "format_number"]


class TimingError(ValueError):
    """Bad input to the fuzzy calculus, the duration table or the planner (one-line message)."""


class EmptyFuzzyError(TimingError):
    """An operation that needs a non-empty fuzzy set (e.g. GMIR) was given the empty one."""


def format_number(value: object) -> str:
    """Short, readable text for a number in an error message (``3`` not ``3.0``; ``nan`` kept)."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return repr(value)
    if math.isfinite(number) and number == int(number) and abs(number) < 1e15:
        return str(int(number))
    return f"{number:.6g}"
