"""The paper's performance metrics E_HLS, E_RLS, E_EF, E_t (Section 4.1, Eqs. 2-5) and Table I.

Each metric is computed as its equation — a mean over the M perturbed versions of an action of a
squared norm — and turned into a percentage by dividing by one stated normaliser (the paper
reports Table I in % but does not say what it divided by; see docs/metrics.md), so that 0 % is a
perfect reproduction and 100 % an error as large as the natural spread of the quantity:

- E_HLS / E_RLS (Eqs. 2, 3), normaliser q (the latent dimension): squared Mahalanobis distance of
  every latent point of perturbation i to the mean trajectory's point at the same frame, with S
  the covariance of the speed class's training cluster in that latent space, averaged over
  frames; divided by q (the expected squared Mahalanobis distance of a cluster point to the
  cluster mean).
- E_EF (Eq. 4), normaliser the total variance of the training hand positions (m^2,
  ``IMFOModel.hand_spread``): squared Euclidean distance between the human hand path retargeted
  to the robot frame and the JACO grip-site path (forward kinematics), frame by frame (same
  execution times), averaged over frames.
- E_t (Eq. 5), normaliser t_HAS^2 (the human copy's execution time squared, s^2): squared
  difference of the human and the robot execution times.

Each function returns the per-perturbation values (shape (M,), in %); Table I reports, per speed,
their mean and standard deviation over all actions and perturbations. Because the values are
squared, the unsquared physical figures (:func:`end_effector_rms`, :func:`latent_rms_mahalanobis`,
:func:`timing_abs_errors`) are reported beside them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError

__all__ = [
    "PAPER_TABLE_I",
    "SPEED_KEYS",
    "MetricSummary",
    "cluster_covariances",
    "end_effector_error",
    "end_effector_rms",
    "latent_consistency_error",
    "latent_rms_mahalanobis",
    "mahalanobis_squared",
    "summarise",
    "timing_abs_errors",
    "timing_error",
]

SPEED_KEYS: dict[str, str] = {"low": "L", "normal": "N", "high": "H"}
"""Speed label -> Table I column key."""

PAPER_TABLE_I: dict[str, dict[str, dict[str, float]]] = {
    "E_HLS": {"L": {"mean": 2.7, "std": 0.1}, "N": {"mean": 3.2, "std": 0.1},
              "H": {"mean": 3.4, "std": 0.2}},
    "E_RLS": {"L": {"mean": 2.9, "std": 0.1}, "N": {"mean": 4.6, "std": 0.3},
              "H": {"mean": 5.1, "std": 0.2}},
    "E_EF": {"L": {"mean": 2.7, "std": 0.2}, "N": {"mean": 3.7, "std": 0.3},
             "H": {"mean": 4.4, "std": 0.3}},
    "E_t": {"L": {"mean": 2.4, "std": 0.1}, "N": {"mean": 2.8, "std": 0.3},
            "H": {"mean": 3.2, "std": 0.3}},
}
"""The paper's Table I (mean and std, %), for printing only.

Measured on the paper's own 30 training demonstrations, with normalisers the paper does not
state; ours are measured on held-out novel actions with stated normalisers, so the numbers are
not comparable (see docs/metrics.md).
"""


class MetricSummary(NamedTuple):
    """Mean and standard deviation (%) of one Table I cell."""

    mean: float
    std: float

    def to_dict(self) -> dict[str, float]:
        """``{"mean": .., "std": ..}`` as in the Table I JSON."""
        return {"mean": float(self.mean), "std": float(self.std)}


def cluster_covariances(latent: Float[np.ndarray, "N q"], speeds: np.ndarray, *,
                        ridge: float = 1e-9) -> dict[str, np.ndarray]:
    """Covariance S of each speed class's training cluster in a latent space (Eqs. 2, 3's S).

    Args:
        latent: (N, q) training latent points.
        speeds: (N,) speed label of every point.
        ridge: added to the diagonal, relative to the trace, so that S is invertible.

    Returns:
        ``{speed: (q, q) covariance}`` for every speed label present.
    """
    latent = np.asarray(latent, dtype=np.float64)
    speeds = np.asarray(speeds)
    result: dict[str, np.ndarray] = {}
    for speed in np.unique(speeds):
        points = latent[speeds == speed]
        if len(points) < latent.shape[1] + 1:
            raise InputError(f"speeds: class {str(speed)!r} has {len(points)} latent points; "
                             f"at least {latent.shape[1] + 1} needed for its covariance")
        cov = np.cov(points, rowvar=False)
        cov = cov + ridge * np.trace(cov) * np.eye(cov.shape[0])
        result[str(speed)] = cov
    return result


def mahalanobis_squared(diff: Float[np.ndarray, "... q"],
                        covariance: Float[np.ndarray, "q q"]) -> np.ndarray:
    """Squared Mahalanobis norm ``d^T S^-1 d`` over the last axis."""
    diff = np.asarray(diff, dtype=np.float64)
    solved = np.linalg.solve(np.asarray(covariance, dtype=np.float64), diff.reshape(-1, diff.shape[-1]).T)
    return np.einsum("ij,ji->i", diff.reshape(-1, diff.shape[-1]), solved).reshape(diff.shape[:-1])


def latent_consistency_error(trajectories: Float[np.ndarray, "M T q"],
                             covariance: Float[np.ndarray, "q q"]) -> np.ndarray:
    """E_HLS / E_RLS terms (Eqs. 2, 3; normaliser q) for the M perturbed versions of one action.

    Args:
        trajectories: (M, T, q) latent trajectories of the perturbed versions.
        covariance: (q, q) covariance S of the speed class's training cluster.

    Returns:
        (M,) values in %: ``100 * mean_t ||X_i,t - Xbar_t||^2_{S^-1} / q``, q the latent
        dimension (the squared Mahalanobis distance of a cluster point to its mean has
        expectation q).
    """
    trajectories = np.asarray(trajectories, dtype=np.float64)
    if trajectories.ndim != 3:
        raise InputError(f"trajectories: shape {trajectories.shape} is not (M, T, q)")
    mean_trajectory = trajectories.mean(axis=0, keepdims=True)
    squared = mahalanobis_squared(trajectories - mean_trajectory, covariance)
    return 100.0 * squared.mean(axis=1) / trajectories.shape[2]


def end_effector_error(human_paths: Float[np.ndarray, "M T 3"],
                       robot_paths: Float[np.ndarray, "M T 3"], *,
                       spread: float) -> np.ndarray:
    """E_EF terms (Eq. 4; normaliser ``spread``, m^2): squared 3-D hand-vs-grip distance.

    Args:
        human_paths: (M, T, 3) human hand paths retargeted to the robot frame (m).
        robot_paths: (M, T, 3) JACO grip-site paths (m), at the same frames.
        spread: normaliser (m^2): the total variance of the training hand positions.

    Returns:
        (M,) values in %: ``100 * mean_t ||h_t - r_t||^2 / spread``.
    """
    human_paths = np.asarray(human_paths, dtype=np.float64)
    robot_paths = np.asarray(robot_paths, dtype=np.float64)
    if human_paths.shape != robot_paths.shape or human_paths.shape[-1] != 3:
        raise InputError(f"paths: shapes {human_paths.shape} and {robot_paths.shape} must both "
                         "be (M, T, 3)")
    if not spread > 0:
        raise InputError(f"spread: value {spread!r} must be > 0 (m^2)")
    squared = np.sum((human_paths - robot_paths) ** 2, axis=-1)
    return 100.0 * squared.mean(axis=-1) / spread


def timing_error(human_durations: Float[np.ndarray, " M"],
                 robot_durations: Float[np.ndarray, " M"]) -> np.ndarray:
    """E_t terms (Eq. 5; normaliser t_HAS^2, s^2): squared execution-time difference.

    Returns:
        (M,) values in %: ``100 * (t_HAS - t_RAS)^2 / t_HAS^2``.
    """
    human = np.asarray(human_durations, dtype=np.float64)
    robot = np.asarray(robot_durations, dtype=np.float64)
    if human.shape != robot.shape or np.any(human <= 0):
        raise InputError(f"durations: shapes {human.shape}/{robot.shape} must match and human "
                         "durations be > 0")
    return 100.0 * ((human - robot) / human) ** 2


def end_effector_rms(human_paths: Float[np.ndarray, "M T 3"],
                     robot_paths: Float[np.ndarray, "M T 3"]) -> float:
    """E_EF (Eq. 4) unsquared and unnormalised: RMS hand-vs-grip distance (m) over all frames.

    ``sqrt(mean_{i,t} ||h_i,t - r_i,t||^2)``; equals ``sqrt(mean(E_EF) / 100 * spread)`` for the
    same paths.
    """
    human_paths = np.asarray(human_paths, dtype=np.float64)
    robot_paths = np.asarray(robot_paths, dtype=np.float64)
    if human_paths.shape != robot_paths.shape or human_paths.shape[-1] != 3:
        raise InputError(f"paths: shapes {human_paths.shape} and {robot_paths.shape} must both "
                         "be (M, T, 3)")
    return float(np.sqrt(np.mean(np.sum((human_paths - robot_paths) ** 2, axis=-1))))


def latent_rms_mahalanobis(trajectories: Float[np.ndarray, "M T q"],
                           covariance: Float[np.ndarray, "q q"]) -> float:
    """E_HLS / E_RLS (Eqs. 2, 3) unsquared: RMS Mahalanobis distance to the mean trajectory.

    In cluster standard deviations: ``sqrt(mean_{i,t} ||X_i,t - Xbar_t||^2_{S^-1})``; equals
    ``sqrt(q * mean(E) / 100)`` for the same trajectories.
    """
    trajectories = np.asarray(trajectories, dtype=np.float64)
    if trajectories.ndim != 3:
        raise InputError(f"trajectories: shape {trajectories.shape} is not (M, T, q)")
    diff = trajectories - trajectories.mean(axis=0, keepdims=True)
    return float(np.sqrt(np.mean(mahalanobis_squared(diff, covariance))))


def timing_abs_errors(human_durations: Float[np.ndarray, " M"],
                      robot_durations: Float[np.ndarray, " M"]) -> tuple[np.ndarray, np.ndarray]:
    """E_t (Eq. 5) unsquared: per copy ``|t_RAS / t_HAS - 1|`` (%) and ``|t_HAS - t_RAS|`` (s).

    The first is ``sqrt(E_t / 100) * 100`` of the same copy.
    """
    human = np.asarray(human_durations, dtype=np.float64)
    robot = np.asarray(robot_durations, dtype=np.float64)
    if human.shape != robot.shape or np.any(human <= 0):
        raise InputError(f"durations: shapes {human.shape}/{robot.shape} must match and human "
                         "durations be > 0")
    return 100.0 * np.abs(robot / human - 1.0), np.abs(human - robot)


def summarise(values: Float[np.ndarray, " n"]) -> MetricSummary:
    """Mean and (population) standard deviation of per-perturbation values (%)."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise InputError("values: no metric values to summarise")
    return MetricSummary(float(values.mean()), float(values.std()))
