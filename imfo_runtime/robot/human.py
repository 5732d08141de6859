"""The demonstrator's right arm: anthropometric segments, minimum-jerk hand paths, elbow swivel.

The paper's HAS (Section 3.1.1) holds the centres of the shoulder, elbow and wrist joints,
computed with a model-based approach. This module is that model. Given the wrist-centre (hand)
path in the robot frame, it gives the 9 joint-centre coordinates:

- Segments from Winter's anthropometric ratios of body height H (D. A. Winter, *Biomechanics and
  Motor Control of Human Movement*, 4th ed., Wiley 2009, Table 4.1 / Fig. 4.1): upper arm
  (shoulder to elbow joint centre) 0.186 H, forearm (elbow to wrist joint centre) 0.146 H. For a
  1.75 m adult: 0.326 m and 0.256 m (reach 0.581 m).
- Placement: the demonstrator sits across the work area from the JACO, facing it (+y), the right
  shoulder 0.40 m above the table top (seated shoulder height above the seat is about 0.34 H;
  Winter's 0.818 H is the standing value), level with the objects' middle. Robot frame throughout
  (the world frame is the JACO base frame; the table top is z = 0).
- Shoulder (trunk) motion: the trunk follows the hand a little (``trunk_coupling``: 8% of the
  hand's displacement), and leans toward targets beyond a comfortable reach (0.9 of the arm's
  length; smooth soft-plus, so the wrist never leaves the reachable sphere). Reaching beyond
  about 80-90% of arm length recruits the trunk (Kaminski, Bock & Gentile, *Exp. Brain Res.*
  106, 1995); the synthetic data adds a small seeded postural sway on top.
- Elbow: on the circle of elbow positions that the two segment lengths allow, at the swivel angle
  phi from the lowest point of that circle, positive outward (to the demonstrator's right). Human
  reaching keeps the elbow low and slightly out, lifting it when the hand goes across the body
  or low (swivel-angle studies, e.g. Kang, He & Helms Tillery, *Exp. Brain Res.* 167, 2005;
  Kim, Miller, Byl, Abrams & Rosen, *IEEE Trans. Biomed. Eng.* 59, 2012); phi is a smooth
  function of the wrist's position relative to the shoulder, so it varies smoothly along a path.
- Hand paths: minimum-jerk point-to-point profiles (Flash & Hogan, *J. Neurosci.* 5, 1985), and
  overlapping submovements (Flash & Henis, *J. Cogn. Neurosci.* 3, 1991) to build corrections.

Retargeting (kinesthetic teaching): the demonstrator holds the JACO's hand from above and from
their side, so the human wrist centre sits at a constant offset :data:`HAND_TO_GRIP_OFFSET` from
the robot's grip site: ``wrist = grip + HAND_TO_GRIP_OFFSET`` (:func:`grip_to_hand`,
:func:`hand_to_grip`). Within one action the JACO's hand keeps the orientation of the action's
grasp id (a handle is carried upright), so the world-frame offset is constant, as the paper's
paired HAS/RAS recordings imply.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.formulas import minimum_jerk_phase

__all__ = [
    "DEFAULT_HEIGHT",
    "FOREARM_RATIO",
    "HAND_TO_GRIP_OFFSET",
    "UPPER_ARM_RATIO",
    "HumanArm",
    "anthropometric_arm",
    "arm_joint_centres",
    "elbow_positions",
    "grip_to_hand",
    "hand_to_grip",
    "minimum_jerk",
    "minimum_jerk_phase",
    "shoulder_path",
    "swivel_angles",
]

UPPER_ARM_RATIO = 0.186
"""Shoulder-to-elbow joint centre length / body height (Winter 2009, Table 4.1)."""
FOREARM_RATIO = 0.146
"""Elbow-to-wrist joint centre length / body height (Winter 2009, Table 4.1)."""
DEFAULT_HEIGHT = 1.75
"""Body height (m) of the modelled adult demonstrator."""

HAND_TO_GRIP_OFFSET: Float[np.ndarray, "3"] = np.array([0.0, -0.05, 0.07])
"""Human wrist centre minus JACO grip site (m, robot frame): the hand holds the JACO's hand from
above (7 cm) and from the demonstrator's side (5 cm toward -y, where they sit)."""

_DEFAULT_SHOULDER = np.array([-0.15, -0.75, 0.40])
_DEFAULT_FORWARD = np.array([0.0, 1.0, 0.0])


class HumanArm(NamedTuple):
    """A right arm: segment lengths, resting shoulder centre and facing direction (robot frame).

    Attributes:
        upper_arm: shoulder-to-elbow length (m).
        forearm: elbow-to-wrist length (m).
        shoulder: resting right-shoulder centre (3,) (m).
        forward: unit horizontal direction the demonstrator faces.
        comfort: fraction of the full reach beyond which the trunk leans in.
        trunk_coupling: fraction of the hand's displacement the shoulder follows.
        swivel_rest: swivel angle (rad) for a hand straight ahead at shoulder height minus 0.3 m.
    """

    upper_arm: float
    forearm: float
    shoulder: Float[np.ndarray, "3"]
    forward: Float[np.ndarray, "3"]
    comfort: float = 0.9
    trunk_coupling: float = 0.08
    swivel_rest: float = 0.35

    @property
    def reach(self) -> float:
        """Full arm length, shoulder to wrist centre (m)."""
        return self.upper_arm + self.forearm

    @property
    def right(self) -> Float[np.ndarray, "3"]:
        """Unit vector to the demonstrator's right (horizontal)."""
        return np.cross(self.forward, np.array([0.0, 0.0, 1.0]))


def anthropometric_arm(
    *,
    height: float = DEFAULT_HEIGHT,
    shoulder: Float[np.ndarray, "3"] | None = None,
    forward: Float[np.ndarray, "3"] | None = None,
) -> HumanArm:
    """A right arm with Winter's segment ratios for a body ``height`` (m).

    Args:
        height: body height (m), 1.4-2.1.
        shoulder: resting shoulder centre (robot frame); default seated across from the JACO.
        forward: facing direction (made horizontal and unit); default +y, toward the robot.

    Returns:
        The :class:`HumanArm`.
    """
    if not isinstance(height, int | float) or not 1.4 <= float(height) <= 2.1:
        raise InputError(
            f"human arm: field 'height' value {height!r} is not a body height in [1.4, 2.1] m"
        )
    shoulder_pos = _DEFAULT_SHOULDER if shoulder is None else np.asarray(shoulder, dtype=float)
    facing = _DEFAULT_FORWARD if forward is None else np.asarray(forward, dtype=float)
    facing = np.array([facing[0], facing[1], 0.0])
    if shoulder_pos.shape != (3,) or not np.all(np.isfinite(shoulder_pos)):
        raise InputError(
            f"human arm: field 'shoulder' value {shoulder_pos.tolist()} is not a "
            "finite (3,) position"
        )
    if not np.all(np.isfinite(facing)) or np.linalg.norm(facing) < 1e-9:
        raise InputError("human arm: field 'forward' has no horizontal direction")
    return HumanArm(
        UPPER_ARM_RATIO * float(height),
        FOREARM_RATIO * float(height),
        shoulder_pos.copy(),
        facing / np.linalg.norm(facing),
    )


def minimum_jerk(
    start: Float[np.ndarray, "3"],
    end: Float[np.ndarray, "3"],
    *,
    times: Float[np.ndarray, " T"],
    t_start: float = 0.0,
    duration: float,
) -> Float[np.ndarray, "T 3"]:
    """The straight minimum-jerk path from ``start`` to ``end`` over ``[t_start, t_start + duration]``.

    Before ``t_start`` it stays at ``start``, after the end at ``end``, so submovements can be
    superposed (Flash & Henis 1991).

    Args:
        start, end: (D,) points.
        times: (T,) sample times (s).
        t_start: when the movement begins (s).
        duration: how long it takes (s, > 0).

    Returns:
        (T, D) positions; zero velocity and acceleration at both ends.
    """
    if not duration > 0:
        raise InputError(f"minimum_jerk: field 'duration' value {duration!r} is not > 0 s")
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    progress = minimum_jerk_phase((np.asarray(times, dtype=np.float64) - t_start) / duration)
    return start + progress[:, None] * (end - start)


def _softplus(x: np.ndarray, *, sharpness: float) -> np.ndarray:
    return np.logaddexp(0.0, sharpness * x) / sharpness


def shoulder_path(
    hand_path: Float[np.ndarray, "T 3"],
    *,
    arm: HumanArm,
    sway: Float[np.ndarray, "T 3"] | None = None,
) -> Float[np.ndarray, "T 3"]:
    """Shoulder centres that follow the hand a little and lean in for far targets.

    Args:
        hand_path: (T, 3) wrist centres.
        arm: the arm model.
        sway: optional (T, 3) extra postural sway added before the lean.

    Returns:
        (T, 3) shoulder centres, each within ``arm.comfort * arm.reach`` of its wrist.
    """
    wrist = _path(hand_path, "hand_path")
    shoulder = arm.shoulder + arm.trunk_coupling * (wrist - wrist[0]) * np.array([1.0, 1.0, 0.3])
    if sway is not None:
        shoulder = shoulder + _path(sway, "sway")
    offset = wrist - shoulder
    distance = np.linalg.norm(offset, axis=1)
    excess = distance - arm.comfort * arm.reach
    # softplus >= max(0, excess): after the lean the wrist is inside the comfortable sphere.
    lean = _softplus(excess, sharpness=40.0)
    return shoulder + (lean / np.maximum(distance, 1e-12))[:, None] * offset


def swivel_angles(
    hand_path: Float[np.ndarray, "T 3"],
    shoulders: Float[np.ndarray, "T 3"],
    *,
    arm: HumanArm,
) -> Float[np.ndarray, " T"]:
    """A human-like elbow swivel angle (rad, 0 = elbow lowest, > 0 outward) for each frame.

    The elbow lifts outward as the hand crosses the body (to the left of the right shoulder) and
    as it goes low; a tanh keeps the angle in (0.05, 1.25) rad, so the arm never flips.
    """
    offset = _path(hand_path, "hand_path") - _path(shoulders, "shoulders")
    across = -(offset @ arm.right)  # > 0: hand left of the right shoulder
    below = -offset[:, 2] - 0.3
    raw = arm.swivel_rest + 0.9 * across + 0.6 * below
    return 0.65 + 0.6 * np.tanh((raw - 0.65) / 0.6)


def elbow_positions(
    hand_path: Float[np.ndarray, "T 3"],
    shoulders: Float[np.ndarray, "T 3"],
    swivel: Float[np.ndarray, " T"],
    *,
    arm: HumanArm,
) -> Float[np.ndarray, "T 3"]:
    """Elbow centres from shoulder, wrist and swivel angle (exact segment lengths).

    Raises:
        InputError: a wrist farther than the arm's reach, or closer than ``|upper - fore|``.
    """
    wrist = _path(hand_path, "hand_path")
    shoulder = _path(shoulders, "shoulders")
    offset = wrist - shoulder
    distance = np.linalg.norm(offset, axis=1)
    low, high = abs(arm.upper_arm - arm.forearm), arm.reach
    bad = (distance >= high) | (distance <= low)
    if np.any(bad):
        frame = int(np.argmax(bad))
        raise InputError(
            f"human arm: field 'hand_path' frame {frame}: shoulder-wrist distance "
            f"{distance[frame]:.4f} m is outside ({low:.3f}, {high:.3f}) m (unreachable)"
        )
    axis = offset / distance[:, None]
    along = (arm.upper_arm**2 - arm.forearm**2 + distance**2) / (2.0 * distance)
    radius = np.sqrt(np.maximum(arm.upper_arm**2 - along**2, 0.0))
    # Reference "down" direction, tilted slightly outward so it never lines up with the axis.
    reference = np.array([0.0, 0.0, -1.0]) + 0.2 * arm.right
    down = reference - (axis @ reference)[:, None] * axis
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    out = np.cross(axis, down)
    out *= np.sign(out @ arm.right + 1e-12)[:, None]
    swivel = np.asarray(swivel, dtype=np.float64)
    direction = np.cos(swivel)[:, None] * down + np.sin(swivel)[:, None] * out
    return shoulder + along[:, None] * axis + radius[:, None] * direction


def arm_joint_centres(
    hand_path: Float[np.ndarray, "T 3"],
    *,
    arm: HumanArm | None = None,
    sway: Float[np.ndarray, "T 3"] | None = None,
    swivel_offset: Float[np.ndarray, " T"] | float = 0.0,
) -> Float[np.ndarray, "T 9"]:
    """The HAS joint centres (shoulder xyz, elbow xyz, wrist xyz) for a wrist-centre path.

    Args:
        hand_path: (T, 3) wrist centres (robot frame, m); the wrist column of the result.
        arm: the arm model (default :func:`anthropometric_arm`).
        sway: optional (T, 3) postural sway of the shoulder.
        swivel_offset: extra swivel (rad), scalar or (T,), e.g. a demonstrator's own style.

    Returns:
        (T, 9) joint centres; |elbow - shoulder| = upper arm and |wrist - elbow| = forearm.
    """
    arm = anthropometric_arm() if arm is None else arm
    wrist = _path(hand_path, "hand_path")
    shoulders = shoulder_path(wrist, arm=arm, sway=sway)
    swivel = swivel_angles(wrist, shoulders, arm=arm) + np.asarray(swivel_offset, dtype=float)
    elbows = elbow_positions(wrist, shoulders, swivel, arm=arm)
    return np.hstack([shoulders, elbows, wrist])


def grip_to_hand(grip_path: Float[np.ndarray, "T 3"]) -> Float[np.ndarray, "T 3"]:
    """Human wrist centres for a JACO grip-site path (kinesthetic teaching retargeting)."""
    return _path(grip_path, "grip_path") + HAND_TO_GRIP_OFFSET


def hand_to_grip(hand_path: Float[np.ndarray, "T 3"]) -> Float[np.ndarray, "T 3"]:
    """The JACO grip-site path for human wrist centres (inverse of :func:`grip_to_hand`)."""
    return _path(hand_path, "hand_path") - HAND_TO_GRIP_OFFSET


def _path(values: Float[np.ndarray, "T 3"], name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"human arm: field '{name}' shape {array.shape} is not (T, 3)")
    if not np.all(np.isfinite(array)):
        raise InputError(f"human arm: field '{name}' has NaN or inf")
    return array
