"""Stand-in HAS-shaped data for GPLVM tests and benchmarks (no dependency on the demos package).

Same layout as the real demonstrations (interfaces: HAS columns 0-2 shoulder, 3-5 elbow, 6-8 wrist,
9 grasp id, 10 timestamp): `actions_per_speed` actions for each of three speed groups (durations
about 16 / 10 / 5 s), `frames` frames each, smooth minimum-jerk wrist paths with a speed-dependent arc,
the elbow from two-link arm geometry. Only for exercising the learner; the real data come from
`imfo_runtime.demos.synth.generate_demos`.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from imfo_runtime.formulas import minimum_jerk_phase

__all__ = ["toy_has_matrix", "TOY_DURATIONS"]

TOY_DURATIONS = {"low": 16.0, "normal": 10.0, "high": 5.0}
_UPPER_ARM = 0.30
_FOREARM = 0.28


def _elbow(shoulder: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """Elbow centre of a two-link arm hanging below the shoulder-wrist line."""
    reach = wrist - shoulder
    distance = np.linalg.norm(reach, axis=1, keepdims=True)
    clipped = np.minimum(distance, 0.99 * (_UPPER_ARM + _FOREARM))
    along = (_UPPER_ARM**2 - _FOREARM**2 + clipped**2) / (2.0 * clipped)
    height = np.sqrt(np.maximum(_UPPER_ARM**2 - along**2, 0.0))
    direction = reach / np.maximum(distance, 1e-9)
    down = np.array([0.0, 0.0, -1.0])
    normal = down - (direction @ down)[:, None] * direction
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    return shoulder + along * direction + height * normal


def toy_has_matrix(
    *, seed: int = 0, actions_per_speed: int = 10, frames: int = 100
) -> Float[np.ndarray, "N 11"]:
    """Stacked HAS rows of 3 * actions_per_speed synthetic actions (low, normal, high speed).

    Args:
        seed: seeds targets, durations and arcs; same seed, same bytes.
        actions_per_speed: actions in each speed group.
        frames: frames per action.

    Returns:
        (3 * actions_per_speed * frames, 11) array, actions stacked low, normal, high.
    """
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, frames)
    shoulder_base = np.array([0.0, -0.25, 0.45])
    rows = []
    for speed_index, base_duration in enumerate(TOY_DURATIONS.values()):
        for action_index in range(actions_per_speed):
            duration = base_duration * rng.uniform(0.92, 1.08)
            kind = action_index % 3
            start = shoulder_base + np.array([0.25, 0.05, -0.2]) + rng.normal(0.0, 0.02, 3)
            goal = shoulder_base + np.array(
                [0.35 + 0.1 * kind, 0.1 + 0.08 * rng.uniform(-1, 1), -0.15 + 0.05 * kind]
            )
            progress = minimum_jerk_phase(phase)
            # slower motions arc higher: shape changes with speed, not only timing
            arc = (0.03 + 0.015 * (2 - speed_index)) * np.sin(np.pi * progress)
            wrist = start + progress[:, None] * (goal - start)
            wrist[:, 2] += arc
            sway = 0.01 * np.sin(np.pi * progress)[:, None] * np.array([1.0, 0.5, 0.4])
            shoulder = shoulder_base + sway
            elbow = _elbow(shoulder, wrist)
            grasp = np.full((frames, 1), float(kind))
            times = (phase * duration)[:, None]
            rows.append(np.hstack([shoulder, elbow, wrist, grasp, times]))
    return np.vstack(rows)
