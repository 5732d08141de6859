"""The fleet across processes: planner + robot processes on loopback Zenoh, kills, restarts."""

from __future__ import annotations

import time

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import (
    FleetAssignment,
    RobotStatus,
    TrayClock,
    decode_as,
    fleet_bus,
    fleet_keys,
)
from imfo_runtime.fleet.nodes.state import FleetTaskSpec, FleetTaskState

FLOORS = {"*": {"reach": 4.2, "grasp": 4.2, "place": 4.2}}


def _places(launch) -> dict[str, list[str]]:
    """Object -> robots that reported placing it (from the robots' own progress)."""
    out: dict[str, list[str]] = {}
    for _, key, record in launch.events:
        if key.endswith("/fleet/progress") and record.get("event") == "step_finished" \
                and record.get("kind") == "place":
            out.setdefault(record["object"], []).append(record["robot"])
    return out


# -- plain data ---------------------------------------------------------------------------------
def test_bad_input_is_one_line():
    with pytest.raises(InputError, match="deadline"):
        FleetTaskSpec.build(deadline=-1.0, robots=("r0",))
    with pytest.raises(InputError, match="objects"):
        FleetTaskSpec.build(deadline=30.0, robots=("r0",), objects=("teapot",))
    with pytest.raises(InputError, match="reserved"):
        fleet_keys(robots=("fleet",))
    with pytest.raises(InputError, match="distinct"):
        fleet_keys(robots=("r0", "r0"))
    with pytest.raises(InputError, match="listen_port"):
        fleet_bus(70000)
    with pytest.raises(InputError, match="fleet message"):
        decode_as(FleetAssignment, b'{"type": "fleet_assignment", "task_id": 3}')
    bus = fleet_bus(7001, [7002, 7001])
    assert bus.listen == ("tcp/127.0.0.1:7001",) and bus.connect == ("tcp/127.0.0.1:7002",)


def _state(deadline: float = 40.0) -> FleetTaskState:
    spec = FleetTaskSpec.build(deadline=deadline, robots=("r0", "r1"), time_scale=1.0)
    return FleetTaskState(spec, TrayClock(time.time(), 1e-9),
                          floors={"r0": FLOORS, "r1": FLOORS})


def test_state_plans_reassigns_and_resumes():
    state = _state()
    state.replan(["r0", "r1"], reason="task_started")
    plan = state.plan
    assert sorted(o for objs in plan.assignment.values() for o in objs) == ["bowl", "cup_1", "cup_2"]
    assert plan.feasible and abs(plan.makespan - 40.0) < 1e-6
    assert all(plan.assignment[r] for r in ("r0", "r1"))
    messages = {m.robot: m for m in state.assignments(["r0", "r1"], reason="t")}
    r1_objects = plan.assignment["r1"]
    # r1 starts its first object, then drops out: everything of it goes to r0
    first = messages["r1"].steps[0]
    from imfo_runtime.fleet.nodes.messages import FleetProgress
    state.on_progress(FleetProgress(robot="r1", event="step_started", task_id="tray",
                                    object=first.object, kind="reach", start=0.0, ends_at=5.0))
    assert state.partial[first.object][0] == "r1"
    moved = state.drop_robot("r1")
    assert set(moved) == set(r1_objects) and first.object not in state.partial
    state.reassign_from("r1", moved, ["r0"])
    assert set(state.plan.assignment["r0"]) == {"bowl", "cup_1", "cup_2"}
    assert all(state.plan.handovers[o] == "r0" for o in moved)
    assert state.plan_seq == 2
    # a planner restarted from the robots' statuses: r0 placed the bowl, is grasping cup_1
    last = state.assignments(["r0"], reason="reassigned")[0]
    status = RobotStatus(robot="r0", floors=FLOORS, assignment=last,
                         done=(("bowl", "reach", 0, 5), ("bowl", "grasp", 5, 10),
                               ("bowl", "place", 10, 15), ("cup_1", "reach", 15, 20)),
                         current=("cup_1", "grasp", 20.0, 25.0))
    resumed = FleetTaskState.resume(state.spec, [status], floors={"r0": FLOORS})
    assert resumed.placed == {"bowl": ("r0", 15.0)}
    assert resumed.partial == {"cup_1": ("r0", ("reach",))}
    assert resumed.ongoing["r0"][:2] == ("cup_1", "grasp") and resumed.plan_seq == 2
    work = resumed.work("r0", ("cup_2",), now=21.0)
    assert [(s.target, s.kind) for s in work.steps] == [
        ("cup_1", "place"), ("cup_2", "reach"), ("cup_2", "grasp"), ("cup_2", "place")]
    assert work.ready_at == 25.0
    assert FleetTaskState.resume(
        FleetTaskSpec.build(task_id="other", deadline=40.0, robots=("r0",)), [status],
        floors={}) is None
    # what the killed planner knew of failures and outcomes comes back from the robots
    on_slot = {"slot_distance": 0.004, "on_slot": True}
    told = RobotStatus(robot="r0", floors=FLOORS, assignment=last,
                       done=(("bowl", "reach", 0, 5), ("bowl", "grasp", 5, 10),
                             ("bowl", "place", 10, 15), ("cup_1", "reach", 15, 20),
                             ("cup_1", "grasp", 20, 25)),
                       current=None, failed={"cup_1": "grasp_missed"},
                       world={"objects": {"bowl": on_slot, "cup_1": {"on_slot": False}}})
    again = FleetTaskState.resume(state.spec, [told], floors={"r0": FLOORS})
    assert again.failed == {"cup_1": ("r0", "grasp_missed")} and "cup_1" not in again.partial
    assert again.outcomes == {"bowl": on_slot}  # placed objects only
    assert not again.finished()  # cup_2 is still to place


def test_a_lost_robots_objects_no_survivor_reaches_are_failed_not_waited_for():
    """In ``sides`` r1 reaches only cup_2: with r0 lost, its bowl and cup_1 end failed with the
    reason (the tray used to wait for them until the caller's timeout); r1's cup_2 still counts."""
    from imfo_runtime.fleet.nodes.messages import FleetProgress

    def sides() -> FleetTaskState:
        spec = FleetTaskSpec.build(deadline=60.0, robots=("r0", "r1"), time_scale=1.0,
                                   layout="sides")
        state = FleetTaskState(spec, TrayClock(time.time(), 1e-9),
                               floors={"r0": FLOORS, "r1": FLOORS})
        state.replan(["r0", "r1"], reason="task_started")
        return state

    state = sides()
    assert set(state.plan.assignment["r1"]) == {"cup_2"}
    moved = state.drop_robot("r0")
    assert set(moved) == {"bowl", "cup_1"}
    assert set(state.reassign_from("r0", moved, ["r1"])) == {"bowl", "cup_1"}
    assert not state.finished()  # cup_2 is still r1's to place
    state.on_progress(FleetProgress(robot="r1", event="step_finished", task_id="tray",
                                    object="cup_2", kind="place", start=10.0, tray_time=15.0))
    assert state.finished()
    result = state.result()
    assert result["success"] is False and set(result["placed"]) == {"cup_2"}
    assert result["failed"]["bowl"][0] == "r0"
    assert "within reach of none of the robots left ['r1']" in result["failed"]["cup_1"][1]
    # the other way round, r0 reaches r1's cup_2: nothing is abandoned
    state = sides()
    moved = state.drop_robot("r1")
    assert moved == ("cup_2",) and state.reassign_from("r1", moved, ["r0"]) == ()
    assert "cup_2" in state.plan.assignment["r0"] and not state.failed


# -- processes ----------------------------------------------------------------------------------
def test_processes_fill_a_tray():
    """Planner + 2 robot processes on loopback fill the tray at the deadline."""
    from imfo_runtime.fleet.nodes.launch import FleetLaunch

    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=20.0)
    launch = FleetLaunch(spec, processes=True)
    try:
        launch.start()
        finished = launch.wait_event("task_finished", timeout=25.0)
        assert finished is not None, launch.logs()
        result = finished[2]["detail"]
        assert result["within_5pct"], result
        assert set(result["placed"]) == {"bowl", "cup_1", "cup_2"}
        assert {r for r, _ in result["placed"].values()} == {"r0", "r1"}
        assert result["zone_overlaps"] == 0 and result["reassigned"] == []
        assert all(len(v) == 1 for v in _places(launch).values())
        # each robot's own key space carries its progress
        keys = {k for _, k, r in launch.events if r.get("event") == "step_started"}
        assert keys == {"imfo/r0/fleet/progress", "imfo/r1/fleet/progress"}
    finally:
        launch.close()
    assert all(m.process.poll() is not None for m in launch.members.values())


def _start_wall(launch) -> float:
    started = launch.wait_event("task_started", timeout=25.0)
    assert started is not None, launch.logs()
    return started[2]["detail"]["tray_start_wall"]


def test_killed_robot_is_reassigned_within_a_second():
    from imfo_runtime.fleet.nodes.launch import FleetLaunch

    spec = FleetTaskSpec.build(deadline=45.0, robots=("r0", "r1"), time_scale=10.0)
    launch = FleetLaunch(spec, processes=True)
    try:
        launch.start()
        start = _start_wall(launch)
        time.sleep(max(0.0, start + 12.0 / spec.time_scale - time.time()))
        killed = launch.kill("r1")
        reassigned = launch.wait_event("reassigned", timeout=5.0)
        assert reassigned is not None, launch.logs()
        assert reassigned[0] - killed < 1.0
        assert reassigned[2]["detail"]["robot"] == "r1"
        finished = launch.wait_event("task_finished", timeout=30.0)
        assert finished is not None, launch.logs()
        result = finished[2]["detail"]
        moved = reassigned[2]["detail"]["moved"]
        assert moved and all(result["placed"][o][0] == "r0" for o in moved)
        assert set(result["placed"]) == {"bowl", "cup_1", "cup_2"}
        assert all(len(v) == 1 for v in _places(launch).values())
        # the restarted robot rejoins the fleet
        launch.start_member("r1")
        assert launch.wait_for(lambda k, r: k == "imfo/r1/fleet/progress"
                               and r.get("event") == "ready", timeout=15.0) is not None
    finally:
        launch.close()


@pytest.mark.slow
def test_killed_planner_restarts_and_resumes():
    from imfo_runtime.fleet.nodes.launch import FleetLaunch

    spec = FleetTaskSpec.build(deadline=60.0, robots=("r0", "r1"), time_scale=4.0)
    launch = FleetLaunch(spec, processes=True)
    try:
        launch.start()
        start = _start_wall(launch)
        time.sleep(max(0.0, start + 3.0 / spec.time_scale - time.time()))
        launch.kill("fleet")
        launch.start_member("fleet")
        resumed = launch.wait_event("planner_resumed", timeout=20.0)
        assert resumed is not None, launch.logs()
        assert resumed[2]["plan_seq"] == 2
        finished = launch.wait_event("task_finished", timeout=40.0)
        assert finished is not None, launch.logs()
        result = finished[2]["detail"]
        assert result["resumed"] == 1 and result["within_5pct"], result
        assert set(result["placed"]) == {"bowl", "cup_1", "cup_2"}
        assert all(len(v) == 1 for v in _places(launch).values())
    finally:
        launch.close()


def test_cli_in_process(capsys):
    from imfo_runtime.cli.fleet import main

    assert main(["--robots", "2", "--deadline", "40", "--time-scale", "25", "--plant", "timed",
                 "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["robots"] == ["r0", "r1"] and result["processes"] is False
    assert result["within_5pct"] and result["zone_overlaps"] == 0
    assert main(["--robots", "0"]) == 2
    assert "robots value 0" in capsys.readouterr().err


@pytest.mark.slow
def test_restarted_robot_rejoins_mid_task():
    from imfo_runtime.fleet.nodes.launch import FleetLaunch

    spec = FleetTaskSpec.build(deadline=60.0, robots=("r0", "r1"), time_scale=5.0)
    launch = FleetLaunch(spec, processes=True)
    try:
        launch.start()
        start = _start_wall(launch)
        time.sleep(max(0.0, start + 3.0 / spec.time_scale - time.time()))
        launch.kill("r1")
        launch.start_member("r1")
        assert launch.wait_event("reassigned", timeout=5.0) is not None, launch.logs()
        joined = launch.wait_event("robot_joined", timeout=20.0)
        assert joined is not None and joined[2]["detail"]["robot"] == "r1", launch.logs()
        replan = launch.wait_for(lambda k, r: k == "imfo/fleet/plan"
                                 and r["detail"]["reason"] == "robot_joined", timeout=5.0)
        assert replan is not None and replan[2]["detail"]["assignment"].get("r1")
        finished = launch.wait_event("task_finished", timeout=40.0)
        assert finished is not None, launch.logs()
        assert "r1" in {r for r, _ in finished[2]["detail"]["placed"].values()}
        assert all(len(v) == 1 for v in _places(launch).values())
    finally:
        launch.close()


def test_a_base_port_gives_consecutive_ports_and_is_checked():
    from _fixtures_runtime import free_port

    from imfo_runtime.cli import main
    from imfo_runtime.fleet.nodes.launch import FleetLaunch

    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"))
    base = free_port()
    launch = FleetLaunch(spec, processes=False, base_port=base)
    ports = {name: member.port for name, member in launch.members.items()}
    assert list(ports.values()) == [base, base + 1, base + 2] and launch.observer_port == base + 3
    assert list(ports)[:2] == ["r0", "r1"]
    for bad in (80, 65533, True, 7447.0):
        with pytest.raises(InputError, match=rf"^fleet: base port {bad!r}: need a whole number "
                                             r"in \[1024, 65532\] \(this fleet listens on 4 "
                                             r"consecutive ports from it\)$"):
            FleetLaunch(spec, processes=False, base_port=bad)
    assert FleetLaunch(spec, processes=False, base_port=65532).observer_port == 65535
    assert main(["fleet", "--robots", "2", "--base-port", "80"]) == 2
