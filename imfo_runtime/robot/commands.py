"""The JACO servo's limited commands (pure): rate- and position-limited arm, speed-limited fingers.

``servo_command`` turns a joint reference into the command the real arm would accept (step 1 of
:mod:`imfo_runtime.robot.control`): positions clipped to ``[ARM_LOWER, ARM_UPPER]``, each step's
change limited by ``ARM_SPEED_LIMIT`` and ``ARM_ACCEL_LIMIT`` (a too-fast reference lags and is
flagged, never breaks a limit). It runs per joint on Python floats: for six joints that is
several times cheaper than numpy's per-call overhead, with the same IEEE arithmetic in the same
order (``tests/robot/test_servo_exact.py`` checks it bit for bit against the array formulation).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import (
    ARM_ACCEL_LIMIT,
    ARM_LOWER,
    ARM_SPEED_LIMIT,
    ARM_UPPER,
    FINGER_LOWER,
    FINGER_SPEED_LIMIT,
    FINGER_UPPER,
)

__all__ = ["ServoCommand", "finger_command", "initial_command", "servo_command"]

# Rate limiting with a hair of margin: float round-off must never report 36.0000001 deg/s.
_SPEED_MARGIN = 1.0 - 1e-9
# Per-joint constants of ``servo_command`` as Python floats, formed once (the same products).
_V_MAX: tuple[float, ...] = tuple((ARM_SPEED_LIMIT * _SPEED_MARGIN).tolist())
_TWO_ACCEL: tuple[float, ...] = tuple((2.0 * ARM_ACCEL_LIMIT).tolist())
_ACCEL: tuple[float, ...] = tuple(ARM_ACCEL_LIMIT.tolist())
_LOWER: tuple[float, ...] = tuple(ARM_LOWER.tolist())
_UPPER: tuple[float, ...] = tuple(ARM_UPPER.tolist())
_FINGER_LOWER: tuple[float, ...] = tuple(FINGER_LOWER.tolist())
_FINGER_UPPER: tuple[float, ...] = tuple(FINGER_UPPER.tolist())
_FINGER_SPEED: tuple[float, ...] = tuple(FINGER_SPEED_LIMIT.tolist())
_ZEROS6 = (0.0,) * 6


class ServoCommand(NamedTuple):
    """What the servo is told at one physics step (all inside the JACO's limits)."""

    q: Float[np.ndarray, "6"]
    """Commanded joint angles (rad), inside ``[ARM_LOWER, ARM_UPPER]``."""
    qd: Float[np.ndarray, "6"]
    """Commanded speed (rad/s) for the servo's damping / feed-forward, ``|qd| <= ARM_SPEED_LIMIT``."""
    qdd: Float[np.ndarray, "6"]
    fingers: Float[np.ndarray, "3"]
    step_velocity: Float[np.ndarray, "6"]
    """(q - previous q) / dt: the speed the command actually moved at (rad/s)."""
    rate_limited: np.ndarray
    """(6,) bool: the reference broke the speed or acceleration limit on this step (command lags)."""
    position_clipped: np.ndarray
    """(6,) bool: the reference lay outside the position limits on this step."""


def initial_command(q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"]) -> ServoCommand:
    """A command at rest at the given (measured) pose, clipped into the limits."""
    return ServoCommand(
        np.clip(np.asarray(q, dtype=np.float64), ARM_LOWER, ARM_UPPER),
        np.zeros(6),
        np.zeros(6),
        np.clip(np.asarray(fingers, dtype=np.float64), FINGER_LOWER, FINGER_UPPER),
        np.zeros(6),
        np.zeros(6, dtype=bool),
        np.zeros(6, dtype=bool),
    )


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def finger_command(
    previous: Float[np.ndarray, "3"], fingers: Float[np.ndarray, "3"] | float | None, *, dt: float
) -> Float[np.ndarray, "3"]:
    """The next finger command: toward ``fingers`` (clipped into the finger limits) at most
    ``FINGER_SPEED_LIMIT * dt`` per step (pure; ``servo_command``'s finger part).

    Args:
        previous: the previous finger command (rad).
        fingers: finger closure target (rad), scalar or (3,); None keeps ``previous``.
        dt: the physics step (s).

    Returns:
        (3,) finger command; ``previous`` itself when ``fingers`` is None.
    """
    if fingers is None:
        return previous
    values = np.asarray(fingers, dtype=np.float64)
    targets = ([float(values)] * 3 if values.ndim == 0 else
               values.tolist() if values.shape == (3,) else np.broadcast_to(values, (3,)).tolist())
    out = []
    for f, p, lo, hi, speed in zip(targets, previous.tolist(), _FINGER_LOWER, _FINGER_UPPER,
                                   _FINGER_SPEED, strict=True):
        step = speed * dt
        out.append(p + _clip(_clip(f, lo, hi) - p, -step, step))
    return np.array(out)


def servo_command(
    previous: ServoCommand,
    q_ref: Float[np.ndarray, "6"],
    *,
    dt: float,
    qd_ref: Float[np.ndarray, "6"] | None = None,
    qdd_ref: Float[np.ndarray, "6"] | None = None,
    fingers: Float[np.ndarray, "3"] | float | None = None,
) -> ServoCommand:
    """The next limited command from the previous one and the reference (pure).

    A reference that moves within ``ARM_SPEED_LIMIT`` and ``ARM_ACCEL_LIMIT`` is passed through
    exactly. Otherwise the command chases it as fast as the limits allow, braking in time
    (speed toward the target at most ``sqrt(2 a_max |error|)``), and the joint is flagged
    ``rate_limited``. Positions are finally clipped into ``[ARM_LOWER, ARM_UPPER]``.

    Per joint, in IEEE double arithmetic (Python floats: six joints cost less so than as numpy
    arrays, and the numbers are the same as the array formulation's, bit for bit):

    - ``target = clip(q_ref, lower, upper)``, ``error = target - q_prev``, ``v_exact = error / dt``;
    - it *follows* when ``|v_exact| <= v_max`` and ``|v_exact - v_prev| <= a_max dt``;
    - ``qd_lim = clip(0 if target clipped else qd_ref, -v_max, v_max)``;
    - chase speed ``clip(qd_lim + sign(error) sqrt(2 a_max |error|), -v_max, v_max)``, then at
      most ``a_max dt`` from ``v_prev``;
    - ``q = clip(q_prev + v dt, lower, upper)`` with ``v = v_exact`` when following, else the
      chase speed; ``step_velocity = (q - q_prev) / dt``;
    - ``qd = qd_lim`` when following, else ``step_velocity``; 0 where ``q`` sits on a limit and
      ``qd`` points out; ``qdd = qdd_ref`` when following an unclipped target, else 0.

    Args:
        previous: the command of the step before (``initial_command`` to start).
        q_ref: reference joint angles (rad).
        dt: time since the previous command (s), the physics step.
        qd_ref, qdd_ref: reference speed and acceleration (zeros when omitted).
        fingers: finger closure target (rad), scalar or (3,); None keeps the previous one.

    Returns:
        A ``ServoCommand`` with ``q`` inside the limits, each joint moved at most
        ``ARM_SPEED_LIMIT * dt`` from ``previous.q``, and ``|qd| <= ARM_SPEED_LIMIT``.
    """
    q_refs = np.asarray(q_ref, dtype=np.float64).reshape(6).tolist()
    qd_refs = _ZEROS6 if qd_ref is None else np.asarray(qd_ref, dtype=np.float64).reshape(6).tolist()
    qdd_refs = (_ZEROS6 if qdd_ref is None
                else np.asarray(qdd_ref, dtype=np.float64).reshape(6).tolist())
    if not all(map(math.isfinite, q_refs)) or not all(map(math.isfinite, qd_refs)):
        raise InputError(f"q_ref: {q_refs} (or qd_ref) has NaN or inf")
    if not dt > 0:
        raise InputError(f"dt: {dt} is not > 0")
    q_out, qd_out, qdd_out, velocity_out, limited, clipped_out = [], [], [], [], [], []
    sqrt = math.sqrt
    for qr, qdr, qddr, q_prev, v_prev, lo, hi, v_max, accel, two_accel in zip(
            q_refs, qd_refs, qdd_refs, previous.q.tolist(), previous.step_velocity.tolist(),
            _LOWER, _UPPER, _V_MAX, _ACCEL, _TWO_ACCEL, strict=True):
        target = lo if qr < lo else hi if qr > hi else qr
        clipped = target != qr
        error = target - q_prev
        v_exact = error / dt
        dv_max = accel * dt
        follows = abs(v_exact) <= v_max and abs(v_exact - v_prev) <= dv_max
        qd_lim = 0.0 if clipped else qdr
        qd_lim = -v_max if qd_lim < -v_max else v_max if qd_lim > v_max else qd_lim
        if follows:
            velocity = v_exact
        else:
            # Chase: reference speed plus a braking-curve approach, then speed and accel limits.
            sign = 1.0 if error > 0 else -1.0 if error < 0 else 0.0
            v_chase = qd_lim + sign * sqrt(two_accel * abs(error))
            v_chase = -v_max if v_chase < -v_max else v_max if v_chase > v_max else v_chase
            dv = v_chase - v_prev
            velocity = v_prev + (-dv_max if dv < -dv_max else dv_max if dv > dv_max else dv)
        q = q_prev + velocity * dt
        q = lo if q < lo else hi if q > hi else q
        velocity = (q - q_prev) / dt
        qd = qd_lim if follows else velocity
        if (q <= lo and qd < 0) or (q >= hi and qd > 0):
            qd = 0.0
        q_out.append(q)
        qd_out.append(qd)
        qdd_out.append(qddr if follows and not clipped else 0.0)
        velocity_out.append(velocity)
        limited.append(not follows)
        clipped_out.append(clipped)
    finger_cmd = finger_command(previous.fingers, fingers, dt=dt)
    return ServoCommand(np.array(q_out), np.array(qd_out), np.array(qdd_out), finger_cmd,
                        np.array(velocity_out), np.array(limited), np.array(clipped_out))
