"""G_T: the rigid map between the human and the robot latent spaces (paper Section 3.1.3, Eq. 1).

Two GPLVMs trained separately give latent spaces that agree only up to a rigid motion, and
PCA initialisation can leave one of them mirrored (a principal direction's sign is arbitrary).
``fit_association`` solves Eq. 1 in closed form (orthogonal Procrustes / Kabsch) when the
correspondences are known, as they are for kinesthetic-teaching pairs; ``fit_association_icp``
solves it with iterative closest points when they are not. A mirrored latent is detected (the
best orthogonal map has determinant -1), handled by keeping the reflection, and reported in
``Association.reflected``.

Convention: ``rls ~= scale * hls @ rotation.T + translation`` (HLS -> RLS, the direction the
reproduction needs; Eq. 1 states the inverse direction, which is the same fit inverted).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float
from scipy.spatial import cKDTree

from imfo_runtime.errors import InputError

__all__ = [
    "Association",
    "apply_association",
    "association_residual",
    "fit_association",
    "fit_association_icp",
    "invert_association",
]


class Association(NamedTuple):
    """G_T(t, r): HLS -> RLS as ``rls = scale * hls @ rotation.T + translation``.

    Attributes:
        rotation: (q, q) orthogonal matrix; determinant -1 when ``reflected``.
        translation: (q,) offset t.
        reflected: True when the two latent spaces are mirror images and the map includes a
            reflection (a proper rotation could not align them).
        residual_rms: root mean square of ``rls - G_T(hls)`` over the fitted pairs (latent units).
        scale: isotropic scale; 1.0 for Eq. 1's rigid map (only ``with_scale=True`` changes it).
    """

    rotation: np.ndarray
    translation: np.ndarray
    reflected: bool
    residual_rms: float
    scale: float = 1.0


def _check_pairs(hls: np.ndarray, rls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hls = np.asarray(hls, dtype=np.float64)
    rls = np.asarray(rls, dtype=np.float64)
    if hls.ndim != 2 or rls.ndim != 2 or hls.shape[1] != rls.shape[1]:
        raise InputError(
            f"latents: shapes {hls.shape} and {rls.shape} must both be (n, q) with the same q")
    if hls.shape[0] < hls.shape[1] + 1:
        raise InputError(f"latents: {hls.shape[0]} points; at least {hls.shape[1] + 1} needed")
    if not (np.all(np.isfinite(hls)) and np.all(np.isfinite(rls))):
        raise InputError("latents: values must be finite (NaN or inf found)")
    return hls, rls


def _procrustes(hls: np.ndarray, rls: np.ndarray, *, allow_reflection: bool,
                with_scale: bool) -> Association:
    """Closed-form least squares for Eq. 1 over corresponding rows (Kabsch / Umeyama)."""
    mean_h, mean_r = hls.mean(axis=0), rls.mean(axis=0)
    centred_h, centred_r = hls - mean_h, rls - mean_r
    cross = centred_r.T @ centred_h
    left, singular, right_t = np.linalg.svd(cross)
    det_sign = np.sign(np.linalg.det(left @ right_t)) or 1.0
    # The unconstrained optimum is a reflection exactly when det(U V^T) = -1.
    reflected = bool(det_sign < 0 and allow_reflection)
    correction = np.ones(hls.shape[1])
    if det_sign < 0 and not allow_reflection:
        correction[-1] = -1.0
    rotation = left @ np.diag(correction) @ right_t
    scale = 1.0
    if with_scale:
        spread = float(np.sum(centred_h**2))
        scale = float(np.sum(singular * correction) / spread) if spread > 0 else 1.0
    translation = mean_r - scale * rotation @ mean_h
    assoc = Association(rotation, translation, reflected, 0.0, scale)
    return assoc._replace(residual_rms=association_residual(assoc, hls, rls))


def fit_association(hls: Float[np.ndarray, "n q"], rls: Float[np.ndarray, "n q"], *,
                    allow_reflection: bool = True, with_scale: bool = False) -> Association:
    """Fit G_T between corresponding HLS and RLS points in closed form (Eq. 1).

    Args:
        hls: (n, q) human latent points.
        rls: (n, q) robot latent points; row i corresponds to ``hls[i]``.
        allow_reflection: keep a reflection when the spaces are mirrored (reported in
            ``reflected``); False forces a proper rotation (det +1).
        with_scale: also fit an isotropic scale (Umeyama); Eq. 1 has none.

    Returns:
        The least-squares :class:`Association`.
    """
    hls, rls = _check_pairs(hls, rls)
    if hls.shape[0] != rls.shape[0]:
        raise InputError(
            f"latents: {hls.shape[0]} HLS points vs {rls.shape[0]} RLS points; known "
            "correspondences need equal counts (use fit_association_icp otherwise)")
    return _procrustes(hls, rls, allow_reflection=allow_reflection, with_scale=with_scale)


def fit_association_icp(hls: Float[np.ndarray, "n q"], rls: Float[np.ndarray, "m q"], *,
                        allow_reflection: bool = True, with_scale: bool = False,
                        max_iterations: int = 100, tolerance: float = 1e-10,
                        num_starts: int = 12) -> Association:
    """Fit G_T without correspondences by iterative closest points (Eq. 1, the paper's ICP).

    ICP only finds a local optimum, so it starts from ``num_starts`` rotations about the centroid
    (and, when reflections are allowed, their mirror images) and keeps the best.

    Args:
        hls: (n, q) human latent points.
        rls: (m, q) robot latent points, in any order.
        allow_reflection: also try mirrored starts and keep a reflection if it fits best.
        with_scale: also fit an isotropic scale.
        max_iterations: ICP iterations per start.
        tolerance: stop when the mean squared residual improves by less than this.
        num_starts: initial rotation angles (evenly spaced over 2 pi; q = 2 only, else 1).

    Returns:
        The best :class:`Association` found; ``residual_rms`` is over nearest-neighbour pairs.
    """
    hls, rls = _check_pairs(hls, rls)
    tree = cKDTree(rls)
    q = hls.shape[1]
    starts: list[np.ndarray] = []
    angles = np.linspace(0.0, 2 * np.pi, num_starts, endpoint=False) if q == 2 else [0.0]
    for angle in angles:
        base = np.eye(q)
        if q == 2:
            base = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        starts.append(base)
        if allow_reflection:
            starts.append(base @ np.diag([1.0] * (q - 1) + [-1.0]))
    best: Association | None = None
    for start in starts:
        assoc = Association(start, rls.mean(0) - start @ hls.mean(0), False, 0.0)
        previous = np.inf
        for _ in range(max_iterations):
            moved = apply_association(assoc, hls)
            dist, index = tree.query(moved)
            error = float(np.mean(dist**2))
            if previous - error < tolerance:
                break
            previous = error
            assoc = _procrustes(hls, rls[index], allow_reflection=allow_reflection,
                                with_scale=with_scale)
        dist, _ = tree.query(apply_association(assoc, hls))
        assoc = assoc._replace(residual_rms=float(np.sqrt(np.mean(dist**2))),
                               reflected=bool(np.linalg.det(assoc.rotation) < 0))
        if best is None or assoc.residual_rms < best.residual_rms:
            best = assoc
    assert best is not None
    return best


def apply_association(assoc: Association, hls: Float[np.ndarray, "T q"]) -> np.ndarray:
    """Map HLS points to RLS with G_T: ``scale * hls @ R^T + t``."""
    hls = np.asarray(hls, dtype=np.float64)
    return assoc.scale * hls @ np.asarray(assoc.rotation).T + np.asarray(assoc.translation)


def invert_association(assoc: Association) -> Association:
    """The RLS -> HLS map (Eq. 1's own direction)."""
    rotation_t = np.asarray(assoc.rotation).T
    inverse_translation = -rotation_t @ np.asarray(assoc.translation) / assoc.scale
    return Association(rotation_t, inverse_translation, assoc.reflected, assoc.residual_rms,
                       1.0 / assoc.scale)


def association_residual(assoc: Association, hls: Float[np.ndarray, "n q"],
                         rls: Float[np.ndarray, "n q"]) -> float:
    """Root mean square of ``rls - G_T(hls)`` over corresponding rows (sqrt of Eq. 1's E)."""
    diff = np.asarray(rls, dtype=np.float64) - apply_association(assoc, hls)
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))
