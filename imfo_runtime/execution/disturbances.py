"""Seeded disturbances of a real serving line, which the time-informed planner has to absorb.

- execution noise: every action runs at a slightly different rate than commanded (the arm's
  timing is never exact) and the objects stand a few millimetres off their nominal places;
- an object handed late: the arm waits before reaching for it;
- an action that runs long: one action runs markedly slower than commanded;
- a bump: the object is knocked aside while the hand closes on it (the grasp then fails, the
  repetition is dropped and repeated, as in the paper);
- an early customer (drawn by the scenario's queue, see :mod:`imfo_runtime.execution.scenario`).

Everything is drawn from ``numpy.random.default_rng(seed)``: same seed, same disturbances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imfo_runtime.errors import InputError

__all__ = [
    "NO_DISTURBANCE",
    "ActionDisturbance",
    "DisturbanceConfig",
    "draw_action_disturbances",
    "draw_object_offsets",
]


@dataclass(frozen=True)
class ActionDisturbance:
    """What happens to one action: a wait before it, its rate factor, a bump of its object.

    Attributes:
        delay_before: seconds the arm waits before the action (object handed late).
        rate_factor: real duration / commanded duration (1.0 exact; 1.2 runs 20% long).
        bump: (3,) displacement in metres applied to the object while the hand closes on it
            (grasp actions only), or None.
    """

    delay_before: float = 0.0
    rate_factor: float = 1.0
    bump: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not (self.delay_before >= 0.0 and np.isfinite(self.delay_before)):
            raise InputError(f"delay_before {self.delay_before!r} s is not a finite value >= 0")
        if not (0.5 <= self.rate_factor <= 2.0):
            raise InputError(f"rate_factor {self.rate_factor!r} is outside [0.5, 2.0]")

    @property
    def labels(self) -> list[tuple[str, float]]:
        """The named disturbances in this record with their sizes (for events)."""
        out: list[tuple[str, float]] = []
        if self.delay_before > 0.0:
            out.append(("object_handed_late", self.delay_before))
        if abs(self.rate_factor - 1.0) > 0.05:
            out.append(("action_runs_long" if self.rate_factor > 1.0 else "action_runs_short",
                        self.rate_factor))
        if self.bump is not None:
            out.append(("object_bumped", float(np.linalg.norm(self.bump))))
        return out


NO_DISTURBANCE = ActionDisturbance()


@dataclass(frozen=True)
class DisturbanceConfig:
    """Rates and sizes of the seeded disturbances (all off with :meth:`none`)."""

    rate_noise: float = 0.01
    late_object_probability: float = 0.12
    late_object_delay: tuple[float, float] = (3.0, 8.0)
    long_action_probability: float = 0.06
    long_action_factor: tuple[float, float] = (1.1, 1.3)
    bump_probability: float = 0.03
    bump_distance: tuple[float, float] = (0.06, 0.09)
    position_noise: float = 0.004
    early_customer_advance: tuple[float, float] = (10.0, 20.0)

    @classmethod
    def none(cls) -> DisturbanceConfig:
        """No disturbance at all (an ideal line)."""
        return cls(rate_noise=0.0, late_object_probability=0.0, long_action_probability=0.0,
                   bump_probability=0.0, position_noise=0.0, early_customer_advance=(0.0, 0.0))


def draw_action_disturbances(
    config: DisturbanceConfig, *, kinds: tuple[str, ...], rng: np.random.Generator
) -> tuple[ActionDisturbance, ...]:
    """Draw one :class:`ActionDisturbance` per action of a task.

    Args:
        config: rates and sizes.
        kinds: the task's action kinds in order ("reach", "grasp", "place", ...).
        rng: the scenario's generator (consumed in a fixed order, so seeded runs repeat).

    Returns:
        A tuple as long as ``kinds``.
    """
    out = []
    for kind in kinds:
        # Draw every number for every action, used or not, so one rate does not shift the others.
        late, long_, bump = rng.random(3)
        delay = rng.uniform(*config.late_object_delay)
        factor_long = rng.uniform(*config.long_action_factor)
        noise = rng.normal(0.0, 1.0)
        bump_dist = rng.uniform(*config.bump_distance)
        bump_angle = rng.uniform(0.0, 2.0 * np.pi)
        factor = float(np.clip(1.0 + config.rate_noise * noise, 0.95, 1.05))
        if long_ < config.long_action_probability:
            factor = float(factor_long)
        bump_vec = None
        if kind == "grasp" and bump < config.bump_probability:
            bump_vec = (float(bump_dist * np.cos(bump_angle)), float(bump_dist * np.sin(bump_angle)), 0.0)
        out.append(ActionDisturbance(
            delay_before=float(delay) if (kind == "reach" and late < config.late_object_probability) else 0.0,
            rate_factor=factor,
            bump=bump_vec,
        ))
    return tuple(out)


def draw_object_offsets(
    config: DisturbanceConfig, *, objects: tuple[str, ...], rng: np.random.Generator
) -> dict[str, tuple[float, float]]:
    """Planar offsets (metres) of each object from its nominal place on the table."""
    offsets = rng.normal(0.0, 1.0, size=(len(objects), 2)) * config.position_noise
    offsets = np.clip(offsets, -3 * config.position_noise, 3 * config.position_noise)
    return {name: (float(dx), float(dy)) for name, (dx, dy) in zip(objects, offsets, strict=True)}
