"""Distances from the hand along a joint path to the scene's other objects (MuJoCo geometry),
and the fit that raises a place over an object in its way."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.execution import TraySim
from imfo_runtime.execution.scene_clearance import SceneClearance
from imfo_runtime.robot import solve_ik


@pytest.fixture(scope="module")
def sim() -> TraySim:
    return TraySim()


def _joints_at(sim: TraySim, point) -> np.ndarray:
    solved = solve_ik(np.asarray(point, dtype=float), target_rot=sim.grip_rotation,
                      q_init=sim.arm_q)
    assert solved.converged
    return solved.q


def test_the_hand_inside_an_object_is_through_it_and_high_above_it_is_clear(sim):
    cup = sim.object_position("cup_1")
    inside = _joints_at(sim, cup + np.array([0.0, 0.0, 0.06]))
    above = _joints_at(sim, cup + np.array([0.0, 0.0, 0.40]))
    check = SceneClearance(sim, target="bowl", carried=False, reach=0.08)
    d = check.distances(np.stack([inside, above]))
    assert d[0] < 0.0  # through cup_1
    assert d[1] == pytest.approx(0.08)  # nothing within reach: reported as the reach


def test_the_actions_own_target_is_no_obstacle(sim):
    cup = sim.object_position("cup_1")
    low = _joints_at(sim, cup + np.array([0.0, 0.0, 0.14]))[None]
    with_it = SceneClearance(sim, target="bowl", carried=False, reach=0.08).distances(low)[0]
    without = SceneClearance(sim, target="cup_1", carried=False, reach=0.08).distances(low)[0]
    assert with_it < 0.0  # the fingers in cup_1 ...
    assert without > with_it + 0.03  # ... are not measured against it when it is the target


def test_a_distance_falls_as_the_hand_comes_down_onto_an_object(sim):
    cup = sim.object_position("cup_2")
    heights = [0.30, 0.25, 0.20, 0.17]
    joints = np.stack([_joints_at(sim, cup + np.array([0.0, 0.0, h])) for h in heights])
    d = SceneClearance(sim, target="bowl", carried=False, reach=0.5).distances(joints)
    assert np.all(np.diff(d) < 0.0)
    assert d[0] - d[-1] == pytest.approx(0.13, abs=0.02)  # the hand came 13 cm lower
