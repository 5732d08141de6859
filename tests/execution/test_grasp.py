"""The simulated grasp observer: a real grasp of a cup handle holds and lifts; a miss does not."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.execution import GraspCriteria, GraspObserver, finger_contacts
from imfo_runtime.execution.grasp import finger_geom_sets


def _move(sim, q_goal, seconds, *, fingers):
    from imfo_runtime.execution.player import play_reference

    q_now = sim.servo.command.q.copy()
    times = np.linspace(0.0, seconds, 30)
    s = times / seconds
    weights = (s**3 * (10 - 15 * s + 6 * s * s))[:, None]
    for _ in play_reference(sim, times, q_now + weights * (q_goal - q_now), fingers=lambda _t: fingers):
        pass


def _approach(sim, name):
    """Drive the open hand onto ``name``'s handle (pre-grasp, then grasp pose)."""
    from imfo_runtime.robot import FINGER_OPEN, solve_ik

    plan = sim.grasp_plan(name)
    pre = solve_ik(plan.pregrasp_point, target_rot=plan.rotation, q_init=sim.arm_q)
    at = solve_ik(plan.grasp_point, target_rot=plan.rotation, q_init=pre.q)
    assert pre.converged and at.converged
    _move(sim, pre.q, 6.0, fingers=FINGER_OPEN)
    _move(sim, at.q, 2.0, fingers=FINGER_OPEN)
    return plan, at.q


def _close_and_lift(sim, plan, q_grasp, observer):
    from imfo_runtime.robot import solve_ik

    _move(sim, q_grasp, 1.5, fingers=plan.finger_closure)
    closed = observer.closed(sim.data)
    up = solve_ik(plan.grasp_point + np.array([0.0, 0.0, 0.08]), target_rot=plan.rotation,
                  q_init=q_grasp)
    _move(sim, up.q, 2.0, fingers=plan.finger_closure)
    return closed, observer.check(sim.data)


def test_finger_geoms_are_three_disjoint_non_empty_sets(tray_sim):
    sets = finger_geom_sets(tray_sim.model)
    assert len(sets) == 3 and all(sets)
    assert not (sets[0] & sets[1]) and not (sets[1] & sets[2]) and not (sets[0] & sets[2])


def test_real_grasp_holds_and_lifts_the_cup(tray_sim):
    plan, q_grasp = _approach(tray_sim, "cup_1")
    body = tray_sim.object_body("cup_1")
    observer = GraspObserver(tray_sim.model, body_id=body, grip_site=tray_sim.indices.grip_site)
    rest_z = tray_sim.object_position("cup_1")[2]
    grip_z = tray_sim.grip_position[2]
    closed, lifted = _close_and_lift(tray_sim, plan, q_grasp, observer)
    assert closed.success and closed.fingers_in_contact >= 2
    assert lifted.success, lifted.reason
    # the handle rose with the hand (8 cm), the cup with it, and it stayed in the fingers
    assert lifted.lifted_by == pytest.approx(tray_sim.grip_position[2] - grip_z, abs=0.01)
    assert tray_sim.object_position("cup_1")[2] - rest_z > 0.05
    assert lifted.slip < 0.01
    assert sum(finger_contacts(tray_sim.model, tray_sim.data, body_id=body)) >= 2


def test_missed_grasp_is_reported_with_its_reason(tray_sim):
    plan, q_grasp = _approach(tray_sim, "cup_1")
    tray_sim.displace_object("cup_1", np.array([0.0, -0.09, 0.0]))  # knocked away
    observer = GraspObserver(tray_sim.model, body_id=tray_sim.object_body("cup_1"),
                             grip_site=tray_sim.indices.grip_site)
    closed, lifted = _close_and_lift(tray_sim, plan, q_grasp, observer)
    assert not closed.success
    assert closed.reason == "only 0 finger(s) touch the object (need 2)"
    assert not lifted.success and lifted.lifted_by < 0.005


def test_lift_threshold_is_part_of_the_verdict(tray_sim):
    plan, q_grasp = _approach(tray_sim, "cup_2")
    strict = GraspCriteria(min_lift=0.5)  # asks for 50 cm: the 8 cm lift cannot pass
    observer = GraspObserver(tray_sim.model, body_id=tray_sim.object_body("cup_2"),
                             grip_site=tray_sim.indices.grip_site, criteria=strict)
    closed, lifted = _close_and_lift(tray_sim, plan, q_grasp, observer)
    assert closed.success
    assert not lifted.success and lifted.reason.startswith("object lifted ")
    assert "(need 50.0 cm)" in lifted.reason


def test_check_before_closed_is_an_error(tray_sim):
    observer = GraspObserver(tray_sim.model, body_id=tray_sim.object_body("bowl"),
                             grip_site=tray_sim.indices.grip_site)
    with pytest.raises(RuntimeError, match="check before closed"):
        observer.check(tray_sim.data)
