"""The robot's real-time control loop (issue 26: 10k ``cmd/speed`` in a second made control steps
late by up to 100 ms in the split runtime): its own thread at ``SCHED_FIFO`` where the OS allows
it, a clean fallback where it does not, and a robot process that reads ``cmd/speed`` from a
one-slot ring instead of decoding every sample of a flood.

Counted, not timed: steps taken while the event loop is blocked, samples read against steps,
the scheduling policy the OS reports for the thread.
"""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time

import pytest
from _fixtures_runtime import Collector, send_command, wait_matching, wait_until

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import HOME_Q
from imfo_runtime.runtime import realtime
from imfo_runtime.runtime.commands import CommandSubscriptions, command_subscriptions
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import ErrorReport, TaskEvent
from imfo_runtime.runtime.realtime import (
    CONTROL_PRIORITY,
    SchedulingPolicy,
    check_priority,
    take_realtime_priority,
)
from imfo_runtime.runtime.robot_node import RobotNode

KEYS = KeySpace()
ROBOT_VERBS = RobotNode.verbs


def _in_a_thread(priority: int | None) -> tuple[SchedulingPolicy, int]:
    """Ask the policy in a throwaway thread: (what it got, what the OS says of that thread)."""
    result: list[tuple[SchedulingPolicy, int]] = []

    def body() -> None:
        policy = take_realtime_priority(priority)
        result.append((policy, os.sched_getscheduler(threading.get_native_id())))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    return result[0]


def _fifo_allowed() -> bool:
    policy, _ = _in_a_thread(1)
    return policy.policy == "SCHED_FIFO"


def test_the_thread_gets_fifo_where_the_os_allows_it_and_only_that_thread():
    policy, reported = _in_a_thread(CONTROL_PRIORITY)
    if policy.refused is None:
        assert policy == SchedulingPolicy("SCHED_FIFO", CONTROL_PRIORITY)
        assert reported == os.SCHED_FIFO
    else:  # CI without CAP_SYS_NICE: time-shared, and it says why
        assert policy.policy == "SCHED_OTHER" and policy.priority == 0
        assert policy.refused.startswith(f"SCHED_FIFO {CONTROL_PRIORITY} refused by the OS (")
        assert reported == os.SCHED_OTHER
    # the policy is the thread's: the test's own thread stays time-shared
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert _in_a_thread(None) == (SchedulingPolicy("SCHED_OTHER", 0), os.SCHED_OTHER)


def test_a_refused_or_missing_fifo_falls_back_to_time_sharing(monkeypatch):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    assert take_realtime_priority(40) == SchedulingPolicy(
        "SCHED_OTHER", 0, "SCHED_FIFO 40 refused by the OS (Operation not permitted)")
    monkeypatch.delattr(realtime.os, "sched_setscheduler")
    assert take_realtime_priority(40) == SchedulingPolicy(
        "SCHED_OTHER", 0, "SCHED_FIFO is not available on this platform")
    assert take_realtime_priority(None).as_dict() == {"policy": "SCHED_OTHER", "priority": 0,
                                                      "refused": None}


@pytest.mark.parametrize("priority", [1, 99, None])
def test_fifo_priorities_one_to_ninety_nine_are_taken(priority):
    assert check_priority(priority) == priority


@pytest.mark.parametrize("priority", [0, 100, -5, True, 40.0, "40"])
def test_other_priorities_are_refused_in_one_line(priority):
    with pytest.raises(InputError) as info:
        check_priority(priority, field="RuntimeConfig control_priority")
    assert str(info.value) == (f"RuntimeConfig control_priority {priority!r}: give an integer "
                               "SCHED_FIFO priority in 1..99, or None for the default "
                               "time-shared policy")


def test_the_robot_process_alone_reads_speed_from_a_ring_and_every_other_takes_cmd_all():
    alone = command_subscriptions(nodes=("robot",), verbs=ROBOT_VERBS)
    assert alone == CommandSubscriptions(False, ("goto", "object", "stop", "track"), ("speed",))
    assert command_subscriptions(nodes=("robot", "planner"), verbs=ROBOT_VERBS) == alone
    everything = CommandSubscriptions(True, (), ())
    for nodes in (("robot", "executor"), ("robot", "planner", "executor"), ("planner",),
                  ("executor",), ("planner", "executor")):
        assert command_subscriptions(nodes=nodes, verbs=ROBOT_VERBS) == everything, nodes
    # stop is never read from a ring: only latest-wins verbs are
    assert command_subscriptions(nodes=("robot",), verbs=("stop", "goto")).latest == ()


async def test_the_control_loop_steps_on_while_the_event_loop_is_blocked(
        start_runtime, runtime_endpoint):
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="realtime")
    robot = runtime.nodes[0]
    await wait_until(lambda: robot.steps > 10, what="the control loop running")
    before = robot.steps
    time.sleep(0.3)  # the event loop's thread does nothing for 30 control periods
    during = robot.steps - before
    # on the event loop (before issue 26's change) no step could run: 0
    assert during >= 15, f"{during} control steps while the event loop was blocked 0.3 s"
    loop_info = robot.status_detail()["control_loop"]
    assert loop_info["thread"] == "own" and loop_info["thread_id"] != threading.get_native_id()
    assert loop_info["policy"] == ("SCHED_FIFO" if _fifo_allowed() else "SCHED_OTHER")
    if loop_info["policy"] == "SCHED_FIFO":
        assert os.sched_getscheduler(loop_info["thread_id"]) == os.SCHED_FIFO
        assert loop_info["priority"] == CONTROL_PRIORITY


async def test_a_refused_priority_is_said_once_and_the_loop_runs_time_shared(
        start_runtime, runtime_endpoint, monkeypatch, capfd):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="realtime")
    robot = runtime.nodes[0]
    await wait_until(lambda: robot.steps > 30, what="30 control steps")
    assert robot.status_detail()["control_loop"] == {
        "thread": "own", "thread_id": robot.control_thread_id, "policy": "SCHED_OTHER",
        "priority": 0, "refused": "SCHED_FIFO 40 refused by the OS (Operation not permitted)"}
    said = [line for line in capfd.readouterr().err.splitlines() if "time-shared" in line]
    assert said == ["imfo runtime: robot control loop runs time-shared: SCHED_FIFO 40 refused "
                    "by the OS (Operation not permitted)"]


async def test_the_fast_clock_keeps_the_loop_on_the_event_loop(start_runtime, runtime_endpoint):
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="fast")
    robot = runtime.nodes[0]
    await wait_until(lambda: robot.steps > 10, what="the control loop running")
    assert robot.status_detail()["control_loop"] == {
        "thread": "event loop", "thread_id": None, "policy": "SCHED_OTHER", "priority": 0,
        "refused": None}


async def test_a_speed_flood_reaches_the_robot_one_per_step_and_a_stop_in_it_is_taken(
        start_runtime, runtime_endpoint, zenoh_peer):
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="realtime")
    robot, gate = runtime.nodes[0], runtime.gate
    assert gate.subscriptions.latest == ("speed",)
    peer = zenoh_peer(runtime_endpoint)
    events, errors = Collector(peer, KEYS.event), Collector(peer, KEYS.error)
    await wait_matching(peer, KEYS.command("speed"))
    goto = await wait_matching(peer, KEYS.command("goto"))
    target = list(HOME_Q)
    target[0] += 0.6
    goto.put(json.dumps({"schema_version": 1, "q": target, "duration": 20.0,
                         "command_id": "long"}))
    await wait_until(lambda: robot.motion is not None, what="the goto's motion")
    steps, read = robot.steps, gate.latest_read
    speed, stop = KEYS.command("speed"), KEYS.command("stop")
    for index in range(3000):
        send_command(peer, speed, '{"schema_version": 1, "speed_scale": %s}'
                     % (0.5 + 0.01 * (index % 40)))
        if index == 1500:
            send_command(peer, stop, '{"schema_version": 1, "reason": "stop in a flood"}')
    send_command(peer, speed, '{"schema_version": 1, "speed_scale": 0.66}')
    await wait_until(lambda: robot.speed_scale == 0.66, what="the last speed in force")
    stopped = [e for e in events.of(TaskEvent) if e.event == "track_stopped"]
    assert len(stopped) == 1 and stopped[0].detail["reason"] == "stop in a flood"
    assert stopped[0].detail["command_id"] == "long" and robot.motion is None
    # one sample read a step at most: the rest were superseded in Zenoh, never decoded
    read = gate.latest_read - read
    assert 1 <= read <= robot.steps - steps + 1, (read, robot.steps - steps)
    assert gate.accepted < 1000
    # the newest speed is checked like any command: a bad one is answered, not applied
    send_command(peer, speed, '{"schema_version": 1, "speed_scale": 9}')
    await wait_until(lambda: errors.of(ErrorReport), what="the bad speed's answer")
    await asyncio.sleep(0.05)
    [report] = errors.of(ErrorReport)
    assert report.key == speed and "speed_scale" in report.error and robot.speed_scale == 0.66


async def test_a_polled_inbox_never_wakes_the_loop_and_a_replacement_never_does():
    from imfo_runtime.runtime.inbox import CommandInbox
    from imfo_runtime.runtime.messages import SetSpeed, StopTask

    loop = asyncio.get_running_loop()
    scheduled: list[object] = []
    real = loop.call_soon_threadsafe

    def counting(callback, *args):
        scheduled.append(callback)
        return real(callback, *args)

    loop.call_soon_threadsafe = counting  # type: ignore[method-assign]
    try:
        polled = CommandInbox(loop=loop, latest_wins=(SetSpeed,), wakes=False)
        woken = CommandInbox(loop=loop, latest_wins=(SetSpeed,))
        for inbox in (polled, woken):
            inbox.push_threadsafe(StopTask(schema_version=1))
            for index in range(1000):  # the loop does not run meanwhile: nothing is taken
                inbox.push_threadsafe(SetSpeed(schema_version=1, speed_scale=0.1 + index * 1e-4))
        assert len(scheduled) == 1  # the woken inbox's first command; speeds only replaced
        await asyncio.sleep(0.01)
        assert [type(c) for c in polled.take(8)] == [StopTask, SetSpeed] == [
            type(c) for c in woken.take(8)]
        woken.push_threadsafe(SetSpeed(schema_version=1, speed_scale=0.5))  # none waits: a wake
        await asyncio.sleep(0.01)  # the wake ran: the consumer is told, and has not taken it
        woken.push_threadsafe(SetSpeed(schema_version=1, speed_scale=0.6))  # replaces: none
        polled.push_threadsafe(StopTask(schema_version=1))
        assert len(scheduled) == 2
        assert (await asyncio.wait_for(woken.get(), 2)).speed_scale == 0.6
    finally:
        loop.call_soon_threadsafe = real  # type: ignore[method-assign]


async def test_the_start_up_objects_are_frozen_out_of_the_collector_while_the_robot_runs(
        start_runtime, runtime_endpoint):
    import gc

    assert gc.get_freeze_count() == 0
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="realtime")
    await wait_until(lambda: runtime.nodes[0].steps > 5, what="the control loop running")
    # the plant, its MuJoCo model and every module: tens of thousands of objects
    assert gc.get_freeze_count() > 10_000
    await runtime.stop()
    assert gc.get_freeze_count() == 0


async def test_in_a_split_runtime_every_refused_speed_of_a_flood_is_still_answered(
        start_runtime, zenoh_peer):
    from _fixtures_runtime import free_port

    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot_rt = await start_runtime(robot_endpoint, nodes=("robot",), clock="realtime")
    split = await start_runtime(f"tcp/127.0.0.1:{free_port()}", nodes=("planner", "executor"),
                                clock="realtime", connect=(robot_endpoint,))
    robot, executor = robot_rt.nodes[0], split.nodes[-1]
    peer = zenoh_peer(robot_endpoint)
    errors = Collector(peer, KEYS.error)
    speed = KEYS.command("speed")
    await wait_matching(peer, speed)
    from imfo_runtime.runtime import wait_for_tokens

    # the executor's process is a gossip hop away from the peer: wait until it is reached
    assert await asyncio.to_thread(wait_for_tokens, peer, [KEYS.consumer("speed", "executor")],
                                   timeout_s=20.0)
    assert split.gate.subscriptions.everything
    assert robot_rt.gate.subscriptions.latest == ("speed",)
    before = split.gate.accepted
    bad = [f"bad-{index}" for index in range(0, 2000, 100)]
    for index in range(2000):
        if index % 100 == 0:
            payload = {"schema_version": 1, "speed_scale": 1.5, "command_id": f"bad-{index}"}
        else:
            payload = {"schema_version": 1, "speed_scale": 0.5 + 0.0002 * index}
        send_command(peer, speed, json.dumps(payload))
    send_command(peer, speed, '{"schema_version": 1, "speed_scale": 0.44}')
    await wait_until(lambda: robot.speed_scale == 0.44 and executor.speed_scale == 0.44,
                     timeout=20, what="the last speed in both processes")
    await wait_until(lambda: split.gate.accepted - before == 2000 - len(bad) + 1, timeout=20,
                     what="every good speed through the executor's gate")
    await wait_until(lambda: {r.command_id for r in errors.of(ErrorReport)} >= set(bad),
                     timeout=20, what="every refused speed answered")
    by_executor = [r for r in errors.of(ErrorReport) if r.node == "planner+executor"]
    assert sorted(r.command_id for r in by_executor) == sorted(bad)
    # the robot's process decoded one sample a step at most, never the whole flood
    assert robot_rt.gate.accepted + robot_rt.hub.errors < 1000


@pytest.mark.parametrize(("text", "priority"), [("off", None), ("OFF", None), ("1", 1),
                                                ("99", 99), ("40", 40)])
def test_the_cli_priority_is_off_or_one_to_ninety_nine(text, priority):
    from imfo_runtime.runtime.realtime import parse_priority

    assert parse_priority(text) == priority


def test_a_bad_cli_priority_is_one_line_and_exit_2(capsys):
    from imfo_runtime.cli import main

    for text in ("0", "100", "high", "4.5"):
        says = (f"--control-priority {text!r}: give an integer SCHED_FIFO priority in 1..99, "
                "or off for the default time-shared policy")
        assert main(["runtime", "--nodes", "robot", "--unsigned", "--control-priority", text]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].endswith(says), err


async def test_a_fifo_loop_that_falls_behind_its_clock_leaves_fifo_and_says_so(
        start_runtime, runtime_endpoint, monkeypatch, capfd):
    """A step whose work outlasts its period, run back to back at FIFO, would starve its core:
    past REALTIME_BEHIND_S behind, the thread goes back to time-sharing (said once)."""
    calls: list[tuple[int, int]] = []
    monkeypatch.setattr(realtime.os, "sched_setscheduler",
                        lambda pid, policy, param: calls.append((policy, param.sched_priority)))
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), clock="realtime")
    robot = runtime.nodes[0]
    await wait_until(lambda: robot.steps > 5, what="the control loop running")
    assert robot.status_detail()["control_loop"]["policy"] == "SCHED_FIFO"
    step = robot._control_step
    period = runtime.hub.clock.state.period

    def slow_step() -> None:  # three periods of work a period: behind by two more each step
        time.sleep(3 * period)
        step()

    monkeypatch.setattr(robot, "_control_step", slow_step)
    await wait_until(lambda: robot.status_detail()["control_loop"]["policy"] == "SCHED_OTHER",
                     timeout=30, what="the loop leaving FIFO")
    detail = robot.status_detail()["control_loop"]
    assert detail["refused"].startswith("left SCHED_FIFO ") and detail["priority"] == 0
    behind = float(detail["refused"].split()[2])
    # said to 0.01 s: a hair past the threshold reads as it
    assert realtime.REALTIME_BEHIND_S - 0.005 <= behind < realtime.REALTIME_BEHIND_S + 4 * period
    assert calls == [(os.SCHED_FIFO, CONTROL_PRIORITY), (os.SCHED_OTHER, 0)]
    said = [line for line in capfd.readouterr().err.splitlines() if "left SCHED_FIFO" in line]
    assert len(said) == 1
