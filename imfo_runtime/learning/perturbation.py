"""Smooth spatial perturbations of human actions (paper Section 4.1: "randomly perturbing the
spatial components", temporal ones unaltered).

Each of the nine joint-centre coordinates gets Gaussian-filtered white noise; each joint centre's
3-D offset is then scaled to the requested RMS. Timestamps and the grasp id are untouched.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.ndimage import gaussian_filter1d

__all__ = ["perturb_has"]


def perturb_has(has: Float[np.ndarray, "T 11"], *, rng: np.random.Generator, rms: float = 0.01,
                smoothness: float = 0.1) -> np.ndarray:
    """A smooth spatial perturbation of a HAS trajectory (time and grasp untouched).

    Args:
        has: (T, 11) HAS rows.
        rng: the random generator.
        rms: RMS offset of each joint centre (m); 0 returns an exact copy.
        smoothness: Gaussian filter width as a fraction of T.

    Returns:
        (T, 11) perturbed copy.
    """
    has = np.array(has, dtype=np.float64, copy=True)
    frames = has.shape[0]
    noise = gaussian_filter1d(rng.standard_normal((frames, 9)),
                              sigma=max(smoothness * frames, 1e-3), axis=0, mode="nearest")
    for joint in range(3):
        block = noise[:, 3 * joint:3 * joint + 3]
        block *= rms / np.sqrt(np.mean(np.sum(block**2, axis=1)))
    has[:, :9] += noise
    return has
