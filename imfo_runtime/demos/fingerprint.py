"""The identity of a demonstration set: its values on a fixed decimal grid, and a sha256 of them.

Why a grid: the generator's arithmetic (numpy's SIMD ``sin``/``cos``, MuJoCo's IK iterations)
rounds differently on other CPUs, library builds and code versions. The shipped
``data/demos.npz`` (made in an earlier round) and ``imfo demos generate --seed 0`` here differed
in 12,399 of 57,000 values by up to 3.1e-15, and GPLVM training is chaotic at round-off level
(``imfo train --seed 0`` here: loss -66112 from the one, -70293 from the other). Rounded to :data:`DEMO_DECIMALS` decimals
(1e-9 m, rad, s: four orders below any sensor) the two are equal in every value, and so is the
set made by the generator's code of that earlier round (``git show c50c7c7``); at 1e-11 one value
differed, at 1e-12 four.

So the generator stores its values on the grid, training rounds its inputs onto it, and the
fingerprint hashes the rounded values: files equal to round-off are one training set, with one
fingerprint and one model. Not guaranteed: a value within round-off of a grid midpoint can round
either way (for differences of 3e-15, about 3e-6 per differing value).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.schema import Action, DemoSet

__all__ = [
    "DEMO_DECIMALS",
    "FINGERPRINT_META",
    "demos_fingerprint",
    "quantise_demos",
    "quantise_values",
]

DEMO_DECIMALS = 9
"""Decimals every stored and trained HAS/RAS value keeps (module docstring)."""

FINGERPRINT_META = ("teacher", "spatial_groups", "thresholds")
"""The ``meta`` keys the fingerprint covers: the ones that change what a model learns or how it
is judged (the held-out truths' teacher, the folds' spatial groups, the speed thresholds). The
others say where a set came from (source, seed, files, notes), not what it holds."""

_FINGERPRINT_TAG = b"imfo-demos-fingerprint/1\0"


def quantise_values(values: Float[np.ndarray, "..."]) -> Float[np.ndarray, "..."]:
    """``values`` rounded to :data:`DEMO_DECIMALS` decimals, as float64.

    Rounding is one IEEE multiply, round-half-even and divide, the same on every machine; it is
    idempotent, so a set already on the grid is unchanged bit for bit.

    Args:
        values: any float array.

    Returns:
        The rounded copy; ``-0.0`` becomes ``0.0`` (a tiny negative and a tiny positive value
        round to the same bytes).
    """
    return np.round(np.asarray(values, dtype=np.float64), DEMO_DECIMALS) + 0.0


def quantise_demos(demos: DemoSet) -> DemoSet:
    """``demos`` with every action's HAS and RAS on the grid (labels and meta unchanged).

    Args:
        demos: a validated set.

    Returns:
        The rounded set (validated again by :class:`DemoSet`).
    """
    return demos.replace_actions(
        Action(quantise_values(a.has), quantise_values(a.ras), a.kind, a.target, a.speed,
               a.action_id) for a in demos)


def _fingerprint_meta(meta: Any) -> dict[str, Any]:
    chosen = {key: meta[key] for key in FINGERPRINT_META if key in meta}
    chosen.setdefault("teacher", "retarget")  # no key means the default teacher (generate_demos)
    return chosen


def demos_fingerprint(demos: DemoSet) -> str:
    """sha256 (hex) of a set's content at the grid's precision.

    Covers, action by action in order, the id, kind, target, speed, frame count and the HAS and
    RAS values rounded by :func:`quantise_values` (little-endian float64, C order), then the
    :data:`FINGERPRINT_META` entries as sorted JSON. File names, zip layout and provenance meta
    do not enter: the same demonstrations saved anywhere have the same fingerprint.

    Args:
        demos: the set.

    Returns:
        64 hex digits.
    """
    digest = hashlib.sha256(_FINGERPRINT_TAG)
    for action in demos:
        labels = json.dumps([action.action_id, action.kind, action.target, action.speed,
                             action.frames])
        digest.update(labels.encode("utf-8") + b"\0")
        for values in (action.has, action.ras):
            rounded = np.ascontiguousarray(quantise_values(values), dtype="<f8")
            digest.update(repr(rounded.shape).encode("ascii") + b"\0")
            digest.update(rounded.tobytes())
    meta = json.dumps(_fingerprint_meta(demos.meta), sort_keys=True, allow_nan=False)
    digest.update(meta.encode("utf-8"))
    return digest.hexdigest()
