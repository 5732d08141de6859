"""How the executor runs actions on the simulated JACO (plain settings, seconds and metres)."""

from __future__ import annotations

from dataclasses import dataclass, field

from imfo_runtime.errors import InputError
from imfo_runtime.execution.grasp import GraspCriteria

__all__ = ["RETIME_MODES", "ExecutorConfig", "hold_time"]

RETIME_MODES = ("latent", "stretch", "off")
"""How a deadline or speed moved during an action's motion is applied: "latent" (the rest of
the motion re-timed with its shape from the reproducer at the new speed), "stretch" (the old
trajectory's rest time-stretched: the no-learning baseline), "off" (from the next action)."""


@dataclass(frozen=True)
class ExecutorConfig:
    """How actions are executed (seconds, metres)."""

    duration_policy: str = "fill"
    """"fill" (scale the planner's plan onto the deadline) or "planner" (its duration as is)."""
    close_time: float = 1.6
    """The fingers start closing this long before a grasp action ends."""
    grasp_hold: float = 0.5
    """A grasp's arm motion ends this long before the action (the fingers finish closing)."""
    contact_window: float = 0.3
    """Finger contacts during this last part of a grasp count for the closing verdict."""
    release_time: float = 0.6
    """After a place's arm motion the fingers open for this long (arm still)."""
    retreat_time: float = 0.8
    """Then the open hand rises straight up for this long, clear of what is on the tray."""
    retreat_height: float = 0.10
    """How far the hand rises after a release (m)."""
    smoothing: float = 2.0
    """Gaussian low-pass of the fitted joints, in frames of the reproduction (0: none)."""
    place_lift: float = 0.05
    """A place first lifts the object straight up this much (m; in 15 % of its motion)."""
    lift_check: float = 0.045
    """The lift verdict is taken once the hand has risen this much above the grasp."""
    place_clearance: float = 0.005
    """The object is released this far above its tray slot."""
    state_period: float = 0.1
    """Simulated seconds between JACO state events."""
    speed_margin: float = 0.95
    """A reference faster than this share of the speed limit is slowed to it (reported)."""
    settle_tolerance: float = 0.1
    """After an action, an arm lagging more than this behind its command (rad; a reference the
    limits slowed down) is let catch up before the next one. Smaller lags carry over: the next
    action starts from the command, not the measured pose, so nothing jumps."""
    settle_max: float = 1.0
    """... for at most this long (s); the time counts in the action's real duration."""
    retime: str = "latent"
    """How a deadline or speed change during an action's motion is applied (:data:`RETIME_MODES`)."""
    retime_check_period: float = 0.1
    """Simulated seconds between two looks at the deadline and speed during a motion."""
    retime_min_left: float = 0.3
    """A motion with less than this left (s) finishes as planned; the change counts from the
    next action."""
    retime_sample_period: float = 0.02
    """Frame spacing (s) of a re-timed remainder."""
    criteria: GraspCriteria = field(default_factory=GraspCriteria)
    clearance: float | None = 0.02
    """Distance (m) a fitted path keeps from every object it is not acting on (its hand and
    what it carries; ``learning.reproduction.clearance``); None: the path as fitted."""
    watch_others: bool = True
    """Judge each action by the world (``execution.outcome``: objects knocked, a placed object
    off its slot). False where other arms move objects in the same world (a fleet: its tray
    run judges every object at the tray's end)."""

    def __post_init__(self) -> None:
        if self.retime not in RETIME_MODES:
            raise InputError(f"retime {self.retime!r} is not one of {', '.join(RETIME_MODES)}")
        for name in ("retime_check_period", "retime_sample_period"):
            value = getattr(self, name)
            if not value > 0.0:
                raise InputError(f"{name} {value!r} s is not > 0")


def hold_time(kind: str, config: ExecutorConfig) -> float:
    """Seconds at the end of an action of ``kind`` in which the arm stands (fingers move)."""
    return {"reach": 0.0, "grasp": config.grasp_hold,
            "place": config.release_time + config.retreat_time}[kind]
