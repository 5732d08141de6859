"""BVH motion-capture files to :class:`~imfo_runtime.demos.recording.ArmRecording`, and back.

Libraries: ``bvhio`` (maintained, pure Python on PyGLM) parses the file and does the forward
kinematics: :func:`bvhio.readAsHierarchy` builds the joint tree with every frame's local pose
(Euler channels in each joint's own channel order, intrinsic, as BVH means them; position
channels replace the joint's OFFSET), ``root.loadPose(frame)`` poses the whole tree and each
joint's ``PositionWorld`` is its centre in the file's world frame. bvhio loops forever on a
truncated file and does not check a frame line's value count, so :func:`_check_bvh_layout`
first checks the whole layout and reports the file and line of the first fault.

Conventions: BVH has no unit field, so ``units=None`` detects m / cm / mm / in / CMU's
1/0.45 inch from the upper-arm length and the skeleton's names
(:func:`~imfo_runtime.demos.skeleton.choose_units`); ``up_axis=None`` takes y up (the BVH
convention) unless the shoulders sit above the pelvis along +z. Returned tracks are metres, z up.
:func:`write_bvh` writes the minimal file the round-trip tests need: a Hips -> Spine -> RightArm
-> RightForeArm -> RightHand chain plus LeftArm, every joint with 6 channels whose rotations are
zero and whose positions are the joint's per-frame offset from its parent.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.skeleton import BVH_JOINT_NAMES, JointChoice, from_z_up
from imfo_runtime.demos.take import MotionTake, arm_recording
from imfo_runtime.demos.units import unit_scale
from imfo_runtime.errors import InputError

__all__ = ["CMU_JOINT_NAMES", "read_bvh", "read_bvh_take", "write_bvh"]

CMU_JOINT_NAMES = {"pelvis": "Hips", "shoulder": "RightArm", "elbow": "RightForeArm",
                   "wrist": "RightHand", "left_shoulder": "LeftArm"}
"""Role -> joint name that :func:`write_bvh` uses by default (the CMU / Mixamo names)."""

_CHANNELS = {f"{axis}{kind}" for axis in "XYZ" for kind in ("position", "rotation")}
_SIX_CHANNELS = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"


def _check_bvh_layout(path: Path) -> tuple[int, float]:
    """Refuse a file bvhio would hang on or misread: one InputError naming file and line.

    Returns:
        The frame count and the frame time (s) the file declares.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: BVH file not found") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read as a BVH file ({exc.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"{path}: line {line}: not text, so not a BVH file") from None
    rows = [(number, raw.split(), raw.strip())
            for number, raw in enumerate(text.replace("\r\n", "\n").split("\n"), 1) if raw.split()]
    last_line = rows[-1][0] if rows else 0
    position = 0

    def take(expected: str) -> tuple[int, list[str], str]:
        nonlocal position
        if position >= len(rows):
            raise InputError(f"{path}: line {last_line + 1}: file ends where {expected} was "
                             "expected (truncated?)")
        position += 1
        return rows[position - 1]

    def refuse(row: tuple[int, list[str], str], expected: str) -> InputError:
        return InputError(f"{path}: line {row[0]}: expected {expected}, found {row[2][:60]!r}")

    def take_offset() -> None:
        row = take("OFFSET x y z")
        try:
            ok = row[1][0] == "OFFSET" and len(row[1]) == 4 and [float(v) for v in row[1][1:]]
        except ValueError:
            ok = False
        if not ok:
            raise refuse(row, "OFFSET and 3 numbers")

    def take_joint(names: list[str]) -> int:
        if (row := take("{"))[1] != ["{"]:
            raise refuse(row, "'{'")
        take_offset()
        row = take("CHANNELS")
        tokens = row[1]
        if (tokens[0] != "CHANNELS" or len(tokens) < 2 or not tokens[1].isdigit()
                or int(tokens[1]) != len(tokens) - 2 or not set(tokens[2:]) <= _CHANNELS):
            raise refuse(row, "CHANNELS n and n of Xposition ... Zrotation")
        channels = int(tokens[1])
        while True:
            row = take("JOINT, End Site or '}'")
            if row[1][0] == "JOINT" and len(row[1]) >= 2:
                if row[1][1] in names:
                    raise InputError(f"{path}: line {row[0]}: joint name {row[1][1]!r} is used "
                                     "twice (names must be unique)")
                names.append(row[1][1])
                channels += take_joint(names)
            elif row[1][:2] == ["End", "Site"]:
                if (brace := take("{"))[1] != ["{"]:
                    raise refuse(brace, "'{'")
                take_offset()
                if (brace := take("}"))[1] != ["}"]:
                    raise refuse(brace, "'}'")
            elif row[1] == ["}"]:
                return channels
            else:
                raise refuse(row, "JOINT name, End Site or '}'")

    if (row := take("HIERARCHY"))[1] != ["HIERARCHY"]:
        raise refuse(row, "'HIERARCHY' (the first line of a BVH file)")
    if (row := take("ROOT name"))[1][0] != "ROOT" or len(row[1]) < 2:
        raise refuse(row, "ROOT and a joint name")
    channels = take_joint([row[1][1]])
    if (row := take("MOTION"))[1] != ["MOTION"]:
        raise refuse(row, "'MOTION' (one ROOT per file)")
    row = take("Frames: N")
    if row[1][0] != "Frames:" or len(row[1]) != 2 or not row[1][1].isdigit():
        raise refuse(row, "'Frames:' and a frame count")
    frames = int(row[1][1])
    row = take("Frame Time: seconds")
    try:
        frame_time = float(row[1][2]) if row[1][:2] == ["Frame", "Time:"] and len(row[1]) == 3 else 0
    except ValueError:
        frame_time = 0
    if not frame_time > 0:
        raise refuse(row, "'Frame Time:' and a positive number of seconds")
    for frame in range(frames):
        row = take(f"frame {frame} of {frames}")
        try:
            values = [float(value) for value in row[1]]
        except ValueError:
            raise refuse(row, f"frame {frame}: {channels} numbers") from None
        if len(values) != channels:
            raise InputError(f"{path}: line {row[0]}: frame {frame} has {len(values)} values, "
                             f"expected {channels} (one per channel)")
    if position < len(rows):
        raise refuse(rows[position], f"end of file after the {frames} frames 'Frames:' declares")
    return frames, frame_time


def read_bvh_take(path: str | Path) -> MotionTake:
    """Every joint centre of a BVH file through its frames (file units and axes).

    Raises:
        InputError: missing, not BVH, truncated, or a frame with the wrong value count (one line
            naming the file and line).
    """
    path = Path(path)
    source = str(path)
    frames, frame_time = _check_bvh_layout(path)
    try:
        import bvhio  # here, not at import: it loads PyGLM (and its warning) for BVH users only

        root = bvhio.readAsHierarchy(str(path))
    except (SyntaxError, ValueError, IndexError) as exc:
        line = exc.args[1][1] if len(exc.args) > 1 and isinstance(exc.args[1], tuple) else "?"
        raise InputError(f"{source}: line {line}: bvhio cannot parse it ({exc.args[0]})") from None
    joints = [joint for joint, _index, _depth in root.layout()]
    positions = np.empty((frames, len(joints), 3))
    for frame in range(frames):
        root.loadPose(frame, recursive=True)
        for index, joint in enumerate(joints):
            positions[frame, index] = tuple(joint.PositionWorld)
    return MotionTake(source, "bvh", tuple(joint.Name for joint in joints), positions,
                      np.zeros(positions.shape[:2], bool), 1.0 / frame_time, "", "y", 0,
                      BVH_JOINT_NAMES)


def read_bvh(
    path: str | Path,
    *,
    mapping: Mapping[str, JointChoice] | None = None,
    units: str | None = None,
    up_axis: str | None = None,
) -> ArmRecording:
    """Read a BVH file's right arm, pelvis and left shoulder (metres, z up).

    Args:
        path: the ``.bvh`` file.
        mapping: role -> joint name (or names to average) overriding
            :data:`~imfo_runtime.demos.skeleton.BVH_JOINT_NAMES` (CMU, Mixamo, Xsens).
        units: a unit name (m, cm, mm, in, cmu) or metres per file unit; None detects it
            from the upper arm (a CMU skeleton: CMU's 1/0.45 inch).
        up_axis: the file's vertical axis "y" or "z"; None: y (BVH convention) unless the
            shoulders sit above the pelvis along +z.

    Returns:
        The checked :class:`ArmRecording`; ``joint_names`` says which joints were used.

    Raises:
        InputError: one line naming the file (and line): missing, not BVH, truncated, a frame
            with the wrong value count, an unmapped role, implausible arm lengths.
    """
    return arm_recording(read_bvh_take(path), mapping=mapping, units=units, up_axis=up_axis)


def write_bvh(
    path: str | Path,
    *,
    shoulder: Float[np.ndarray, "T 3"],
    elbow: Float[np.ndarray, "T 3"],
    wrist: Float[np.ndarray, "T 3"],
    pelvis: Float[np.ndarray, "T 3"],
    left_shoulder: Float[np.ndarray, "T 3"],
    frame_time: float,
    units: str = "cm",
    up_axis: str = "y",
    joint_names: Mapping[str, str] | None = None,
    precision: int = 6,
) -> Path:
    """Write joint centres (metres, z up) as a minimal BVH whose forward kinematics gives them.

    The skeleton is pelvis -> Spine (midway to the shoulders) -> shoulder -> elbow -> wrist
    (-> End Site), and Spine -> left shoulder (-> End Site). Every joint has 6 channels, the
    rotations zero and the positions the joint's offset from its parent in that frame.

    Args:
        path: the file to write (overwritten).
        shoulder, elbow, wrist, pelvis, left_shoulder: (T, 3) metres, z up.
        frame_time: seconds per frame (> 0).
        units: the unit written (a name, e.g. "cm" or "cmu", or metres per unit).
        up_axis: the file's vertical axis ("y", BVH's usual, or "z").
        joint_names: role -> joint name; default :data:`CMU_JOINT_NAMES` (give
            ``"mixamorig:RightArm"`` etc. for a Mixamo-style file).
        precision: decimals written.

    Returns:
        The path written.
    """
    if not frame_time > 0:
        raise InputError(f"{path}: option 'frame_time' value {frame_time!r} is not > 0")
    names = {**CMU_JOINT_NAMES, **dict(joint_names or {})}
    track = {role: from_z_up(np.asarray(value, float), up_axis) / unit_scale(units)
             for role, value in (("shoulder", shoulder), ("elbow", elbow), ("wrist", wrist),
                                 ("pelvis", pelvis), ("left_shoulder", left_shoulder))}
    spine = (track["pelvis"] + (track["shoulder"] + track["left_shoulder"]) / 2) / 2
    # (name, world track, parent track, depth, end-site offset or None)
    chain = [(names["pelvis"], track["pelvis"], np.zeros_like(spine), 0, None),
             ("Spine", spine, track["pelvis"], 1, None),
             (names["shoulder"], track["shoulder"], spine, 2, None),
             (names["elbow"], track["elbow"], track["shoulder"], 3, None),
             (names["wrist"], track["wrist"], track["elbow"], 4,
              0.3 * (track["wrist"][0] - track["elbow"][0])),
             (names["left_shoulder"], track["left_shoulder"], spine, 2,
              0.3 * (track["left_shoulder"][0] - spine[0]))]

    def numbers(values: np.ndarray) -> str:
        return " ".join(f"{value:.{precision}f}" for value in values)

    lines = ["HIERARCHY"]
    depth_open: list[int] = []
    for index, (name, world, parent, depth, end_site) in enumerate(chain):
        while depth_open and depth_open[-1] >= depth:
            lines.append("  " * depth_open.pop() + "}")
        pad = "  " * depth
        lines += [f"{pad}{'ROOT' if index == 0 else 'JOINT'} {name}", pad + "{",
                  f"{pad}  OFFSET {numbers(world[0] - parent[0])}", f"{pad}  {_SIX_CHANNELS}"]
        if end_site is not None:
            lines += [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {numbers(end_site)}",
                      pad + "  }"]
        depth_open.append(depth)
    while depth_open:
        lines.append("  " * depth_open.pop() + "}")
    offsets = np.concatenate([np.concatenate([world - parent, np.zeros_like(world)], axis=1)
                              for _name, world, parent, _depth, _end in chain], axis=1)
    lines += ["MOTION", f"Frames: {len(offsets)}", f"Frame Time: {float(frame_time)!r}"]
    lines += [numbers(row) for row in offsets]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
