"""Shared fixtures of the execution area: a fast stand-in reproducer and the planner's durations.

The stand-in replays the demonstrated JACO trajectory (RAS) of the requested kind and object,
time-scaled to the requested duration: the spatially equivalent action at another speed, with no
latent model. It exists only in the tests; the library's default is the latent reproduction.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest


class ScaledDemoReproducer:
    """(step, duration) -> the normal-speed demonstration of that kind/object, time-scaled."""

    def __init__(self, demos) -> None:
        self.actions = {}
        for action in demos.actions:
            key = (action.kind, action.target)
            if key not in self.actions or action.speed == "normal":
                self.actions[key] = action
        self.calls: list[tuple[str, str, float]] = []

    def reference_joints(self, step):
        return self.actions[(step.kind, step.target)].ras[:, :6].copy()

    def __call__(self, step, duration: float):
        action = self.actions[(step.kind, step.target)]
        self.calls.append((step.kind, step.target, float(duration)))
        times = action.ras[:, 7] - action.ras[0, 7]
        times = times * (float(duration) / times[-1])
        return SimpleNamespace(times=times, joints=action.ras[:, :6].copy(),
                               grasp=action.ras[:, 6].copy(), requested_duration=float(duration),
                               achieved_duration=float(duration))


@pytest.fixture
def scaled_reproducer(generated_demos) -> ScaledDemoReproducer:
    """A fresh stand-in reproducer (it records its calls)."""
    return ScaledDemoReproducer(generated_demos)


@pytest.fixture(scope="session")
def duration_table(generated_demos):
    """The planner's fuzzy durations learned from the generated demonstrations."""
    from imfo_runtime.timing import DurationTable

    return DurationTable.from_actions(generated_demos)


@pytest.fixture
def tray_sim():
    """A fresh simulated work cell (arm home, objects on the table)."""
    from imfo_runtime.execution import TraySim

    return TraySim()


def reference_sequence(length: int = 400, *, dt: float = 0.002, seed: int = 0) -> np.ndarray:
    """A smooth joint reference from rest at home, inside the speed and acceleration limits."""
    from imfo_runtime.robot import HOME_Q

    rng = np.random.default_rng(seed)
    t = (np.arange(1, length + 1) * dt)[:, None]
    amplitude = rng.uniform(0.02, 0.05, size=6) * rng.choice([-1.0, 1.0], size=6)
    return HOME_Q + amplitude * (1.0 - np.cos(2.0 * np.pi * 0.8 * t))
