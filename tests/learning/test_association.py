"""G_T (Eq. 1): Procrustes with known correspondences, ICP without, reflections reported."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.learning.association import (
    Association,
    apply_association,
    association_residual,
    fit_association,
    fit_association_icp,
    invert_association,
)


def _rotation(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def _curves(seed: int = 0) -> np.ndarray:
    """An asymmetric 2-D point set (three spiral arms), like latent trajectories."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, 120)
    arms = [np.c_[(1 + k) * s * np.cos(3 * s + k), (0.5 + k) * s * np.sin(3 * s + k)]
            for k in range(3)]
    return np.concatenate(arms) + rng.normal(0.0, 0.002, (360, 2))


@settings(max_examples=40, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), tx=st.floats(-5, 5), ty=st.floats(-5, 5),
       mirror=st.booleans(), seed=st.integers(0, 1000))
def test_procrustes_recovers_any_rigid_map(angle, tx, ty, mirror, seed):
    hls = np.random.default_rng(seed).normal(size=(50, 2))
    rot = _rotation(angle) @ (np.diag([1.0, -1.0]) if mirror else np.eye(2))
    rls = hls @ rot.T + np.array([tx, ty])
    assoc = fit_association(hls, rls)
    np.testing.assert_allclose(assoc.rotation, rot, atol=1e-9)
    np.testing.assert_allclose(assoc.translation, [tx, ty], atol=1e-9)
    assert assoc.reflected is mirror
    assert assoc.residual_rms < 1e-9
    np.testing.assert_allclose(apply_association(assoc, hls), rls, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), seed=st.integers(0, 1000))
def test_inverse_undoes_the_map(angle, seed):
    pts = np.random.default_rng(seed).normal(size=(20, 2))
    assoc = Association(_rotation(angle), np.array([0.3, -1.2]), False, 0.0, 1.7)
    back = apply_association(invert_association(assoc), apply_association(assoc, pts))
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_procrustes_is_least_squares_under_noise():
    rng = np.random.default_rng(1)
    hls = rng.normal(size=(200, 2))
    rls = hls @ _rotation(0.7).T + 1.0 + rng.normal(0, 0.05, (200, 2))
    best = fit_association(hls, rls)
    # Any nearby rotation or translation fits worse: the closed form is the minimum of Eq. 1.
    for d_angle in (-0.02, 0.02):
        worse = best._replace(rotation=_rotation(d_angle) @ best.rotation)
        assert association_residual(worse, hls, rls) > best.residual_rms
    worse = best._replace(translation=best.translation + 0.01)
    assert association_residual(worse, hls, rls) > best.residual_rms
    assert 0.04 < best.residual_rms * np.sqrt(0.5) < 0.06


def test_reflection_forbidden_gives_proper_rotation_and_large_residual():
    hls = _curves()
    rls = hls @ np.diag([1.0, -1.0]).T
    forced = fit_association(hls, rls, allow_reflection=False)
    assert np.linalg.det(forced.rotation) > 0 and not forced.reflected
    allowed = fit_association(hls, rls)
    assert allowed.reflected and allowed.residual_rms < 1e-9
    assert forced.residual_rms > 100 * max(allowed.residual_rms, 1e-6)


def test_scale_fit_recovers_isotropic_scale():
    hls = _curves()
    rls = 2.5 * hls @ _rotation(-1.0).T + 3.0
    assoc = fit_association(hls, rls, with_scale=True)
    assert assoc.scale == pytest.approx(2.5, rel=1e-9)
    assert fit_association(hls, rls).residual_rms > 0.1


@pytest.mark.parametrize("mirror", [False, True])
def test_icp_without_correspondences(mirror):
    hls = _curves()
    rot = _rotation(2.2) @ (np.diag([1.0, -1.0]) if mirror else np.eye(2))
    rls = hls @ rot.T + np.array([4.0, -2.0])
    shuffled = rls[np.random.default_rng(3).permutation(len(rls))]
    assoc = fit_association_icp(hls, shuffled)
    assert assoc.reflected is mirror
    # Point-to-point ICP on sampled curves settles within a fraction of the sample spacing.
    np.testing.assert_allclose(assoc.rotation, rot, atol=0.05)
    assert assoc.residual_rms < 0.02
    np.testing.assert_allclose(apply_association(assoc, hls), rls, atol=0.1)


def test_bad_inputs_are_refused():
    with pytest.raises(InputError, match="equal counts"):
        fit_association(np.zeros((5, 2)), np.zeros((6, 2)))
    with pytest.raises(InputError, match="same q"):
        fit_association(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(InputError, match="finite"):
        fit_association(np.full((5, 2), np.nan), np.zeros((5, 2)))
