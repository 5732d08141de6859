"""Table I's metric functions at their rules: float64 whatever comes in, exact error texts, the
covariance's minimum point count, the ridge's sign (mutation-testing survivors, docs/testing.md)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.metrics import (
    cluster_covariances,
    end_effector_error,
    end_effector_rms,
    latent_consistency_error,
    latent_rms_mahalanobis,
    mahalanobis_squared,
    summarise,
    timing_abs_errors,
    timing_error,
)

RNG = np.random.default_rng(3)
PATHS_A = RNG.normal(size=(3, 7, 3)).astype(np.float32)
PATHS_B = RNG.normal(size=(3, 7, 3)).astype(np.float32)
LATENT = RNG.normal(size=(3, 7, 2)).astype(np.float32)
COV = np.array([[2.0, 0.3], [0.3, 0.5]], dtype=np.float32)
HUMAN_T = np.array([3.3, 5.1, 7.7], dtype=np.float32)
ROBOT_T = np.array([3.1, 5.9, 7.2], dtype=np.float32)


def _wide(*arrays):
    return [np.asarray(a, dtype=np.float64) for a in arrays]


@pytest.mark.parametrize("function, args", [
    (end_effector_error, (PATHS_A, PATHS_B)),
    (end_effector_rms, (PATHS_A, PATHS_B)),
    (latent_consistency_error, (LATENT, COV)),
    (latent_rms_mahalanobis, (LATENT, COV)),
    (mahalanobis_squared, (LATENT, COV)),
    (timing_error, (HUMAN_T, ROBOT_T)),
    (timing_abs_errors, (HUMAN_T, ROBOT_T)),
    (summarise, (PATHS_A.ravel(),)),
])
def test_single_precision_input_is_computed_in_double(function, args):
    kwargs = {"spread": 0.7} if function is end_effector_error else {}
    narrow = function(*args, **kwargs)
    wide = function(*_wide(*args), **kwargs)
    for got, want in zip(np.atleast_1d(np.asarray(narrow, dtype=object)),
                         np.atleast_1d(np.asarray(wide, dtype=object)), strict=True):
        got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
        assert np.array_equal(got, want), f"{function.__name__}: float32 input changed the result"
    if isinstance(narrow, np.ndarray):
        assert narrow.dtype == np.float64


def test_the_mean_trajectory_is_subtracted_per_frame():
    base = np.array([[[1.0, 0.0], [2.0, 0.0]], [[3.0, 0.0], [6.0, 0.0]]])  # mean (2, 0), (4, 0)
    identity = np.eye(2)
    # deviations +-1 at frame 0, +-2 at frame 1: mean squared 2.5, RMS sqrt(2.5)
    assert latent_rms_mahalanobis(base, identity) == pytest.approx(np.sqrt(2.5), abs=1e-12)
    np.testing.assert_allclose(latent_consistency_error(base, identity), [125.0, 125.0])
    shifted = base + np.array([10.0, -4.0])  # the same deviations about another mean
    assert latent_rms_mahalanobis(shifted, identity) == pytest.approx(np.sqrt(2.5), abs=1e-12)


def test_a_covariance_needs_one_more_point_than_dimensions():
    latent = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0], [6.0, 5.0]])
    speeds = np.array(["low", "low", "low", "high", "high"])
    with pytest.raises(InputError, match=r"^speeds: class 'high' has 2 latent points; at least 3 "
                                         r"needed for its covariance$"):
        cluster_covariances(latent, speeds)
    covs = cluster_covariances(latent[:3], speeds[:3], ridge=0.5)  # exactly q + 1 = 3 points
    plain = np.cov(latent[:3], rowvar=False)
    np.testing.assert_allclose(covs["low"], plain + 0.5 * np.trace(plain) * np.eye(2))


def test_mahalanobis_of_a_batch_matches_each_point():
    diff = np.array([[[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]]])
    cov = np.array([[2.0, 0.3], [0.3, 0.5]])
    out = mahalanobis_squared(diff, cov)
    assert out.shape == (1, 3)
    for index, d in enumerate(diff[0]):
        assert out[0, index] == pytest.approx(d @ np.linalg.solve(cov, d), abs=1e-12)


@pytest.mark.parametrize("a, b", [((2, 5, 3), (2, 4, 3)), ((2, 5, 2), (2, 5, 2))])
def test_paths_of_other_shapes_are_refused_with_both_shapes(a, b):
    message = "^" + re.escape(f"paths: shapes {a} and {b} must both be (M, T, 3)") + "$"
    for call in (lambda: end_effector_error(np.zeros(a), np.zeros(b), spread=1.0),
                 lambda: end_effector_rms(np.zeros(a), np.zeros(b))):
        with pytest.raises(InputError, match=message):
            call()


def test_other_refusals_say_exactly_what_is_wrong():
    with pytest.raises(InputError, match=r"^trajectories: shape \(2, 3\) is not \(M, T, q\)$"):
        latent_consistency_error(np.zeros((2, 3)), np.eye(3))
    with pytest.raises(InputError, match=r"^trajectories: shape \(2, 3\) is not \(M, T, q\)$"):
        latent_rms_mahalanobis(np.zeros((2, 3)), np.eye(3))
    for function in (timing_error, timing_abs_errors):
        with pytest.raises(InputError, match=r"^durations: shapes \(2,\)/\(2,\) must match and "
                                             r"human durations be > 0$"):
            function(np.array([1.0, 0.0]), np.array([1.0, 1.0]))
        # durations under a second are durations: accepted
        assert np.all(np.isfinite(function(np.array([0.5, 0.25]), np.array([0.5, 0.5]))))
    with pytest.raises(InputError, match=r"^values: no metric values to summarise$"):
        summarise(np.array([]))
    with pytest.raises(InputError, match=r"^spread: value 0 must be > 0 \(m\^2\)$"):
        end_effector_error(np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), spread=0)
