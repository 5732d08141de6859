"""What the readers share: joint-name mappings, length units, vertical axes, arm plausibility.

A motion-capture file names its joints (BVH) or markers (C3D) in its own convention; a *mapping*
says which file name (or which names, averaged) gives each of :data:`ARM_ROLES`. The defaults
cover the common skeletons:

* BVH, CMU / Vicon and Mixamo: the shoulder centre is where the upper-arm bone starts, i.e. the
  ``RightArm`` joint (``RightShoulder`` is the clavicle, NOT the shoulder centre); elbow
  ``RightForeArm``, wrist ``RightHand``, pelvis ``Hips``, left shoulder ``LeftArm``. Mixamo's
  ``mixamorig:RightArm`` matches because a ``prefix:`` namespace is ignored.
* BVH, Xsens MVN: ``RightUpperArm``, ``RightForeArm``, ``RightHand``, ``Pelvis``, ``LeftUpperArm``.
* C3D, Vicon Plug-in Gait markers: shoulder ``RSHO``, elbow ``RELB``, wrist the midpoint of
  ``RWRA``/``RWRB`` (else one of them, or ``RWRI``), pelvis the mean of ``LASI``/``RASI``/
  ``LPSI``/``RPSI`` (else of the two ASIS markers), left shoulder ``LSHO``. Markers sit on the
  skin, so these are approximations of the joint centres (a few cm).

Units are detected from the median shoulder-elbow distance (an adult upper arm is 0.2-0.45 m; the
ranges for m, cm and mm cannot overlap). Axes: readers return z up; a y-up file is turned by
+90 degrees about x, ``(x, y, z) -> (x, -z, y)`` (a proper rotation, right-handed, det +1).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.recording import ARM_ROLES
from imfo_runtime.errors import InputError

__all__ = [
    "BVH_JOINT_NAMES",
    "C3D_MARKER_NAMES",
    "UNIT_SCALE",
    "UP_AXES",
    "JointChoice",
    "check_arm_lengths",
    "choice_label",
    "detect_units",
    "detect_up_axis",
    "from_z_up",
    "parse_mapping_text",
    "read_mapping_file",
    "resolve_mapping",
    "to_metres",
    "to_z_up",
]

JointChoice = str | tuple[str, ...]
"""One file joint name, or several whose positions are averaged (e.g. the four pelvis markers)."""

BVH_JOINT_NAMES: dict[str, tuple[JointChoice, ...]] = {
    "shoulder": ("RightArm", "RightUpperArm", "RUpperArm", "R_UpperArm"),
    "elbow": ("RightForeArm", "RightLowerArm", "RForeArm", "R_Forearm"),
    "wrist": ("RightHand", "RightWrist", "RHand", "R_Hand"),
    "pelvis": ("Hips", "Pelvis"),
    "left_shoulder": ("LeftArm", "LeftUpperArm", "LUpperArm", "L_UpperArm"),
}
"""Default BVH joint candidates per role, first match wins (CMU/Vicon, Mixamo, Xsens, others)."""

C3D_MARKER_NAMES: dict[str, tuple[JointChoice, ...]] = {
    "shoulder": ("RSHO", "RShoulder"),
    "elbow": ("RELB", "RElbow"),
    "wrist": (("RWRA", "RWRB"), "RWRA", "RWRB", "RWRI", "RWrist"),
    "pelvis": (("LASI", "RASI", "LPSI", "RPSI"), ("LASI", "RASI"), "SACR", "Pelvis"),
    "left_shoulder": ("LSHO", "LShoulder"),
}
"""Default C3D marker candidates per role (Vicon Plug-in Gait); a tuple is averaged."""

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per file unit."""

UP_AXES = ("y", "z")
UPPER_ARM_RANGE = (0.2, 0.45)
FOREARM_RANGE = (0.18, 0.4)
BONE_VARIATION = 0.15
"""Largest per-frame deviation of a bone length from its median, as a fraction of the median."""

_Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _plain(name: str) -> str:
    """A name as matched: without a ``prefix:`` namespace, case-folded, stripped."""
    return name.rsplit(":", 1)[-1].strip().casefold()


def choice_label(choice: JointChoice) -> str:
    """The one-string form of a choice: ``"RWRA+RWRB"`` for an average."""
    return choice if isinstance(choice, str) else "+".join(choice)


def _find(wanted: str, available: Sequence[str], source: str) -> str | None:
    """The available name that is ``wanted`` (exactly, else namespace- and case-blind)."""
    if wanted in available:
        return wanted
    hits = [name for name in available if _plain(name) == _plain(wanted)]
    if len(hits) > 1:
        raise InputError(f"{source}: joint name {wanted!r} matches several names {hits[:4]} "
                         "(give the full name in the mapping)")
    return hits[0] if hits else None


def _find_choice(choice: JointChoice, available: Sequence[str], source: str) -> JointChoice | None:
    names = (choice,) if isinstance(choice, str) else tuple(choice)
    found = [_find(name, available, source) for name in names]
    chosen = [name for name in found if name is not None]
    if len(chosen) < len(found):
        return None
    return chosen[0] if isinstance(choice, str) else tuple(chosen)


def resolve_mapping(
    available_names: Iterable[str],
    *,
    mapping: Mapping[str, JointChoice] | None = None,
    defaults: Mapping[str, Sequence[JointChoice]] = BVH_JOINT_NAMES,
    source: str = "<recording>",
) -> dict[str, JointChoice]:
    """Which file joint (or joints, averaged) gives each arm role.

    Args:
        available_names: the joint or marker names in the file.
        mapping: user choices per role; they win over the defaults (and must exist in the file).
        defaults: candidates per role, first present wins (:data:`BVH_JOINT_NAMES`,
            :data:`C3D_MARKER_NAMES`). Matching is case-insensitive and ignores ``prefix:``.
        source: the file, named in errors.

    Returns:
        role -> the file's name, or a tuple of file names to average, for every role.

    Raises:
        InputError: an unknown role, or a role with no name in the file (lists some names).
    """
    available = list(available_names)
    mapping = dict(mapping or {})
    unknown = sorted(set(mapping) - set(ARM_ROLES))
    if unknown:
        raise InputError(f"{source}: mapping role {unknown[0]!r} is not one of {', '.join(ARM_ROLES)}")
    resolved: dict[str, JointChoice] = {}
    for role in ARM_ROLES:
        if role in mapping:
            found = _find_choice(mapping[role], available, source)
            if found is None:
                raise InputError(f"{source}: mapping role {role!r} names {choice_label(mapping[role])!r}"
                                 f", not in the file (has {_preview(available)})")
            resolved[role] = found
            continue
        for candidate in defaults.get(role, ()):
            found = _find_choice(candidate, available, source)
            if found is not None:
                resolved[role] = found
                break
        else:
            tried = ", ".join(choice_label(c) for c in defaults.get(role, ()))
            raise InputError(f"{source}: no joint for role {role!r} (tried {tried}; the file has "
                             f"{_preview(available)}); give it with mapping {role}=NAME")
    return resolved


def _preview(names: Sequence[str], count: int = 8) -> str:
    shown = ", ".join(names[:count])
    return shown + (f", ... ({len(names)} in all)" if len(names) > count else "") if names else "none"


def parse_mapping_text(text: str, *, source: str = "--mapping") -> dict[str, JointChoice]:
    """Parse ``"shoulder=RightArm,elbow=RightForeArm,pelvis=LASI+RASI"`` (``+`` averages).

    Args:
        text: comma-separated ``role=NAME`` pairs.
        source: named in errors (the CLI option).

    Returns:
        role -> name or tuple of names.

    Raises:
        InputError: a pair without ``=``, an unknown role, an empty name or a repeated role.
    """
    result: dict[str, JointChoice] = {}
    for pair in (part.strip() for part in text.split(",")):
        if not pair:
            continue
        role, sep, names = (piece.strip() for piece in pair.partition("="))
        parts = tuple(name.strip() for name in names.split("+"))
        if not sep or not all(parts):
            raise InputError(f"{source}: mapping entry {pair!r} is not role=NAME (or role=A+B)")
        if role not in ARM_ROLES:
            raise InputError(f"{source}: mapping role {role!r} is not one of {', '.join(ARM_ROLES)}")
        if role in result:
            raise InputError(f"{source}: mapping role {role!r} is given twice")
        result[role] = parts[0] if len(parts) == 1 else parts
    return result


def read_mapping_file(path: str | Path) -> dict[str, JointChoice]:
    """Read a JSON mapping file: ``{"shoulder": "RightArm", "pelvis": ["LASI", "RASI"]}``.

    Args:
        path: the JSON file (an object of role -> name or list of names to average).

    Returns:
        role -> name or tuple of names.

    Raises:
        InputError: missing file, bad JSON (with its line), or a value that is not a name.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: mapping file not found") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        line = getattr(exc, "lineno", 1)
        raise InputError(f"{path}: line {line}: not a JSON mapping ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: mapping is a {type(data).__name__}, expected a JSON object")
    result: dict[str, JointChoice] = {}
    for role, value in data.items():
        if role not in ARM_ROLES:
            raise InputError(f"{path}: mapping role {role!r} is not one of {', '.join(ARM_ROLES)}")
        names = [value] if isinstance(value, str) else value
        if not isinstance(names, list) or not names or not all(
                isinstance(name, str) and name for name in names):
            raise InputError(f"{path}: mapping role {role!r} value {value!r} is not a name or a "
                             "list of names")
        result[role] = names[0] if len(names) == 1 else tuple(names)
    return result


def detect_units(upper_arm_lengths: Float[np.ndarray, " T"], *, source: str = "<recording>") -> str:
    """The unit ("m", "cm" or "mm") that makes the median upper arm 0.2-0.45 m long.

    Args:
        upper_arm_lengths: shoulder-elbow distances per frame, in the file's units.
        source: the file, named in errors.

    Returns:
        "m", "cm" or "mm".

    Raises:
        InputError: no unit makes the length plausible (names the measured length).
    """
    lengths = np.asarray(upper_arm_lengths, dtype=np.float64)
    lengths = lengths[np.isfinite(lengths)]
    median = float(np.median(lengths)) if lengths.size else float("nan")
    for unit, scale in UNIT_SCALE.items():
        if UPPER_ARM_RANGE[0] <= median * scale <= UPPER_ARM_RANGE[1]:
            return unit
    raise InputError(f"{source}: median shoulder-elbow distance {median:.4g} (file units) is an "
                     f"adult upper arm ({UPPER_ARM_RANGE[0]}-{UPPER_ARM_RANGE[1]} m) in no unit of "
                     "m, cm, mm: check the joint mapping or give the units")


def to_metres(values: Float[np.ndarray, "*shape"], units: str) -> Float[np.ndarray, "*shape"]:
    """``values`` in ``units`` ("m", "cm", "mm") converted to metres (a new float64 array)."""
    if units not in UNIT_SCALE:
        raise InputError(f"field 'units' value {units!r} is not m, cm or mm")
    return np.asarray(values, dtype=np.float64) * UNIT_SCALE[units]


def to_z_up(points: Float[np.ndarray, "*T 3"], up_axis: str) -> Float[np.ndarray, "*T 3"]:
    """Points of a ``up_axis``-up frame in the z-up frame (a new float64 array).

    "y" up is turned +90 degrees about x: ``(x, y, z) -> (x, -z, y)``, a proper rotation
    (lengths kept, det +1); "z" up is returned as is.
    """
    points = np.asarray(points, dtype=np.float64)
    if up_axis == "z":
        return points.copy()
    if up_axis == "y":
        return points @ _Y_UP_TO_Z_UP.T
    raise InputError(f"field 'up_axis' value {up_axis!r} is not y or z")


def from_z_up(points: Float[np.ndarray, "*T 3"], up_axis: str) -> Float[np.ndarray, "*T 3"]:
    """The inverse of :func:`to_z_up`: z-up points in a ``up_axis``-up frame."""
    points = np.asarray(points, dtype=np.float64)
    if up_axis == "z":
        return points.copy()
    if up_axis == "y":
        return points @ _Y_UP_TO_Z_UP
    raise InputError(f"field 'up_axis' value {up_axis!r} is not y or z")


def detect_up_axis(
    pelvis: Float[np.ndarray, "T 3"],
    shoulders: Float[np.ndarray, "T 3"],
    *,
    default: str,
) -> str:
    """The axis ("y" or "z") along which the shoulders sit above the pelvis.

    Args:
        pelvis: (T, 3) the pelvis track (file axes).
        shoulders: (T, 3) a point between the shoulders (or a shoulder, or the head).
        default: returned when the trunk points along neither +y nor +z (a lying or
            upside-down recording, or x up).

    Returns:
        "y" or "z".
    """
    trunk = np.nanmedian(np.asarray(shoulders, float) - np.asarray(pelvis, float), axis=0)
    axis = int(np.argmax(np.abs(trunk)))
    if axis in (1, 2) and trunk[axis] > 0 and abs(trunk[axis]) > 0.7 * np.linalg.norm(trunk):
        return "xyz"[axis]
    return default


def check_arm_lengths(
    shoulder: Float[np.ndarray, "T 3"],
    elbow: Float[np.ndarray, "T 3"],
    wrist: Float[np.ndarray, "T 3"],
    *,
    source: str,
) -> None:
    """Refuse an arm (metres) whose bones are not an adult's or change length over time.

    Upper arm median 0.2-0.45 m, forearm 0.18-0.4 m, and no frame more than 15 % off its
    bone's median length.

    Raises:
        InputError: naming the bone, its length and the likely cause (units or mapping).
    """
    bones = (("upper arm (shoulder-elbow)", shoulder, elbow, UPPER_ARM_RANGE),
             ("forearm (elbow-wrist)", elbow, wrist, FOREARM_RANGE))
    for bone, start, end, (low, high) in bones:
        lengths = np.linalg.norm(np.asarray(end, float) - np.asarray(start, float), axis=1)
        median = float(np.median(lengths))
        if not low <= median <= high:
            raise InputError(f"{source}: {bone} median length {median:.4g} m is not {low}-{high} m"
                             ": probably wrong units or a wrong joint mapping")
        deviation = np.abs(lengths - median) / median
        frame = int(np.argmax(deviation))
        if deviation[frame] >= BONE_VARIATION:
            raise InputError(f"{source}: {bone} length {lengths[frame]:.4g} m at frame {frame} is "
                             f"{100 * deviation[frame]:.0f} % off its median {median:.4g} m (allowed "
                             f"< {100 * BONE_VARIATION:.0f} %): probably a wrong joint mapping")


def tracks_in_metres(raw: dict[str, np.ndarray], *, units: str | None, up_axis: str | None,
                     file_units: str | None, default_up: str, source: str
                     ) -> tuple[dict[str, np.ndarray], str, str]:
    """The role tracks in metres and z up, arm lengths checked (what both readers end with).

    Args:
        raw: role -> (T, 3) positions in the file's units and axes.
        units, up_axis: the caller's choice; None: the file's (``file_units`` when it states one)
            or detected (:func:`detect_units`, :func:`detect_up_axis` with ``default_up``).
        source: the file, named in errors.

    Returns:
        (tracks, units used, up axis used).
    """
    if units is None:
        units = file_units if file_units in UNIT_SCALE else detect_units(
            np.linalg.norm(raw["elbow"] - raw["shoulder"], axis=1), source=source)
    elif units not in UNIT_SCALE:
        raise InputError(f"{source}: option 'units' value {units!r} is not m, cm or mm")
    if up_axis is None:
        up_axis = detect_up_axis(raw["pelvis"], (raw["shoulder"] + raw["left_shoulder"]) / 2,
                                 default=default_up)
    elif up_axis not in UP_AXES:
        raise InputError(f"{source}: option 'up_axis' value {up_axis!r} is not y or z")
    tracks = {role: to_z_up(to_metres(track, units), up_axis) for role, track in raw.items()}
    check_arm_lengths(tracks["shoulder"], tracks["elbow"], tracks["wrist"], source=source)
    return tracks, units, up_axis
