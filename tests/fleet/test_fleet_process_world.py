"""The MuJoCo fleet robot's world (issue 25, point 4): mirrored arms, object authority, conflicts.

Fast checks of ``fleet.nodes.mirror`` (pure) and ``fleet.nodes.robot_world`` (one MuJoCo world,
no bus); the processes over zenoh are in ``test_fleet_process_mujoco.py``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import FleetWorldState, ObjectReport, TrayClock, decode_as
from imfo_runtime.fleet.nodes.mirror import (
    MirrorBook,
    interpolate_pose,
    object_authority,
    peer_arm_at,
)

UPRIGHT = (1.0, 0.0, 0.0, 0.0)


def _state(robot, t, q=0.0, objects=None, task="tray"):
    return FleetWorldState(robot=robot, task_id=task, tray_time=t, q=(q,) * 6, qd=(0.0,) * 6,
                           fingers=(0.2,) * 3, objects=objects or {})


def _report(x, held, since):
    return ObjectReport((x, 0.0, 0.0, *UPRIGHT), held, since)


def test_peer_arm_is_interpolated_between_states_and_held_past_the_newest():
    states = [_state("r1", 1.0, q=0.0), _state("r1", 1.1, q=1.0)]
    assert peer_arm_at([], 1.0) is None
    assert np.allclose(peer_arm_at(states, 1.025).q, 0.25)
    assert np.allclose(peer_arm_at(states, 0.5).q, 0.0)  # before the first: the first
    assert np.allclose(peer_arm_at(states, 7.0).q, 1.0)  # ahead of the newest: no guess
    held = [_state("r1", 1.0, objects={"cup_1": _report(0.0, True, 1.0)}),
            _state("r1", 2.0, objects={"cup_1": _report(1.0, True, 1.0),
                                       "bowl": _report(5.0, False, 0.5)})]
    arm = peer_arm_at(held, 1.5)
    assert list(arm.held) == ["cup_1"] and arm.held["cup_1"][0] == pytest.approx(0.5)


def test_interpolated_quaternion_takes_the_short_way_and_stays_unit():
    a = np.array([0, 0, 0, 1.0, 0, 0, 0])
    b = np.array([2, 0, 0, -np.cos(0.2), 0, 0, -np.sin(0.2)])  # the same turn, other sign
    mid = interpolate_pose(a, b, 0.5)
    assert mid[0] == pytest.approx(1.0) and np.linalg.norm(mid[3:]) == pytest.approx(1.0)
    assert mid[3] > 0.99  # half of a 0.4 rad turn, not half of the long way round


def test_authority_is_the_fresh_holder_else_the_latest_word():
    setout = {"cup_1": _report(0.0, False, float("-inf")), "bowl": _report(0.0, False, -1e9)}
    # nobody moved them: the set-out's pose
    out = object_authority({"": setout}, fresh={""})
    assert out["cup_1"].robot == "" and not out["cup_1"].orphan
    # r1 holds cup_1: r1, although r0 set it down later in its own world
    reports = {"": setout, "r0": {"cup_1": _report(1.0, False, 5.0)},
               "r1": {"cup_1": _report(2.0, True, 4.0)}}
    assert object_authority(reports, fresh={"", "r0", "r1"})["cup_1"].robot == "r1"
    # ... unless r1 is stale: then the latest word is r0's
    assert object_authority(reports, fresh={"", "r0"})["cup_1"].robot == "r0"
    # a stale robot's hand as the last word: an orphan
    reports["r1"] = {"cup_1": _report(2.0, True, 6.0)}
    gone = object_authority(reports, fresh={"", "r0"})["cup_1"]
    assert gone.robot == "r1" and gone.orphan
    # two fresh holders: the earlier claim, then by name
    reports["r0"] = {"cup_1": _report(1.0, True, 6.0)}
    assert object_authority(reports, fresh={"", "r0", "r1"})["cup_1"].robot == "r0"


def test_mirror_book_keeps_peers_in_order_and_marks_them_stale():
    book = MirrorBook("r0", timeout=1.0)
    book.add(_state("r0", 1.0), now=0.0)  # its own: not kept
    book.add(_state("r1", 2.0, q=2.0), now=0.0)
    book.add(_state("r1", 1.0, q=1.0), now=0.1)  # older than the newest: dropped
    assert book.peers() == ["r1"] and book.received == 1
    assert np.allclose(book.arm_at("r1", 5.0).q, 2.0)
    assert book.fresh(now=0.9) == {"r1"} and book.fresh(now=1.01) == frozenset()


def test_world_state_decodes_and_refuses_a_bad_arm():
    import msgspec

    state = _state("r1", 1.0, objects={"cup_1": _report(0.1, True, 1.0)})
    assert decode_as(FleetWorldState, msgspec.json.encode(state)) == state
    bad = msgspec.json.encode(state).replace(b'"q":[0.0,0.0,0.0,0.0,0.0,0.0]', b'"q":[0.0]')
    with pytest.raises(InputError, match="fleet message"):
        decode_as(FleetWorldState, bad)


@pytest.fixture
def world():
    from imfo_runtime.fleet.nodes.robot_world import RobotWorld

    sent = []
    world = RobotWorld("r0", ("r0", "r1"), publish=sent.append)
    world.sent = sent
    # a tray clock already running, far ahead of the world: nothing waits in the tests
    world.start_task("tray", TrayClock(time.time() - 100.0, 1.0),
                     {"r0": ("bowl", "cup_1"), "r1": ("cup_2",)})
    return world


def test_world_refuses_robots_that_are_not_the_layouts():
    from imfo_runtime.fleet.nodes.robot_world import RobotWorld

    with pytest.raises(InputError, match=r"robots \['a', 'b'\].*\['r0', 'r1'\]"):
        RobotWorld("a", ("a", "b"))
    with pytest.raises(InputError, match="robot 'r2' is not one of"):
        RobotWorld("r2", ("r0", "r1"))


def test_world_sets_the_tray_out_at_each_robots_station_and_publishes_its_arm(world):
    from imfo_runtime.fleet.scene import station_spots

    r1 = world.cell.arms["r1"].base
    assert np.allclose(world.pose("cup_2")[:2], station_spots(r1, objects=("cup_2",))["cup_2"][:2])
    assert np.allclose(world.pose("bowl")[:2], world.station_spot("bowl")[:2])
    for _ in range(25):
        world.idle()
    assert world.sent and world.sent[-1].robot == "r0" and world.sent[-1].task_id == "tray"
    assert np.allclose(world.sent[-1].q, world.arm.arm_q, atol=1e-3)  # a few steps ago
    assert world.sent[-1].objects == {}  # authority of nothing yet


def test_world_mirrors_the_other_arm_and_the_object_in_its_hand(world):
    r1 = world.cell.arms["r1"]
    q = r1.rest_q + np.array([0.3, -0.2, 0.1, 0.0, 0.2, 0.0])
    cup = (0.3, -0.4, 0.25, *UPRIGHT)
    now = world.tray_time
    world.mirror.add(FleetWorldState(robot="r1", task_id="tray", tray_time=now + 1.0,
                                     q=tuple(q), qd=(0.0,) * 6, fingers=(1.0,) * 3,
                                     objects={"cup_2": ObjectReport(cup, True, now)}))
    for _ in range(10):
        world.idle()
    assert np.allclose(world.cell.data.qpos[r1.indices.arm_qpos], q, atol=2e-3)
    assert np.allclose(world.pose("cup_2")[:3], cup[:3], atol=2e-3)  # in r1's hand, not here
    assert world.authorities()["cup_2"].robot == "r1"


def test_an_object_knocked_here_is_put_back_and_a_claim_on_a_held_one_is_counted(world):
    bowl = world.pose("bowl")
    world.cell.displace_object("bowl", np.array([0.05, 0.0, 0.0]))  # not by this arm
    for _ in range(10):
        world.idle()
    assert world.conflicts["knocked_here"] == 1 and world.conflicts["adopted"] == 0
    assert np.allclose(world.pose("bowl")[:3], bowl[:3], atol=1e-3)
    # r1 says it holds cup_1 while r0 takes it: one double claim
    now = world.tray_time
    world.mirror.add(FleetWorldState(robot="r1", task_id="tray", tray_time=now,
                                     q=tuple(world.cell.arms["r1"].rest_q), qd=(0.0,) * 6,
                                     fingers=(1.0,) * 3,
                                     objects={"cup_1": ObjectReport(world.pose("cup_1"), True,
                                                                    now)}))
    world.claim("cup_1")
    assert world.conflicts["double_claim"] == 1
    report = world.report()
    assert report["conflicts"]["double_claim"] == 1 and report["plant"] == "mujoco"
    assert set(report["objects"]) >= {"bowl", "cup_1", "cup_2"}


def test_hand_over_brings_an_object_to_this_robots_station_once(world):
    assert not world.hand_over("bowl")  # at r0's station already
    assert world.hand_over("cup_2")  # from r1's station
    assert np.allclose(world.pose("cup_2")[:2], world.station_spot("cup_2")[:2])
    assert world.mine["cup_2"].held is False
    assert world.authorities()["cup_2"].robot == "r0"


def test_a_mirrored_arm_that_touches_this_arm_is_an_arm_arm_contact_here(world):
    """r1's state puts its hand on r0's forearm (a pose found by sampling): r0's world counts
    the contact, in its own physics, from r1's published joints alone."""
    r0 = world.cell.arms["r0"]
    q0 = np.array([5.692, 3.873, 2.293, 2.953, 2.693, 1.072])
    q1 = (5.465, 3.729, 1.993, 3.214, 1.01, 2.621)
    world.cell.data.qpos[r0.indices.arm_qpos] = q0
    world.cell.data.ctrl[r0.indices.arm_actuators] = q0
    for _ in range(10):
        world.idle()
    assert world.cell.contacts.episodes == 0  # r1 at rest, far away
    world.mirror.add(FleetWorldState(robot="r1", task_id="tray", tray_time=world.tray_time,
                                     q=q1, qd=(0.0,) * 6, fingers=(0.2,) * 3))
    for _ in range(10):
        world.idle()
    report = world.report()
    assert report["arm_contact_episodes"] == 1 and report["arm_contact_steps"] >= 1
    assert {report["first_contacts"][0][1]["arm_a"], report["first_contacts"][0][1]["arm_b"]} \
        == {"r0", "r1"}


def test_world_measures_its_speed_without_its_waits_for_the_clock():
    """A world ahead of the tray clock waits (``slept``), and its speed leaves that out."""
    from imfo_runtime.fleet.nodes.robot_world import RobotWorld

    world = RobotWorld("r0", ("r0", "r1"))
    world.start_task("tray", TrayClock(time.time(), 1.0), {"r0": ("bowl",)})
    began = time.perf_counter()
    for _ in range(100):  # 0.2 s simulated at 1x: about 0.2 s of it waiting
        world.idle()
    wall = time.perf_counter() - began
    assert world.slept > 0.1 and wall >= 0.15
    assert world.speed() > 0.2 / (wall - world.slept) * 0.5 and world.lag < 0.05


def test_a_replan_starts_from_the_slowest_mujoco_worlds_time():
    """A MuJoCo world behind the tray clock (a loaded machine) gates its steps on its own time:
    the planner's re-plan starts there, not at the clock's now (else every planned start lies
    ahead of the worlds by their lag)."""
    from imfo_runtime.fleet.nodes.state import FleetTaskSpec, FleetTaskState

    # a deadline already passed: the plan runs at the fastest from the re-plan's now
    spec = FleetTaskSpec.build(deadline=10.0, robots=("r0", "r1"), objects=("bowl",))
    floors = {r: {"*": {"reach": 1.0, "grasp": 1.0, "place": 1.0}} for r in spec.robots}
    state = FleetTaskState(spec, TrayClock(time.time() - 100.0, 1.0), floors=floors)

    def first_start() -> float:
        robot = next(r for r, o in state.plan.assignment.items() if o)
        return min(s.start for s in state.plan.steps[robot])

    state.replan(["r0", "r1"], reason="test")
    assert first_start() >= 99.0  # the clock's now
    state.world_times = {"r0": 40.0, "r1": 30.0}
    assert state.now() == 30.0
    state.replan(["r0", "r1"], reason="test")
    assert 30.0 <= first_start() < 31.0
