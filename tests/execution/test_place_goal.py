"""A place's goal turned clear of the objects already on the tray (issue 25's 18/20 trays: the
demonstrated turn set cup_2 down with its handle, the hand and the fingers against the bowl)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from imfo_runtime.demos.targets import place_turn
from imfo_runtime.execution import (
    ExecutorConfig,
    SceneClearance,
    TraySim,
    execute_task,
    object_task,
    place_goals,
    turned_goal,
)
from imfo_runtime.robot import TRAY_SLOTS, solve_ik

MARGIN = ExecutorConfig().clearance
CLOSED = (1.2, 1.27, 1.26)  # the fingers round cup_2's handle, as measured in a tray run


def _stand(sim: TraySim, name: str, position, yaw: float) -> None:
    adr = sim.indices.object_qpos[name]
    sim.data.qpos[adr:adr + 3] = position
    sim.data.qpos[adr + 3:adr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    sim.data.qvel[sim.indices.object_qvel[name]:sim.indices.object_qvel[name] + 6] = 0.0


def _placed(sim: TraySim, names) -> None:
    """``names`` on their tray slots, turned as the demonstrations set them down."""
    for name in names:
        _stand(sim, name, TRAY_SLOTS[name], place_turn(name))
    mujoco.mj_forward(sim.model, sim.data)


def _holding(sim: TraySim, target: str) -> np.ndarray:
    """The arm at the grasp of ``target`` where it stands, fingers closed: the object in hand."""
    plan = sim.grasp_plan(target)
    solved = solve_ik(plan.grasp_point, target_rot=plan.rotation, q_init=sim.arm_q)
    assert solved.converged
    sim.data.qpos[sim.indices.arm_qpos] = solved.q
    sim.data.qpos[sim.indices.finger_qpos] = CLOSED
    mujoco.mj_forward(sim.model, sim.data)
    return solved.q


def _goal_of(sim: TraySim, target: str, clearance: SceneClearance):
    goal = sim.place_point(target, clearance=ExecutorConfig().place_clearance)
    return goal, goal[0] + goal[1] @ clearance.held_offset


def test_a_turned_goal_leaves_the_held_object_where_it_was_and_turns_the_hand():
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    position, about = np.array([0.3, -0.2, 0.1]), np.array([0.4, -0.2, 0.05])
    offset = rotation.T @ (about - position)  # the object's origin in the grip frame
    same = turned_goal(position, rotation, about=about, turn=0.0)
    np.testing.assert_allclose(same[0], position)
    np.testing.assert_allclose(same[1], rotation)
    moved, turned = turned_goal(position, rotation, about=about, turn=np.pi / 2)
    np.testing.assert_allclose(moved, [0.4, -0.3, 0.1], atol=1e-12)  # swung round the object
    np.testing.assert_allclose(moved + turned @ offset, about, atol=1e-12)  # which stays put
    np.testing.assert_allclose(turned[:, 2], rotation[:, 2])  # turned about the vertical only
    np.testing.assert_allclose(turned[:, 0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_a_goal_that_keeps_the_margin_keeps_the_demonstrated_turn():
    sim = TraySim()
    _placed(sim, ("bowl",))
    q_grasp = _holding(sim, "cup_1")  # cup_1's slot is 20 cm from the bowl's (4 cm walls apart)
    clearance = SceneClearance(sim, target="cup_1", carried=True, reach=MARGIN + 0.05)
    goal, about = _goal_of(sim, "cup_1", clearance)
    kept = place_goals(clearance, goal, about=about, q_init=q_grasp, margin=MARGIN)[0]
    assert kept.turn == 0.0 and kept.distance >= MARGIN
    np.testing.assert_allclose(kept.position, goal[0])
    # asked for more than the demonstrated goal keeps, it is turned (at the boundary: kept)
    at = place_goals(clearance, goal, about=about, q_init=q_grasp, margin=kept.distance)[0]
    assert at.turn == 0.0
    # more than any turn can give (the held cup's own wall is 4 cm from the bowl's at every
    # turn): the clearest are listed first, the demonstrated one ahead of equally clear turns
    goals = place_goals(clearance, goal, about=about, q_init=q_grasp,
                        margin=kept.distance + 0.005)
    assert len(goals) > 3 and goals[0].turn == 0.0
    assert all(g.distance <= goals[0].distance + 1e-3 for g in goals)


class _Measured:
    """A stand-in clearance: each goal's distance, in the order ``place_goals`` measures them
    (the demonstrated goal, then each turn), the same at every finger opening."""

    def __init__(self, per_goal):
        self.fingers = np.zeros(3)
        self.per_goal = list(per_goal)
        self.calls = 0

    def distances(self, joints, *, fingers=None):
        value = self.per_goal[self.calls // 5]  # five finger openings per goal
        self.calls += 1
        return np.full(len(joints), value)


@pytest.mark.parametrize(("turned_distance", "first_turn"), [
    (0.025, 30.0),  # keeps the margin: turned
    (0.005, 30.0),  # touches nothing, clearer: turned
    (-0.009, 30.0),  # through, but 2.1 cm less deep than the demonstrated goal: turned
    (-0.011, 0.0),  # through and only 1.9 cm less deep: the demonstrated goal
])
def test_the_order_of_goals_prefers_clear_turns_and_keeps_the_demonstrated_one_when_all_go_through(
        turned_distance, first_turn):
    sim = TraySim()
    plan = sim.grasp_plan("cup_1")  # a pose the JACO reaches, and one turned 30 deg about it
    about = plan.grasp_point + 0.1 * plan.rotation[:, 2]
    measured = _Measured([-0.03, turned_distance])
    goals = place_goals(measured, (plan.grasp_point, plan.rotation), about=about,
                        q_init=sim.arm_q, margin=MARGIN, turns=(np.radians(30.0),))
    assert [round(float(np.degrees(g.turn))) for g in goals] == (
        [first_turn, 0.0] if first_turn else [0.0, 30.0])
    assert measured.calls == 10


def test_cup_2_is_set_down_beside_the_placed_bowl_without_touching_it(scaled_reproducer,
                                                                       duration_table):
    sim = TraySim()
    _placed(sim, ("bowl", "cup_1"))
    bowl = sim.object_body("bowl")
    others = {sim.object_body(n) for n in ("bowl", "cup_1")}
    tray = {int(b) for b in range(sim.model.nbody)
            if (mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_BODY, b) or "") in
            ("world", "tray", "table")}
    touched: list[str] = []

    def record() -> None:
        data = sim.data
        for contact in data.contact[:data.ncon]:
            a, b = (int(sim.model.geom_bodyid[g]) for g in (contact.geom1, contact.geom2))
            for mine, other in ((a, b), (b, a)):
                if mine in others and other not in others | tray:
                    touched.append(mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM,
                                                     int(contact.geom1 if mine == a
                                                         else contact.geom2)))

    step, step_planned = sim.step, sim.step_planned

    def watched_step(*args, **kwargs):
        out = step(*args, **kwargs)
        record()
        return out

    def watched_planned(*args, **kwargs):
        step_planned(*args, **kwargs)
        record()

    sim.step, sim.step_planned = watched_step, watched_planned  # type: ignore[method-assign]
    bowl_before = sim.data.xpos[bowl].copy()
    result = execute_task(object_task("cup_2"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=sim, deadline=36.0)
    assert result.success, result.failure
    assert touched == []  # no finger, hand, wrist or cup_2 ever touched the bowl or cup_1
    assert np.linalg.norm(sim.data.xpos[bowl] - bowl_before) < 1e-3
    assert result.objects["cup_2"]["on_slot"]
    assert result.objects["cup_2"]["slot_distance"] < 0.015
    assert "turned" in next(a.fit for a in result.actions if a.kind == "place")
    assert result.actual_time == pytest.approx(36.0, rel=0.05)


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_twenty_trays_are_filled_on_time_with_every_object_on_its_slot(generated_demos,
                                                                        duration_table):
    """Issue 25's done-when on the stand-in reproducer: 20 full trays (bowl, two cups), seed 0,
    each within 5 % with every object on its slot, nothing knocked (2-4 min alone, 5+ on a
    loaded machine)."""
    from _fixtures_execution import ScaledDemoReproducer

    from imfo_runtime.execution import run_tray_scenario

    report = run_tray_scenario(reps=20, seed=0, reproducer=ScaledDemoReproducer(generated_demos),
                               durations=duration_table)
    failed = [(t.rep, t.failure, t.knocked) for t in report.trays if not t.within_5pct]
    assert report.within_5pct == 20, failed
    assert report.knocked == 0 and report.off_slot == 0
