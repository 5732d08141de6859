"""Formulas with one home: the minimum-jerk phase (and its rates) and the angle wrap (pure numpy).

Every package may import this module (it imports nothing of the project), so the formulas that
``robot/``, ``demos/``, ``learning/``, ``execution/`` and ``runtime/`` all need live here once and
the rest call them (issue 27: one home per formula). GMIR lives in :mod:`imfo_runtime.timing.fuzzy`
(:func:`~imfo_runtime.timing.fuzzy.trapezoid_gmir`), where its fuzzy numbers are.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from jaxtyping import Float

__all__ = ["minimum_jerk_phase", "minimum_jerk_rates", "wrap_angle"]

_Angle = TypeVar("_Angle", float, np.ndarray)


def minimum_jerk_phase(tau: Float[np.ndarray, " T"]) -> Float[np.ndarray, " T"]:
    """Minimum-jerk progress ``10 tau^3 - 15 tau^4 + 6 tau^5`` (Flash & Hogan 1985).

    Zero velocity and acceleration at both ends; ``tau`` is clipped to [0, 1] first, so the
    phase holds at 0 before the movement and at 1 after it. Evaluated as
    ``tau^3 (10 - 15 tau + 6 tau tau)``, the order the executor's retargeting always used: the
    tray scenario (a contact simulation, where a last-bit change moves later decisions) then
    gives the same output as before the copies were merged.

    Args:
        tau: (T,) normalised time (elapsed / duration).

    Returns:
        (T,) progress in [0, 1].
    """
    tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def minimum_jerk_rates(tau: Float[np.ndarray, " T"]) -> tuple[np.ndarray, np.ndarray]:
    """The first and second derivatives of :func:`minimum_jerk_phase` with respect to ``tau``.

    ``30 tau^2 (1 - tau)^2`` and ``60 tau (1 - tau) (1 - 2 tau)``; divide by the duration (its
    square) for the rate (acceleration) in time. ``tau`` is clipped to [0, 1] first, so both are
    zero outside the movement.

    Args:
        tau: (T,) normalised time (elapsed / duration).

    Returns:
        (T,) d phase / d tau and (T,) d^2 phase / d tau^2.
    """
    tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return 30.0 * tau**2 * (1.0 - tau) ** 2, 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)


def wrap_angle(angle: _Angle) -> _Angle:
    """An angle (rad), or each of an array of them, wrapped into [-pi, pi).

    Args:
        angle: a float or an array of angles (rad).

    Returns:
        The same angle(s) plus the multiple of 2 pi that lands in [-pi, pi).
    """
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
