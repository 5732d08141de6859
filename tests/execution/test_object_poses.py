"""Object poses in the execution's state stream: cups and the bowl carried to the tray.

Every :class:`imfo_runtime.execution.events.JacoSampled` carries each movable object's free-joint
pose (x, y, z, qw, qx, qy, qz) of the same physics step, so a recorded tray replays the whole
scene. (The runtime's ``jaco/state`` over Zenoh: tests/runtime/test_nodes.py.)
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from imfo_runtime.execution import (
    Deadline,
    DisturbanceConfig,
    ScenarioConfig,
    execute_task,
    object_task,
)
from imfo_runtime.execution.events import JacoSampled
from imfo_runtime.execution.player import object_poses, state_event
from imfo_runtime.robot.scene import TRAY_SLOTS

OBJECTS = {"cup_1", "cup_2", "bowl"}


def _poses(states, name):
    return np.array([s.objects[name] for s in states])


def test_a_state_of_the_sim_has_every_object_at_its_qpos(tray_sim):
    state = state_event(tray_sim)
    assert set(state.objects) == OBJECTS
    for name, pose in state.objects.items():
        adr = tray_sim.indices.object_qpos[name]
        np.testing.assert_array_equal(pose, tray_sim.data.qpos[adr:adr + 7])
        np.testing.assert_allclose(pose[:3], tray_sim.object_position(name), atol=1e-9)
        assert np.linalg.norm(pose[3:]) == pytest.approx(1.0, abs=1e-9)
    raw = state.to_dict()
    assert raw["objects"]["cup_1"] == state.objects["cup_1"] and json.dumps(raw)
    # a simulation without movable objects gives none (the field's default)
    arm_only = SimpleNamespace(indices=SimpleNamespace(object_qpos={}), data=None)
    assert object_poses(arm_only) == {} and object_poses(object()) == {}
    assert JacoSampled(t=0.0, q=[], qd=[], q_ref=[], fingers=[], grip_pos=[]).objects == {}


def test_the_cup_is_carried_to_the_tray_between_the_first_and_the_last_state(
        tray_sim, scaled_reproducer, duration_table):
    events = []
    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=Deadline(27.0),
                          emit=events.append)
    assert result.success, result.failure
    states = [e for e in events if e.kind == "jaco_state"]
    assert all(set(s.objects) == OBJECTS for s in states)
    cup = _poses(states, "cup_1")
    start, end = cup[0], cup[-1]
    # on the table at first, on its tray slot at the end (xy), lifted in between
    assert np.linalg.norm(end[:2] - start[:2]) > 0.15
    assert np.linalg.norm(end[:2] - TRAY_SLOTS["cup_1"][:2]) < 0.03
    assert cup[:, 2].max() > max(start[2], end[2]) + 0.02
    np.testing.assert_allclose(end[:3], tray_sim.object_position("cup_1"), atol=0.01)
    np.testing.assert_allclose(np.linalg.norm(cup[:, 3:], axis=1), 1.0, atol=1e-6)
    # the hand comes to the standing cup, then carries it: once grasped, the cup keeps its
    # distance to the grip site (the first half of the place; the release ends it)
    grasp = next(e for e in events if e.kind == "grasp")

    def gaps(chosen):
        return [np.linalg.norm(np.asarray(s.grip_pos) - np.asarray(s.objects["cup_1"][:3]))
                for s in chosen]
    before, after = gaps(s for s in states if s.t <= grasp.t), gaps(s for s in states if s.t > grasp.t)
    assert np.ptp(before) > 0.2
    assert np.ptp(after[: len(after) // 2]) < 0.01
    # the objects nobody touched stay where they were
    for other in ("cup_2", "bowl"):
        track = _poses(states, other)
        assert np.max(np.abs(track[:, :3] - track[0, :3])) < 0.005


def test_a_scenario_tray_replays_with_its_objects_on_the_tray(scaled_reproducer, duration_table):
    from imfo_runtime.execution import run_tray_scenario
    from workbench.scenario import StateRecord, tray_recording

    cups = ("cup_1", "cup_2")
    config = ScenarioConfig(period=75.0, objects=cups, early_customer=False,
                            disturbances=DisturbanceConfig.none())
    events = []
    report = run_tray_scenario(reps=1, seed=3, reproducer=scaled_reproducer,
                               durations=duration_table, config=config, emit=events.append)
    assert report.reps == 1
    records = [StateRecord(e.t, tuple(e.q), tuple(e.fingers), e.objects)
               for e in events if e.kind == "jaco_state"]
    recording = tray_recording(records)
    assert set(recording.objects) == OBJECTS
    for name in cups:
        track = recording.objects[name]
        assert track.shape == (len(recording.times), 7)
        assert np.linalg.norm(track[-1, :2] - track[0, :2]) > 0.15
        assert np.linalg.norm(track[-1, :2] - TRAY_SLOTS[name][:2]) < 0.03
    bowl = recording.objects["bowl"]  # not in this tray: it stays on the table
    assert np.max(np.abs(bowl[:, :3] - bowl[0, :3])) < 0.005
