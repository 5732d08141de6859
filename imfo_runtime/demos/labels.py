"""Speed labels from durations (paper Section 4): high < 7 s <= normal < 14 s <= low.

The thresholds are configurable; a label can be overridden by hand (the workbench's labeller).
Overrides live in the set's meta (``meta["overrides"]``: action id as a string -> speed), so a
relabel with new thresholds keeps them and a saved file remembers them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from imfo_runtime.demos.schema import SPEEDS, DemoSet
from imfo_runtime.errors import InputError

__all__ = [
    "DEFAULT_THRESHOLDS",
    "SpeedThresholds",
    "clear_override",
    "duration_labels",
    "label_speed",
    "make_thresholds",
    "override_speed",
    "relabel",
    "thresholds_of",
]


class SpeedThresholds(NamedTuple):
    """Duration thresholds (s): ``high`` below ``high_below``, ``low`` from ``low_from`` on."""

    high_below: float = 7.0
    low_from: float = 14.0

    def to_dict(self) -> dict[str, float]:
        """Plain-data form, as stored in ``DemoSet.meta["thresholds"]``."""
        return {"high_below": float(self.high_below), "low_from": float(self.low_from)}


DEFAULT_THRESHOLDS = SpeedThresholds()


def make_thresholds(*, high_below: float = 7.0, low_from: float = 14.0) -> SpeedThresholds:
    """Validated thresholds: both finite and > 0, and ``high_below < low_from``."""
    for name, value in (("high_below", high_below), ("low_from", low_from)):
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise InputError(f"thresholds: field '{name}' value {value!r} is not a finite "
                             "duration > 0 s")
    if not high_below < low_from:
        raise InputError(f"thresholds: field 'high_below' value {high_below!r} is not < "
                         f"low_from {low_from!r}")
    return SpeedThresholds(float(high_below), float(low_from))


def label_speed(duration: float, *, high_below: float = 7.0, low_from: float = 14.0) -> str:
    """The speed class of one execution time (paper Section 4).

    Args:
        duration: execution time (s), finite and > 0.
        high_below: durations below this are "high".
        low_from: durations from this on are "low"; in between "normal".

    Returns:
        "high", "normal" or "low".
    """
    limits = make_thresholds(high_below=high_below, low_from=low_from)
    if isinstance(duration, bool) or not isinstance(duration, int | float) \
            or not math.isfinite(duration) or duration <= 0:
        raise InputError(f"label_speed: field 'duration' value {duration!r} is not a finite "
                         "duration > 0 s")
    if duration < limits.high_below:
        return "high"
    if duration < limits.low_from:
        return "normal"
    return "low"


def thresholds_of(demos: DemoSet) -> SpeedThresholds:
    """The thresholds recorded in a set's meta (validated)."""
    stored = demos.meta.get("thresholds", {})
    return make_thresholds(high_below=stored.get("high_below", 7.0),
                           low_from=stored.get("low_from", 14.0))


def duration_labels(demos: DemoSet, *, high_below: float | None = None,
                    low_from: float | None = None) -> dict[int, str]:
    """The label each action's duration gives (ignoring overrides), by action id."""
    current = thresholds_of(demos)
    limits = make_thresholds(
        high_below=current.high_below if high_below is None else high_below,
        low_from=current.low_from if low_from is None else low_from,
    )
    return {a.action_id: label_speed(a.duration, high_below=limits.high_below,
                                     low_from=limits.low_from) for a in demos}


def _checked_overrides(demos: DemoSet, overrides: Mapping[int | str, str | None]) -> dict[str, str | None]:
    ids = set(demos.action_ids)
    checked: dict[str, str | None] = {}
    for key, speed in overrides.items():
        try:
            action_id = int(key)
        except (TypeError, ValueError):
            raise InputError(f"overrides: field 'action_id' value {key!r} is not an integer") from None
        if action_id not in ids:
            raise InputError(f"overrides: field 'action_id' value {action_id} is not in this set")
        if speed is not None and speed not in SPEEDS:
            raise InputError(f"action {action_id}: field 'speed' value {speed!r} is not one of "
                             f"{', '.join(SPEEDS)}")
        checked[str(action_id)] = speed
    return checked


def relabel(
    demos: DemoSet,
    *,
    high_below: float | None = None,
    low_from: float | None = None,
    overrides: Mapping[int | str, str | None] | None = None,
) -> DemoSet:
    """Relabel every action from its duration, then apply the hand overrides.

    Args:
        demos: the set.
        high_below: new threshold (s); ``None`` keeps the set's.
        low_from: new threshold (s); ``None`` keeps the set's.
        overrides: action id -> speed to set by hand, or ``None`` to drop that id's override;
            merged into the overrides already in ``demos.meta``.

    Returns:
        A new set, its meta holding the thresholds used and all overrides.
    """
    current = thresholds_of(demos)
    limits = make_thresholds(
        high_below=current.high_below if high_below is None else high_below,
        low_from=current.low_from if low_from is None else low_from,
    )
    merged: dict[str, str | None] = dict(demos.meta.get("overrides", {}))
    merged.update(_checked_overrides(demos, overrides or {}))
    kept = {key: speed for key, speed in merged.items() if speed is not None}
    auto = duration_labels(demos, high_below=limits.high_below, low_from=limits.low_from)
    actions = [a.with_speed(kept.get(str(a.action_id), auto[a.action_id])) for a in demos]
    return demos.replace_actions(actions, thresholds=limits.to_dict(),
                                 overrides=dict(sorted(kept.items(), key=lambda kv: int(kv[0]))))


def override_speed(demos: DemoSet, action_id: int, speed: str) -> DemoSet:
    """Set one action's label by hand (kept across later relabels)."""
    return relabel(demos, overrides={action_id: speed})


def clear_override(demos: DemoSet, action_id: int) -> DemoSet:
    """Drop one action's hand label: it goes back to the label of its duration."""
    return relabel(demos, overrides={action_id: None})

