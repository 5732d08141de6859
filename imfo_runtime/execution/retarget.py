"""Fit a reproduced joint trajectory to the scene the JACO really faces (pure numpy).

The latent model reproduces the learned action with the learned timing, but its end points are
where the demonstrated objects were, and its start is where the demonstration started. Before the
JACO runs it, the trajectory's start is moved onto the arm's actual configuration and its end onto
an IK solution at the object's actual grasp (or tray) pose. The offsets are blended in with a
minimum-jerk weight, so the shape and timing of the learned motion stay and no jump appears.
Continuous joints take the shortest way round (offsets wrapped to [-pi, pi]).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float

from imfo_runtime.errors import InputError
from imfo_runtime.formulas import minimum_jerk_phase, wrap_angle

__all__ = [
    "blend_endpoints",
    "blend_hand_path",
    "lift_off",
    "smooth_joints",
    "dynamic_ratio",
    "scale_to_duration",
    "wrap_offset",
]


def wrap_offset(delta: Float[np.ndarray, "6"], *, continuous: Bool[np.ndarray, "6"]) -> np.ndarray:
    """Wrap the continuous joints' entries of a joint offset to [-pi, pi] (shortest way round)."""
    delta = np.asarray(delta, dtype=float).copy()
    wrapped = wrap_angle(delta)
    delta[continuous] = wrapped[continuous]
    return delta


def blend_endpoints(
    times: Float[np.ndarray, " T"],
    q_ref: Float[np.ndarray, "T 6"],
    *,
    q_start: Float[np.ndarray, "6"],
    q_goal: Float[np.ndarray, "6"] | None,
    continuous: Bool[np.ndarray, "6"],
    lower: Float[np.ndarray, "6"] | None = None,
    upper: Float[np.ndarray, "6"] | None = None,
) -> Float[np.ndarray, "T 6"]:
    """Move a trajectory's start onto ``q_start`` and its end onto ``q_goal``, keeping its shape.

    q(t) = q_ref(t) + (1 - w(t)) d0 + w(t) d1, with w minimum-jerk over the action,
    d0 = q_start - q_ref(0) and d1 = q_goal - q_ref(T) (continuous joints wrapped).

    Args:
        times: (T,) increasing time stamps.
        q_ref: (T, 6) reproduced joint angles.
        q_start: the arm's actual configuration when the action starts.
        q_goal: the configuration the action must end in (None: keep the learned end, moved by
            the start offset, d1 = d0).
        continuous: which joints are continuous (their offsets are wrapped).
        lower, upper: joint range the end must lie in: a continuous joint whose short way
            round would end outside it goes the other way round (a full turn less or more),
            so that clipping to the range never changes the end pose.

    Returns:
        (T, 6) joint trajectory starting exactly at ``q_start`` and ending at ``q_goal``.
    """
    times = np.asarray(times, dtype=float)
    q_ref = np.asarray(q_ref, dtype=float)
    if q_ref.ndim != 2 or q_ref.shape[1] != 6 or q_ref.shape[0] != times.shape[0]:
        raise InputError(f"q_ref shape {q_ref.shape} does not match times {times.shape} x 6 joints")
    if times.shape[0] < 2 or not np.all(np.diff(times) > 0):
        raise InputError("times must have at least 2 strictly increasing entries")
    # The start offset is not wrapped: q_start is the arm's real (possibly multi-turn) angle, and
    # the reference must begin exactly there.
    d0 = np.asarray(q_start, dtype=float) - q_ref[0]
    if q_goal is None:
        d1 = d0
    else:
        # Where the shifted reference would end, then the shortest way to the goal's equivalent.
        end_shifted = q_ref[-1] + d0
        d1 = d0 + wrap_offset(np.asarray(q_goal, dtype=float) - end_shifted, continuous=continuous)
        if lower is not None and upper is not None:
            end = q_ref[-1] + d1
            turn = 2.0 * np.pi * np.asarray(continuous, dtype=float)
            d1 = np.where(end > upper, d1 - turn, np.where(end < lower, d1 + turn, d1))
    s = (times - times[0]) / (times[-1] - times[0])
    w = minimum_jerk_phase(s)[:, None]
    return q_ref + (1.0 - w) * d0 + w * d1


def blend_hand_path(
    times: Float[np.ndarray, " T"],
    positions: Float[np.ndarray, "T 3"],
    rotations: Float[np.ndarray, "T 3 3"],
    *,
    start: tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]],
    goal: tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]],
) -> tuple[Float[np.ndarray, "T 3"], Float[np.ndarray, "T 3 3"]]:
    """The learned hand path with its start moved onto ``start`` and its end onto ``goal``.

    p(t) = p_ref(t) + (1 - w) dp0 + w dp1 and R(t) = slerp(dR0, dR1; w) R_ref(t), with w the
    minimum-jerk weight; dp0, dR0 take the path's first pose to ``start``, dp1, dR1 its last to
    ``goal``. The hand keeps the learned path's shape and timing (the kinesthetic demonstration
    *is* the hand path), and the offsets never pull it below both of its end points, as a
    joint-space blend of a large offset can.

    Returns:
        (T, 3) positions and (T, 3, 3) orientations, exactly ``start`` first and ``goal`` last.
    """
    from scipy.spatial.transform import Rotation, Slerp

    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    rotations = np.asarray(rotations, dtype=float)
    d0 = np.asarray(start[0], dtype=float) - positions[0]
    d1 = np.asarray(goal[0], dtype=float) - positions[-1]
    w = minimum_jerk_phase((times - times[0]) / (times[-1] - times[0]))
    out_pos = positions + (1.0 - w)[:, None] * d0 + w[:, None] * d1
    r0 = Rotation.from_matrix(np.asarray(start[1], dtype=float) @ rotations[0].T)
    r1 = Rotation.from_matrix(np.asarray(goal[1], dtype=float) @ rotations[-1].T)
    offsets = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(np.clip(w, 0.0, 1.0))
    out_rot = np.einsum("tij,tjk->tik", offsets.as_matrix(), rotations)
    return out_pos, out_rot


def lift_off(
    times: Float[np.ndarray, " T"],
    positions: Float[np.ndarray, "T 3"],
    *,
    height: float,
    fraction: float = 0.15,
) -> Float[np.ndarray, "T 3"]:
    """A carrying path that starts by lifting the held object straight up.

    For the first ``fraction`` of the time the hand rises ``height`` vertically (minimum-jerk);
    from there the learned path continues, offset so that it starts at the lift-off point, the
    offset fading out (minimum-jerk) by the end, which is unchanged, and never lower than both
    ends. A demonstrated place lifts
    first anyway and is barely changed; a reproduction that drags or dips at the start would
    pull the object out of the fingers or push it into the table.

    Returns:
        (T, 3) positions with the same start and end.
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    span = times[-1] - times[0]
    s = (times - times[0]) / span
    k = int(np.searchsorted(s, float(fraction)))
    if k < 1 or k >= len(times) - 1 or height <= 0:
        return positions.copy()
    out = positions.copy()
    start = positions[0]
    up = minimum_jerk_phase(s[: k + 1] / s[k])
    out[: k + 1] = start
    out[: k + 1, 2] = start[2] + height * up
    offset = out[k] - positions[k]
    fade = minimum_jerk_phase((s[k:] - s[k]) / (1.0 - s[k]))[:, None]
    out[k:] = positions[k:] + (1.0 - fade) * offset
    # Never lower than both ends: a carried object does not dip toward the table on the way.
    out[:, 2] = np.maximum(out[:, 2], min(positions[0, 2], positions[-1, 2]))
    return out


def smooth_joints(q: Float[np.ndarray, "T 6"], *, sigma: float) -> Float[np.ndarray, "T 6"]:
    """A joint trajectory low-passed (Gaussian, ``sigma`` frames) with its two ends kept exactly.

    A decoded reproduction carries frame-to-frame noise, and shaping or IK can leave kinks; the
    servo would chase them with accelerations far above the JACO's, which makes a trajectory
    look slower than it is. The end offsets the filter leaves are blended back out
    (minimum-jerk weight), so the start and the goal configuration are unchanged.
    """
    from scipy.ndimage import gaussian_filter1d

    q = np.asarray(q, dtype=float)
    if sigma <= 0 or len(q) < 3:
        return q.copy()
    smooth = gaussian_filter1d(q, sigma=float(sigma), axis=0, mode="nearest")
    w = minimum_jerk_phase(np.linspace(0.0, 1.0, len(q)))[:, None]
    return smooth + (1.0 - w) * (q[0] - smooth[0]) + w * (q[-1] - smooth[-1])


def dynamic_ratio(
    times: Float[np.ndarray, " T"],
    q: Float[np.ndarray, "T 6"],
    *,
    speed_limit: Float[np.ndarray, "6"],
    accel_limit: Float[np.ndarray, "6"],
) -> float:
    """How much slower the trajectory must run to respect both speed and acceleration limits.

    Running it k times slower divides speeds by k and accelerations by k^2, so the answer is
    max(peak speed / limit, sqrt(peak acceleration / limit)); <= 1 means it fits as it is.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    dt = np.diff(times)[:, None]
    velocity = np.diff(q, axis=0) / dt
    speed = float(np.max(np.abs(velocity) / np.asarray(speed_limit, dtype=float)[None, :]))
    if len(times) < 3:
        return speed
    mid_dt = 0.5 * (dt[1:] + dt[:-1])
    accel = np.abs(np.diff(velocity, axis=0) / mid_dt) / np.asarray(accel_limit, dtype=float)[None, :]
    return max(speed, float(np.sqrt(np.max(accel))))


def scale_to_duration(times: Float[np.ndarray, " T"], duration: float) -> Float[np.ndarray, " T"]:
    """Time stamps shifted to start at 0 and scaled linearly to end at ``duration``.

    The learned action's relative timing is kept; only its length changes (a reproduction that
    achieved 10.02 s for a requested 10 s is run in exactly 10 s).
    """
    times = np.asarray(times, dtype=float)
    if not duration > 0.0:
        raise InputError(f"duration {duration!r} s is not > 0")
    span = times[-1] - times[0]
    if not span > 0.0:
        raise InputError(f"times span {span!r} s is not > 0")
    return (times - times[0]) * (float(duration) / span)
