"""Speed-dependent hand paths: how a demonstrator's motion changes shape with its duration.

Human point-to-point motion is not the same path played faster or slower. This module builds a
path from two overlapping minimum-jerk submovements (a primary transport and a correction,
Flash & Henis 1991) plus a curvature bump and seeded noise, with every shape parameter a smooth
function of one speed coordinate ``u = ln(D / 5 s) / ln(16 s / 5 s)`` (0 at the paper's high
speed, about 0.6 at normal, 1 at low):

- faster (u -> 0): straighter (curvature 5% of the distance), the primary submovement ends late
  (93% of the time) beyond the target (overshoot up to 8% of the distance + 1 cm) and the
  correction pulls back; more path noise and end-point scatter (speed-accuracy trade-off, Fitts).
- slower (u -> 1): more curved (20%), the primary ends early (60%) short of the target, and a long
  slow final approach (the last ~40% of the time) covers the last ~4.5 cm: a careful end.

Same ``variation`` (drawn from a seed) and end points with another duration give the same action's
spatially equivalent version at that speed: the shape morphs continuously with the duration.
A method that only rescales time cannot reproduce another speed's version exactly.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import minimum_jerk, minimum_jerk_phase

__all__ = [
    "MotionStyle",
    "PathVariation",
    "draw_variation",
    "motion_style",
    "shaped_hand_path",
    "speed_coordinate",
]

_HIGH_REF, _LOW_REF = 5.0, 16.0
_UP = np.array([0.0, 0.0, 1.0])


class MotionStyle(NamedTuple):
    """Shape parameters of a hand path at one duration (see the module docstring)."""

    speed: float
    """Speed coordinate u (0 high, ~0.6 normal, 1 low)."""
    curvature: float
    """Mid-path bump, as a fraction of the start-end distance."""
    overshoot: float
    """Fraction of the distance (plus ``overshoot_base``) the primary submovement goes past."""
    overshoot_base: float
    hover: float
    """How far short of the target (m) the primary submovement ends (the careful approach)."""
    primary_end: float
    """Phase (0..1) at which the primary submovement ends."""
    correction_start: float
    """Phase at which the correcting submovement begins (it ends at 1)."""
    path_noise: float
    """Standard deviation (m) of the smooth path perturbation."""
    end_noise: float
    """Standard deviation (m) of the end-point scatter."""


class PathVariation(NamedTuple):
    """The seeded, duration-independent part of one demonstration's path."""

    bend_angle: float
    """Turn (rad) of the bend direction about the start-end line, from "upward"."""
    path_coefficients: Float[np.ndarray, "3 3"]
    """Amplitudes (unit normal) of three smooth path modes sin(k pi s), per axis (scaled 1/k)."""
    end_direction: Float[np.ndarray, "3"]
    """Unit-normal draw for the end-point scatter."""
    overshoot_jitter: Float[np.ndarray, "3"]
    """Unit-normal draw that tilts the overshoot direction."""
    side_sign: float
    """+1 or -1: which side a grasp's imprecise arrival falls on."""


def speed_coordinate(duration: float) -> float:
    """u = ln(D / 5 s) / ln(16 s / 5 s), clipped to [-0.5, 1.5]."""
    if not isinstance(duration, int | float) or not math.isfinite(duration) or duration <= 0:
        raise InputError(f"motion: field 'duration' value {duration!r} is not a finite duration > 0 s")
    u = math.log(duration / _HIGH_REF) / math.log(_LOW_REF / _HIGH_REF)
    return min(max(u, -0.5), 1.5)


def motion_style(duration: float) -> MotionStyle:
    """The shape parameters at ``duration`` seconds (smooth in the duration)."""
    u = speed_coordinate(duration)
    fast = max(1.0 - u, 0.0)
    slow = min(max(u, 0.0), 1.3)
    primary_end = 0.93 - 0.33 * min(max(u, 0.0), 1.2)
    return MotionStyle(
        speed=u,
        curvature=0.05 + 0.15 * min(max(u, -0.2), 1.3),
        overshoot=0.07 * fast**2,
        overshoot_base=0.008 * fast**2,
        hover=0.045 * slow**1.5,
        primary_end=primary_end,
        correction_start=primary_end - 0.14,
        path_noise=0.002 + 0.003 * fast,
        end_noise=0.001 + 0.003 * fast,
    )


def draw_variation(rng: np.random.Generator, *, bend_angle: float = 0.0) -> PathVariation:
    """Draw the duration-independent variation of one demonstration.

    Args:
        rng: the generator (seeded by the caller).
        bend_angle: the kind's mean bend angle (rad); a 0.25 rad spread is added.
    """
    return PathVariation(
        bend_angle=float(bend_angle + 0.25 * rng.standard_normal()),
        path_coefficients=rng.standard_normal((3, 3)),
        end_direction=rng.standard_normal(3),
        overshoot_jitter=rng.standard_normal(3),
        side_sign=float(rng.choice([-1.0, 1.0])),
    )


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 1e-12 else vector


def _frame(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit 'up' and 'side' directions perpendicular to the movement direction."""
    up = _UP - (_UP @ direction) * direction
    if np.linalg.norm(up) < 1e-6:  # vertical movement: bend sideways along x
        up = np.array([1.0, 0.0, 0.0]) - direction[0] * direction
    up = _unit(up)
    return up, np.cross(direction, up)


def shaped_hand_path(
    start: Float[np.ndarray, "3"],
    end: Float[np.ndarray, "3"],
    *,
    times: Float[np.ndarray, " T"],
    duration: float,
    variation: PathVariation,
    lift: float = 0.0,
    approach_up: float = 0.5,
    overshoot_up: float = 0.0,
) -> Float[np.ndarray, "T 3"]:
    """A point-to-point hand path whose shape depends on ``duration`` (module docstring).

    Args:
        start, end: (3,) end points (m).
        times: (T,) sample times, 0 .. duration.
        duration: the movement's duration (s).
        variation: the seeded variation (:func:`draw_variation`).
        lift: extra height (m) of the mid-path bump (carrying an object over the table).
        approach_up: how much the careful final approach comes from above (0 = straight back
            along the movement, larger = more from above).
        overshoot_up: tilt of the overshoot from "along the movement" toward "up and to the
            side" (0..1; a grasp arrives imprecisely beside the handle, not through it).

    Returns:
        (T, 3) positions: ``start`` at t = 0, the scattered end at t = duration, zero velocity
        at both ends.
    """
    style = motion_style(duration)
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    chord = end - start
    distance = float(np.linalg.norm(chord))
    if distance < 1e-6:
        raise InputError("motion: fields 'start' and 'end' are the same point")
    direction = chord / distance
    up, side = _frame(direction)
    final = end + style.end_noise * variation.end_direction

    overshoot_dir = _unit((1.0 - overshoot_up) * direction
                          + overshoot_up * _unit(up + 0.6 * variation.side_sign * side)
                          + 0.25 * variation.overshoot_jitter)
    overshoot = (style.overshoot * distance + style.overshoot_base) * overshoot_dir
    hover = style.hover * _unit(-direction + approach_up * _UP)
    primary_goal = final + overshoot + hover

    primary = minimum_jerk(start, primary_goal, times=times, duration=style.primary_end * duration)
    correction = minimum_jerk(np.zeros(3), final - primary_goal, times=times,
                              t_start=style.correction_start * duration,
                              duration=(1.0 - style.correction_start) * duration)

    progress = minimum_jerk_phase(times / (style.primary_end * duration))
    bump = 4.0 * progress * (1.0 - progress)
    bend = np.cos(variation.bend_angle) * up + np.sin(variation.bend_angle) * side
    curve = (style.curvature * distance * bend + lift * _UP)[None, :] * bump[:, None]

    phase = minimum_jerk_phase(times / duration)
    # Higher modes weaker (1, 1/2, 1/3): a wobble, not a tremor the JACO could not follow.
    modes = np.stack([np.sin((k + 1) * np.pi * phase) / (k + 1) for k in range(3)], axis=1)
    noise = style.path_noise * modes @ variation.path_coefficients
    return primary + correction + curve + noise
