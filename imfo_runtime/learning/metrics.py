"""The paper's performance metrics E_HLS, E_RLS, E_EF, E_t (Section 4.1, Eqs. 2-5) and Table I.

Each metric is computed exactly as its equation — a mean over the M perturbed versions of an
action of a squared norm — and turned into a percentage by one documented normaliser (see
docs/metrics.md), so that 0 % is a perfect reproduction and 100 % an error as large as the
natural spread of the quantity:

- E_HLS / E_RLS (Eqs. 2, 3): squared Mahalanobis distance of every latent point of perturbation i
  to the mean trajectory's point at the same frame, with S the covariance of the speed class's
  training cluster in that latent space, averaged over frames; divided by q (the expected squared
  Mahalanobis distance of a cluster point to the cluster mean).
- E_EF (Eq. 4): squared Euclidean distance between the human hand path retargeted to the robot
  frame and the JACO grip-site path (forward kinematics), frame by frame (same execution times),
  averaged over frames; divided by the total variance of the training hand positions (m^2).
- E_t (Eq. 5): squared difference of the human and the robot execution times, divided by the
  human execution time squared.

Each function returns the per-perturbation values (shape (M,), in %); Table I reports, per speed,
their mean and standard deviation over all actions and perturbations.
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
    "latent_consistency_error",
    "mahalanobis_squared",
    "summarise",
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
"""The paper's Table I (mean and std, %) for side-by-side printing."""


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
            raise InputError(f"speeds: class {speed!r} has {len(points)} latent points; "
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
    """E_HLS / E_RLS terms (Eqs. 2, 3) for the M perturbed versions of one action at one speed.

    Args:
        trajectories: (M, T, q) latent trajectories of the perturbed versions.
        covariance: (q, q) covariance S of the speed class's training cluster.

    Returns:
        (M,) values in %: ``100 * mean_t ||X_i,t - Xbar_t||^2_{S^-1} / q``.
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
    """E_EF terms (Eq. 4): squared 3-D distance of hand and grip-site paths, frame by frame.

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
    """E_t terms (Eq. 5): squared execution-time difference relative to the human's.

    Returns:
        (M,) values in %: ``100 * ((t_HAS - t_RAS) / t_HAS)^2``.
    """
    human = np.asarray(human_durations, dtype=np.float64)
    robot = np.asarray(robot_durations, dtype=np.float64)
    if human.shape != robot.shape or np.any(human <= 0):
        raise InputError(f"durations: shapes {human.shape}/{robot.shape} must match and human "
                         "durations be > 0")
    return 100.0 * ((human - robot) / human) ** 2


def summarise(values: Float[np.ndarray, " n"]) -> MetricSummary:
    """Mean and (population) standard deviation of per-perturbation values (%)."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise InputError("values: no metric values to summarise")
    return MetricSummary(float(values.mean()), float(values.std()))
