"""Task commands at their race: a stop that arrives before its start has begun (issue 26)."""

from __future__ import annotations

import asyncio

from _fixtures_runtime import wait_matching, wait_until

from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import StartTask, StopTask, TaskEvent, encode

KEYS = KeySpace()


class WaitingRunner:
    """Runs until cancelled; counts the tasks whose body began."""

    def __init__(self) -> None:
        self.began = 0

    async def run_task(self, request: StartTask, session) -> None:
        self.began += 1
        await asyncio.Event().wait()


async def test_start_then_stop_at_once_never_locks_the_executor(
        runtime_endpoint, start_runtime, zenoh_peer, collect_messages):
    """Reported: ``cmd/start`` followed at once by ``cmd/stop`` left the executor refusing every
    start ("task is running") until restart. Here the two puts 1,000 times in a row: every task
    is started or cancelled, each ends in ``task_stopped``, and the executor takes the next."""
    runner = WaitingRunner()
    runtime = await start_runtime(runtime_endpoint, nodes=("executor",), clock="fast",
                                  runner=runner)
    executor = next(node for node in runtime.nodes if node.name == "executor")
    session = zenoh_peer(runtime_endpoint)
    events = collect_messages(session, KEYS.event)
    errors = collect_messages(session, KEYS.error)
    start = await wait_matching(session, KEYS.command("start"))
    stop = await wait_matching(session, KEYS.command("stop"))
    rounds = 1000
    for index in range(rounds):
        start.put(encode(StartTask(schema_version=1, object="bowl", deadline=40.0,
                                   task_id=f"r{index}")))
        stop.put(encode(StopTask(schema_version=1)))
        # the next start only once this one has ended (the executor refuses a start while one runs)
        await wait_until(lambda i=index: any(m.task_id == f"r{i}" for m in
                                             events.events("task_stopped")),
                         what=f"task r{index} stopped")
        await wait_until(lambda: executor.session is None, what="executor ready")
    stopped = [m for m in events.events("task_stopped")]
    assert sorted(m.task_id for m in stopped) == sorted(f"r{i}" for i in range(rounds))
    assert all(isinstance(m, TaskEvent) for m in stopped)
    assert errors.messages == []
    # every task either began and was stopped, or was cancelled before it began: both say so
    before = sum(bool(m.detail.get("before_start")) for m in stopped)
    assert before + runner.began == rounds
    # and the executor is ready: a last start runs
    start.put(encode(StartTask(schema_version=1, object="cup_1", deadline=40.0, task_id="last")))
    await wait_until(lambda: any(m.task_id == "last" for m in events.events("task_start")),
                     what="the last task started")
