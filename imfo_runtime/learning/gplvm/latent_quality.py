"""How well a latent space keeps the paper's two promises (Fig. 5, issue 30).

- Separation: the mean silhouette of the latent points grouped by a label (speed, kind,
  object): for each point, a = mean distance to its own group, b = the smallest mean distance to
  another group, s = (b - a) / max(a, b); 1 = tight, far-apart groups, 0 = no separation,
  < 0 = points nearer another group. Points alone in their group count 0 (Rousseeuw 1987, as
  scikit-learn defines it; scikit-learn is not a dependency, scipy's distances do the work).
- Continuity: per trajectory, the largest frame-to-frame step over the median step; a curve
  that is torn somewhere has a step many times its median there.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.spatial.distance import cdist

from imfo_runtime.errors import InputError

__all__ = ["silhouette", "step_ratio", "step_ratios"]

_BLOCK = 1024  # rows of the distance matrix held at once (3000 points: 3 blocks of 24 MB)


def silhouette(points: Float[np.ndarray, "N q"], labels: np.ndarray) -> float:
    """The mean silhouette of `points` grouped by `labels` (Euclidean distances).

    Args:
        points: (N, q) latent points.
        labels: (N,) group of every point (any hashable values); at least two groups.

    Returns:
        The mean silhouette over all points, in [-1, 1].
    """
    values = np.asarray(points, dtype=np.float64)
    groups = np.asarray(labels)
    if values.ndim != 2 or groups.shape != (values.shape[0],):
        raise InputError(f"points/labels: shapes {values.shape} and {groups.shape} are not "
                         "(N, q) and (N,)")
    names, codes = np.unique(groups, return_inverse=True)
    if names.size < 2:
        raise InputError(f"labels: {names.size} group(s); a silhouette needs at least 2")
    counts = np.bincount(codes, minlength=names.size).astype(np.float64)
    one_hot = np.eye(names.size)[codes]
    scores = np.empty(values.shape[0])
    for start in range(0, values.shape[0], _BLOCK):
        stop = min(start + _BLOCK, values.shape[0])
        sums = cdist(values[start:stop], values) @ one_hot  # (B, G) distance sums per group
        own = codes[start:stop]
        rows = np.arange(stop - start)
        own_count = counts[own] - 1.0  # the point itself is at distance 0 and is left out
        a = np.where(own_count > 0, sums[rows, own] / np.maximum(own_count, 1.0), 0.0)
        means = sums / counts[None, :]
        means[rows, own] = np.inf
        b = means.min(axis=1)
        score = (b - a) / np.maximum(np.maximum(a, b), 1e-300)
        scores[start:stop] = np.where(own_count > 0, score, 0.0)
    return float(scores.mean())


def step_ratio(trajectory: Float[np.ndarray, "T q"]) -> float:
    """Largest frame-to-frame step of one latent trajectory over its median step.

    Args:
        trajectory: (T, q) latent points in time order, T >= 3.

    Returns:
        max step / median step (inf where the median step is 0 and some step is not).
    """
    values = np.asarray(trajectory, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] < 3:
        raise InputError(f"trajectory: shape {values.shape} is not (T, q) with T >= 3")
    steps = np.linalg.norm(np.diff(values, axis=0), axis=1)
    median = float(np.median(steps))
    largest = float(steps.max())
    if median <= 0.0:
        return 0.0 if largest <= 0.0 else float("inf")
    return largest / median


def step_ratios(latent: Float[np.ndarray, "N q"], trajectory_ids: np.ndarray) -> np.ndarray:
    """`step_ratio` of every trajectory in stacked latents, in order of first appearance.

    Args:
        latent: (N, q) latents of several trajectories stacked (each one's frames contiguous).
        trajectory_ids: (N,) which trajectory each row belongs to.

    Returns:
        (A,) ratios, one per trajectory.
    """
    ids = np.asarray(trajectory_ids)
    values = np.asarray(latent)
    if ids.shape != (values.shape[0],):
        raise InputError(f"trajectory_ids: shape {ids.shape} is not ({values.shape[0]},)")
    _, first = np.unique(ids, return_index=True)
    return np.array([step_ratio(values[ids == ids[i]]) for i in np.sort(first)])
