"""Teachers: how the JACO's motion departs from the human's retargeted hand path.

In kinesthetic teaching the person steers the JACO by hand, so the robot's motion is the
teacher's, not a copy of the person's hand: it departs from plain retargeting (the human wrist
less ``HAND_TO_GRIP_OFFSET``) in systematic, robot-specific ways. A *teacher* is a named rule
that gives the JACO's grip-site path ``p_r(t)`` (and, for ``wrist_tilt``, its hand orientation)
from the human's retargeted grip path ``p_h(t)`` and the action: kind, object, grasp id, times
and duration ``D``, and, through ``p_h``, the (displaced) target. The human side (HAS) never
changes with the teacher. Every rule is a deterministic, smooth function of that geometry, so a
method can learn it from the pairs and held-out truths (displaced targets, new durations) follow
the same rule. Notation: ``tau = t / D`` (0..1), ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``
(minimum-jerk phase), ``v_h = dp_h/dt``, ``z`` the vertical, ``R_0(t)`` the hand orientation of
the grasp (turned during a place), ``a`` its approach axis (third column), ``k`` the kind,
``o`` the object.

- ``retarget`` (the default): ``p_r = p_h`` and ``R = R_0``: the generator's rule before
  teachers (files byte-identical to it; no ``teacher`` key in their meta).
- ``approach_above``: the grasp, the reach and the place approached from above and along the
  handle's axis: ``p_r = p_h + A_k(L) b(tau) u`` with the bump
  ``b(tau) = c tau^4 (1 - tau)^3`` (``c`` makes its peak, at ``tau = 4/7``, equal to 1),
  ``u = unit(z - 0.5 unit(a_xy))`` (up and back along the handle's horizontal axis; for a
  place ``u = unit(z - 0.5 unit(p_h(D)_xy))``, up and in toward the base from the place
  point: a cup carried further out would leave the JACO's reach) and the size
  ``A_k(L) = A0_k + c_k L`` growing with the start-end distance ``L = |p_h(D) - p_h(0)|``
  (:data:`APPROACH_SIZE`). It vanishes with its first two derivatives at the start and at the
  end: the robot still starts where the person does and ends at the object.
- ``wrist_tilt``: the robot's wrist held differently from the person's forearm. The person
  holds the JACO's wrist ``w = p_h + R_0 l`` (``l`` = the wrist site in the grip-site frame,
  :data:`WRIST_LEVER` back along the approach axis) and the hand is pitched by
  ``theta(tau) = Theta_o m_k 64 tau^3 (1 - tau)^3`` (:data:`TILT_ANGLE`, :data:`TILT_KIND`)
  about the horizontal axis
  ``n = unit(z x a)``: ``R = Rot(n, theta) R_0`` and the grip point moves by the lever arm,
  ``p_r = w - R l = p_h + (I - Rot(n, theta)) R_0 l``. Zero at the start and the end.
- ``trailing``: the robot trails the steering hand, more at high speed: a lag proportional to
  the hand's velocity, ``p_r = p_h - T_lag v_h`` (:data:`TRAIL_LAG`; to first order the hand's
  position ``T_lag`` earlier). Largest where the hand is fastest, zero where it rests (both
  ends), so short durations depart most.
- ``grip_offset``: an object-dependent offset between the person's hand and the robot's grip
  point, in the hand frame, faded in over the movement's course:
  ``p_r = p_h + s(tau) R_0(t) g_o`` (:data:`GRIP_OFFSET`); zero at the start, the full offset at
  the end.
- ``combined``: the trailing lag growing non-linearly with speed, times an object factor, plus
  the approach: ``p_r = p_h - K_o T_c (|v_h| / v_ref) v_h + c_a A_k(L) b(tau) u``
  (:data:`COMBINED_FACTOR`, :data:`COMBINED_LAG`, :data:`COMBINED_SPEED`,
  :data:`COMBINED_APPROACH`).

Sizes chosen so that each non-default teacher departs 15-60 mm path RMS from plain retargeting
over the generated 30-action set and stays inside the JACO's joint, speed and acceleration
limits (docs/teachers.md has the measured figures).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.motion import motion_style
from imfo_runtime.demos.schema import Action
from imfo_runtime.errors import InputError
from imfo_runtime.formulas import minimum_jerk_phase
from imfo_runtime.robot.human import hand_to_grip

__all__ = [
    "APPROACH_SIZE",
    "COMBINED_APPROACH",
    "COMBINED_FACTOR",
    "COMBINED_LAG",
    "COMBINED_SPEED",
    "DEFAULT_TEACHER",
    "GRIP_OFFSET",
    "TEACHERS",
    "TILT_ANGLE",
    "TILT_KIND",
    "TRAIL_LAG",
    "WRIST_LEVER",
    "TeacherPath",
    "approach_bump",
    "check_teacher",
    "departure_rms",
    "grasp_rotations",
    "measured_departure",
    "teacher_path",
]

TEACHERS: tuple[str, ...] = ("retarget", "approach_above", "wrist_tilt", "trailing",
                             "grip_offset", "combined")
"""The teachers' names; the first, ``retarget``, is the default."""
DEFAULT_TEACHER = TEACHERS[0]

APPROACH_SIZE: dict[str, tuple[float, float]] = {"reach": (0.045, 0.1), "grasp": (0.05, 0.1),
                                                 "place": (0.04, 0.04)}
"""``(A0_k, c_k)``: the approach bump's size ``A_k(L) = A0_k + c_k L`` (m) per kind (a place,
already carried high over the table, is lifted less: more would leave the JACO's reach)."""
WRIST_LEVER: Float[np.ndarray, "3"] = np.array([0.0001, 0.0, -0.159])
"""``l`` (m): the JACO's wrist site in the grip-site frame (FK of the model: 159 mm back along
the approach axis), the point the person holds."""
TILT_ANGLE: dict[str, float] = {"cup_1": 0.40, "cup_2": -0.35, "bowl": 0.30}
"""``Theta_o`` (rad): the wrist's peak pitch per object (the sign: which way the wrist dips)."""
TILT_KIND: dict[str, float] = {"reach": 1.0, "grasp": 1.0, "place": 0.4}
"""``m_k``: the pitch's share per kind (a place carries the object at the edge of the JACO's
reach, where a full tilt leaves no IK solution for displaced places)."""
TRAIL_LAG = 0.4
"""``T_lag`` (s): the trailing teacher's lag."""
GRIP_OFFSET: dict[str, Float[np.ndarray, "3"]] = {
    "cup_1": np.array([0.030, 0.025, -0.020]),
    "cup_2": np.array([-0.025, 0.030, -0.025]),
    "bowl": np.array([0.035, -0.020, -0.030]),
}
"""``g_o`` (m, grip-site frame): where the robot's grip point sits from the person's hand at the
end of an action on each object."""
COMBINED_FACTOR: dict[str, float] = {"cup_1": 1.0, "cup_2": 1.3, "bowl": 0.7}
"""``K_o``: the combined teacher's object factor on the speed-dependent lag."""
COMBINED_LAG = 0.12
"""``T_c`` (s): the combined teacher's lag at the reference speed."""
COMBINED_SPEED = 0.1
"""``v_ref`` (m/s): the hand speed at which the combined teacher's lag is ``T_c``."""
COMBINED_APPROACH = 0.7
"""``c_a``: the share of ``approach_above``'s bump in the combined teacher."""

_UP = np.array([0.0, 0.0, 1.0])
_BUMP_PEAK = (4.0 / 7.0) ** 4 * (3.0 / 7.0) ** 3


class TeacherPath(NamedTuple):
    """The JACO's grip path a teacher gives, and its extra hand rotation.

    Attributes:
        grip: (T, 3) grip-site positions (m, robot frame).
        tilt: (T, 3, 3) rotation applied (in the world frame, on the left) to the grasp's hand
            orientation; None: the grasp's orientation unchanged.
    """

    grip: np.ndarray
    tilt: np.ndarray | None


def check_teacher(teacher: object, *, field: str = "teacher") -> str:
    """``teacher`` if it is one of :data:`TEACHERS`.

    Raises:
        InputError: one line naming the field, the value and the allowed names.
    """
    if not isinstance(teacher, str) or teacher not in TEACHERS:
        raise InputError(f"{field}: value {teacher!r} is not one of {', '.join(TEACHERS)}")
    return teacher


def grasp_rotations(kind: str, target: str, grasp_id: int,
                    times: Float[np.ndarray, " T"]) -> Float[np.ndarray, "T 3 3"]:
    """``R_0(t)``: the grasp's hand orientation, turned during a place by the primary
    submovement's minimum-jerk progress (the generator's rule; :mod:`~.motion`)."""
    # late import: keeps mujoco (the IK behind the targets) off this module's import path
    from imfo_runtime.demos.targets import action_rotations

    times = np.asarray(times, dtype=np.float64)
    duration = float(times[-1] - times[0])
    turn = minimum_jerk_phase((times - times[0]) / (motion_style(duration).primary_end * duration))
    return action_rotations(kind, target, grasp_id, turn)


def approach_bump(tau: Float[np.ndarray, " T"]) -> Float[np.ndarray, " T"]:
    """``b(tau) = c tau^4 (1 - tau)^3``, peak 1 at ``tau = 4/7``; zero value, slope and
    curvature at both ends (the robot starts and stops at rest)."""
    tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return tau**4 * (1.0 - tau) ** 3 / _BUMP_PEAK


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / float(np.linalg.norm(vector))


def _approach(kind: str, target: str, grasp_id: int, grip: np.ndarray, tau: np.ndarray,
              rotation0: np.ndarray) -> np.ndarray:
    """``A_k(L) b(tau) u_o`` (module docstring)."""
    if kind == "place":  # up and in toward the base, seen from the (displaced) place point
        inward = -np.array([grip[-1, 0], grip[-1, 1], 0.0])
    else:  # up and back along the handle's horizontal axis
        inward = -np.array([rotation0[0, 2], rotation0[1, 2], 0.0])
    direction = _unit(_UP + 0.5 * inward / max(float(np.linalg.norm(inward)), 1e-9))
    base, per_metre = APPROACH_SIZE[kind]
    size = base + per_metre * float(np.linalg.norm(grip[-1] - grip[0]))
    return size * approach_bump(tau)[:, None] * direction[None, :]


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (rad) about the unit ``axis``."""
    x, y, z = axis
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * skew + (1.0 - math.cos(angle)) * skew @ skew


def teacher_path(
    teacher: str,
    *,
    kind: str,
    target: str,
    grasp_id: int,
    grip: Float[np.ndarray, "T 3"],
    times: Float[np.ndarray, " T"],
) -> TeacherPath:
    """The JACO's grip path (and extra hand rotation) by ``teacher`` (module docstring).

    Args:
        teacher: one of :data:`TEACHERS`.
        kind, target, grasp_id: the action.
        grip: (T, 3) the human's retargeted grip path ``p_h`` (m, robot frame; the displaced
            target is in it).
        times: (T,) its times (s, from 0 to the duration ``D``).

    Returns:
        :class:`TeacherPath`; for ``retarget`` the very ``grip`` array given and no tilt.

    Raises:
        InputError: an unknown teacher.
    """
    check_teacher(teacher)
    if teacher == DEFAULT_TEACHER:
        return TeacherPath(grip, None)
    grip = np.asarray(grip, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    tau = (times - times[0]) / float(times[-1] - times[0])
    rotations = grasp_rotations(kind, target, grasp_id, times)
    if teacher == "approach_above":
        return TeacherPath(grip + _approach(kind, target, grasp_id, grip, tau, rotations[0]), None)
    if teacher == "wrist_tilt":
        angles = TILT_ANGLE[target] * TILT_KIND[kind] * 64.0 * tau**3 * (1.0 - tau) ** 3
        tilts = np.empty((len(times), 3, 3))
        moved = np.empty_like(grip)
        for frame, (rotation, angle) in enumerate(zip(rotations, angles, strict=True)):
            pitch_axis = _unit(np.cross(_UP, rotation[:, 2]))
            tilts[frame] = _rotation(pitch_axis, float(angle))
            lever = rotation @ WRIST_LEVER
            moved[frame] = grip[frame] + lever - tilts[frame] @ lever
        return TeacherPath(moved, tilts)
    velocity = np.gradient(grip, times, axis=0)
    if teacher == "trailing":
        return TeacherPath(grip - TRAIL_LAG * velocity, None)
    if teacher == "grip_offset":
        fade = minimum_jerk_phase(tau)
        offset = np.einsum("tij,j->ti", rotations, GRIP_OFFSET[target])
        return TeacherPath(grip + fade[:, None] * offset, None)
    speed = np.linalg.norm(velocity, axis=1, keepdims=True)
    lag = COMBINED_FACTOR[target] * COMBINED_LAG * (speed / COMBINED_SPEED) * velocity
    approach = COMBINED_APPROACH * _approach(kind, target, grasp_id, grip, tau, rotations[0])
    return TeacherPath(grip - lag + approach, None)


def measured_departure(action: Action) -> Float[np.ndarray, "T 3"]:
    """(T, 3) how far an action's robot rows depart from plain retargeting (m): the grip path
    by FK of its RAS less the human's retargeted grip path (``hand_to_grip`` of the HAS wrist).

    Works on any paired action (generated, imported or recorded): what a teacher did, measured.
    """
    # late import: keeps mujoco off this module's import path
    from imfo_runtime.robot.kinematics import grip_path

    return grip_path(action.joints) - hand_to_grip(np.asarray(action.has)[:, 6:9])


def departure_rms(demos: Iterable[Action]) -> dict[str, object]:
    """The path RMS (mm) of a set's robot rows from plain retargeting (:func:`measured_departure`).

    Returns:
        ``{"set_mm": RMS over every frame of every action, "per_action_mm": {id: RMS},
        "range_mm": [min, max] per action}`` (mm, rounded to 0.01); ``set_mm`` None for an empty
        set.
    """
    squares, per_action = [], {}
    for action in demos:
        square = np.sum(measured_departure(action) ** 2, axis=1)
        squares.append(square)
        per_action[int(action.action_id)] = round(1000.0 * math.sqrt(float(square.mean())), 2)
    if not squares:
        return {"set_mm": None, "per_action_mm": {}, "range_mm": None}
    values = list(per_action.values())
    return {"set_mm": round(1000.0 * math.sqrt(float(np.concatenate(squares).mean())), 2),
            "per_action_mm": per_action, "range_mm": [min(values), max(values)]}
