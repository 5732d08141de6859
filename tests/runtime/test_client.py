"""The client reaches the node that takes a command, not just any runtime (issue 26: a start
sent in a split launch before the peers met was dropped by the robot's process, and the task
never began)."""

from __future__ import annotations

import asyncio

import pytest
from _fixtures_runtime import free_port, wait_until

from imfo_runtime.runtime import Client, wait_for_consumer
from imfo_runtime.runtime.keys import KeySpace

SECRET = b"client-consumer-test-secret-32b!"
KEYS = KeySpace()


async def test_a_start_with_no_executor_reachable_is_refused_not_reported_sent(start_runtime):
    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    await start_runtime(robot_endpoint, nodes=("robot",), clock="fast", secret=SECRET)

    def send() -> None:
        with Client(connect=robot_endpoint) as client:
            # The robot's own process subscribes only the verbs its node takes: start is not one.
            client.send("start", {"object": "cup_2", "deadline": 30}, match_timeout_s=0.5)

    with pytest.raises(TimeoutError, match=r"no runtime node takes cmd/start at tcp/127\.0\.0\.1"):
        await asyncio.to_thread(send)
    with Client(connect=robot_endpoint) as client:  # the robot's own verbs are taken at once
        assert await asyncio.to_thread(wait_for_consumer, client.session, KEYS, "track",
                                       timeout_s=5.0)
        assert not await asyncio.to_thread(wait_for_consumer, client.session, KEYS, "deadline",
                                           timeout_s=0.3)


async def test_a_start_sent_while_the_executor_joins_reaches_it(start_runtime, collect_messages):
    """The executor's process starts after the sender has reached the robot's: the send waits
    for it and the task begins."""
    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    await start_runtime(robot_endpoint, nodes=("robot",), clock="fast", secret=SECRET)
    executor_endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Client(connect=robot_endpoint) as client:
        seen = collect_messages(client.session, KEYS.event)
        sending = asyncio.create_task(asyncio.to_thread(
            client.send, "start", {"object": "cup_2", "deadline": 30, "task_id": "late"},
            match_timeout_s=20.0))
        await asyncio.sleep(0.5)
        assert not sending.done()  # nobody takes start yet: the client waits
        runtime = await start_runtime(executor_endpoint, nodes=("planner", "executor"),
                                      clock="fast", connect=(robot_endpoint,), secret=SECRET)
        outcome = await sending
        assert outcome.ok, outcome.error
        await wait_until(lambda: seen.events("task_start"), timeout=30,
                         what="the late executor's task_start")
        assert seen.events("task_start")[0].task_id == "late"
        assert runtime.nodes[-1].name == "executor"


async def test_status_of_a_named_node_waits_for_its_process(start_runtime):
    """A fresh client's status query reached only the process it connected to; asked for the
    executor, it waits for the executor's token (the bench's replay row lost its figures so)."""
    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    await start_runtime(robot_endpoint, nodes=("robot",), clock="fast", secret=SECRET)
    with Client(connect=robot_endpoint) as client:
        alone = await asyncio.to_thread(client.status, timeout_s=0.5, nodes=("executor",))
        assert [report.node for report in alone] == ["robot"]  # waited 0.5 s, then asked
        await start_runtime(f"tcp/127.0.0.1:{free_port()}", nodes=("planner", "executor"),
                            clock="fast", connect=(robot_endpoint,), secret=SECRET)
    with Client(connect=robot_endpoint) as client:
        reports = await asyncio.to_thread(client.status, timeout_s=20.0, nodes=("executor",))
        assert "executor" in {report.node for report in reports}
