"""C3D motion-capture files (marker trajectories) to :class:`ArmRecording`.

Library: ``c3d`` (pure Python on NumPy; ezc3d, the usual C++ reader, did not build here).
``c3d.Reader(handle)`` reads the header and parameters: ``point_labels`` (POINT:LABELS),
``point_rate`` (POINT:RATE), ``get("POINT:UNITS").string_value``, ``first_frame``,
``frame_count``; ``read_frames()`` yields ``(frame number, points, analog)`` with ``points`` a
(markers, 5) array: x, y, z, residual (-1 = invalid, e.g. an occluded marker; NaN coordinates
are marked invalid too) and camera mask.

Markers are skin markers, so the default mapping
(:data:`~imfo_runtime.demos.skeleton.C3D_MARKER_NAMES`, Vicon Plug-in Gait) approximates joint
centres: RSHO, RELB, the RWRA/RWRB midpoint, the mean of the four pelvis markers, LSHO.

Gaps: a sample is missing when its residual is negative, a coordinate is not finite, or x = y =
z = 0 (how many systems write an occluded marker). A gap of n missing frames with
n / rate <= ``max_gap_s`` (0.1 s) between two seen samples is filled by linear interpolation
(per axis, in time); a longer gap, or one at the start
or end of the take, is refused with one line naming the marker and frame (trim the take or fill
it in the capture software).

Units: POINT:UNITS when it is m, cm or mm, else detected from the upper arm; ``units=`` overrides
both. Axes: C3D labs record z up; ``up_axis=None`` takes z unless the shoulders sit above the
pelvis along +y. Returned tracks are metres, z up.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
from jaxtyping import Bool, Float

from imfo_runtime.demos.recording import ARM_ROLES, ArmRecording, check_recording
from imfo_runtime.demos.skeleton import (
    C3D_MARKER_NAMES,
    JointChoice,
    choice_label,
    resolve_mapping,
    tracks_in_metres,
)
from imfo_runtime.errors import InputError

__all__ = ["MAX_GAP_S", "fill_marker_gaps", "read_c3d"]

MAX_GAP_S = 0.1
"""Longest marker gap (s) filled by linear interpolation."""

_C3D_KEY = 0x50
"""Second byte of every C3D file (the parameter-section key)."""


class _C3dContent(NamedTuple):
    """What :func:`_read_points` takes from the file."""

    labels: list[str]
    points: Float[np.ndarray, "T markers 5"]
    rate: float
    units: str
    first_frame: int


def _read_points(path: Path) -> _C3dContent:
    """Labels, (T, markers, 5) points, rate, POINT:UNITS and first frame number of a C3D file."""
    try:
        handle = path.open("rb")
    except FileNotFoundError:
        raise InputError(f"{path}: C3D file not found") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read as a C3D file ({exc.strerror})") from None
    with handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no analog data" etc.; truncation is checked below
        head = handle.read(2)
        if len(head) < 2 or head[1] != _C3D_KEY:
            raise InputError(f"{path}: byte 2 is not the C3D key 0x50, so not a C3D file")
        handle.seek(0)
        try:
            import c3d  # here, not at import: only C3D users need it

            reader = c3d.Reader(handle)
            labels = [str(label).strip() for label in reader.point_labels]
            frames = [points.copy() for _number, points, _analog in reader.read_frames()]
            rate, expected, first = float(reader.point_rate), reader.frame_count, reader.first_frame
            unit_param = reader.get("POINT:UNITS")
            units = unit_param.string_value.strip().lower() if unit_param is not None else ""
        except (AssertionError, AttributeError, IndexError, KeyError, OverflowError, TypeError,
                ValueError, struct.error) as exc:
            raise InputError(f"{path}: not a readable C3D file ({type(exc).__name__}: {exc})"
                             ) from None
    if len(frames) < expected:
        raise InputError(f"{path}: C3D data ends at frame {len(frames)} of {expected} "
                         "(truncated file)")
    if not rate > 0:
        raise InputError(f"{path}: field 'POINT:RATE' value {rate} is not > 0")
    points = np.stack(frames).astype(np.float64) if frames else np.zeros((0, len(labels), 5))
    return _C3dContent(labels, points, rate, units, int(first))


def fill_marker_gaps(
    track: Float[np.ndarray, "T 3"],
    missing: Bool[np.ndarray, " T"],
    *,
    max_frames: int,
    marker: str,
    source: str,
    first_frame: int = 1,
) -> Float[np.ndarray, "T 3"]:
    """Fill a marker's short interior gaps by linear interpolation.

    Args:
        track: (T, 3) the marker's positions (missing frames hold anything).
        missing: (T,) True where the marker was not seen.
        max_frames: longest gap (frames) that is filled.
        marker: the marker's label (named in errors).
        source: the file (named in errors).
        first_frame: the file's number of frame 0 (named in errors).

    Returns:
        A new (T, 3) track with every gap filled.

    Raises:
        InputError: a gap longer than ``max_frames`` or touching the take's start or end.
    """
    track = np.array(track, dtype=np.float64)
    missing = np.asarray(missing, dtype=bool)
    if not missing.any():
        return track
    edges = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        length = int(stop - start)
        if start == 0 or stop == len(track) or length > max_frames:
            where = "at the take's start" if start == 0 else (
                "at the take's end" if stop == len(track) else f"longer than {max_frames} frames")
            raise InputError(f"{source}: marker {marker!r} is missing for {length} frames from "
                             f"frame {start} (file frame {first_frame + start}), {where}: only "
                             "short interior gaps are filled; trim the take or fill the gap")
    seen = np.flatnonzero(~missing)
    for axis in range(3):
        track[missing, axis] = np.interp(np.flatnonzero(missing), seen, track[seen, axis])
    return track


def read_c3d(
    path: str | Path,
    *,
    mapping: Mapping[str, JointChoice] | None = None,
    units: str | None = None,
    up_axis: str | None = None,
    max_gap_s: float = MAX_GAP_S,
) -> ArmRecording:
    """Read a C3D file's right arm, pelvis and left shoulder markers (metres, z up).

    Args:
        path: the ``.c3d`` file.
        mapping: role -> marker label (or labels to average) overriding
            :data:`~imfo_runtime.demos.skeleton.C3D_MARKER_NAMES`.
        units: "m", "cm" or "mm"; None: POINT:UNITS, else detected from the upper arm.
        up_axis: "y" or "z"; None: z (C3D convention) unless the trunk points along +y.
        max_gap_s: longest marker gap (s) filled by linear interpolation.

    Returns:
        The checked :class:`ArmRecording`; ``joint_names`` says which markers were used
        (``"RWRA+RWRB"`` for an average).

    Raises:
        InputError: one line naming the file: missing, not C3D, truncated, an unmapped role,
            a long gap (names marker and frame), implausible arm lengths.
    """
    path = Path(path)
    source = str(path)
    content = _read_points(path)
    chosen = resolve_mapping(content.labels, mapping=mapping, defaults=C3D_MARKER_NAMES,
                             source=source)
    max_frames = int(np.floor(max_gap_s * content.rate + 1e-9))
    filled: dict[str, np.ndarray] = {}
    for choice in chosen.values():
        for label in (choice,) if isinstance(choice, str) else choice:
            if label in filled:
                continue
            samples = content.points[:, content.labels.index(label)]
            xyz = samples[:, :3]
            missing = ((samples[:, 3] < 0) | ~np.all(np.isfinite(xyz), axis=1)
                       | np.all(xyz == 0, axis=1))
            filled[label] = fill_marker_gaps(xyz, missing, max_frames=max_frames, marker=label,
                                             source=source, first_frame=content.first_frame)
    raw = {role: np.mean([filled[label] for label in ((choice,) if isinstance(choice, str)
                                                       else choice)], axis=0)
           for role, choice in chosen.items()}
    tracks, units, up_axis = tracks_in_metres(
        {role: raw[role] for role in ARM_ROLES}, units=units, up_axis=up_axis,
        file_units=content.units, default_up="z", source=source)
    frames = len(content.points)
    return check_recording(ArmRecording(
        times=np.arange(frames) / content.rate, **tracks, source=source, units=units,
        up_axis=up_axis, frame_rate=content.rate,
        joint_names={role: choice_label(chosen[role]) for role in ARM_ROLES}))
