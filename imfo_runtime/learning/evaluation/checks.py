"""The protocol's pass/fail checks, and the broken models they must fail.

``imfo evaluate --check`` exits 1 when one of these fails for the checked method (the default
method unless ``--check-method`` names another) and the model:

- ``latent_reconstruction`` (model): on the largest displacement of the ``displaced`` set, the
  human GPLVM's reconstruction of the held-out actions from their projections
  (``hls_reconstruction_mm``) must be closer than copying the nearest training action of the same
  kind and object (``nearest_training_mm``) by :data:`RECONSTRUCTION_GAIN`. A latent space that
  only stores the training trajectories (a projection replaced by a copy) cannot do better than
  the copy; a shuffled one does worse. On ``same`` the held-out actions lie a centimetre from a
  training one, too close for this to tell a copy from a projection, hence ``displaced``.
- ``robot_decoding`` (model): on ``same``, the robot GPLVM's decoding of G_T(HLS) must lie within
  :data:`RLS_PATH_LIMIT_MM` (RMS) of the truth's grip path: a rotated G_T or shuffled latents
  decode to another place.
- ``same_path`` (method): on ``same``, the method's path RMS at most :data:`SAME_PATH_RATIO` times
  the no-learning ``replay``'s (a method that picks the wrong demonstrations fails).
- ``displaced_follow`` (method): on ``displaced``, the mean ``follow`` at least
  :data:`FOLLOW_MIN` at every displacement (``replay`` — and every method that goes where the
  object was demonstrated — fails).
- ``speed_shape`` (method): on ``durations``, the method's path RMS averaged over the requested
  durations (cells both answered) below the time-scaled ``retarget``'s: the human's own path
  played faster or slower is the no-learning answer to a new speed, so a method whose change of
  shape with the speed is no better than none fails.

``latent_use`` (:func:`latent_use_check`, joined by ``imfo evaluate --check``): the checked
method on a copy of the model with its training latents shuffled must lose at least
:data:`LATENT_USE_LOSS` of its path RMS, and at least :data:`LATENT_USE_MIN_MM`, on some cell.
It gates the exit code only for a method that claims to use the latent spaces; for those listed in
:data:`LATENT_FREE_METHODS` it is reported, not gated: measured, a model with shuffled latents
makes the same recognition picks (45 of 45 held-out actions, bench/reproduce.py), because the
projection starts from the training action nearest in data space, so those methods owe the
latent spaces nothing measurable (README, first screen).

The builders :func:`shuffled_latents`, :func:`rotated_association` and :func:`copied_projection`
make the broken models the tests (and bench/generalisation.py) check the checks with.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from imfo_runtime.learning.gplvm.model import build_gplvm
from imfo_runtime.learning.gplvm.objectives import GPLVMParams

if TYPE_CHECKING:
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "FOLLOW_MIN",
    "LATENT_FREE_METHODS",
    "LATENT_USE_LOSS",
    "LATENT_USE_MIN_MM",
    "RECONSTRUCTION_GAIN",
    "RLS_PATH_LIMIT_MM",
    "SAME_PATH_RATIO",
    "SPEED_SHAPE_METHOD",
    "copied_projection",
    "latent_use_check",
    "protocol_checks",
    "rotated_association",
    "shuffled_latents",
]

RECONSTRUCTION_GAIN = 0.025
"""The projection's reconstruction must beat the nearest-copy distance by this fraction."""
RLS_PATH_LIMIT_MM = 40.0
"""Largest RMS (mm) between the robot GPLVM's decoding of G_T(HLS) and the truth on ``same``."""
SAME_PATH_RATIO = 1.25
"""Largest path RMS on ``same`` relative to ``replay``'s."""
FOLLOW_MIN = 0.5
"""Smallest mean share of a target's displacement a method must follow."""
LATENT_USE_LOSS = 0.2
"""Smallest share of path RMS a model with shuffled latents must lose (``latent_use``)."""
LATENT_USE_MIN_MM = 0.5
"""Smallest rise of path RMS (mm) a shuffled model's loss must also reach to count (a share of a
round-off-sized figure is no loss: 0.02 -> 0.024 mm is +20 %)."""
LATENT_FREE_METHODS = ("correspond", "warp", "blend", "replay", "retarget", "dmp", "promp",
                       "residual_linear", "direct_gp")
"""Methods that do not measurably use the latent spaces: ``latent_use`` reports, not gates."""
SPEED_SHAPE_METHOD = "retarget"
"""The no-learning method ``speed_shape`` compares with (the human's path, time-scaled)."""


def _check(name: str, passed: bool, detail: str) -> dict[str, Any]:
    return {"check": name, "passed": bool(passed), "detail": detail}


def latent_use_check(rows: list[dict[str, Any]], shuffled_rows: list[dict[str, Any]], *,
                     method: str) -> dict[str, Any]:
    """``latent_use`` (module docstring): ``method``'s rows beside its rows on a shuffled model.

    Returns:
        ``{"check", "passed", "detail", "gating"}``; ``gating`` False for a method of
        :data:`LATENT_FREE_METHODS` (``passed`` is then still the measured verdict).
    """
    mine = {(r["set"], r["displacement_m"], r["duration_s"]): r["path_rms_mm"] for r in rows
            if r["method"] == method and r["path_rms_mm"] is not None}
    losses = []
    for row in shuffled_rows:
        key = (row["set"], row["displacement_m"], row["duration_s"])
        if row["method"] == method and row["path_rms_mm"] is not None and mine.get(key):
            losses.append((row["path_rms_mm"] / mine[key] - 1.0, key, mine[key],
                           row["path_rms_mm"]))
    gating = method not in LATENT_FREE_METHODS
    if not losses:
        result = _check("latent_use", False, f"no answered cells for {method} on both models")
        return {**result, "gating": gating}
    counted = [item for item in losses if item[3] - item[2] >= LATENT_USE_MIN_MM]
    loss, key, ours, shuffled = max(counted or losses)
    detail = (f"{method} on a model with shuffled latents: largest loss {100 * loss:+.0f} % path "
              f"RMS ({key[0]}: {ours:.2f} -> {shuffled:.2f} mm; needs "
              f"{100 * LATENT_USE_LOSS:.0f} % and {LATENT_USE_MIN_MM:g} mm)"
              + ("" if counted else f"; no cell rose by {LATENT_USE_MIN_MM:g} mm")
              + ("" if gating else "; reported only: it does not claim to use the latent spaces"))
    passed = bool(counted) and loss >= LATENT_USE_LOSS
    return {**_check("latent_use", passed, detail), "gating": gating}


def _row(rows: list[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    for row in rows:
        if all(row.get(k) == v for k, v in match.items()):
            return row
    return None


def protocol_checks(report: dict[str, Any], *, method: str) -> list[dict[str, Any]]:
    """The checks (module docstring) on a generalisation report for ``method``.

    Args:
        report: ``{"generalisation": rows, "latent": latent rows}`` as ``imfo evaluate`` prints.
        method: the method checked (its rows and ``replay``'s must be in the report).

    Returns:
        One ``{"check", "passed", "detail"}`` per check that the report's sets allow; a check
        whose set or rows are missing is reported as not passed with the reason.
    """
    rows, latent = report.get("generalisation", []), report.get("latent", [])
    results = []
    displaced = [r for r in latent if r["set"] == "displaced"]
    if displaced:
        worst = max(displaced, key=lambda r: r["displacement_m"])
        limit = (1.0 - RECONSTRUCTION_GAIN) * worst["nearest_training_mm"]
        results.append(_check(
            "latent_reconstruction", worst["hls_reconstruction_mm"] <= limit,
            f"displaced {worst['displacement_m']:g} m: reconstruction "
            f"{worst['hls_reconstruction_mm']:.1f} mm, nearest training action "
            f"{worst['nearest_training_mm']:.1f} mm (limit {limit:.1f} mm)"))
    else:
        results.append(_check("latent_reconstruction", False, "no displaced set in the report"))
    same_latent = _row(latent, set="same")
    if same_latent is not None:
        results.append(_check(
            "robot_decoding", same_latent["rls_path_mm"] <= RLS_PATH_LIMIT_MM,
            f"same: decoded G_T(HLS) {same_latent['rls_path_mm']:.1f} mm RMS from the truth "
            f"(limit {RLS_PATH_LIMIT_MM:g} mm)"))
    else:
        results.append(_check("robot_decoding", False, "no same set in the report"))
    ours, replay = _row(rows, method=method, set="same"), _row(rows, method="replay", set="same")
    if ours is not None and replay is not None and ours["path_rms_mm"] is not None:
        limit = SAME_PATH_RATIO * replay["path_rms_mm"]
        results.append(_check(
            "same_path", ours["path_rms_mm"] <= limit,
            f"same: {method} path RMS {ours['path_rms_mm']:.1f} mm, replay "
            f"{replay['path_rms_mm']:.1f} mm (limit {limit:.1f} mm)"))
    else:
        results.append(_check("same_path", False,
                              f"no answered same-set rows for {method} and replay"))
    followed = [r for r in rows if r["method"] == method and r["set"] == "displaced"]
    if followed:
        worst = min(followed, key=lambda r: -1.0 if r["follow"] is None else r["follow"])
        value = -1.0 if worst["follow"] is None else worst["follow"]
        results.append(_check(
            "displaced_follow", value >= FOLLOW_MIN,
            f"displaced {worst['displacement_m']:g} m: {method} follows {value:.2f} of the "
            f"displacement (at least {FOLLOW_MIN:g})"))
    else:
        results.append(_check("displaced_follow", False, f"no displaced rows for {method}"))
    results.append(_speed_shape(rows, method))
    return results


def _speed_shape(rows: list[dict[str, Any]], method: str) -> dict[str, Any]:
    def cells(name: str) -> dict[float, float]:
        return {r["duration_s"]: r["path_rms_mm"] for r in rows
                if r["method"] == name and r["set"] == "durations" and r["path_rms_mm"] is not None}

    ours, plain = cells(method), cells(SPEED_SHAPE_METHOD)
    common = sorted(set(ours) & set(plain))
    if not common or method == SPEED_SHAPE_METHOD:
        return _check("speed_shape", False,
                      f"no answered durations rows for {method} and {SPEED_SHAPE_METHOD}")
    mine = float(np.mean([ours[d] for d in common]))
    theirs = float(np.mean([plain[d] for d in common]))
    return _check("speed_shape", mine < theirs,
                  f"durations {', '.join(f'{d:g}' for d in common)} s: {method} path RMS "
                  f"{mine:.1f} mm on average, {SPEED_SHAPE_METHOD} (time-scaled) {theirs:.1f} mm")


def _rebuilt(gplvm: Any, latent: np.ndarray) -> Any:
    import jax.numpy as jnp


    params = GPLVMParams(jnp.asarray(latent), gplvm.kernel, gplvm.inducing)
    return build_gplvm(params, gplvm.data, data_mean=gplvm.data_mean, data_std=gplvm.data_std)


def shuffled_latents(model: IMFOModel, *, seed: int) -> IMFOModel:
    """The model with its training latents permuted against their data rows (both GPLVMs)."""
    order = np.random.default_rng(seed).permutation(len(model.hls))
    return dataclasses.replace(model, hls_model=_rebuilt(model.hls_model, model.hls[order]),
                               rls_model=_rebuilt(model.rls_model, model.rls[order]))


def rotated_association(model: IMFOModel, *, degrees: float) -> IMFOModel:
    """The model with G_T turned by ``degrees`` about the robot latent space's origin."""
    angle = np.deg2rad(degrees)
    turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    association = model.association._replace(
        rotation=turn @ np.asarray(model.association.rotation),
        translation=turn @ np.asarray(model.association.translation))
    return dataclasses.replace(model, association=association)


def copied_projection(model: IMFOModel) -> IMFOModel:
    """The model whose projection copies the nearest training action's latent trajectory
    (the trajectory projection's refinement off: its start, the nearest action, is returned)."""
    return dataclasses.replace(model, projection=model.projection._replace(iterations=0))
