"""A path's start-end chord frame: shapes of movements of other lengths and directions compare.

A grip path written in its own chord frame (origin at its start, axes along the start-end chord,
"up" and "side", lengths over the chord length) is independent of where the movement was made and
how long it was: what the speed shape (:mod:`.speed_warp`) and kind recognition
(:func:`~.speed_blend.recognise`) compare.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError

__all__ = ["chord_frame", "from_chord", "to_chord"]

_UP = np.array([0.0, 0.0, 1.0])


def chord_frame(path: Float[np.ndarray, "T 3"]) -> tuple[np.ndarray, np.ndarray, float]:
    """Origin (3,), axes (3, 3: columns along, up, side) and length of a path's start-end chord.

    Raises:
        InputError: a path whose start and end coincide (no chord to measure shape against).
    """
    path = np.asarray(path, dtype=np.float64)
    chord = path[-1] - path[0]
    length = float(np.linalg.norm(chord))
    if length < 1e-4:
        raise InputError(f"human_action: hand path start and end are {1000 * length:.2f} mm "
                         "apart (a movement of at least 0.1 mm is needed)")
    along = chord / length
    up = _UP - (_UP @ along) * along
    if np.linalg.norm(up) < 1e-6:  # a vertical movement: "up" is taken along x
        up = np.array([1.0, 0.0, 0.0]) - along[0] * along
    up /= np.linalg.norm(up)
    return path[0], np.stack([along, up, np.cross(along, up)], axis=1), length


def to_chord(path: Float[np.ndarray, "T 3"]) -> Float[np.ndarray, "T 3"]:
    """A path in its own chord frame, lengths over the chord length (starts at 0, ends at x=1)."""
    origin, axes, length = chord_frame(path)
    return (np.asarray(path, dtype=np.float64) - origin) @ axes / length


def from_chord(shape: Float[np.ndarray, "T 3"], path: Float[np.ndarray, "T 3"]
               ) -> Float[np.ndarray, "T 3"]:
    """Chord coordinates (or their differences) carried into ``path``'s chord frame, in metres
    and without its origin (so a difference of shapes becomes a displacement)."""
    _, axes, length = chord_frame(path)
    return np.asarray(shape, dtype=np.float64) @ axes.T * length
