"""The fleet's 4-object tray: cup_3 (a copy of cup_2 on a slot of its own), the serving line,
the per-robot order and the planner's 2 + 2 split; two filled trays (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError


def _sides(robots: int, reproducer):
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import fleet_setup

    return fleet_setup(robots, "sides", reproducer=reproducer, objects=tray_objects(4))


def test_four_object_scene_builds_and_the_three_object_one_is_unchanged():
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.extras import TRAY_EXTENSION, tray_objects
    from imfo_runtime.fleet.scene import fleet_layout
    from imfo_runtime.robot import SCENE_OBJECTS

    bases = fleet_layout(2, "sides")
    plain, four = FleetCell(bases), FleetCell(bases, extra=("cup_3",))
    assert four.model.nbody == plain.model.nbody + 2  # cup_3 and the serving shelf
    assert np.allclose(plain.model.geom("tray_plate").size, [0.18, 0.13, 0.006])
    plate = four.model.geom("tray_plate")
    tray_x = SCENE_OBJECTS["tray"].position[0]
    west = tray_x + plate.pos[0] - plate.size[0]
    assert west == pytest.approx(tray_x - 0.18 - TRAY_EXTENSION)
    assert tray_x + plate.pos[0] + plate.size[0] == pytest.approx(tray_x + 0.18)  # east end kept
    # cup_3 starts on the serving shelf, out of every arm's reach (a JACO reaches 0.9 m)
    start = four.object_position("cup_3")
    assert min(np.linalg.norm(start[:2] - b.position[:2]) for b in bases) > 0.95
    assert start[2] == pytest.approx(0.0, abs=2e-3)
    assert tray_objects(4) == ("bowl", "cup_1", "cup_2", "cup_3")
    with pytest.raises(InputError, match="objects"):
        tray_objects(5)
    with pytest.raises(InputError, match="extra"):
        FleetCell(bases, extra=("cup_9",))
    with pytest.raises(InputError, match="object_spots"):
        FleetCell(bases, object_spots={"cup_3": (0.0, -0.6)})  # no cup_3 in a 3-object cell


def test_cup_3_slot_and_spot_are_where_the_design_says():
    from imfo_runtime.fleet.extras import TRAY_EXTENSION, object_role, tray_slot
    from imfo_runtime.fleet.scene import fleet_layout, slot_reach, station_spots
    from imfo_runtime.robot import TRAY_SLOTS

    slot, cup_2 = tray_slot("cup_3"), TRAY_SLOTS["cup_2"]
    assert object_role("cup_3") == "cup_2" and object_role("bowl") == "bowl"
    assert np.allclose(slot - cup_2, [-0.11, 0.0, 0.0])  # 11 cm west, same height
    assert np.linalg.norm(slot[:2] - cup_2[:2]) - 2 * 0.04 >= 0.03 - 1e-9  # 3 cm apart
    inner_west = -0.40 - 0.18 - TRAY_EXTENSION + 0.005
    assert slot[0] - 0.04 - inner_west >= 0.02 - 1e-9  # 2 cm inside the lengthened tray's rim
    bases = fleet_layout(2, "sides")
    for base in bases:
        # each arm sees it 11 cm from where its demonstrations put cup_2
        seen = base.to_robot(slot)[:2] - cup_2[:2]
        assert np.linalg.norm(seen) == pytest.approx(0.11, abs=1e-9)
        # it is handed where cup_2 stands at this robot's station
        assert station_spots(base, objects=("cup_3",))["cup_3"] == station_spots(base)["cup_2"]
    objects = ("bowl", "cup_1", "cup_2", "cup_3")
    reach = slot_reach(bases, objects=objects)
    assert reach == {"r0": frozenset(objects), "r1": frozenset({"cup_2", "cup_3"})}
    assert "cup_3" not in slot_reach(bases, objects=objects, displaced=0.10)["r0"]
    assert slot_reach(bases) == {"r0": frozenset({"bowl", "cup_1", "cup_2"}),
                                 "r1": frozenset({"cup_2"})}


def test_planner_splits_two_and_two_and_orders_far_slot_first(scaled_reproducer,
                                                              duration_table):
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import SOONEST, plan_tray, tray_spots
    from imfo_runtime.fleet.serving import serving_queue

    objects = tray_objects(4)
    one, one_options = _sides(1, scaled_reproducer)
    two, two_options = _sides(2, scaled_reproducer)
    # r0 sees cup_3's slot beyond cup_2's: it places cup_3 first; r1 the other way round
    assert one_options["orders"] == {"r0": ("bowl", "cup_1", "cup_3", "cup_2")}
    assert two_options["orders"]["r1"] == ("bowl", "cup_1", "cup_2", "cup_3")
    solo = plan_tray(one, objects, deadline=SOONEST, reproducer=scaled_reproducer,
                     durations=duration_table, **one_options)
    pair = plan_tray(two, objects, deadline=SOONEST, reproducer=scaled_reproducer,
                     durations=duration_table, **two_options)
    # a loose deadline keeps the rules too: cup_2 does not come down last
    loose = plan_tray(one, objects, deadline=1e6, reproducer=scaled_reproducer,
                      durations=duration_table, **one_options).assignment["r0"]
    assert loose.index("cup_3") < loose.index("cup_2") < loose.index("bowl")
    # one robot: cup_3 (far slot) before cup_2, and cup_2 before the bowl (the knock rule):
    # cup_2 never comes down last between the bowl and cup_3
    order = solo.assignment["r0"]
    assert sorted(order) == sorted(objects)
    assert order.index("cup_3") < order.index("cup_2") < order.index("bowl")
    assert set(pair.assignment) == {"r0", "r1"} and pair.assignment["r1"] == ("cup_2", "cup_3")
    assert sorted(pair.assignment["r0"]) == ["bowl", "cup_1"]
    # the one robot's order is searched too (73.9 s here, 87.4 s in the tray's order before):
    # two robots plan 0.64 x it, r0's cup_1 + bowl the floor
    assert pair.fastest_makespan < 0.65 * solo.fastest_makespan
    # the second object of a station spot waits on the shelf for the first one's place
    assert serving_queue(solo.assignment) == {"cup_2": "cup_3"}
    assert serving_queue(pair.assignment) == {"cup_3": "cup_2"}
    spots = tray_spots(two, pair.assignment)
    assert spots["cup_3"] == two.serving_spot("cup_3")
    assert spots["cup_2"] == tray_spots(two, {"r1": ("cup_2",)})["cup_2"]


def test_arm_runs_cup_3_under_cup_2_s_name_and_the_serving_line_hands_it():
    from imfo_runtime.fleet.cell import FleetCell
    from imfo_runtime.fleet.extras import tray_slot
    from imfo_runtime.fleet.scene import fleet_layout, station_spots
    from imfo_runtime.fleet.serving import ServingLine, executor_steps

    task, names = executor_steps(("cup_2", "cup_3"))
    assert [s.target for s in task.steps] == ["cup_2"] * 6
    assert names == ("cup_2",) * 3 + ("cup_3",) * 3
    cell = FleetCell(fleet_layout(2, "sides"), extra=("cup_3",))
    arm = cell.arms["r1"]
    spot = station_spots(arm.base)["cup_2"]
    cell.place_object("cup_2", spot)
    reference = arm.grasp_plan("cup_2")
    # cup_3 standing exactly where cup_2 stood is grasped the same way, and set on its own slot
    cell.place_object("cup_2", (0.5, 0.1, 0.0))
    cell.place_object("cup_3", spot)
    arm.roles = {"cup_2": "cup_3"}
    copy = arm.grasp_plan("cup_2")
    assert np.allclose(copy.grasp_point, reference.grasp_point, atol=1e-9)
    assert np.allclose(copy.rotation, reference.rotation, atol=1e-9)
    assert arm.object_body("cup_2") == cell.model.body("cup_3").id
    assert np.allclose(arm.object_position("cup_2"), cell.object_position("cup_3"))
    arm.roles = {}
    # the serving line: cup_3 waits on the shelf until cup_2 has been placed
    cell.reset_objects(spots={"cup_2": spot, "cup_3": cell.serving_spot("cup_3")},
                       object_offsets={"cup_3": (0.003, -0.002)})
    line = ServingLine(cell, {"r1": ("cup_2", "cup_3")})
    assert line.pending("cup_3") and not line.pending("cup_2")
    cell.place_object("cup_2", (*tray_slot("cup_2")[:2], 0.0))  # cup_2 has left its spot
    assert line.after_place("cup_2", 12.5) == ""
    assert not line.pending("cup_3") and line.served == {"cup_3": 12.5}
    assert np.allclose(cell.object_position("cup_3")[:2], np.add(spot[:2], (0.003, -0.002)))
    cell.reset_objects(spots={"cup_3": (0.06, -0.6)})
    with pytest.raises(InputError, match="serving shelf"):
        ServingLine(cell, {"r1": ("cup_2", "cup_3")})


def _fill(robots: int, reproducer, durations):
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import plan_tray
    from imfo_runtime.fleet.tray_run import TrayRun

    objects = tray_objects(4)
    cell, options = _sides(robots, reproducer)
    fastest = plan_tray(cell, objects, deadline=1e6, reproducer=reproducer,
                        durations=durations, **options).fastest_makespan
    result = TrayRun(cell, objects, deadline=1.15 * fastest, reproducer=reproducer,
                     durations=durations, **options).run()
    return cell, result


@pytest.mark.slow
def test_two_arms_fill_the_four_object_tray(scaled_reproducer, duration_table):
    cell, result = _fill(2, scaled_reproducer, duration_table)
    assert result.success, result.failure
    assert sorted(result.placed["r0"]) == ["bowl", "cup_1"]
    assert result.placed["r1"] == ["cup_2", "cup_3"]
    assert abs(result.relative_difference) <= 0.05
    assert result.contact_steps == 0 and result.zone["overlap_steps"] == 0
    errors = result.placement_errors()
    assert set(errors) == {"bowl", "cup_1", "cup_2", "cup_3"} and max(errors.values()) < 0.03
    # cup_3 was handed once cup_2's place had ended, then reached
    cup_2_place = next(a for a in result.timeline if a["target"] == "cup_2" and
                       a["kind"] == "place")
    cup_3_reach = next(a for a in result.timeline if a["target"] == "cup_3" and
                       a["kind"] == "reach")
    assert cup_2_place["end"] <= result.served["cup_3"] <= cup_3_reach["end"]
    assert all(f["moved"] < 0.01 and f["tilt"] < 0.2 for f in result.final.values())
    assert np.linalg.norm(cell.object_position("cup_3")[:2] - cell.slots["cup_3"][:2]) < 0.03


@pytest.mark.slow
def test_one_arm_places_cup_3_before_cup_2_on_the_same_tray(scaled_reproducer,
                                                            duration_table):
    _, result = _fill(1, scaled_reproducer, duration_table)
    assert result.success, result.failure
    placed = result.placed["r0"]
    assert sorted(placed) == ["bowl", "cup_1", "cup_2", "cup_3"]
    assert placed.index("cup_3") < placed.index("cup_2") < placed.index("bowl")
    assert abs(result.relative_difference) <= 0.05
    assert result.placement_errors()["cup_3"] < 0.03
    cup_3_place = next(a for a in result.timeline if a["target"] == "cup_3" and
                       a["kind"] == "place")
    assert result.served == {"cup_2": pytest.approx(cup_3_place["end"])}


@pytest.mark.parametrize("argv", [["--objects", "4"], ["--objects", "5", "--robots", "2"]])
def test_cli_objects_4_needs_a_fleet(capsys, argv):
    from imfo_runtime.cli import main

    assert main(["scenario", "tray", "--reps", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--objects" in err[0]


def test_ring_layout_gives_cup_3_only_to_the_robot_that_sees_its_slot():
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import fleet_setup

    cell, options = fleet_setup(2, "ring", reproducer=None, objects=tray_objects(4))
    assert cell.extra == ("cup_3",)
    assert options["reach"] == {"r0": frozenset(tray_objects(4)),
                                "r1": frozenset(tray_objects(3))}
    assert options["landing"] == ("bowl", "cup_1", "cup_3", "cup_2")
    assert fleet_setup(2, "ring", reproducer=None, objects=tray_objects(3))[1] == {}
