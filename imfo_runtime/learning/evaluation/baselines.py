"""The generalisation protocol's classic baselines: replay, retarget, DMP and ProMP.

Each factory takes the training demonstrations (HAS and RAS per action) and returns a method
:class:`~imfo_runtime.learning.evaluation.methods.MethodRequest` ->
:class:`~imfo_runtime.learning.evaluation.methods.Trajectory`; a method is told only the test's
human action (HAS), its kind, object, grasp id and the requested duration, never its robot
trajectory or its target's displacement. The human's retargeted hand path is the JACO grip-site
path the human showed (:func:`~imfo_runtime.robot.human.hand_to_grip` of the wrist column).

- ``replay`` (no learning): the training robot trajectory of the same kind and object nearest
  in log-duration (ties: the grip path nearest to the human's), resampled and time-scaled; it
  knows nothing of where the human went.
- ``retarget`` (no learning): the demonstrations' own IK
  (:func:`~imfo_runtime.demos.synth.solve_action_joints`) along the human's retargeted path at
  the human's timestamps, the IK branch walked to the offset of the human's end point; then
  time-scaled. At the human's own duration this is the generator's ground truth by
  construction (the generator solves the same IK along the same path), up to the IK tolerance.
- ``dmp``: one joint-space DMP per training demonstration of that kind and object
  (movement_primitives, 20 weights per joint); the forcing-term weights interpolated linearly in
  duration between the two demonstrations bracketing the request (clamped), started and aimed
  at the IK of the human's retargeted start and end points; Euler-integrated at the request.
- ``promp``: a joint-space ProMP over the same demonstrations at phase 0..1, conditioned on the
  same start and end joints; its mean, time-scaled.

Start and end IK (DMP, ProMP) keep the demonstrations' hand orientation (position-only for an
imported ``unknown`` target, which has none), warm-start from the nearest-duration
demonstration, and put each continuous joint on the turn nearest to it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.human_retarget import retarget_human_action
from imfo_runtime.demos.schema import OBJECTS
from imfo_runtime.demos.synth import solve_action_joints
from imfo_runtime.demos.targets import action_endpoints, action_rotations
from imfo_runtime.errors import InputError
from imfo_runtime.formulas import wrap_angle
from imfo_runtime.learning.evaluation.method_types import MethodRequest, Trajectory
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER, CONTINUOUS_JOINTS, clip_to_limits
from imfo_runtime.robot.kinematics import grip_path, solve_ik

if TYPE_CHECKING:
    from movement_primitives.promp import ProMP

    from imfo_runtime.demos.schema import Action, DemoSet

__all__ = ["dmp_method", "promp_method", "replay_method", "retarget_method"]

DMP_WEIGHTS = 20
"""Forcing-term weights per joint of a DMP (as in bench/speed_baselines.py)."""
PROMP_WEIGHTS = 15
"""Basis functions per joint of the ProMP."""
PROMP_PRIOR_VAR = 1e-2
"""Variance (rad^2) of the smooth prior added to the ProMP weight covariance (:func:`_fit_promp`)."""
PROMP_PRIOR_LENGTH = 0.4
"""Correlation length (phase) of that prior between basis functions of one joint."""
END_IK_TOLERANCE = 1e-3
"""Largest grip-site error (m) accepted for the start / end joints of the DMP and ProMP."""

Method = Callable[[MethodRequest], Trajectory]


class _Pair(NamedTuple):
    """The training demonstrations of one (kind, object), sorted by duration."""

    durations: Float[np.ndarray, " N"]
    joints: tuple[Float[np.ndarray, "T 6"], ...]


class _Ends(NamedTuple):
    """Joint angles at the human's retargeted start and end points."""

    start: Float[np.ndarray, "6"]
    goal: Float[np.ndarray, "6"]


def _pair(train_demos: DemoSet, request: MethodRequest, name: str) -> _Pair:
    """The demonstrations of the request's kind and object (InputError if there are none)."""
    chosen: list[Action] = sorted((a for a in train_demos if a.kind == request.kind
                                   and a.target == request.target), key=lambda a: a.duration)
    if not chosen:
        raise InputError(f"{name}: field 'kind' value {request.kind!r} with target "
                         f"{request.target!r} has no training demonstration")
    return _Pair(np.array([a.duration for a in chosen]), tuple(np.array(a.joints) for a in chosen))


def _resample(values: Float[np.ndarray, "N D"], frames: int) -> Float[np.ndarray, "T D"]:
    """``values`` at ``frames`` equally spaced phases (linear interpolation)."""
    source, target = np.linspace(0.0, 1.0, len(values)), np.linspace(0.0, 1.0, frames)
    return np.stack([np.interp(target, source, column) for column in values.T], axis=1)


def _human_grip(request: MethodRequest) -> Float[np.ndarray, "T 3"]:

    return hand_to_grip(np.asarray(request.has, dtype=np.float64)[:, 6:9])


def _trajectory(joints: Float[np.ndarray, "T 6"], duration: float) -> Trajectory:

    return Trajectory(np.linspace(0.0, float(duration), len(joints)), clip_to_limits(joints))


def _nearest(durations: Float[np.ndarray, " N"], duration: float) -> Float[np.ndarray, " N"]:
    """|log d_i - log d| (the log-duration distance of every demonstration to the request)."""
    return np.abs(np.log(durations) - np.log(float(duration)))


def _same_turn(q: Float[np.ndarray, "6"], reference: Float[np.ndarray, "6"]) -> Float[np.ndarray, "6"]:
    """``q`` with each continuous joint on the turn nearest ``reference`` (inside the limits)."""

    q = q.copy()
    for j in CONTINUOUS_JOINTS:
        q[j] = reference[j] + wrap_angle(q[j] - reference[j])
        q[j] += 2.0 * np.pi * (int(q[j] < ARM_LOWER[j]) - int(q[j] > ARM_UPPER[j]))
    return q


def _end_joints(pair: _Pair, request: MethodRequest, name: str) -> _Ends:
    """IK of the human's retargeted start and end points (module docstring)."""

    grip = _human_grip(request)
    nearest = pair.joints[int(np.argmin(_nearest(pair.durations, request.duration)))]
    solved = []
    known = request.target in OBJECTS  # an unknown target has no grasp orientation to hold
    for label, point, progress, warm in (("start", grip[0], 0.0, nearest[0]),
                                         ("end", grip[-1], 1.0, nearest[-1])):
        rotation = action_rotations(request.kind, request.target, request.grasp_id,
                                    np.array([progress]))[0] if known else None
        result = solve_ik(point, target_rot=rotation, q_init=warm, restarts=0)
        if not result.position_error <= END_IK_TOLERANCE:
            raise InputError(f"{name}: field 'has' {label} point {np.round(point, 4).tolist()} m: "
                             f"grip-site IK error {result.position_error:.4f} m is above "
                             f"{END_IK_TOLERANCE} m (out of the JACO's reach)")
        solved.append(_same_turn(result.q, warm))
    return _Ends(*solved)


def replay_method(train_demos: DemoSet) -> Method:
    """Replay the training robot trajectory nearest in log-duration (ties: nearest grip path).

    Args:
        train_demos: the training demonstrations.

    Returns:
        The method; its trajectory is the chosen demonstration's joints at ``T`` equal phases.
    """

    def method(request: MethodRequest) -> Trajectory:
        pair = _pair(train_demos, request, "replay")
        frames = len(request.has)
        grip = _human_grip(request)
        candidates = [_resample(j, frames) for j in pair.joints]
        rms = [float(np.sqrt(np.mean(np.sum((grip_path(c) - grip) ** 2, axis=1))))
               for c in candidates]
        gaps = np.round(_nearest(pair.durations, request.duration), 12)
        best = min(range(len(candidates)), key=lambda i: (gaps[i], rms[i]))
        return _trajectory(candidates[best], request.duration)

    return method


def retarget_method(train_demos: DemoSet) -> Method:
    """IK along the human's retargeted hand path at the human's timing, then time-scaled.

    Args:
        train_demos: unused (no learning); taken for the common factory signature.

    Returns:
        The method; at the human's own duration its joints are the generator's ground truth
        (for an ``unknown`` target: the importer's position-only retargeting, its robot rows).
    """

    del train_demos

    def method(request: MethodRequest) -> Trajectory:
        has = np.asarray(request.has, dtype=np.float64)
        if request.target not in OBJECTS:
            # no object, no grasp orientation: the importer's own position-only retargeting

            found = retarget_human_action(has, kind=request.kind, target=request.target,
                                          grasp_id=request.grasp_id, label="retarget: field 'has'")
            return _trajectory(found.joints, request.duration)
        grip = _human_grip(request)
        end = action_endpoints(request.kind, request.target, request.grasp_id)[1]
        offset = grip[-1] - end
        joints = solve_action_joints(
            kind=request.kind, target=request.target, grasp_id=request.grasp_id, grip=grip,
            times=has[:, 10] - has[0, 10], label="retarget: field 'has'",
            target_offset=None if np.linalg.norm(offset) < 1e-9 else offset)
        return _trajectory(joints, request.duration)

    return method


class _DMPFit(NamedTuple):
    """The demonstrations of one (kind, object) and their DMP forcing-term weights (N, 6, W)."""

    pair: _Pair
    weights: Float[np.ndarray, "N 6 W"]


def _dmp(duration: float, frames: int) -> Any:  # a movement_primitives DMP (untyped library)
    from movement_primitives.dmp import DMP

    step = duration / (frames - 1)
    # Internal Euler step a tenth of a frame: the same discretisation at every duration (so a
    # DMP run is an exact time-scaling of its shape), ~17 ms a run instead of ~200 ms at 1 ms.
    return DMP(n_dims=6, execution_time=duration, dt=step, n_weights_per_dim=DMP_WEIGHTS,
               int_dt=step / 10.0)


def _fit_dmps(pair: _Pair) -> _DMPFit:
    weights = []
    for duration, joints in zip(pair.durations, pair.joints, strict=True):
        dmp = _dmp(float(duration), len(joints))
        dmp.imitate(np.linspace(0.0, float(duration), len(joints)), joints)
        weights.append(dmp.forcing_term.weights_.copy())
    return _DMPFit(pair, np.stack(weights))


def _interpolated_weights(fit: _DMPFit, duration: float) -> Float[np.ndarray, "6 W"]:
    """Weights linear in duration between the two bracketing demonstrations (clamped)."""
    durations = fit.pair.durations
    if len(durations) == 1:
        return fit.weights[0]
    clamped = float(np.clip(duration, durations[0], durations[-1]))
    upper = int(np.clip(np.searchsorted(durations, clamped), 1, len(durations) - 1))
    span = durations[upper] - durations[upper - 1]
    share = 0.0 if span <= 0.0 else (clamped - durations[upper - 1]) / span
    return (1.0 - share) * fit.weights[upper - 1] + share * fit.weights[upper]


def dmp_method(train_demos: DemoSet) -> Method:
    """Joint-space DMPs with duration-interpolated weights, from and to the human's end points.

    Args:
        train_demos: the training demonstrations (one DMP fitted per demonstration, cached per
            kind and object on first use).

    Returns:
        The method; the DMP is run (Euler) at the requested duration and resampled to ``T``.
    """
    fits: dict[tuple[str, str], _DMPFit] = {}

    def method(request: MethodRequest) -> Trajectory:
        key = (request.kind, request.target)
        if key not in fits:
            fits[key] = _fit_dmps(_pair(train_demos, request, "dmp"))
        fit = fits[key]
        ends = _end_joints(fit.pair, request, "dmp")
        duration, frames = float(request.duration), len(request.has)
        dmp = _dmp(duration, frames)
        dmp.forcing_term.weights_[:, :] = _interpolated_weights(fit, duration)
        dmp.configure(start_y=ends.start, goal_y=ends.goal)
        times, joints = dmp.open_loop(step_function="euler")
        target = np.linspace(0.0, duration, frames)
        return _trajectory(np.stack([np.interp(target, times, j) for j in joints.T], axis=1),
                           duration)

    return method


def _fit_promp(pair: _Pair) -> ProMP:
    """A ProMP: the mean and covariance of the demonstrations' weights, plus a smooth prior.

    With 3-4 demonstrations the sample covariance of 6 x 15 weights has rank <= 3 (zero with one
    demonstration), so conditioning cannot move the mean to an arbitrary 6-joint start or end:
    the conditioned mean misses the point. Added to it: a Gaussian-process prior on each joint's
    weights, :data:`PROMP_PRIOR_VAR` times a squared-exponential kernel over the basis centres
    (length :data:`PROMP_PRIOR_LENGTH`), joints independent. Conditioning then reaches any point,
    and the correction is spread smoothly over the movement: an isotropic ridge (1e-3 I) also
    reaches it but as a bump in the last basis functions (measured on four displaced test
    actions: 55-156 mm RMS grip error against the truth, peak joint speed up to 1.9x the limit at
    10 s; with this prior 5-28 mm and at most 0.5x).
    """
    from movement_primitives.promp import ProMP

    promp = ProMP(n_dims=6, n_weights_per_dim=PROMP_WEIGHTS)
    weights = np.stack([promp.weights(np.linspace(0.0, 1.0, len(j)), j) for j in pair.joints])
    centred = weights - weights.mean(axis=0)
    cov = centred.T @ centred / max(len(weights) - 1, 1)
    gap = promp.centers[:, None] - promp.centers[None, :]
    kernel = np.exp(-0.5 * (gap / PROMP_PRIOR_LENGTH) ** 2)
    prior = PROMP_PRIOR_VAR * np.kron(np.eye(6), kernel)
    return promp.from_weight_distribution(weights.mean(axis=0), cov + prior)


class _ProMPFit(NamedTuple):
    """The demonstrations of one (kind, object) and their (unconditioned) ProMP."""

    pair: _Pair
    promp: ProMP


def promp_method(train_demos: DemoSet) -> Method:
    """A joint-space ProMP conditioned on the human's start and end joints; its mean trajectory.

    Args:
        train_demos: the training demonstrations (one ProMP per kind and object, cached).

    Returns:
        The method; the conditioned mean at ``T`` equal phases, time-scaled to the request.
    """
    fits: dict[tuple[str, str], _ProMPFit] = {}

    def method(request: MethodRequest) -> Trajectory:
        key = (request.kind, request.target)
        if key not in fits:
            pair = _pair(train_demos, request, "promp")
            fits[key] = _ProMPFit(pair, _fit_promp(pair))
        fit = fits[key]
        ends = _end_joints(fit.pair, request, "promp")
        noise = 1e-6 * np.eye(6)
        conditioned = fit.promp.condition_position(ends.start, y_cov=noise, t=0.0)
        conditioned = conditioned.condition_position(ends.goal, y_cov=noise, t=1.0)
        # mean_trajectory normalises the phases it is given in place: hand it its own array.
        joints = conditioned.mean_trajectory(np.linspace(0.0, 1.0, len(request.has)))
        return _trajectory(joints, request.duration)

    return method
