"""Fleet robot processes on MuJoCo over zenoh on loopback (issue 25, point 4).

Each robot process steps its own world; the tests read what the worlds say through the
planner's ``task_finished`` (its ``worlds``: every live robot's status reply) and the
observer's records. Sessions: ``fleet_bus`` (tcp/127.0.0.1 ports, multicast scouting off).
The robots reproduce with the minimum-jerk posture reproduction (no model to train).
"""

from __future__ import annotations

import time

import pytest

from imfo_runtime.fleet.nodes.launch import FleetLaunch, launch_tray
from imfo_runtime.fleet.nodes.state import FleetTaskSpec

SECRET = b"0123456789abcdef-fleet-world-test"


def test_a_mujoco_robot_mirrors_only_signed_world_states_from_their_own_key_space():
    """Over zenoh: r0 (MuJoCo plant) takes r1's signed world states and mirrors r1's arm in its
    world; an unsigned state, one signed with another secret and one on r1's key naming r2 are
    not taken."""
    import numpy as np

    from imfo_runtime.fleet.nodes.launch import free_ports
    from imfo_runtime.fleet.nodes.messages import (
        FleetAssignment,
        FleetWire,
        FleetWorldState,
        TrayClock,
        fleet_bus,
        fleet_keys,
    )
    from imfo_runtime.fleet.nodes.robot_process import FleetRobot
    from imfo_runtime.runtime.bus import open_session

    keys = fleet_keys(robots=("r0", "r1"))
    port_a, port_b = free_ports(2)
    robot_session = open_session(fleet_bus(port_a, (port_b,)))
    peer_session = open_session(fleet_bus(port_b, (port_a,)))
    robot = FleetRobot("r0", robot_session, secret=SECRET, plant="mujoco", robots=("r0", "r1"))
    try:
        assert robot.status().plant == "mujoco" and robot.status().world["plant"] == "mujoco"
        robot.assignment = FleetAssignment(
            task_id="tray", plan_seq=1, robot="r0", tray_start_wall=time.time() - 50.0,
            time_scale=1.0, deadline=30.0, objects=("bowl",), assignment={"r0": ("bowl",)},
            placed={}, steps=())
        world = robot.world
        world.start_task("tray", TrayClock(time.time() - 50.0, 1.0), {"r0": ("bowl",)})
        q = tuple(float(v) for v in world.cell.arms["r1"].rest_q + 0.2)
        honest = FleetWire(peer_session, SECRET, member="r1")
        forger = FleetWire(peer_session, b"another-secret-of-16-bytes", member="r1")
        unsigned = FleetWire(peer_session, None, member="r1")
        time.sleep(0.5)  # the sessions meet
        for k in range(5):
            state = FleetWorldState(robot="r1", task_id="tray", tray_time=world.tray_time + k,
                                    q=q, qd=(0.0,) * 6, fingers=(0.5,) * 3)
            honest.put(keys.world("r1"), state)
            forger.put(keys.world("r1"), state)
            unsigned.put(keys.world("r1"), state)
        r2 = FleetWorldState(robot="r2", task_id="tray", tray_time=1.0, q=q, qd=(0.0,) * 6,
                             fingers=(0.5,) * 3)
        honest.put(keys.world("r1"), r2)  # signed, but r1 speaks for r2
        until = time.time() + 10.0
        while time.time() < until and (world.mirror.received < 5 or robot.wire.refused < 10):
            time.sleep(0.05)
        assert world.mirror.received == 5 and world.mirror.peers() == ["r1"]
        assert robot.wire.refused == 10  # the forged and the unsigned ones
        for _ in range(10):
            world.idle()
        mirrored = world.cell.data.qpos[world.cell.arms["r1"].indices.arm_qpos]
        assert np.allclose(mirrored, q, atol=2e-3)
    finally:
        robot.close()
        robot_session.close()
        peer_session.close()


@pytest.mark.slow
def test_two_mujoco_robot_processes_share_one_tray_and_its_bowl():
    """One object, two robot processes: the one given the bowl grasps and places it in its world;
    the other mirrors its arm and takes the bowl's pose from its release, so in both worlds the
    bowl ends on its slot."""
    spec = FleetTaskSpec.build(deadline=30.0, robots=("r0", "r1"), objects=("bowl",),
                               time_scale=8.0, ordered=True)
    result = launch_tray(spec, processes=True, plant="mujoco", timeout=150.0)
    assert result["plants"] == ["mujoco"], result
    placer = result["placed"]["bowl"][0]
    other = "r1" if placer == "r0" else "r0"
    worlds = result["worlds"]
    assert set(worlds) == {"r0", "r1"}
    assert result["outcomes"]["bowl"]["on_slot"], result["outcomes"]
    # the other world never touched the bowl: it is on its slot there by the placer's release
    assert worlds[other]["on_slot"]["bowl"] and worlds[other]["authority"]["bowl"] == placer
    assert worlds[other]["states_received"] > 10 and worlds[placer]["states_received"] > 10
    assert worlds[other]["peers"] == {placer: {"fresh": True}}
    for world in worlds.values():
        assert isinstance(world["arm_contact_episodes"], int)
        assert world["conflicts"]["double_claim"] == 0


@pytest.mark.slow
def test_a_killed_mujoco_robots_object_is_handed_over_and_placed():
    """SIGKILL the robot that has an object still to place: the planner reassigns it, the
    survivor brings it to its station in its own world, grasps and places it."""
    spec = FleetTaskSpec.build(deadline=60.0, robots=("r0", "r1"), objects=("bowl", "cup_1"),
                               time_scale=6.0, ordered=True)
    launch = FleetLaunch(spec, processes=True, plant="mujoco", startup_timeout=90.0)
    try:
        launch.start()
        started = launch.wait_event("task_started", timeout=150.0)
        assert started is not None, [m.log for m in launch.members.values()]
        plan = launch.wait_for(lambda key, rec: rec.get("event") == "plan", timeout=5.0)
        assignment = plan[2]["detail"]["assignment"]
        victim = next(r for r, objects in assignment.items() if objects)
        survivor = "r1" if victim == "r0" else "r0"
        start_wall = started[2]["detail"]["tray_start_wall"]
        time.sleep(max(0.0, start_wall + 2.0 / spec.time_scale - time.time()))
        launch.kill(victim)
        finished = launch.wait_event("task_finished", timeout=240.0)
        assert finished is not None, [m.log for m in launch.members.values()]
    finally:
        launch.close()
    result = finished[2]["detail"]
    moved = set(assignment[victim])
    assert result["reassigned"] and set(result["reassigned"][0]["moved"]) == moved
    assert {o for o, (robot, _) in result["placed"].items() if robot == survivor} >= moved
    assert set(result["worlds"]) == {survivor}
    world = result["worlds"][survivor]
    assert world["peers"] == {victim: {"fresh": False}}  # its states stopped with it
    assert all(world["authority"][o] == survivor for o in moved)


def test_cli_defaults_to_mujoco_robots_with_a_deadline_and_scale_they_can_keep(monkeypatch):
    """`imfo fleet` runs MuJoCo robots unless told `--plant timed`; on MuJoCo, 2 robots stand in
    `sides`, the tray lands in order, and the deadline and time scale are ones a MuJoCo fleet
    meets (60 s, 2x)."""
    import argparse

    import imfo_runtime.fleet.nodes.launch as launch_module
    from imfo_runtime.cli import fleet as cli

    seen = {}

    def fake_launch(spec, **kwargs):
        seen.update(spec=spec, **kwargs)
        raise SystemExit(0)

    monkeypatch.setattr(launch_module, "launch_tray", fake_launch)
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers(dest="command"))
    for argv, plant, layout, deadline, scale in (
            (["fleet", "--processes"], "mujoco", "sides", 60.0, 2.0),
            (["fleet", "--robots", "3"], "mujoco", "ring", 60.0, 2.0),
            (["fleet", "--plant", "timed"], "timed", "ring", 40.0, 10.0),
            (["fleet", "--layout", "ring", "--deadline", "70", "--time-scale", "3"], "mujoco",
             "ring", 70.0, 3.0)):
        with pytest.raises(SystemExit):
            cli.run(parser.parse_args(argv))
        spec = seen["spec"]
        assert (seen["plant"], spec.layout, spec.deadline, spec.time_scale) == \
            (plant, layout, deadline, scale), argv
        assert spec.ordered is (plant == "mujoco")
