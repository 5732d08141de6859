"""The demonstration generator: the paper's 30 primitive actions (Section 4), HAS paired with RAS.

Each action is a reach, grasp or place of one scene object (cup_1, cup_2, bowl; place puts it on
its tray slot), 100 frames, at a duration like the paper's trained demonstrator: high ~5 s,
normal 10 +/- 2 s, low ~16 s (each drawn inside its speed class of the 7 s / 14 s thresholds).

Pipeline of one action (all in the robot frame = JACO base frame):

1. Grip-site end points and hand orientations from the scene (:mod:`imfo_runtime.demos.targets`).
2. The speed-shaped grip path (:mod:`imfo_runtime.demos.motion`).
3. HAS: the human wrist path is the grip path plus the constant retargeting offset
   ``HAND_TO_GRIP_OFFSET`` (the demonstrator holds the JACO's hand); shoulder and elbow from the
   arm model (:func:`imfo_runtime.robot.human.arm_joint_centres`) with seeded postural sway and
   elbow style.
4. RAS (the kinesthetic-teaching stand-in): IK of the teacher's grip path
   (:mod:`imfo_runtime.demos.teachers`; the default ``retarget`` is the human's grip path
   itself) with the hand orientation of the grasp id (tilted where the teacher says so), each
   frame warm-started from the one before, the first from the object's IK branch
   (``targets.warm_start``). Checked: every frame within :data:`IK_TOLERANCE`, inside the joint
   limits, no jump (no 2 pi wrap), joint speeds under ``ARM_SPEED_LIMIT`` (and, for a
   non-default teacher, accelerations under ``ARM_ACCEL_LIMIT``).
"""

from __future__ import annotations

import math

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.fingerprint import quantise_demos
from imfo_runtime.demos.labels import label_speed
from imfo_runtime.demos.motion import draw_variation, shaped_hand_path
from imfo_runtime.demos.schema import (
    KINDS,
    OBJECTS,
    SCHEMA_VERSION,
    SPEEDS,
    Action,
    DemoSet,
    validate_action,
)
from imfo_runtime.demos.targets import (
    GRASP_OF_OBJECT,
    GRIP_STANDOFF,
    action_endpoints,
    check_target_offset,
    warm_start,
)
from imfo_runtime.demos.teachers import (
    DEFAULT_TEACHER,
    check_teacher,
    grasp_rotations,
    teacher_path,
)
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import (
    HAND_TO_GRIP_OFFSET,
    anthropometric_arm,
    arm_joint_centres,
    minimum_jerk_phase,
)
from imfo_runtime.robot.jaco import (
    ARM_ACCEL_LIMIT,
    ARM_JOINT_NAMES,
    ARM_SPEED_LIMIT,
    check_arm_configuration,
    peak_accel_ratio,
)
from imfo_runtime.robot.kinematics import solve_ik_path

__all__ = [
    "DURATION_BANDS",
    "GRASP_OF_OBJECT",
    "GRIP_STANDOFF",
    "IK_TOLERANCE",
    "check_joint_path",
    "draw_duration",
    "generate_demos",
    "peak_accel_ratio",
    "solve_action_joints",
    "synthesize_action",
]

IK_TOLERANCE = 1e-3
"""Largest grip-site position error (m) accepted in a generated RAS frame."""

DURATION_BANDS: dict[str, tuple[float, float, float]] = {
    "high": (5.4, 5.05, 6.0),
    "normal": (10.0, 8.3, 11.7),
    "low": (16.0, 14.6, 18.5),
}
"""Per speed: (centre, lowest, highest) duration (s): within 20% of the paper's 5 / 10 / 16 s,
inside the 7 s / 14 s classes, and slow enough for the JACO's joint speed limits."""

# Mean bend angle per kind (rad from "upward" about the start-end line) and the approach style.
_BEND = {"reach": 0.6, "grasp": 0.0, "place": 0.0}
_LIFT = {"reach": 0.0, "grasp": 0.0, "place": 0.10}
_APPROACH_UP = {"reach": 0.5, "grasp": 0.3, "place": 1.5}
_OVERSHOOT_UP = {"reach": 0.0, "grasp": 0.8, "place": 0.2}
# Each speed class repeats all 9 (kind, object) pairs; with 10 per class the tenth is the pair at
# index 3 * class, chosen so the 3 extras cover every kind and object once (10 of each overall).
_PAIRS: tuple[tuple[str, str], ...] = (
    ("reach", "cup_1"), ("reach", "cup_2"), ("reach", "bowl"),
    ("grasp", "cup_2"), ("grasp", "bowl"), ("grasp", "cup_1"),
    ("place", "bowl"), ("place", "cup_1"), ("place", "cup_2"),
)


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(f"synthesize_action: field '{name}' value {value!r} is not one of "
                         f"{', '.join(allowed)}")


def check_joint_path(
    q: Float[np.ndarray, "T 6"], times: Float[np.ndarray, " T"], *, label: str = "joint path",
    limit_speed: bool = True, limit_accel: bool = False,
) -> Float[np.ndarray, "6"]:
    """Check joint angles for limits, jumps (no 2 pi wraps) and speed limits; return peak speeds.

    ``limit_speed=False`` skips the speed limits (the peak speeds are still returned);
    ``limit_accel=True`` also refuses accelerations above ``ARM_ACCEL_LIMIT``
    (:func:`peak_accel_ratio`).

    Raises:
        InputError: naming the joint, frame and value that break a limit.
    """

    check_arm_configuration(q, field=label)
    step = np.abs(np.diff(q, axis=0))
    if np.any(step > 0.5):
        frame, joint = (int(i) for i in np.argwhere(step > 0.5)[0])
        raise InputError(f"{label}: {ARM_JOINT_NAMES[joint]} jumps {step[frame, joint]:.3f} rad "
                         f"between frames {frame} and {frame + 1} (not continuous)")
    speed = np.abs(np.gradient(q, times, axis=0))
    peak = speed.max(axis=0)
    over = peak / ARM_SPEED_LIMIT
    if limit_speed and np.any(over > 1.0):
        joint = int(np.argmax(over))
        raise InputError(f"{label}: {ARM_JOINT_NAMES[joint]} speed {peak[joint]:.3f} rad/s is "
                         f"above the JACO limit {ARM_SPEED_LIMIT[joint]:.3f} rad/s (duration "
                         f"{times[-1]:.2f} s is too short)")
    if limit_accel:
        ratio, joint = peak_accel_ratio(times, q)
        if ratio > 1.0:
            raise InputError(f"{label}: {ARM_JOINT_NAMES[joint]} acceleration "
                             f"{ratio * ARM_ACCEL_LIMIT[joint]:.3f} rad/s^2 is above the limit "
                             f"{ARM_ACCEL_LIMIT[joint]:.3f} rad/s^2 (duration {times[-1]:.2f} s "
                             "is too short)")
    return peak


def solve_action_joints(
    *,
    kind: str,
    target: str,
    grasp_id: int,
    grip: Float[np.ndarray, "T 3"],
    times: Float[np.ndarray, " T"],
    target_offset: Float[np.ndarray, "3"] | None = None,
    pick_offset: Float[np.ndarray, "3"] | None = None,
    label: str = "joint path",
    tilt: Float[np.ndarray, "T 3 3"] | None = None,
) -> Float[np.ndarray, "T 6"]:
    """The JACO's joints along a grip-site path, by the demonstrations' own IK (module step 4).

    The hand keeps the orientation of ``grasp_id`` (turned during a place by the path's
    progress), each frame warm-started from the one before, the first from the object's IK
    branch walked to the (displaced) target.

    Args:
        kind, target, grasp_id: the action (they fix the orientation and the IK branch).
        grip: (T, 3) grip-site positions (m, robot frame).
        times: (T,) their times (s, from 0): a place's hand turn follows its duration.
        target_offset: the target's displacement (m) the branch is walked to; None: none.
        pick_offset: a place's pick-up displacement (m) the branch is walked to; None: none.
        label: names the path in errors.
        tilt: (T, 3, 3) rotations applied on the left of the grasp's hand orientation (a
            teacher's, :class:`~imfo_runtime.demos.teachers.TeacherPath`); None: none.

    Returns:
        (T, 6) joint angles, inside the joint limits and without jumps.

    Raises:
        InputError: a frame's IK error above :data:`IK_TOLERANCE` (out of reach), a joint limit
            or a jump.
    """

    grip = np.asarray(grip, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    rotations = grasp_rotations(kind, target, grasp_id, times)
    if tilt is not None:  # a teacher's hand held differently: the extra rotation, world frame
        rotations = np.einsum("tij,tjk->tik", np.asarray(tilt, dtype=np.float64), rotations)
    solved = solve_ik_path(grip, target_rot=rotations,
                           q_init=warm_start(kind, target, grasp_id, grip[0],
                                             target_offset=target_offset,
                                             pick_offset=pick_offset))
    worst = int(np.argmax(solved.position_error))
    if solved.position_error[worst] > IK_TOLERANCE:
        raise InputError(f"{label} frame {worst}: grip-site IK error {solved.position_error[worst]:.4f} m "
                         f"is above {IK_TOLERANCE} m (target out of the JACO's reach)")
    check_joint_path(solved.q, times, label=label, limit_speed=False)
    return solved.q


def _sway(rng: np.random.Generator, times: np.ndarray) -> np.ndarray:
    """Postural sway of the trunk: a few mm of slow (0.1-0.4 Hz) drift, zero at t = 0."""
    freqs = rng.uniform(0.1, 0.4, size=(2, 3))
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(2, 3))
    amps = np.array([0.003, 0.003, 0.0015]) * rng.uniform(0.5, 1.0, size=(2, 3))
    wave = np.sin(2.0 * np.pi * freqs[None] * times[:, None, None] + phases[None])
    sway = (amps[None] * wave).sum(axis=1)
    return sway - sway[0]


def synthesize_action(
    *,
    kind: str,
    target: str,
    duration: float,
    seed: int,
    frames: int = 100,
    grasp_id: int | None = None,
    action_id: int = 0,
    speed: str | None = None,
    target_offset: Float[np.ndarray, "3"] | None = None,
    pick_offset: Float[np.ndarray, "3"] | None = None,
    check_speed: bool = True,
    teacher: str = DEFAULT_TEACHER,
) -> Action:
    """One synthetic demonstration, HAS and RAS, of ``kind`` on ``target`` lasting ``duration``.

    The same ``seed`` and target with another duration give the spatially equivalent action at
    that speed (the path's shape morphs with the duration; see :mod:`imfo_runtime.demos.motion`).

    Args:
        kind: "reach", "grasp" or "place".
        target: "cup_1", "cup_2" or "bowl" (a place carries it to its tray slot).
        duration: execution time (s); too short for the JACO's speed limits is an error.
        seed: seeds the spatial variation (independent of the duration).
        frames: number of frames T (>= 2), evenly spaced from 0 to ``duration``.
        grasp_id: 0 / 1 / 2; default :data:`GRASP_OF_OBJECT`.
        action_id: the id to give the action.
        speed: the label; default from the duration (7 s / 14 s thresholds).
        target_offset: displacement (m, 3-D) of the action's target from the demonstrated scene
            (:func:`~imfo_runtime.demos.targets.action_endpoints`: the object for a reach or a
            grasp, the place point for a place); the human moves there and the JACO's rows are
            its own IK along the same grip path. For evaluation ground truth; None: the
            demonstrated scene (the same action, byte for byte, as without the argument).
        pick_offset: a place only: displacement (m) of the spot the object was picked up from
            (a place after a displaced grasp starts there); None: where it was demonstrated.
        check_speed: refuse a duration whose joint path is faster than the JACO's speed limits
            (False returns it: the ground truth of a request the JACO cannot do; joint limits,
            jumps and the IK tolerance are still checked).
        teacher: the correspondence that gives the robot rows from the human's retargeted grip
            path (:data:`~imfo_runtime.demos.teachers.TEACHERS`; default "retarget", plain
            retargeting); the HAS does not depend on it. With ``check_speed`` a non-default
            teacher's joints are also held to ``ARM_ACCEL_LIMIT``.

    Returns:
        The validated :class:`Action`.

    Raises:
        InputError: bad arguments, a target the JACO cannot reach (IK error above
            :data:`IK_TOLERANCE`), or a path that breaks the JACO's limits.
    """

    _check_choice("kind", kind, KINDS)
    _check_choice("target", target, OBJECTS)
    check_teacher(teacher, field="synthesize_action: field 'teacher'")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 2:
        raise InputError(f"synthesize_action: field 'frames' value {frames!r} is not an integer >= 2")
    if not isinstance(duration, int | float) or not math.isfinite(duration) or not 1.0 <= duration <= 60.0:
        raise InputError(f"synthesize_action: field 'duration' value {duration!r} is not in "
                         "[1, 60] s")
    grasp_id = GRASP_OF_OBJECT[target] if grasp_id is None else grasp_id
    if grasp_id not in (0, 1, 2) or isinstance(grasp_id, bool):
        raise InputError(f"synthesize_action: field 'grasp_id' value {grasp_id!r} is not 0, 1 or 2")
    speed = label_speed(float(duration)) if speed is None else speed
    _check_choice("speed", speed, SPEEDS)

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7331]))
    variation = draw_variation(rng, bend_angle=_BEND[kind])
    start_jitter = 0.015 * rng.standard_normal(3) if kind == "reach" else np.zeros(3)
    sway_rng = np.random.default_rng(rng.integers(2**63))
    swivel_rest, swivel_drift = 0.08 * rng.standard_normal(), 0.05 * rng.standard_normal()

    duration = float(duration)
    times = np.linspace(0.0, duration, frames)
    offset = check_target_offset(target_offset)
    picked = None if pick_offset is None else check_target_offset(pick_offset)
    start, end = action_endpoints(kind, target, grasp_id, target_offset=offset,
                                  pick_offset=picked)
    start = start + start_jitter
    grip = shaped_hand_path(start, end, times=times, duration=duration, variation=variation,
                            lift=_LIFT[kind], approach_up=_APPROACH_UP[kind],
                            overshoot_up=_OVERSHOOT_UP[kind])

    label = f"action {action_id}: field 'ras'"
    robot = teacher_path(teacher, kind=kind, target=target, grasp_id=grasp_id, grip=grip,
                         times=times)
    joints = solve_action_joints(kind=kind, target=target, grasp_id=grasp_id, grip=robot.grip,
                                 times=times, target_offset=offset, pick_offset=picked,
                                 label=label, tilt=robot.tilt)
    if check_speed:
        check_joint_path(joints, times, label=label, limit_accel=teacher != DEFAULT_TEACHER)

    hand = grip + HAND_TO_GRIP_OFFSET
    # The demonstrator's own elbow style: an offset plus a slow drift over the movement.
    swivel = swivel_rest + swivel_drift * minimum_jerk_phase(times / duration)
    centres = arm_joint_centres(hand, arm=anthropometric_arm(), sway=_sway(sway_rng, times),
                                swivel_offset=swivel)
    grasp_column = np.full((frames, 1), float(grasp_id))
    has = np.hstack([centres, grasp_column, times[:, None]])
    ras = np.hstack([joints, grasp_column, times[:, None]])
    return validate_action(Action(has, ras, kind, target, speed, action_id))


def draw_duration(rng: np.random.Generator, speed: str) -> float:
    """A demonstrator's duration (s) for a speed class: log-normal around the class centre,
    redrawn until inside :data:`DURATION_BANDS` (hence inside the class)."""
    _check_choice("speed", speed, SPEEDS)
    centre, low, high = DURATION_BANDS[speed]
    spread = {"high": 0.06, "normal": 0.09, "low": 0.06}[speed]
    while True:  # rejection keeps the draws smooth inside the band (no pile-up at its edges)
        value = centre * math.exp(spread * rng.standard_normal())
        if low <= value <= high:
            return float(value)


def generate_demos(*, seed: int, per_speed: int = 10, frames: int = 100,
                   teacher: str = DEFAULT_TEACHER, triplets: bool = False) -> DemoSet:
    """The paper's demonstration set: ``per_speed`` actions per speed class (30 by default).

    Every class holds each (kind, object) pair; with 10 per class the extras make kinds and objects
    balanced (10 reach / grasp / place, 10 per object). Same seed, same set (and same file bytes):
    the values are stored on :mod:`~imfo_runtime.demos.fingerprint`'s grid (1e-9), so the last
    bits that differ between machines and library builds do not show.

    Args:
        seed: master seed (durations and every action's variation derive from it).
        per_speed: actions per speed class (>= 1).
        frames: frames per action (>= 2).
        teacher: the robot rows' correspondence (:mod:`imfo_runtime.demos.teachers`); a
            non-default one is recorded as ``meta["teacher"]`` (absent: "retarget").
        triplets: the paper's "spatially equivalent actions at the three speeds" (Section 4):
            ``per_speed`` spatial actions (kind, object and synthesis seed; the (kind, object)
            pairs in their fixed order, cycling after nine), each at a high, a normal and a low
            duration. The ids stay ordered
            high, normal, low (spatial action j is ids j, per_speed + j, 2 per_speed + j) and
            ``meta["spatial_groups"]`` lists them: ``[[high id, normal id, low id], ...]``.

    Returns:
        The validated :class:`DemoSet`, actions ordered high, normal, low; ids 0 .. 3 per_speed - 1.
    """
    if isinstance(per_speed, bool) or not isinstance(per_speed, int) or per_speed < 1:
        raise InputError(f"generate_demos: field 'per_speed' value {per_speed!r} is not an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"generate_demos: field 'seed' value {seed!r} is not an integer >= 0")
    check_teacher(teacher, field="generate_demos: field 'teacher'")
    if not isinstance(triplets, bool):
        raise InputError(f"generate_demos: field 'triplets' value {triplets!r} is not True or "
                         "False")
    master = np.random.SeedSequence([seed, 2024])
    duration_rng = np.random.default_rng(master.spawn(1)[0])
    action_seeds = np.random.default_rng(master.spawn(2)[1]).integers(0, 2**31 - 1, size=3 * per_speed)
    actions: list[Action] = []
    for class_index, speed in enumerate(("high", "normal", "low")):
        for j in range(per_speed):
            action_id = len(actions)
            # triplets: spatial action j (its pair and seed) again in every class
            kind, target = _PAIRS[(j if triplets else j + 3 * class_index) % len(_PAIRS)]
            action_seed = int(action_seeds[j if triplets else action_id])
            actions.append(synthesize_action(
                kind=kind, target=target, duration=draw_duration(duration_rng, speed),
                seed=action_seed, frames=frames, action_id=action_id, speed=speed,
                teacher=teacher,
            ))
    meta = {
        "schema_version": SCHEMA_VERSION,
        "source": "synth",
        "seed": seed,
        "per_speed": per_speed,
        "frames": frames,
        "thresholds": {"high_below": 7.0, "low_from": 14.0},
        "overrides": {},
        "hand_to_grip_offset": HAND_TO_GRIP_OFFSET.tolist(),
        "grasp_of_object": dict(GRASP_OF_OBJECT),
        "arm": {"upper_arm": anthropometric_arm().upper_arm, "forearm": anthropometric_arm().forearm,
                "shoulder": anthropometric_arm().shoulder.tolist()},
    }
    # only beside the default: today's files stay byte for byte what they were
    if teacher != DEFAULT_TEACHER:
        meta["teacher"] = teacher
    if triplets:
        meta["spatial_groups"] = [[j, per_speed + j, 2 * per_speed + j] for j in range(per_speed)]
    return quantise_demos(DemoSet(tuple(actions), meta))
