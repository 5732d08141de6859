"""The fleet: planner (assignment, timing, zones), the zone board, the fleet cell and a two-arm tray."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.planner import (
    RobotWork,
    StepTimes,
    assign_objects,
    plan_fleet,
    reassign,
    schedule_fleet,
    zone_overlaps,
    zone_runs,
)
from imfo_runtime.fleet.zones import ZoneBoard


def _steps(objects, *, fast=(4.0, 5.0, 5.0), slow=3.0):
    out = []
    for name in objects:
        for kind, seconds in zip(("reach", "grasp", "place"), fast, strict=True):
            out.append(StepTimes(kind, name, {}, seconds, seconds * slow,
                                 "tray" if kind in ("reach", "place") else None))
    return tuple(out)


def _work_for(robot, extra):
    return RobotWork(robot, _steps(extra))


def test_zone_runs_merge_consecutive_zone_steps():
    steps = _steps(("bowl", "cup_1"))
    # reach | grasp | place + reach | grasp | place
    assert zone_runs(steps) == [(0, 1), (2, 4), (5, 6)]


def test_two_robots_never_hold_the_zone_together_and_meet_the_deadline():
    work = [RobotWork("r0", _steps(("bowl",))), RobotWork("r1", _steps(("cup_1", "cup_2")))]
    fastest, uses = schedule_fleet(work)
    assert uses and len({u.robot for u in uses}) == 2
    plan = plan_fleet(work, deadline=60.0)
    assert plan.feasible and plan.makespan == pytest.approx(60.0, abs=1e-6)
    assert plan.scale > 1.0 and not zone_overlaps(plan)
    late = plan_fleet(work, deadline=5.0)
    assert not late.feasible and late.scale == 1.0 and late.makespan > 5.0
    with pytest.raises(InputError, match="deadline"):
        plan_fleet(work, deadline=float("nan"))


def test_landing_order_is_kept_across_robots():
    work = [RobotWork("r0", _steps(("cup_2",))), RobotWork("r1", _steps(("bowl",), fast=(9, 9, 9)))]
    free, _ = schedule_fleet(work)
    ordered, _ = schedule_fleet(work, landing=("bowl", "cup_2"))
    # without the order cup_2 lands first; with it, after the bowl's place has ended
    assert free["r0"][2][1] < free["r1"][2][1]
    assert ordered["r0"][2][0] >= ordered["r1"][2][1] - 1e-9


def test_assignment_picks_the_soonest_allowed_split_and_reassigns_a_dropout():
    objects = ("bowl", "cup_1", "cup_2")
    plan = assign_objects(objects, ["r0", "r1"], work_for=_work_for, deadline=200.0)
    assert sorted(o for objs in plan.assignment.values() for o in objs) == sorted(objects)
    assert all(plan.assignment.values())  # both robots work
    one = assign_objects(objects, ["r0"], work_for=_work_for, deadline=200.0)
    assert plan.fastest_makespan < one.fastest_makespan
    only_runs = assign_objects(objects, ["r0", "r1"], work_for=_work_for, deadline=200.0,
                               allowed=lambda seq: seq in {("bowl",), ("cup_1", "cup_2"),
                                                           ("bowl", "cup_1"), ("cup_2",)})
    assert set(only_runs.assignment.values()) <= {("bowl",), ("cup_1", "cup_2"),
                                                  ("bowl", "cup_1"), ("cup_2",)}
    failed = next(r for r, objs in plan.assignment.items() if len(objs) >= 1)
    moved = plan.assignment[failed]
    new = reassign(plan, failed=failed, moved=moved, work_for=_work_for, now=10.0, earliest=13.0)
    survivor = next(r for r in plan.assignment if r != failed)
    assert new.handovers == {o: survivor for o in moved}
    assert new.assignment[failed] == ()
    first = new.steps[survivor]
    assert all(s.start >= 13.0 - 1e-9 for s in first if s.target in moved)
    with pytest.raises(InputError, match="no robot is left"):
        reassign(one, failed="r0", moved=objects, work_for=_work_for, now=0.0, earliest=0.0)
    with pytest.raises(InputError, match="no split"):
        assign_objects(objects, ["r0"], work_for=_work_for, deadline=9.0, allowed=lambda s: False)


def test_zone_board_grants_in_order_and_releases_when_the_hand_is_out():
    board = ZoneBoard(centre=np.zeros(2), radius=0.2)
    board.set_order(["r1", "r0"])
    inside, outside = np.array([[0.05, 0.0, 0.1]]), np.array([[0.5, 0.0, 0.1]])
    assert not board.try_enter("r0", 0.0)  # not its turn
    assert board.try_enter("r1", 0.0)
    board.update(0.0, {"r1": inside, "r0": outside})
    board.done("r1")
    board.update(0.1, {"r1": inside, "r0": outside})
    assert board.holder == "r1"  # done, but its hand is still in the zone
    board.update(0.2, {"r1": outside, "r0": outside})
    assert board.holder is None and board.try_enter("r0", 0.3)
    board.update(0.3, {"r1": inside, "r0": inside})
    assert board.overlap_steps == 1 and board.intruders == {"r1": 1}
    with pytest.raises(InputError, match="radius"):
        ZoneBoard(centre=np.zeros(2), radius=0.0)


def test_a_leaving_step_gives_the_zone_back_at_its_exit_not_its_end():
    place = StepTimes("place", "bowl", {}, 5.0, 15.0, "tray")
    leave = StepTimes("reach", "cup_1", {}, 10.0, 30.0, "tray", 0.0, 0.4)
    r0 = RobotWork("r0", (place, leave))
    r1 = RobotWork("r1", (StepTimes("reach", "cup_2", {}, 1.0, 3.0),
                          StepTimes("place", "cup_2", {}, 5.0, 15.0, "tray")))
    times, uses = schedule_fleet([r0, r1], park_time={"r0": 0.5, "r1": 2.0})
    held = [u for u in uses if u.robot == "r0"][0]
    assert held.end == pytest.approx(5.0 + 0.4 * 10.0)  # not 15 (the reach's end)
    assert times["r1"][1][0] == pytest.approx(9.0)  # r1's place starts as r0's hand is out
    assert [u for u in uses if u.robot == "r1"][0].end == pytest.approx(16.0)  # + its park
    whole = StepTimes("reach", "cup_1", {}, 10.0, 30.0, "tray")
    old, _ = schedule_fleet([RobotWork("r0", (place, whole)), r1])
    assert old["r1"][1][0] >= 15.0  # zone_exit 1: held to the step's end (+ exit_share)


def test_in_sequence_allows_ordered_subsequences():
    from imfo_runtime.fleet.plan import in_sequence

    allowed = in_sequence(("bowl", "cup_1", "cup_2"))
    assert allowed(("bowl", "cup_2")) and allowed(("cup_1",)) and allowed(("bowl", "cup_1"))
    assert not allowed(("cup_2", "bowl")) and not allowed(()) and not allowed(("mug",))


def test_zone_board_release_needs_margin_and_a_path_that_stays_out():
    board = ZoneBoard(centre=np.zeros(2), radius=0.2, release_margin=0.05)
    board.set_order(["r0"])
    assert board.try_enter("r0", 0.0)
    board.done("r0")
    board.update(0.0, {"r0": np.array([[0.22, 0.0, 0.1]])})  # out, but within the margin
    assert board.holder == "r0"
    board.update(0.1, {"r0": np.array([[0.3, 0.0, 0.1]])}, stays_out=lambda r: False)
    assert board.holder == "r0"  # its planned path comes back in
    board.update(0.2, {"r0": np.array([[0.3, 0.0, 0.1]])}, stays_out=lambda r: True)
    assert board.holder is None
    assert board.try_enter("r1", 0.3, unplanned=True) and board.unplanned_enters == 1
    with pytest.raises(InputError, match="release_margin"):
        ZoneBoard(centre=np.zeros(2), release_margin=-1.0)


def test_sides_layout_each_arm_on_its_own_side():
    from imfo_runtime.fleet.scene import (
        SIDES_SLOT,
        fleet_bases,
        fleet_layout,
        slot_reach,
        station_spots,
    )
    from imfo_runtime.robot import TRAY_SLOTS

    bases = fleet_layout(2, "sides")
    assert bases[0] == fleet_bases(1)[0]  # r0 is the one-arm robot
    assert slot_reach(bases) == {"r0": frozenset(TRAY_SLOTS), "r1": frozenset({SIDES_SLOT})}
    seen = bases[1].to_robot(TRAY_SLOTS[SIDES_SLOT])
    assert np.allclose(seen[:2], TRAY_SLOTS[SIDES_SLOT][:2], atol=1e-9)
    tray_west = -0.40 - 0.18
    assert station_spots(bases[1])[SIDES_SLOT][0] < tray_west  # r1's cup stands west
    assert all(station_spots(bases[0])[o][0] > -0.22 for o in TRAY_SLOTS)  # r0's east
    assert slot_reach(fleet_bases(2))["r1"] == frozenset()  # the ring's r1 sees no slot right
    with pytest.raises(InputError, match="layout"):
        fleet_layout(2, "star")
    with pytest.raises(InputError, match="1 or 2"):
        fleet_layout(3, "sides")


def test_fleet_cell_rest_poses_and_the_hand_look_ahead():
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.scene import fleet_layout
    from imfo_runtime.fleet.zones import hand_points
    from imfo_runtime.robot import HOME_Q

    ready = HOME_Q + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    cell = FleetCell(fleet_layout(2, "sides"), rest={"r1": ready})
    r0, r1 = cell.arms["r0"], cell.arms["r1"]
    assert np.allclose(r1.arm_q, ready) and np.allclose(r0.arm_q, HOME_Q)
    points = hand_points(r1, np.vstack([ready, HOME_Q]))
    assert np.allclose(points[0, 0], cell.data.site_xpos[r1.indices.grip_site])
    assert not np.allclose(points[0, 0], points[1, 0])
    assert r1.remaining_path() is None
    r1.expect_path(np.vstack([ready, HOME_Q]))
    assert r1.remaining_path().shape == (3, 6)  # the last command first
    with pytest.raises(InputError, match="rest"):
        FleetCell(fleet_layout(1, "sides"), rest={"r9": HOME_Q})


def test_in_order_allows_contiguous_runs_only():
    from imfo_runtime.fleet.plan import in_order

    allowed = in_order(("bowl", "cup_1", "cup_2"))
    assert allowed(("bowl", "cup_1")) and allowed(("cup_2",)) and allowed(("cup_1", "cup_2"))
    assert not allowed(("bowl", "cup_2")) and not allowed(("cup_2", "cup_1")) and not allowed(())


def test_fleet_cell_counts_arm_arm_contacts():
    import mujoco

    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.scene import RobotBase, fleet_bases

    apart = FleetCell(fleet_bases(2))
    mujoco.mj_forward(apart.model, apart.data)
    assert apart.arm_contacts_now() == []
    assert set(apart.arms) == {"r0", "r1"}
    close = FleetCell([RobotBase("r0"), RobotBase("r1", 0.05, 0.0, 0.0)])
    mujoco.mj_forward(close.model, close.data)
    contacts = close.arm_contacts_now()
    assert contacts and {contacts[0].arm_a, contacts[0].arm_b} == {"r0", "r1"}
    with pytest.raises(InputError, match="used twice"):
        FleetCell([RobotBase("r0"), RobotBase("r0", 1.0)])


@pytest.mark.slow
def test_two_arms_fill_one_tray_on_time_with_no_contacts(scaled_reproducer, duration_table):
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.plan import plan_tray
    from imfo_runtime.fleet.scene import fleet_bases
    from imfo_runtime.fleet.tray_run import TrayRun

    cell = FleetCell(fleet_bases(2))
    # r1 faces the tray from the far side: it sets the bowl down after r0's cup is there
    # (the other way round its forearm passes over the cup's slot)
    objects = ("cup_1", "bowl")
    reach = {"r0": frozenset({"cup_1"}), "r1": frozenset({"bowl"})}  # both arms must work
    options = dict(reproducer=scaled_reproducer, durations=duration_table, reach=reach)
    fastest = plan_tray(cell, objects, deadline=1.0, **options).fastest_makespan
    plan = plan_tray(cell, objects, deadline=1.1 * fastest, **options)
    result = TrayRun(cell, objects, deadline=1.1 * fastest, reproducer=scaled_reproducer,
                     durations=duration_table, plan=plan).run()
    assert result.success, result.failure
    assert result.placed == {"r0": ["cup_1"], "r1": ["bowl"]}
    assert abs(result.relative_difference) <= 0.05
    assert result.contact_steps == 0
    assert result.zone["overlap_steps"] == 0 and result.zone["intrusions"] == 0
    enters = [e["robot"] for e in result.zone["events"] if e["what"] == "enter"]
    assert set(enters) == {"r0", "r1"}  # the tray was shared, one hand at a time
    assert max(result.placement_errors().values()) < 0.03


@pytest.mark.slow
def test_a_dropped_robot_s_objects_are_reassigned(scaled_reproducer, duration_table):
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.plan import plan_tray
    from imfo_runtime.fleet.scene import fleet_bases
    from imfo_runtime.fleet.tray_run import TrayRun

    cell = FleetCell(fleet_bases(2))
    objects = ("cup_1", "bowl")
    reach = {"r0": frozenset(objects), "r1": frozenset()}  # r0 is given both
    plan = plan_tray(cell, objects, deadline=80.0, reproducer=scaled_reproducer,
                     durations=duration_table, reach=reach)
    assert plan.assignment == {"r0": objects, "r1": ()}
    result = TrayRun(cell, objects, deadline=80.0, reproducer=scaled_reproducer,
                     durations=duration_table, plan=plan, drop={"r0": 1}).run()
    assert result.success, result.failure
    assert result.dropped == ["r0"] and result.reassigned == {"bowl": "r1"}
    assert result.placed == {"r0": ["cup_1"], "r1": ["bowl"]}
    assert len(result.plans) == 2 and result.contact_steps == 0
    assert result.zone["overlap_steps"] == 0


@pytest.mark.slow
def test_sides_layout_two_arms_overlap_in_time_not_in_the_zone(scaled_reproducer,
                                                                duration_table):
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.plan import plan_tray, ready_poses
    from imfo_runtime.fleet.scene import fleet_layout, slot_reach
    from imfo_runtime.fleet.tray_run import TrayRun

    objects = ("bowl", "cup_1", "cup_2")
    bases = fleet_layout(2, "sides")
    reach = slot_reach(bases)
    cell = FleetCell(bases, rest=ready_poses(scaled_reproducer, reach, objects))
    options = dict(reproducer=scaled_reproducer, durations=duration_table, reach=reach,
                   landing=(), contiguous=False)
    fastest = plan_tray(cell, objects, deadline=1.0, **options).fastest_makespan
    plan = plan_tray(cell, objects, deadline=1.15 * fastest, **options)
    assert plan.assignment == {"r0": ("bowl", "cup_1"), "r1": ("cup_2",)}
    result = TrayRun(cell, objects, deadline=1.15 * fastest, plan=plan,
                     reproducer=scaled_reproducer, durations=duration_table,
                     reach=reach, landing=(), contiguous=False).run()
    assert result.success, result.failure
    assert abs(result.relative_difference) <= 0.05
    assert result.contact_steps == 0
    assert result.zone["overlap_steps"] == 0 and result.zone["intrusions"] == 0
    spans = {r: (min(a["start"] for a in result.timeline if a["robot"] == r),
                 max(a["end"] for a in result.timeline if a["robot"] == r)) for r in ("r0", "r1")}
    assert spans["r1"][0] < spans["r0"][1] and spans["r0"][0] < spans["r1"][1]  # concurrent
    assert max(result.placement_errors().values()) < 0.03
