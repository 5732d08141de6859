"""The fleet planner's order search (issue 25): each robot's order and the zone's (landing)
order chosen for the soonest tray, within the order rules; the bound raised to measured floors."""

from __future__ import annotations

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.planner import RobotWork, StepTimes, assign_objects


def _object(name, reach, *, place=2.0):
    """reach (own area), grasp 1 s, place (the tray zone)."""
    return (StepTimes("reach", name, {}, reach, 3 * reach),
            StepTimes("grasp", name, {}, 1.0, 3.0),
            StepTimes("place", name, {}, place, 3 * place, "tray"))


# r0: a then b costs a 6 s reach to b; b then a only 2 s each. r1: c, a 2.2 s place.
_REACH = {("r0", ("a", "b")): (2.0, 6.0), ("r0", ("b", "a")): (2.0, 2.0),
          ("r0", ("a",)): (2.0,), ("r0", ("b",)): (2.0,)}


def _work_for(robot, objects):
    if robot == "r1":
        return RobotWork(robot, sum((_object(o, 1.0, place=2.2) for o in objects), ()))
    reaches = _REACH[robot, objects]
    return RobotWork(robot, sum((_object(o, r) for o, r in zip(objects, reaches, strict=True)),
                                ()))


_REACH_OF = {"r0": frozenset({"a", "b"}), "r1": frozenset({"c"})}


def test_permute_takes_each_robots_fastest_order():
    fixed = assign_objects(("a", "b", "c"), ["r0", "r1"], work_for=_work_for, deadline=100.0,
                           reach=_REACH_OF, park_time=0.0)
    searched = assign_objects(("a", "b", "c"), ["r0", "r1"], work_for=_work_for,
                              deadline=100.0, reach=_REACH_OF, park_time=0.0, permute=True)
    assert fixed.assignment["r0"] == ("a", "b")
    assert searched.assignment["r0"] == ("b", "a")
    assert searched.fastest_makespan < fixed.fastest_makespan


def test_permute_orders_the_zone_so_the_busier_robot_does_not_wait():
    # r1 asks for the tray first (t = 2) and would make r0 wait; landing r0's first object
    # before c gives r1 the zone in r0's gap instead: r0 never waits
    searched = assign_objects(("a", "b", "c"), ["r0", "r1"], work_for=_work_for,
                              deadline=1.0, reach=_REACH_OF, park_time=0.0, permute=True)
    r0 = searched.steps["r0"]  # an impossible deadline: the fastest schedule as it is
    assert all(s.wait == 0.0 for s in r0)
    assert searched.fastest_makespan == pytest.approx(sum(s.end - s.start for s in r0))
    order = [u.robot for u in sorted(searched.reservations, key=lambda u: u.start)]
    assert order == ["r0", "r1", "r0"]
    greedy = assign_objects(("b", "a", "c"), ["r0", "r1"], work_for=_work_for, deadline=1.0,
                            reach=_REACH_OF, park_time=0.0, landing=())
    assert greedy.fastest_makespan > searched.fastest_makespan + 1.0


def test_permute_keeps_to_the_order_rules():
    def no_b_first(seq):
        return not (seq and seq[0] == "b" and "a" in seq)

    plan = assign_objects(("a", "b", "c"), ["r0", "r1"], work_for=_work_for, deadline=100.0,
                          reach=_REACH_OF, park_time=0.0, permute=True,
                          allowed={"r0": no_b_first, "r1": None})
    assert plan.assignment["r0"] == ("a", "b")
    with pytest.raises(InputError, match="no split"):
        assign_objects(("a", "b", "c"), ["r0", "r1"], work_for=_work_for, deadline=100.0,
                       reach=_REACH_OF, park_time=0.0, permute=True,
                       allowed={"r0": lambda seq: False, "r1": None})


def test_order_rules_serve_far_slot_first_and_put_cup_2_before_the_bowl():
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import fleet_setup, order_rules

    one, options = fleet_setup(1, "sides", reproducer=None, objects=tray_objects(4))
    assert options["permute"] is True
    rule = order_rules(one, tray_objects(4))["r0"]
    assert rule(("cup_3", "cup_2", "bowl", "cup_1"))
    assert rule(("cup_1", "cup_3", "cup_2", "bowl"))
    assert not rule(("cup_2", "cup_3", "bowl", "cup_1"))  # cup_3 waits for cup_2's spot
    assert not rule(("cup_3", "bowl", "cup_2", "cup_1"))  # cup_2 would come down on the bowl
    assert not rule(("cup_3", "cup_3", "cup_2"))
    two, _ = fleet_setup(2, "sides", reproducer=None, objects=tray_objects(4))
    rules = order_rules(two, tray_objects(4))
    # r1 sees cup_2's slot from the far end: cup_2 first there, and no bowl rule (not its slot)
    assert rules["r1"](("cup_2", "cup_3")) and not rules["r1"](("cup_3", "cup_2"))
    assert rules["r0"](("cup_1", "bowl")) and rules["r0"](("bowl", "cup_1"))


def test_measured_floors_raise_the_bound_and_say_what_the_executor_cannot_see(
        scaled_reproducer, duration_table):
    from imfo_runtime.fleet.plan import fleet_setup, robot_work

    cell, _ = fleet_setup(1, "sides", reproducer=scaled_reproducer, objects=("cup_1",))
    arm = cell.arms["r0"]
    before = robot_work(arm, ("cup_1",), reproducer=scaled_reproducer,
                        durations=duration_table, q_from=arm.rest_q)
    assert all(s.unseen == 0.0 for s in before.steps)
    place = before.steps[2].fastest
    cell.action_floors[("r0", ("grasp", "cup_1"), ("place", "cup_1"))] = place + 2.5
    cell.action_floors[("r0", None, ("reach", "cup_1"))] = 0.5 * before.steps[0].fastest
    cell.action_floors[("r0", ("reach", "bowl"), ("grasp", "cup_1"))] = 99.0  # not this path
    after = robot_work(arm, ("cup_1",), reproducer=scaled_reproducer, durations=duration_table,
                       q_from=arm.rest_q)
    assert after.steps[2].fastest == pytest.approx(place + 2.5)
    assert after.steps[2].unseen == pytest.approx(2.5)
    # a measured floor under the demonstrations' bound does not lower it
    assert after.steps[0].fastest == pytest.approx(before.steps[0].fastest)
    assert after.steps[1].fastest == pytest.approx(before.steps[1].fastest)
    assert after.steps[0].unseen == after.steps[1].unseen == 0.0


def test_steer_gives_a_segment_its_due_and_the_rest_less_what_the_executor_cannot_see():
    from imfo_runtime.fleet.planner import plan_fleet
    from imfo_runtime.fleet.tray_run import steer_deadline

    hidden = StepTimes("place", "b", {}, 2.0, 6.0, "tray", unseen=1.0)
    work = RobotWork("r0", _object("a", 2.0) + _object("b", 2.0)[:2] + (hidden,))
    plan = plan_fleet([work], deadline=1.0, park_time=0.0)  # the fastest schedule: 0 .. 10 s
    steps = [(s.kind, s.target) for s in work.steps]
    # reach a + grasp a end at 3 s; then place a, reach b, grasp b, place b: 2 + 2 + 1 + (2 - 1)
    assert steer_deadline(plan, "r0", steps, 0, now=0.0, batch_start=0.0) == pytest.approx(9.0)
    # the grasp, 2 s in: the same segment, the same due
    assert steer_deadline(plan, "r0", steps, 1, now=2.0, batch_start=0.0) == pytest.approx(9.0)
    # the last step alone: its due (10 s) less nothing after it; a batch started at 1 s
    assert steer_deadline(plan, "r0", steps, 5, now=8.0, batch_start=1.0) == pytest.approx(9.0)
    # a tray deadline moved to 1.5 x: the due and the rest scale with it
    assert steer_deadline(plan, "r0", steps, 0, now=0.0, batch_start=0.0,
                          ratio=1.5) == pytest.approx(13.5)
    assert steer_deadline(plan, "r0", [("reach", "z")], 0, now=0.0, batch_start=0.0) is None


@pytest.mark.slow
def test_a_rehearsed_plan_is_one_the_arms_meet(scaled_reproducer, duration_table):
    from imfo_runtime.execution.config import ExecutorConfig
    from imfo_runtime.fleet.extras import tray_objects
    from imfo_runtime.fleet.plan import fleet_setup, plan_tray
    from imfo_runtime.fleet.scenario import rehearse
    from imfo_runtime.fleet.tray_run import TrayRun

    objects = tray_objects(3)
    cell, options = fleet_setup(2, "sides", reproducer=scaled_reproducer, objects=objects)

    def fastest():
        return plan_tray(cell, objects, deadline=1e6, reproducer=scaled_reproducer,
                         durations=duration_table, **options).fastest_makespan

    plain = fastest()
    runs = rehearse(cell, objects, reproducer=scaled_reproducer, durations=duration_table,
                    config=ExecutorConfig(), options=options, rounds=3)
    assert 1 <= runs <= 3 and cell.action_floors
    rehearsed = fastest()
    assert rehearsed >= plain
    cell.reset()
    result = TrayRun(cell, objects, deadline=1.02 * rehearsed, reproducer=scaled_reproducer,
                     durations=duration_table, **options).run()
    assert result.success, result.failure
    assert abs(result.relative_difference) <= 0.05
    assert result.contact_episodes == 0 and result.zone["overlap_steps"] == 0
