"""INV_Tr: from the robot latent space back to robot actions, RLS -> RAS (paper Section 3.1.4).

Two candidates, chosen by held-out error at training time (:func:`fit_inverse_map`):

- "rbf", the paper's: robot configurations (RAS rows) are sampled off-line, projected into RLS with
  the fixed robot GPLVM, and scipy's ``RBFInterpolator`` interpolates RAS over those RLS/RAS
  pairs. The paper iterates a grid over every arm DoF within the joint limits; a 6-D (8-D with
  grasp and time) grid is out of reach, so configurations are drawn at random inside the joint
  limits, concentrated where the arm actually moves: each sample is a demonstrated RAS frame
  plus Gaussian noise (a fraction of each column's spread), clipped to the JACO's limits and to
  the demonstrated envelope.
- "decoder": the robot GPLVM's own posterior mean (the GP regression from latent to data, which is
  what the GPLVM learned; no interpolation layer).

Held-out errors (RMS joint error in % of each joint's demonstrated range):

- sampled: configurations not used for the RBF fit, projected to RLS and mapped back by each
  candidate (also picks the RBF's smoothing);
- pipeline (:func:`choose_inverse`, what decides): the demonstrated actions, each perturbed
  (1 cm, as in the evaluation) so that no input is a training frame, taken through the whole
  reproduction path (human action -> HLS -> G_T -> RLS -> candidate) and compared with their
  robot joints. The sampled error alone is a poor judge: both candidates score alike on it (the
  projection of an off-manifold configuration dominates), and on a model with 300 inducing
  points it picked an RBF that missed the actual reproduction path by 76 mm (decoder: 28 mm).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np
from jaxtyping import Float
from scipy.interpolate import RBFInterpolator

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import GPLVM, decode_latent, project_to_latent
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER

__all__ = [
    "INVERSE_METHODS",
    "InverseMap",
    "choose_inverse",
    "fit_inverse_map",
    "inverse_map",
    "joint_error_percent",
    "sample_configurations",
]

INVERSE_METHODS: tuple[Literal["rbf", "decoder"], ...] = ("rbf", "decoder")


class InverseMap(NamedTuple):
    """INV_Tr with both candidates' data and the choice made on held-out error.

    Attributes:
        method: "rbf" or "decoder": the one :func:`inverse_map` uses.
        centres: (n, q) RLS points of the sampled configurations (the RBF's nodes).
        values: (n, 8) the sampled RAS configurations.
        kernel: the RBF kernel (scipy name).
        smoothing: the RBF smoothing parameter (on standardised values).
        heldout_rbf: the deciding held-out RMS joint error of the RBF, % of the demonstrated
            joint range (the pipeline error once :func:`choose_inverse` ran, else the sampled).
        heldout_decoder: the same for the GP decoder.
        joint_range: (6,) demonstrated range of each joint (rad), the errors' normaliser.
        sampled_rbf: the RBF's error on held-out sampled configurations.
        sampled_decoder: the decoder's error on them.
    """

    method: str
    centres: np.ndarray
    values: np.ndarray
    kernel: str
    smoothing: float
    heldout_rbf: float
    heldout_decoder: float
    joint_range: np.ndarray
    sampled_rbf: float = float("nan")
    sampled_decoder: float = float("nan")


def joint_error_percent(predicted: Float[np.ndarray, "n c"], truth: Float[np.ndarray, "n c"],
                        joint_range: Float[np.ndarray, " 6"]) -> float:
    """RMS joint error, each joint in % of its range, averaged over joints.

    ``predicted`` and ``truth`` are (n, 6) joints or wider rows whose first 6 columns are the
    joints (the (n, 8) RAS rows).
    """
    diff = (np.asarray(predicted)[:, :6] - np.asarray(truth)[:, :6]) / np.asarray(joint_range)
    return float(100.0 * np.sqrt(np.mean(diff**2)))


def sample_configurations(ras: Float[np.ndarray, "N 8"], *, count: int, seed: int,
                          spread: float = 0.1) -> np.ndarray:
    """Random RAS configurations near the demonstrated ones, inside the JACO's joint limits.

    Args:
        ras: (N, 8) demonstrated RAS rows.
        count: how many configurations.
        seed: seeds the draw.
        spread: noise standard deviation as a fraction of each column's standard deviation.

    Returns:
        (count, 8) configurations: joints clipped to the limits and the demonstrated envelope,
        grasp id kept from the source frame, timestamps clipped to the demonstrated range.
    """
    ras = np.asarray(ras, dtype=np.float64)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4711]))
    source = ras[rng.integers(0, len(ras), size=count)]
    noise = rng.standard_normal(source.shape) * spread * ras.std(axis=0)
    noise[:, 6] = 0.0
    samples = source + noise
    low = np.maximum(ras[:, :6].min(axis=0), ARM_LOWER)
    high = np.minimum(ras[:, :6].max(axis=0), ARM_UPPER)
    samples[:, :6] = np.clip(samples[:, :6], low, high)
    samples[:, 7] = np.clip(samples[:, 7], ras[:, 7].min(), ras[:, 7].max())
    return samples


def _rbf_from(centres: np.ndarray, values: np.ndarray, *, kernel: str,
              smoothing: float) -> tuple[RBFInterpolator, np.ndarray, np.ndarray]:
    mean, std = values.mean(axis=0), values.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    # kernel: a plain str (the stubs want their Literal); RBFInterpolator rejects a bad name
    rbf = RBFInterpolator(centres, (values - mean) / std, kernel=kernel,  # type: ignore[call-overload]
                          smoothing=smoothing)
    return rbf, mean, std


@lru_cache(maxsize=8)
def _cached_rbf(key: tuple[int, int], centres_bytes: bytes, values_bytes: bytes, kernel: str,
                smoothing: float) -> tuple[RBFInterpolator, np.ndarray, np.ndarray]:
    centres = np.frombuffer(centres_bytes).reshape(key[0], -1)
    values = np.frombuffer(values_bytes).reshape(key[0], -1)
    return _rbf_from(centres, values, kernel=kernel, smoothing=smoothing)


def _rbf_predict(inverse: InverseMap, rls: np.ndarray) -> np.ndarray:
    centres = np.ascontiguousarray(inverse.centres, dtype=np.float64)
    values = np.ascontiguousarray(inverse.values, dtype=np.float64)
    rbf, mean, std = _cached_rbf((len(centres), values.shape[1]), centres.tobytes(),
                                 values.tobytes(), inverse.kernel, float(inverse.smoothing))
    return rbf(rls) * std + mean


def inverse_map(inverse: InverseMap, rls_model: GPLVM, rls: Float[np.ndarray, "T q"], *,
                method: Literal["auto", "rbf", "decoder"] = "auto") -> np.ndarray:
    """INV_Tr: RAS rows (T, 8) for RLS points (T, q), by the chosen (or the named) method."""
    rls = np.asarray(rls, dtype=np.float64)
    if rls.ndim != 2 or rls.shape[1] != np.asarray(inverse.centres).shape[1]:
        raise InputError(f"rls: shape {rls.shape} is not (T, {np.asarray(inverse.centres).shape[1]})")
    chosen = inverse.method if method == "auto" else method
    if chosen == "decoder":
        return decode_latent(rls_model, rls)[0]
    if chosen == "rbf":
        return _rbf_predict(inverse, rls)
    raise InputError(f"method: {method!r} is not one of auto, rbf, decoder")


def fit_inverse_map(rls_model: GPLVM, ras: Float[np.ndarray, "N 8"], *, seed: int,
                    samples: int = 2000, heldout: int = 500, spread: float = 0.1,
                    kernel: str = "thin_plate_spline",
                    smoothings: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0),
                    method: Literal["auto", "rbf", "decoder"] = "auto") -> InverseMap:
    """Build INV_Tr (Section 3.1.4) and choose between the RBF and the GP decoder.

    Args:
        rls_model: the trained robot GPLVM (RAS -> RLS).
        ras: (N, 8) the demonstrated RAS rows it was trained on.
        seed: seeds the configuration sampling.
        samples: configurations for the RBF's RLS/RAS pairs.
        heldout: further configurations kept out of the fit, for the choice.
        spread: sampling noise (fraction of each column's standard deviation).
        kernel: RBF kernel.
        smoothings: RBF smoothing values tried; the best on held-out error is kept.
        method: "auto" (lower held-out error wins) or force one.

    Returns:
        The :class:`InverseMap`.
    """
    if method not in ("auto", *INVERSE_METHODS):
        raise InputError(f"method: {method!r} is not one of auto, rbf, decoder")
    ras = np.asarray(ras, dtype=np.float64)
    configs = sample_configurations(ras, count=samples + heldout, seed=seed, spread=spread)
    latent = project_to_latent(rls_model, configs)
    fit_latent, fit_values = latent[:samples], configs[:samples]
    test_latent, test_values = latent[samples:], configs[samples:]
    joint_range = np.ptp(ras[:, :6], axis=0)
    joint_range = np.where(joint_range > 1e-9, joint_range, 1.0)
    best_smoothing, best_error = smoothings[0], np.inf
    for smoothing in smoothings:
        rbf, mean, std = _rbf_from(fit_latent, fit_values, kernel=kernel, smoothing=smoothing)
        error = joint_error_percent(rbf(test_latent) * std + mean, test_values, joint_range)
        if error < best_error:
            best_smoothing, best_error = smoothing, error
    decoder_error = joint_error_percent(decode_latent(rls_model, test_latent)[0], test_values,
                                        joint_range)
    chosen = method if method != "auto" else ("rbf" if best_error < decoder_error else "decoder")
    return InverseMap(chosen, fit_latent, fit_values, kernel, float(best_smoothing),
                      float(best_error), float(decoder_error), joint_range,
                      float(best_error), float(decoder_error))


def choose_inverse(inverse: InverseMap, rls_model: GPLVM, rls: Float[np.ndarray, "n q"],
                   ras: Float[np.ndarray, "n 8"], *,
                   method: Literal["auto", "rbf", "decoder"] = "auto") -> InverseMap:
    """Score both candidates on RLS points of the reproduction path and keep the better one.

    Args:
        inverse: the map from :func:`fit_inverse_map`.
        rls_model: the robot GPLVM.
        rls: (n, q) RLS points reached from (perturbed) demonstrated human actions.
        ras: (n, 8) the demonstrated robot rows they should give.
        method: "auto" (lower error wins) or force one.

    Returns:
        The map with ``heldout_*`` set to these errors and ``method`` chosen.
    """
    if method not in ("auto", *INVERSE_METHODS):
        raise InputError(f"method: {method!r} is not one of auto, rbf, decoder")
    errors = {name: joint_error_percent(inverse_map(inverse, rls_model, rls, method=name), ras,
                                        inverse.joint_range)
              for name in INVERSE_METHODS}
    chosen = method if method != "auto" else min(errors, key=errors.__getitem__)
    return inverse._replace(method=chosen, heldout_rbf=errors["rbf"],
                            heldout_decoder=errors["decoder"])
