"""Baselines that also learn from the training pairs, without latent spaces: residual_linear, direct_gp.

Both get exactly what every method gets (:mod:`~imfo_runtime.learning.evaluation.methods`): the
training demonstrations (HAS and RAS of each pair) and the test's human action with its kind,
object, grasp id and the requested duration.

- ``residual_linear``: the robot's departure from the human's retargeted path (grip path by
  forward kinematics of the robot rows less :func:`~imfo_runtime.robot.human.hand_to_grip` of the
  wrist column, at equal phase) regressed linearly, per kind, on a phase basis
  (:data:`PHASE_BASIS` Gaussian bumps over s in [0, 1]) times ``[1, end offset]`` (the human's
  retargeted end point less the kind's mean end point: where the target is), by ridge least
  squares (:data:`RIDGE`); a new human action's path plus its predicted departure is solved as
  ``retarget`` solves the human's (the demonstrations' IK, then time-scaled). It knows no speed.
- ``direct_gp``: a direct HAS -> RAS regression: a Gaussian process from each human frame
  (elbow and wrist centres, grasp id, phase, ln duration, the kind one-hot; standardised) to the robot's six joint angles, RBF
  kernel with one length scale picked from :data:`GP_LENGTH_SCALES` by its error on every third
  training action held out, then fitted on all frames; the request's frames are its human frames
  with the duration asked for. No latent space, no IK: where the human went beyond the
  demonstrations it reverts towards the demonstrations' mean.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.linalg
from jaxtyping import Float

from imfo_runtime.demos.schema import KINDS
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.baselines import retarget_method
from imfo_runtime.learning.evaluation.method_types import MethodRequest, Trajectory
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER, CONTINUOUS_JOINTS, clip_to_limits
from imfo_runtime.robot.kinematics import grip_path

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import DemoSet

__all__ = [
    "GP_LENGTH_SCALES",
    "GP_NOISE",
    "PHASE_BASIS",
    "RIDGE",
    "direct_gp_method",
    "pair_departure_of",
    "residual_linear_method",
]

PHASE_BASIS = 10
"""Gaussian bumps over the phase in ``residual_linear``'s basis."""
RIDGE = 1e-3
"""Ridge weight of ``residual_linear``'s least squares (m^2 of departure per unit coefficient)."""
GP_LENGTH_SCALES = (0.6, 1.2, 2.4, 4.8)
"""Candidate RBF length scales of ``direct_gp`` (standardised input units)."""
GP_NOISE = 1e-3
"""Noise variance of ``direct_gp`` (standardised joint units)."""
_PHASES = 50
_HAS_TIME = 10

Method = Callable[[MethodRequest], Trajectory]


def pair_departure_of(has: Float[np.ndarray, "T 11"], joints: Float[np.ndarray, "T 6"]
                      ) -> Float[np.ndarray, "T 3"]:
    """The robot's grip path less the human's retargeted grip path, frame by frame (m)."""

    return grip_path(np.asarray(joints, dtype=np.float64)) - hand_to_grip(
        np.asarray(has, dtype=np.float64)[:, 6:9])


def _at_phases(values: np.ndarray, phases: np.ndarray) -> np.ndarray:
    source = np.linspace(0.0, 1.0, len(values))
    return np.stack([np.interp(phases, source, column) for column in values.T], axis=1)


def _phase_basis(phases: np.ndarray) -> np.ndarray:
    centres = np.linspace(0.0, 1.0, PHASE_BASIS)
    width = 1.0 / (PHASE_BASIS - 1)
    return np.exp(-0.5 * ((phases[:, None] - centres[None]) / width) ** 2)


class _KindFit(NamedTuple):
    mean_end: np.ndarray
    weights: np.ndarray


def _design(phases: np.ndarray, end_offset: np.ndarray) -> np.ndarray:
    basis = _phase_basis(phases)
    return np.concatenate([basis] + [basis * value for value in end_offset], axis=1)


def residual_linear_method(train_demos: DemoSet) -> Method:
    """``residual_linear`` (module docstring), fitted on ``train_demos``."""

    phases = np.linspace(0.0, 1.0, _PHASES)
    fits: dict[str, _KindFit] = {}
    for kind in sorted({a.kind for a in train_demos}):
        actions = [a for a in train_demos if a.kind == kind]
        ends = np.stack([hand_to_grip(a.has[:, 6:9])[-1] for a in actions])
        mean_end = ends.mean(axis=0)
        rows = np.concatenate([_design(phases, end - mean_end) for end in ends])
        targets = np.concatenate([_at_phases(pair_departure_of(a.has, a.joints), phases)
                                  for a in actions])
        gram = rows.T @ rows + RIDGE * np.eye(rows.shape[1])
        fits[kind] = _KindFit(mean_end, np.linalg.solve(gram, rows.T @ targets))
    retarget = retarget_method(train_demos)

    def method(request: MethodRequest) -> Trajectory:
        fit = fits.get(request.kind)
        if fit is None:
            raise InputError(f"residual_linear: field 'kind' value {request.kind!r} has no "
                             "training demonstration")
        has = np.array(request.has, dtype=np.float64)
        end = hand_to_grip(has[:, 6:9])[-1]
        own = np.linspace(0.0, 1.0, len(has))
        departure = _design(own, end - fit.mean_end) @ fit.weights
        has[:, 6:9] += departure  # the wrist carries the grip path: retarget solves the sum
        return retarget(request._replace(has=has))

    return method


def _gp_inputs(has: np.ndarray, duration: float, kind: str) -> np.ndarray:
    phase = np.linspace(0.0, 1.0, len(has))
    kinds = np.array([[float(kind == name) for name in KINDS]] * len(has))
    return np.concatenate([has[:, 3:10], phase[:, None],
                           np.full((len(has), 1), np.log(float(duration))), kinds], axis=1)


class _GP(NamedTuple):
    inputs: np.ndarray
    alpha: np.ndarray
    length: float
    in_mean: np.ndarray
    in_std: np.ndarray
    out_mean: np.ndarray
    out_std: np.ndarray


def _rbf(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    squared = (a ** 2).sum(1)[:, None] + (b ** 2).sum(1)[None] - 2.0 * a @ b.T
    return np.exp(-0.5 * np.maximum(squared, 0.0) / length ** 2)


def _gp_fit(inputs: np.ndarray, outputs: np.ndarray, length: float) -> np.ndarray:
    gram = _rbf(inputs, inputs, length) + GP_NOISE * np.eye(len(inputs))
    return scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram, lower=True), outputs)


def _one_turn(joints: np.ndarray) -> np.ndarray:
    """Continuous joints put on one turn, cut in the widest gap between the angles shown:
    demonstrations on different turns of the same angle would otherwise be averaged into a
    third angle, and a cut through the angles shown would tear them apart."""

    joints = np.array(joints, dtype=np.float64)
    for j in CONTINUOUS_JOINTS:
        angles = np.sort(joints[:, j] % (2.0 * np.pi))
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * np.pi]))
        widest = int(np.argmax(gaps))
        cut = angles[widest] + 0.5 * gaps[widest]
        joints[:, j] = cut + (joints[:, j] - cut) % (2.0 * np.pi) - 2.0 * np.pi
    return joints


def _into_limits(joints: np.ndarray) -> np.ndarray:
    """Continuous joints moved by whole turns into the JACO's range, then clipped to it."""

    joints = np.array(joints, dtype=np.float64)
    for j in CONTINUOUS_JOINTS:
        joints[:, j] += 2.0 * np.pi * np.ceil((ARM_LOWER[j] - joints[:, j]) / (2.0 * np.pi)).clip(0)
        joints[:, j] -= 2.0 * np.pi * np.ceil((joints[:, j] - ARM_UPPER[j]) / (2.0 * np.pi)).clip(0)
    return clip_to_limits(joints)


def direct_gp_method(train_demos: DemoSet) -> Method:
    """``direct_gp`` (module docstring), fitted on ``train_demos``."""
    actions = list(train_demos)
    if not actions:
        raise InputError("direct_gp: the training demonstrations are empty")
    per_action = [_gp_inputs(np.asarray(a.has), a.duration, a.kind) for a in actions]
    raw_in = np.concatenate(per_action)
    raw_out = _one_turn(np.concatenate([np.asarray(a.joints) for a in actions]))
    in_mean, in_std = raw_in.mean(0), np.maximum(raw_in.std(0), 1e-9)
    out_mean, out_std = raw_out.mean(0), np.maximum(raw_out.std(0), 1e-9)
    inputs, outputs = (raw_in - in_mean) / in_std, (raw_out - out_mean) / out_std
    owner = np.concatenate([np.full(len(x), i) for i, x in enumerate(per_action)])
    held = owner % 3 == 0
    errors = []
    for length in GP_LENGTH_SCALES:
        alpha = _gp_fit(inputs[~held], outputs[~held], length)
        guess = _rbf(inputs[held], inputs[~held], length) @ alpha
        errors.append(float(np.mean((guess - outputs[held]) ** 2)))
    length = GP_LENGTH_SCALES[int(np.argmin(errors))] if held.any() and (~held).any() \
        else GP_LENGTH_SCALES[1]
    gp = _GP(inputs, _gp_fit(inputs, outputs, length), length, in_mean, in_std, out_mean, out_std)

    def method(request: MethodRequest) -> Trajectory:
        has = np.asarray(request.has, dtype=np.float64)
        query = (_gp_inputs(has, request.duration, request.kind) - gp.in_mean) / gp.in_std
        joints = (_rbf(query, gp.inputs, gp.length) @ gp.alpha) * gp.out_std + gp.out_mean
        return Trajectory(np.linspace(0.0, float(request.duration), len(has)),
                          _into_limits(joints))

    return method
