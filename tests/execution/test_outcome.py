"""Success measured from the world (issue 25 points 2, 3): the verdicts at their boundaries, a
task judged by where its objects end, and the tray whose place of cup_2 knocks the bowl unless
the path keeps clear."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from imfo_runtime.execution import (
    KNOCK_DISTANCE,
    SLOT_TOLERANCE,
    UPRIGHT_TILT,
    ExecutorConfig,
    execute_task,
    knocked_objects,
    object_outcomes,
    reason_of,
    tilt_of,
)
from imfo_runtime.execution.task import object_task, tray_task
from imfo_runtime.robot import TRAY_SLOTS


def _tipped(angle: float) -> np.ndarray:
    """A (w, x, y, z) quaternion tipped ``angle`` rad about x."""
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])


def _pose(xyz, quat=UPRIGHT) -> np.ndarray:
    return np.concatenate([np.asarray(xyz, dtype=float), quat])


@pytest.mark.parametrize("angle", [0.0, 0.1, UPRIGHT_TILT, 1.0, np.pi / 2])
def test_tilt_is_the_angle_from_the_vertical(angle):
    assert tilt_of(_tipped(angle)) == pytest.approx(angle, abs=1e-9)
    # a turn about the vertical is no tilt
    assert tilt_of(np.array([np.cos(0.7), 0.0, 0.0, np.sin(0.7)])) == pytest.approx(0.0, abs=1e-9)


def test_a_cup_over_its_slot_but_above_the_tray_is_not_on_it():
    slot = TRAY_SLOTS["cup_1"]
    for rise, on in ((0.0149, True), (0.0151, False), (0.10, False)):
        outcome = object_outcomes({"cup_1": _pose(slot + [0.0, 0.0, rise])}, TRAY_SLOTS)["cup_1"]
        assert outcome.rise == pytest.approx(rise) and outcome.on_slot is on


@pytest.mark.parametrize(("dx", "angle", "on"), [
    (0.0, 0.0, True), (SLOT_TOLERANCE - 1e-4, 0.0, True), (SLOT_TOLERANCE + 1e-4, 0.0, False),
    (0.0, UPRIGHT_TILT - 1e-3, True), (0.0, UPRIGHT_TILT + 1e-3, False)])
def test_on_slot_means_within_3_cm_and_upright(dx, angle, on):
    slot = TRAY_SLOTS["cup_1"]
    outcome = object_outcomes({"cup_1": _pose(slot + [dx, 0.0, 0.0], _tipped(angle))},
                              TRAY_SLOTS)["cup_1"]
    assert outcome.slot_distance == pytest.approx(dx, abs=1e-12)
    assert outcome.on_slot is on and outcome.to_dict()["on_slot"] is on
    assert outcome.to_dict()["pose"][:3] == pytest.approx(list(slot + [dx, 0.0, 0.0]))


@pytest.mark.parametrize(("moved", "angle", "knocked"), [
    (KNOCK_DISTANCE - 1e-4, 0.0, False), (KNOCK_DISTANCE + 1e-4, 0.0, True),
    (0.0, UPRIGHT_TILT - 1e-3, False), (0.0, UPRIGHT_TILT + 1e-3, True)])
def test_an_object_not_acted_on_is_knocked_past_1_cm_or_tipped(moved, angle, knocked):
    before = {"cup_1": _pose([0.2, -0.5, 0.0]), "cup_2": _pose([0.0, -0.6, 0.0])}
    after = {"cup_1": _pose([0.2 + moved, -0.5, 0.0], _tipped(angle)),
             "cup_2": _pose([0.5, 0.0, 0.3])}  # the target itself moves freely
    found = knocked_objects(before, after, acting_on="cup_2")
    assert ("cup_1" in found) is knocked and "cup_2" not in found


def test_a_failure_names_its_reason_first():
    assert reason_of("knocked:cup_1: moved 4.2 cm") == "knocked:cup_1"
    assert reason_of("grasp_missed: grasp of bowl failed: ...") == "grasp_missed"
    assert reason_of("") == ""


def _run(task, sim, reproducer, table, deadline, **config):
    events: list = []
    result = execute_task(task, reproducer=reproducer, durations=table, sim=sim,
                          deadline=deadline, emit=events.append,
                          config=dataclasses.replace(ExecutorConfig(), **config))
    return result, events


def test_a_cup_rammed_into_another_on_its_slot_is_dropped_and_the_task_says_why(
        tray_sim, scaled_reproducer, duration_table):
    # cup_2 stands on cup_1's slot: the place of cup_1 runs into it and loses the cup
    adr = tray_sim.indices.object_qpos["cup_2"]
    tray_sim.data.qpos[adr:adr + 3] = TRAY_SLOTS["cup_1"]
    mujoco.mj_forward(tray_sim.model, tray_sim.data)
    result, events = _run(object_task("cup_1"), tray_sim, scaled_reproducer, duration_table,
                          27.0)
    assert not result.success and result.reason == "object_dropped" and result.repeatable
    place_end = [e for e in events if e.kind == "action_end"][-1]
    assert place_end.action == "place" and place_end.success is False
    assert place_end.reason == result.failure
    done = events[-1]
    assert done.kind == "task_done" and done.success is False
    assert done.reason == "object_dropped" and done.reasons == list(result.reasons)
    assert set(done.objects) == {"cup_1", "cup_2", "bowl"}
    assert done.objects["bowl"]["slot_distance"] > 0.2  # still on the table
    cup = done.objects["cup_1"]
    assert len(cup["pose"]) == 7 and not cup["on_slot"]
    if cup["slot_distance"] <= 0.03 and cup["tilt"] <= 0.2:
        assert cup["rise"] > 0.015  # over its slot, but on top of cup_2: not on the tray


@pytest.mark.parametrize(("shift", "on"), [(0.02, True), (0.05, False)])
def test_a_place_is_judged_by_where_the_cup_stands_against_its_slot(
        monkeypatch, tray_sim, scaled_reproducer, duration_table, shift, on):
    from imfo_runtime.execution import actions

    # the judge's slot moved (the hand still sets the cup on the real one): 2 cm is within
    # the 3 cm tolerance, 5 cm is not
    moved = dict(TRAY_SLOTS, cup_1=TRAY_SLOTS["cup_1"] + np.array([shift, 0.0, 0.0]))
    monkeypatch.setattr(actions, "TRAY_SLOTS", moved)
    result, events = _run(object_task("cup_1"), tray_sim, scaled_reproducer, duration_table,
                          27.0)
    assert result.success is on, result.reasons
    if not on:
        assert result.reason == "not_on_tray" and not result.repeatable
        assert "cup_1 " in result.failure and "cm from its slot" in result.failure
        assert [e for e in events if e.kind == "action_end"][-1].reason == result.failure


def test_a_missed_grasp_is_said_by_its_reason(tray_sim, scaled_reproducer, duration_table):
    from imfo_runtime.execution import ActionDisturbance

    bump = ActionDisturbance(bump=(0.0, -0.09, 0.0))  # knocked away as the hand closes
    events: list = []
    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=27.0,
                          disturbances=(ActionDisturbance(), bump), emit=events.append)
    assert result.reason == "grasp_missed" and result.repeatable
    grasp_end = [e for e in events if e.kind == "action_end"][-1]
    assert grasp_end.action == "grasp" and grasp_end.reason.startswith("grasp_missed")


def test_the_tray_keeps_clear_of_what_is_already_on_it(scaled_reproducer, duration_table):
    """With the clearance (the default) the place of cup_2, filled last in the bowl-first order,
    is raised over the bowl and cup_1 and its hand turned away from the bowl: the tray ends
    with every object on its slot and nothing knocked (without it the bowl is knocked: the slow
    test below)."""
    from imfo_runtime.execution import TRAY_ORDER, TraySim

    cleared, _ = _run(tray_task(TRAY_ORDER), TraySim(), scaled_reproducer, duration_table, 100.0)
    assert cleared.success, cleared.reasons
    assert cleared.knocked == ()
    assert all(o["on_slot"] for o in cleared.objects.values())
    assert "+clear" in cleared.actions[-1].fit  # the place of cup_2 was raised


@pytest.mark.slow
def test_without_the_clearance_the_place_of_cup_2_knocks_the_bowl(scaled_reproducer,
                                                                   duration_table):
    from imfo_runtime.execution import TRAY_ORDER, TraySim

    plain, _ = _run(tray_task(TRAY_ORDER), TraySim(), scaled_reproducer, duration_table, 100.0,
                    clearance=None)
    assert "knocked:bowl" in [reason_of(r) for r in plain.reasons], plain.reasons
    assert not plain.objects["bowl"]["on_slot"] and not plain.repeatable
    assert [a.fit.endswith("+clear") for a in plain.actions] == [False] * 9
    assert len(plain.actions) == 9  # the task went on after the knock
