"""What the pairs teach about human -> robot: the robot's departure from the human's retargeted path.

In kinesthetic teaching (paper Sec. 3.1.1) the JACO's motion is the teacher's, not the human's
hand path: each training pair holds the human's retargeted grip path ``g_h`` (the wrist less the
retargeting offset, :func:`~imfo_runtime.robot.human.hand_to_grip`) and the robot's own grip path
``g_r`` (forward kinematics of its recorded joints). Their difference at equal phase,

    r_a(s) = g_r,a(s) - g_h,a(s),   s = t / D_a in [0, 1],

is the *departure* the pair teaches: where the action is in its course (s), which action and
object (a), how fast (D_a). This module keeps the departures of the model's training pairs
(:func:`pair_departures`, from the model's own training rows, cached per model and frame count)
and predicts the departure of a new human action from the demonstrations recognised for it
(:func:`predict_departure`):

1. the recognised demonstrations (one per demonstrated speed class, found in the latent spaces:
   :func:`~imfo_runtime.learning.reproduction.speed_blend.recognise`) give K departures at their
   durations D_k;
2. at the requested duration D the departure is their Lagrange blend in ln D (exact for a departure
   quadratic in ln D through three speeds); beyond the recognised durations the least-squares
   trend in ln D continues at the share of its slope that held on the training pairs
   themselves (:func:`departure_trust`: per action and object the slowest, or fastest, pair
   held out and predicted by the line through the others, the gain pooled; measured on the
   shipped set's teachers: 0 for ``combined``, ``approach_above``, ``trailing`` and ``retarget``,
   0.6-1.0 for ``wrist_tilt`` and ``grip_offset``, whose departures hardly change with speed),
   faded past the distance it was validated over
   (:func:`~imfo_runtime.learning.reproduction.speed_warp.trusted_distance`);
   2b. the part of the departure that goes with speed follows the new path's own velocity: a lag
   ``L`` (s) is fitted by least squares to how the K departures differ with their humans'
   velocities (:func:`lag_coefficient`; 0 for a habit that does not change with speed), the
   blend of step 2 is taken of ``r_k - L v_k``, and ``L v`` of the path the reproduction follows
   is added back. A robot that trails the steering hand more at speed then trails a faster or
   longer new movement by as much, where the ln-D trend of three speed classes would guess;
3. the departure is carried in the robot frame (world axes): the held-out targets move by
   translation, and a departure tied to the object (an approach from above, a grip point on the
   handle) stays with it;
4. far from every demonstration the departure fades to zero (plain retargeting): its weight is 1
   while the human's end point lies within :data:`FADE_START` of the recognised demonstrations'
   end points, falls as a raised cosine and is 0 beyond :data:`FADE_END`. The reported
   ``variance`` (m^2, per frame) is ``w * spread^2 + (1 - w) * prior``: the spread of the
   recognised departures about their blend where the pairs speak, the training departures' mean
   square where they do not; beyond the recognised durations the trend's validated error grown
   with the square of the distance (over the validated one) is added.

A human action with no grasp (an imported movement toward no object, grasp id -1) gets no
departure: such recordings carry no robot rows of their own (their robot rows were retargeted),
and a departure learned from other sources' pairs is not theirs (``learned`` False).
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.learning.reproduction.speed_blend import demonstration_bank
from imfo_runtime.learning.reproduction.speed_warp import (
    TrendTrust,
    shape_at_duration,
    validate_trend,
)
from imfo_runtime.learning.trajectory_projection import build_trajectory_bank
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.kinematics import grip_path

if TYPE_CHECKING:
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "DEPARTURE_EXTRAPOLATION_GAIN",
    "DEPARTURE_NONE_MM",
    "FADE_END",
    "FADE_START",
    "Departure",
    "PairDepartures",
    "departure_at_duration",
    "departure_trust",
    "fade_weight",
    "grip_velocity",
    "lag_coefficient",
    "pair_departures",
    "predict_departure",
]

DEPARTURE_EXTRAPOLATION_GAIN = 1.0
"""Default share of the ln-duration trend :func:`departure_at_duration` continues beyond the
recognised durations (:func:`predict_departure` uses the share the pairs bear out instead,
:func:`departure_trust`)."""
FADE_START = 0.25
"""Distance (m) between the human's end point and the recognised demonstrations' within which
the learned departure applies in full (the held-out sets move targets by at most 0.2 m)."""
FADE_END = 0.5
"""Distance (m) beyond which the learned departure is zero (plain retargeting)."""
DEPARTURE_NONE_MM = 1.0
"""A learned departure below this (mm, largest over the frames) is reported as none learned:
the pairs' robot paths are the human's retargeted paths to within the IK tolerance."""
_HAS_WRIST = slice(6, 9)
_RAS_TIME = 7
_CACHE: weakref.WeakKeyDictionary[IMFOModel, dict[int, PairDepartures]] = weakref.WeakKeyDictionary()
_TRUST: weakref.WeakKeyDictionary[IMFOModel, dict[tuple[int, int], TrendTrust]] = (
    weakref.WeakKeyDictionary())


class PairDepartures(NamedTuple):
    """The model's training pairs at equal phase, one row per action (bank order).

    Attributes:
        departure: (A, T, 3) robot grip path less the human's retargeted grip path (m).
        human_grip: (A, T, 3) the human's retargeted grip paths (m, robot frame).
        robot_grip: (A, T, 3) the robot's grip paths (forward kinematics, m).
        durations: (A,) the robot rows' durations (s).
        prior_variance: mean squared departure over every frame (m^2): the variance reported
            where no demonstration speaks.
        human_velocity: (A, T, 3) the human grip paths' velocities (m/s, module step 2b).
    """

    departure: np.ndarray
    human_grip: np.ndarray
    robot_grip: np.ndarray
    durations: np.ndarray
    prior_variance: float
    human_velocity: np.ndarray


class Departure(NamedTuple):
    """The predicted departure of a new human action at a requested duration.

    Attributes:
        shift: (T, 3) the departure to add to the human's (speed-shaped) grip path (m).
        variance: (T,) its variance (m^2, module step 4).
        weight: the fade weight in [0, 1] (1: the recognised demonstrations' departure in full).
        distance_m: the human's end point's distance to the recognised demonstrations' (m).
        learned: False where no departure is applied or it is below :data:`DEPARTURE_NONE_MM`.
        lag_s: the lag fitted on the recognised pairs (s, module step 2b; 0 when not used).
    """

    shift: np.ndarray
    variance: np.ndarray
    weight: float
    distance_m: float
    learned: bool
    lag_s: float = 0.0


def pair_departures(model: IMFOModel, *, frames: int) -> PairDepartures:
    """The departures of the model's training pairs at ``frames`` phases (cached per model and T).

    Args:
        model: the trained model (its GPLVMs keep the training rows: HAS and RAS).
        frames: phases per action.

    Returns:
        The :class:`PairDepartures`, in the robot trajectory bank's action order.
    """

    cached = _CACHE.setdefault(model, {})
    if frames not in cached:
        ids = np.asarray(model.train_action_ids)
        human = build_trajectory_bank(model.hls_model, ids, frames=frames).data
        robot = build_trajectory_bank(model.rls_model, ids, frames=frames).data
        human = human * np.asarray(model.hls_model.data_std) + np.asarray(model.hls_model.data_mean)
        robot = robot * np.asarray(model.rls_model.data_std) + np.asarray(model.rls_model.data_mean)
        human_grip = np.stack([hand_to_grip(h[:, _HAS_WRIST]) for h in human])
        robot_grip = np.stack([grip_path(r[:, :6]) for r in robot])
        departure = robot_grip - human_grip
        durations = robot[:, -1, _RAS_TIME] - robot[:, 0, _RAS_TIME]
        prior = float(np.mean(np.sum(departure ** 2, axis=-1)))
        velocity = grip_velocity(human_grip, 1.0) / durations[:, None, None]
        cached[frames] = PairDepartures(departure, human_grip, robot_grip, durations, prior,
                                        velocity)
    return cached[frames]


def fade_weight(distance_m: float, *, start: float = FADE_START, end: float = FADE_END) -> float:
    """1 within ``start`` (m), 0 beyond ``end``, a raised cosine between (module step 4)."""
    if distance_m <= start:
        return 1.0
    if distance_m >= end:
        return 0.0
    return float(0.5 * (1.0 + np.cos(np.pi * (distance_m - start) / (end - start))))


def departure_at_duration(departures: Float[np.ndarray, "K T 3"],
                          durations: Float[np.ndarray, " K"], duration: float, *,
                          gain: float = DEPARTURE_EXTRAPOLATION_GAIN,
                          reach: float = float("inf")) -> Float[np.ndarray, "T 3"]:
    """The departure at ``duration`` from K departures at their durations (module step 2).

    Inside the durations' range: the Lagrange blend in ln D; beyond: the blend at the nearest end
    plus ``gain`` times the least-squares slope in ln D times the distance in ln D (faded past
    a finite ``reach``).
    """
    return shape_at_duration(departures, durations, duration, gain=gain, reach=reach)


def departure_trust(model: IMFOModel, *, frames: int, side: int) -> TrendTrust:
    """How much of the departures' ln-D trend the training pairs themselves bear out (step 2).

    The pairs are grouped as the recognised demonstrations are (one action and object; by kind
    alone for a model that keeps no training set); within each group the part of the departure
    that goes with the human's velocity (the group's own lag, step 2b) is taken out first, then
    :func:`~imfo_runtime.learning.reproduction.speed_warp.validate_trend` holds out the slowest
    (``side`` +1) or fastest (-1) third and pools the gain. Cached per model, T and side.

    Args:
        model: the trained model.
        frames: phases per action.
        side: +1 beyond the slowest demonstrations, -1 beyond the fastest.

    Returns:
        The :class:`~imfo_runtime.learning.reproduction.speed_warp.TrendTrust` (error in m^2).
    """
    cached = _TRUST.setdefault(model, {})
    if (frames, side) not in cached:
        pairs = pair_departures(model, frames=frames)
        bank = demonstration_bank(model, frames=frames)
        kinds = bank.kinds if bank.kinds is not None else np.zeros(len(pairs.durations))
        objects = np.zeros(len(pairs.durations), dtype=str)
        if model.training is not None:
            target_of = {int(a.action_id): a.target for a in model.training.demos}
            objects = np.asarray([str(target_of.get(int(i), "")) for i in bank.action_ids])
        labels = np.char.add(np.asarray(kinds, dtype=str), np.char.add("/", objects))
        groups = [np.flatnonzero(labels == label) for label in np.unique(labels)]
        speedless = pairs.departure.copy()
        for group in groups:
            lag = lag_coefficient(pairs.departure[group], pairs.human_velocity[group])
            speedless[group] = pairs.departure[group] - lag * pairs.human_velocity[group]
        cached[(frames, side)] = validate_trend(speedless, pairs.durations, groups, side=side)
    return cached[(frames, side)]


def grip_velocity(grip: Float[np.ndarray, "*K T 3"], duration: float) -> Float[np.ndarray, "*K T 3"]:
    """(..., T, 3) velocity (m/s) of grip paths sampled at T equal phases over ``duration`` s."""
    grip = np.asarray(grip, dtype=np.float64)
    return np.gradient(grip, axis=-2) * (grip.shape[-2] - 1) / float(duration)


def lag_coefficient(departures: Float[np.ndarray, "K T 3"],
                    velocities: Float[np.ndarray, "K T 3"]) -> float:
    """The lag ``L`` (s) that best explains how the K departures differ with the K velocities.

    Least squares of ``r_k - mean r = L (v_k - mean v)`` over every frame and axis of K pairs of
    one action at different speeds: a teacher whose habit does not change with speed gives 0.
    """
    d_r = departures - departures.mean(axis=0, keepdims=True)
    d_v = velocities - velocities.mean(axis=0, keepdims=True)
    power = float(np.sum(d_v * d_v))
    return float(np.sum(d_r * d_v) / power) if power > 1e-12 else 0.0


def predict_departure(model: IMFOModel, rows: np.ndarray, *,
                      human_grip: Float[np.ndarray, "T 3"], duration: float,
                      has_grasp: bool = True,
                      path_grip: Float[np.ndarray, "T 3"] | None = None) -> Departure:
    """The departure of a new human action at ``duration`` (module steps 1-4).

    Args:
        model: the trained model.
        rows: (K,) bank rows of the recognised demonstrations (one per speed class).
        human_grip: (T, 3) the human's retargeted grip path (m).
        duration: the requested duration (s).
        has_grasp: False for a human action with no grasp (no departure, module docstring).
        path_grip: (T, 3) the grip path the reproduction follows at ``duration`` (the speed-shaped
            human path); given, the part of the departure that goes with speed follows this
            path's own velocity (module step 2b).

    Returns:
        The :class:`Departure`.
    """
    frames = int(np.shape(human_grip)[0])
    pairs = pair_departures(model, frames=frames)
    rows = np.asarray(rows, dtype=np.int64)
    if not has_grasp or rows.size == 0:
        return Departure(np.zeros((frames, 3)), np.full(frames, pairs.prior_variance), 0.0,
                         float("inf"), False)
    ends = pairs.human_grip[rows, -1]
    distance = float(np.linalg.norm(np.asarray(human_grip)[-1] - ends.mean(axis=0)))
    weight = fade_weight(distance)
    recognised = pairs.departure[rows]
    lag = 0.0
    if path_grip is not None and rows.size > 1:
        velocities = pairs.human_velocity[rows]
        lag = lag_coefficient(recognised, velocities)
        recognised = recognised - lag * velocities
    durations = pairs.durations[rows]
    beyond = float(np.log(duration) - np.log(np.clip(duration, durations.min(), durations.max())))
    trust = departure_trust(model, frames=frames, side=1 if beyond > 0 else -1)
    blended = departure_at_duration(recognised, durations, float(duration), gain=trust.gain,
                                    reach=trust.reach)
    if lag != 0.0:
        blended = blended + lag * grip_velocity(np.asarray(path_grip), float(duration))
    spread = np.mean(np.sum((pairs.departure[rows] - blended[None]) ** 2, axis=-1), axis=0)
    if beyond != 0.0 and trust.reach > 0.0:  # the trend's validated error, grown with distance
        spread = spread + trust.error * (beyond / trust.reach) ** 2
    shift = weight * blended
    variance = weight * spread + (1.0 - weight) * pairs.prior_variance
    learned = bool(1000.0 * np.max(np.linalg.norm(shift, axis=1)) >= DEPARTURE_NONE_MM)
    return Departure(shift, variance, weight, distance, learned, lag)
