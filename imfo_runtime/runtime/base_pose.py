"""Where a robot's base stands in the shared world frame: :class:`BasePose` and its parser.

Its own module because both the robot node (which reports it) and the node builder (which is
given it by ``--base X,Y,YAW``) need it; :mod:`.nodes` re-exports it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.formulas import wrap_angle

__all__ = ["BASE_LIMIT_M", "BasePose", "parse_base_pose"]

BASE_LIMIT_M = 100.0
"""Largest |x|, |y| of a base pose (m): a typo, not a room, beyond it."""


class BasePose(NamedTuple):
    """Where a robot's base stands in the shared world frame (on the table top, z = 0).

    The robot frame is the world frame moved by (``x``, ``y``) and turned by ``yaw`` (rad) about
    the vertical: the convention of ``fleet.scene.RobotBase``. States (``grip_pos``) stay in the
    robot's own frame; :meth:`to_world` carries them into the world.
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def to_world(self, point: Float[np.ndarray, "3"]) -> Float[np.ndarray, "3"]:
        """A point given in the robot's frame, in the world frame.

        Args:
            point: (x, y, z) in the robot's base frame (m).

        Returns:
            The same point in the world frame (m).
        """
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        px, py, pz = (float(v) for v in np.asarray(point, dtype=np.float64).reshape(3))
        return np.array([self.x + c * px - s * py, self.y + s * px + c * py, pz])

    def as_dict(self) -> dict[str, Any]:
        """For status replies: ``{"x", "y", "yaw", "frame"}``."""
        return {"x": self.x, "y": self.y, "yaw": self.yaw,
                "frame": "world; robot frame = world moved by (x, y), turned by yaw about z"}


def parse_base_pose(value: str | Sequence[float] | BasePose) -> BasePose:
    """``"0.5,-0.2,3.14159"`` (x m, y m, yaw rad) -> :class:`BasePose`, checked.

    Args:
        value: the text ``X,Y,YAW``, three numbers, or a pose.

    Returns:
        The pose, yaw wrapped into [-pi, pi).

    Raises:
        InputError: not three finite numbers, or |x| or |y| over :data:`BASE_LIMIT_M`.
    """
    parts: Sequence[Any]
    parts = value.split(",") if isinstance(value, str) else tuple(value)
    try:
        numbers = [float(part) for part in parts]
    except (TypeError, ValueError):
        numbers = []
    if len(numbers) != 3 or not all(math.isfinite(n) for n in numbers):
        raise InputError(f"base {value!r}: give three finite numbers X,Y,YAW (metres, metres, "
                         "radians), e.g. 0.5,-0.2,3.1416")
    x, y, yaw = numbers
    if max(abs(x), abs(y)) > BASE_LIMIT_M:
        raise InputError(f"base {value!r}: x and y must be within +-{BASE_LIMIT_M:g} m")
    return BasePose(x, y, wrap_angle(yaw))
