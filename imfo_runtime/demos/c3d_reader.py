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
z = 0 (how many systems write an occluded marker); short interior gaps are filled
(:func:`~imfo_runtime.demos.take.fill_marker_gaps`, 0.1 s at most), longer ones refused.
:func:`read_c3d_take` gives every marker (for ``imfo demos inspect``), :func:`read_c3d` the arm.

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
from jaxtyping import Float

from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.skeleton import C3D_MARKER_NAMES, JointChoice
from imfo_runtime.demos.take import MAX_GAP_S, MotionTake, arm_recording, fill_marker_gaps
from imfo_runtime.errors import InputError

__all__ = ["MAX_GAP_S", "fill_marker_gaps", "read_c3d", "read_c3d_take"]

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


def read_c3d_take(path: str | Path) -> MotionTake:
    """Every marker of a C3D file (file units and axes; gaps marked, not filled).

    A sample is missing when its residual is negative, a coordinate is not finite, or
    x = y = z = 0 (how many systems write an occluded marker).

    Raises:
        InputError: missing, not C3D, truncated, or a bad rate (one line naming the file).
    """
    path = Path(path)
    content = _read_points(path)
    xyz = content.points[:, :, :3]
    missing = ((content.points[:, :, 3] < 0) | ~np.all(np.isfinite(xyz), axis=2)
               | np.all(xyz == 0, axis=2))
    return MotionTake(str(path), "c3d", tuple(content.labels), xyz, missing, content.rate,
                      content.units, "z", content.first_frame, C3D_MARKER_NAMES)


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
            :data:`~imfo_runtime.demos.skeleton.C3D_MARKER_NAMES` (Plug-in Gait, CAST / ISB);
            ``sternum`` / ``c7`` stand in for a missing left shoulder.
        units: a unit name (m, cm, mm, in, cmu) or metres per file unit; None: POINT:UNITS,
            else detected from the upper arm.
        up_axis: "y" or "z"; None: z (C3D convention) unless the trunk points along +y.
        max_gap_s: longest marker gap (s) filled by linear interpolation.

    Returns:
        The checked :class:`ArmRecording`; ``joint_names`` says which markers were used
        (``"RWRA+RWRB"`` for an average).

    Raises:
        InputError: one line naming the file: missing, not C3D, truncated, an unmapped role,
            a long gap (names marker and frame), implausible arm lengths.
    """
    return arm_recording(read_c3d_take(path), mapping=mapping, units=units, up_axis=up_axis,
                         max_gap_s=max_gap_s)
