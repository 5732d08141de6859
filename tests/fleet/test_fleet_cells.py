"""The tray cut into one zone cell per slot (issue 25): which zones exclude each other, where a
hand is, two robots at the two ends at once, the ``across`` layout and the start-pose rule."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.planner import (
    RobotWork,
    StepTimes,
    assign_objects,
    schedule_fleet,
    zone_overlaps,
    zone_parts,
    zone_union,
    zones_conflict,
)
from imfo_runtime.fleet.zones import ZoneBoard, tray_cells

EAST, WEST, MIDDLE = "tray/cup_1", "tray/cup_2", "tray/bowl"
SLOTS = {EAST: np.array([0.1, 0.0]), WEST: np.array([-0.1, 0.0]), MIDDLE: np.array([0.0, 0.1])}


def test_zones_exclude_each_other_exactly_when_they_share_a_part():
    assert zone_parts("tray/bowl+tray/cup_1") == {MIDDLE, EAST}
    assert zone_parts("tray") == {"tray"} and zone_parts(None) == frozenset()
    assert zone_union([EAST, None, f"{MIDDLE}+{EAST}"]) == f"{MIDDLE}+{EAST}"
    assert zone_union([None]) is None
    assert not zones_conflict(EAST, WEST)  # the two ends: at once
    assert zones_conflict(f"{MIDDLE}+{EAST}", f"{WEST}+{MIDDLE}")  # one shared cell
    assert not zones_conflict(f"{MIDDLE}+{EAST}", WEST)
    assert zones_conflict("tray", "tray") and not zones_conflict("tray", None)


def test_a_point_is_in_its_nearest_slot_s_cell_and_in_those_within_the_band():
    kw = dict(centre=np.zeros(2), radius=0.25, slots={EAST: SLOTS[EAST], WEST: SLOTS[WEST]},
              band=0.05)
    # on the bisector: both; 2 * band farther from one than the other: both, just
    assert tray_cells(np.array([[0.0, -0.1, 0.2]]), **kw) == {EAST, WEST}
    assert tray_cells(np.array([[0.0499, 0.0, 0.2]]), **kw) == {EAST, WEST}
    assert tray_cells(np.array([[0.0501, 0.0, 0.2]]), **kw) == {EAST}  # past it: one
    assert tray_cells(np.array([[0.0501, 0.0, 0.2]]), **kw, margin=0.001) == {EAST, WEST}
    assert tray_cells(np.array([[0.3, 0.0, 0.2]]), **kw) == frozenset()  # off the tray
    assert tray_cells(np.array([[0.2, 0.0, 0.2]]), centre=np.zeros(2), radius=0.25,
                      slots={}) == {"tray"}  # no cells: the tray is one


def test_hands_in_cells_no_robot_shares_are_two_bands_apart():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.25, 0.25, (4000, 3))
    kw = dict(centre=np.zeros(2), radius=0.3, slots=SLOTS, band=0.04)
    cells = [tray_cells(p[None], **kw) for p in points]
    closest = min(np.linalg.norm(points[i, :2] - points[j, :2])
                  for i in range(0, 4000, 7) for j in range(1, 4000, 5)
                  if cells[i] and cells[j] and not cells[i] & cells[j])
    assert closest >= 2 * 0.04 - 1e-9
    assert closest < 2 * 0.04 + 0.02  # and the bound is near: the band is what keeps them apart


def _place(target, zone, seconds=5.0):
    return StepTimes("place", target, {}, seconds, 3 * seconds, zone)


def test_two_robots_place_at_the_two_ends_at_once_and_wait_for_a_shared_cell():
    east = RobotWork("r0", (_place("cup_1", EAST),))
    west = RobotWork("r1", (_place("cup_2", WEST),))
    times, uses = schedule_fleet([east, west], park_time=1.0)
    assert times["r0"][0][0] == times["r1"][0][0] == 0.0  # both at once
    middle = RobotWork("r1", (_place("bowl", f"{MIDDLE}+{EAST}"),))
    times, uses = schedule_fleet([east, middle], park_time=1.0)
    assert times["r1"][0][0] == pytest.approx(6.0)  # after r0's place and its park
    plan_uses = [u for u in uses]
    assert len(plan_uses) == 2 and plan_uses[0].end <= plan_uses[1].start + 1e-9
    one = RobotWork("r1", (_place("bowl", "tray"),))
    whole = schedule_fleet([RobotWork("r0", (_place("cup_1", "tray"),)), one],
                           park_time=1.0)[0]
    assert whole["r1"][0][0] == pytest.approx(6.0)  # one cell, "tray": as before


def test_a_run_into_a_larger_zone_grows_the_robot_s_own_hold_without_waiting_for_it():
    place = _place("bowl", f"{MIDDLE}+{EAST}")
    swing = StepTimes("reach", "cup_1", {}, 10.0, 30.0, f"{MIDDLE}+{EAST}+{WEST}", 0.0, 0.5)
    r0 = RobotWork("r0", (place, swing))
    r1 = RobotWork("r1", (StepTimes("reach", "cup_2", {}, 1.0, 3.0), _place("cup_2", WEST)))
    times, uses = schedule_fleet([r0, r1], park_time=1.0)
    # r1's place (west) runs beside r0's (middle + east); r0's swing over the whole tray waits
    # for r1's hand to be out, not for its own place's hold
    assert times["r1"][1][0] == pytest.approx(1.0)
    assert times["r0"][1][0] == pytest.approx(1.0 + 5.0 + 1.0)
    fake = type("P", (), {"reservations": tuple(uses)})
    assert not zone_overlaps(fake)  # type: ignore[arg-type]


def test_the_split_search_lets_the_ends_land_in_any_order_when_that_is_sooner():
    def work_for(robot, extra):
        zone = {"cup_1": EAST, "cup_2": WEST}
        return RobotWork(robot, tuple(_place(o, zone[o]) for o in extra))

    reach = {"r0": frozenset({"cup_1"}), "r1": frozenset({"cup_2"})}
    plan = assign_objects(("cup_1", "cup_2"), ["r0", "r1"], work_for=work_for, deadline=1e-3,
                          reach=reach, permute=True, park_time=1.0)
    assert plan.fastest_makespan == pytest.approx(5.0)  # a landing order would make it 10
    assert not zone_overlaps(plan)


def test_zone_board_grants_disjoint_cells_at_once_in_order_among_those_sharing_one():
    board = ZoneBoard(centre=np.zeros(2), radius=0.25, slots=SLOTS, band=0.02)
    assert board.whole == f"{MIDDLE}+{EAST}+{WEST}"
    board.set_order([("r1", WEST), ("r2", f"{WEST}+{MIDDLE}"), ("r0", EAST)])
    assert board.try_enter("r0", 0.0, zone=EAST)  # r1's and r2's turns share no cell with it
    assert not board.try_enter("r2", 0.0, zone=f"{WEST}+{MIDDLE}")  # r1 asked for west first
    assert board.try_enter("r1", 0.0, zone=WEST)
    assert board.holder == "r0" and board.holds("r1")
    east_hand, west_hand = np.array([[0.1, 0.0, 0.1]]), np.array([[-0.1, 0.0, 0.1]])
    board.update(0.0, {"r0": east_hand, "r1": west_hand})
    assert board.overlap_steps == 0 and board.intrusions == 0
    board.done("r1")
    board.update(0.1, {"r0": east_hand, "r1": west_hand})
    assert not board.try_enter("r2", 0.1, zone=f"{WEST}+{MIDDLE}")  # r1's hand still there
    board.update(0.2, {"r0": east_hand, "r1": np.array([[-0.4, 0.0, 0.1]])})
    assert not board.holds("r1") and board.try_enter("r2", 0.2, zone=f"{WEST}+{MIDDLE}")
    board.update(0.3, {"r0": np.array([[0.0, 0.1, 0.1]]), "r2": np.array([[0.0, 0.1, 0.1]])})
    assert board.overlap_steps == 1 and board.intruders == {"r0": 1}  # r0 strayed to the middle
    with pytest.raises(InputError, match="band"):
        ZoneBoard(centre=np.zeros(2), band=-0.1)


def test_across_layout_r1_sees_cup_1_s_slot_where_the_one_arm_robot_does():
    from imfo_runtime.fleet.scene import ACROSS_SLOT, fleet_layout, slot_reach, station_spots
    from imfo_runtime.robot import TRAY_SLOTS

    bases = fleet_layout(2, "across")
    assert bases[0] == fleet_layout(1, "across")[0] and bases[0].x == bases[0].y == 0.0
    assert slot_reach(bases) == {"r0": frozenset(TRAY_SLOTS), "r1": frozenset({ACROSS_SLOT})}
    seen = bases[1].to_robot(TRAY_SLOTS[ACROSS_SLOT])
    assert np.allclose(seen[:2], TRAY_SLOTS[ACROSS_SLOT][:2], atol=1e-9)
    assert np.linalg.norm(bases[1].position[:2]) == pytest.approx(1.10, abs=0.01)
    assert station_spots(bases[1])[ACROSS_SLOT][0] < -0.58  # r1's cup_1 stands west of the tray
    with pytest.raises(InputError, match="across"):
        fleet_layout(3, "across")


def test_every_robot_waits_at_the_demonstrated_start_of_its_first_reach(scaled_reproducer,
                                                                        duration_table):
    from imfo_runtime.execution.task import ActionStep
    from imfo_runtime.fleet.plan import SOONEST, fleet_setup, plan_tray, reach_start

    objects = ("bowl", "cup_1", "cup_2")
    for robots in (1, 2):
        cell, options = fleet_setup(robots, "sides", reproducer=scaled_reproducer,
                                    objects=objects, durations=duration_table)
        plan = plan_tray(cell, objects, deadline=SOONEST, reproducer=scaled_reproducer,
                         durations=duration_table, **options)
        for robot, share in plan.assignment.items():
            start = np.asarray(scaled_reproducer.reference_joints(
                ActionStep("reach", share[0])), dtype=float)[0]
            assert np.allclose(cell.arms[robot].rest_q, start)  # one robot or two: one rule
            assert np.allclose(cell.arms[robot].arm_q, start, atol=1e-6)
            assert np.allclose(reach_start(scaled_reproducer, share[0]), start)
        assert options["cells"] == objects
    assert reach_start(object(), "bowl") is None  # no demonstrations: no such pose


def test_a_turn_taken_while_the_hand_is_still_in_its_cells_is_not_left_in_the_order():
    board = ZoneBoard(centre=np.zeros(2), radius=0.25, slots=SLOTS, band=0.02)
    board.set_order([("r0", board.whole), ("r0", EAST), ("r1", f"{EAST}+{MIDDLE}")])
    assert board.try_enter("r0", 0.0)  # the whole tray (a swing over it)
    board.done("r0")
    assert board.try_enter("r0", 1.0, zone=EAST)  # its place, the swing not yet released
    board.update(2.0, {"r0": np.array([[0.6, 0.0, 0.1]])})  # out of every cell
    assert not board.holds("r0")
    assert board.try_enter("r1", 2.0, zone=f"{EAST}+{MIDDLE}")  # r0's turn is not in the way


def test_a_park_comes_to_rest_and_asks_the_zone_gate_before_it_swings():
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.scene import fleet_layout
    from imfo_runtime.fleet.tray_run import park_arm

    cell = FleetCell(fleet_layout(1, "sides"))
    arm = cell.arms["r0"]
    speed = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(1, 40):  # leave it moving, as at the end of a place
        arm.step(arm.rest_q + speed * k * arm.dt, speed, np.zeros(6), fingers=None)
    assert np.max(np.abs(arm.servo.command.qd)) > 0.1
    seen = []
    arm.before_motion = lambda a, path: seen.append(
        (float(np.max(np.abs(a.servo.command.qd))), np.asarray(path)))
    park_arm(arm)
    assert len(seen) == 1 and seen[0][0] <= 1e-3  # at rest when the gate is asked
    assert np.allclose(seen[0][1][-1], arm.rest_q) and np.allclose(arm.servo.command.q, arm.rest_q)
