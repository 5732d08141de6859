"""Clearance of a reproduced path from the objects it is not meant to touch (issue 25, point 3).

A reproduction follows the human's hand path, which was demonstrated with the other objects
elsewhere (the demonstrations move one object at a time, each from its own spot), so on the tray
the place of ``cup_2`` carries it through ``cup_1`` and the bowl. The scene's poses are known: the
executor measures, per frame of the fitted path, the signed distance from the hand and the object
it carries to every other object (MuJoCo's geometry), and this module turns the shortfall from a
wanted ``margin`` into a change of the path: the hand path is raised where it would pass
through an object, by a smooth envelope of the shortfall (a raised-cosine bump ``spread`` frames
either side of each short frame, so the arm's speed and acceleration stay smooth), its ends kept
(the start is where the arm is, the end is the goal). Raising works here because every object is
lower than the hand's way over it (cups 10 cm, the bowl 9 cm); a shortfall at the path's own ends
(the goal itself too close to another object) cannot be raised away and is reported as left.

Pure arithmetic on arrays; the distances come from the caller.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

__all__ = ["Clearance", "ClearedPath", "allowed_distance", "clearance_raise", "raise_envelope"]


class Clearance(NamedTuple):
    """How a path keeps clear of the scene's other objects (metres, frames)."""

    margin: float = 0.02
    """Distance kept between the hand (or what it carries) and every other object."""
    spread: int = 10
    """Frames either side of a short frame over which the raise rises and falls."""
    max_raise: float = 0.15
    """Largest raise of the hand path (m); more than this and the path is left as it was."""
    rounds: int = 4
    """Measure-and-raise rounds (the raise of a frame changes its distances only roughly 1:1)."""
    ends: int = 3
    """Frames at each end where the path is kept (the arm's pose and the goal)."""
    approach: float = 0.5
    """Near its ends the path may come as close as its end does, plus this many metres per
    metre of hand travel from it: a goal beside another object is approached gently, not by
    a raise that drops onto it in the last frames."""


class ClearedPath(NamedTuple):
    """A path's raise and what was left short after it."""

    raise_z: Float[np.ndarray, " T"]
    """Metres added to the hand path's height, per frame (0 at both ends)."""
    shortfall: float
    """Largest remaining shortfall from the margin (m; 0: clear everywhere)."""
    rounds: int
    """Rounds that changed the path."""


def raise_envelope(shortfall: Float[np.ndarray, " T"], *, spread: int,
                   ends: int = 0) -> Float[np.ndarray, " T"]:
    """A smooth raise at least ``shortfall`` wherever that is positive, 0 at the ends.

    Args:
        shortfall: metres missing from the margin, per frame (negative or 0: clear).
        spread: frames over which each frame's need rises from 0 (raised cosine).
        ends: frames at each end forced to 0 (the envelope tapers into them, min-jerk like).

    Returns:
        (T,) the raise (m), >= 0.
    """
    need = np.clip(np.asarray(shortfall, dtype=float), 0.0, None)
    count = len(need)
    if count == 0 or not np.any(need > 0):
        return np.zeros(count)
    offsets = np.arange(-spread, spread + 1)
    bump = 0.5 * (1.0 + np.cos(np.pi * offsets / (spread + 1)))
    frames = np.arange(count)
    # envelope[t] = max_j need[j] * bump[t - j]: >= need, smooth, one bump per short frame
    shifted = frames[:, None] - frames[None, :]
    inside = np.abs(shifted) <= spread
    weights = np.where(inside, bump[np.clip(shifted + spread, 0, 2 * spread)], 0.0)
    envelope = np.max(weights * need[None, :], axis=1)
    if ends > 0 and count > 2 * ends:
        # taper to 0 over ``ends`` frames at each end: the arm starts and finishes where asked
        s = np.clip(np.minimum(frames, count - 1 - frames) / ends, 0.0, 1.0)
        envelope = envelope * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return envelope


def allowed_distance(
    positions: Float[np.ndarray, "T 3"],
    distances: Float[np.ndarray, " T"],
    *,
    config: Clearance = Clearance(),
) -> Float[np.ndarray, " T"]:
    """The distance each frame must keep: the margin, less near an end that is itself closer.

    An end (the arm's pose, the goal) cannot be moved: within ``(margin - d_end) / approach``
    metres of hand travel from it the wanted distance grows from ``d_end`` (at least 0) to the
    margin.

    Returns:
        (T,) metres.
    """
    positions = np.asarray(positions, dtype=float)
    distances = np.asarray(distances, dtype=float)
    wanted = np.full(len(positions), float(config.margin))
    for end in (0, len(positions) - 1):
        travel = np.linalg.norm(positions - positions[end], axis=1)
        wanted = np.minimum(wanted, max(float(distances[end]), 0.0) + config.approach * travel)
    return wanted


def clearance_raise(
    distances_of: Callable[[np.ndarray], np.ndarray | None],
    positions: Float[np.ndarray, "T 3"],
    *,
    config: Clearance = Clearance(),
) -> tuple[ClearedPath, Float[np.ndarray, "T 3"]]:
    """Raise ``positions`` until ``distances_of`` says the path keeps ``config.margin``.

    Args:
        distances_of: (T, 3) hand path -> (T,) smallest signed distance (m) from the hand and
            what it carries to every other object along it, or None when that path cannot be
            followed (the caller's IK failed): the last good raise is kept.
        positions: the hand path as fitted (start on the arm, end at the goal).
        config: margin, spread, rounds.

    Returns:
        (what was done, the raised (T, 3) path). A path already clear is returned unchanged
        (``rounds`` 0). Each frame must keep :func:`allowed_distance` (the margin, less near
        an end that is itself closer).
    """
    base = np.asarray(positions, dtype=float)
    raise_z = np.zeros(len(base))
    distances = distances_of(base)
    if distances is None:
        return ClearedPath(raise_z, float("nan"), 0), base.copy()
    wanted = allowed_distance(base, np.asarray(distances, dtype=float), config=config)
    used = 0
    for _ in range(config.rounds):
        short = wanted - np.asarray(distances, dtype=float)
        if not np.any(short > 1e-4):
            break
        step = raise_envelope(short, spread=config.spread, ends=config.ends)
        candidate = raise_z + step
        if not np.any(step > 1e-6) or candidate.max() > config.max_raise:
            break
        moved = base.copy()
        moved[:, 2] += candidate
        new = distances_of(moved)
        if new is None:
            break
        raise_z, distances, used = candidate, new, used + 1
    short = wanted - np.asarray(distances, dtype=float)
    out = base.copy()
    out[:, 2] += raise_z
    return ClearedPath(raise_z, float(max(short.max(), 0.0)), used), out
