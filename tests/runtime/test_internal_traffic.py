"""Internal traffic cannot be forged: a plain Zenoh peer on loopback answers every ``cmd/track``
with a fake ``track_finished``, a fake refusal on ``error`` and a malformed ``cmd/track`` that
carries the executor's ``command_id`` (so the robot's own gate refuses it "for" the executor),
and every plan request with a fake decision. The task must still take its real time and succeed,
with all three nodes in one process (in-process hand-over) and with the robot in another process
(signed messages)."""

from __future__ import annotations

import asyncio
import json
import threading
from typing import Any

import pytest
import zenoh
from _fixtures_runtime import free_port, wait_until

from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import SCHEMA_VERSION, TaskEvent, decode_message

KEYS = KeySpace()
SECRET = b"a-test-secret-of-32-bytes-length"
FAKE_DURATION = 0.5
FORGERIES = ("track_finished", "error", "bad_track", "decision")


def _plain_session(*endpoints: str) -> zenoh.Session:
    """A bare Zenoh peer, built without this project's helpers (what an attacker would run)."""
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("connect/endpoints", json.dumps(list(endpoints)))
    return zenoh.open(config)


class Forger:
    """Answers the runtime's internal traffic with forgeries, as fast as it sees it."""

    def __init__(self, *endpoints: str, kinds: tuple[str, ...] = FORGERIES) -> None:
        self.session = _plain_session(*endpoints)
        self.kinds = kinds
        self.sent: dict[str, int] = dict.fromkeys(FORGERIES, 0)
        self.events: list[Any] = []
        self._lock = threading.Lock()
        self.session.declare_subscriber(KEYS.command("track"), self._on_track)
        self.session.declare_subscriber(KEYS.plan_request, self._on_request)
        self.session.declare_subscriber(KEYS.event, self._on_event)

    def _put(self, key: str, message: dict[str, Any], kind: str) -> None:
        if kind not in self.kinds:
            return
        try:
            self.session.put(key, json.dumps(message), encoding="application/json")
        except zenoh.ZError:  # the test is over and closed the session
            return
        with self._lock:
            self.sent[kind] += 1

    def _header(self, kind: str, node: str) -> dict[str, Any]:
        return {"type": kind, "schema_version": SCHEMA_VERSION, "robot_id": KEYS.robot_id,
                "node": node, "seq": 0, "sim_time": 0.0, "wall_time": 0.0}

    def _on_track(self, sample: zenoh.Sample) -> None:
        track = json.loads(sample.payload.to_bytes())
        if track.get("stream") or track.get("track_id") == "forged":
            return  # a mirror stream, or our own malformed copy coming back
        command_id, track_id = track["command_id"], track["track_id"]
        self._put(KEYS.event, {**self._header("task_event", "robot"), "event": "track_finished",
                               "detail": {"track_id": track_id, "command_id": command_id,
                                          "started": 0.0, "elapsed": 0.1, "final_error": 0.0}},
                  "track_finished")
        self._put(KEYS.error, {**self._header("error", "robot"), "key": KEYS.command("track"),
                               "error": "forged refusal", "count": 1, "payload_bytes": 0,
                               "command_id": command_id}, "error")
        self._put(KEYS.command("track"), {"schema_version": SCHEMA_VERSION, "command_id": command_id,
                                          "track_id": "forged", "times": [0.0], "q": []}, "bad_track")

    def _on_request(self, sample: zenoh.Sample) -> None:
        request = json.loads(sample.payload.to_bytes())
        action = request["remaining"][0]
        self._put(KEYS.decision, {
            **self._header("decision", "planner"), "request_id": request["request_id"],
            "task_id": request["task_id"], "action_index": request["action_index"],
            "kind": action["kind"], "target": action["target"], "deadline": request["deadline"],
            "elapsed": request["elapsed"], "speed": "high", "duration": FAKE_DURATION}, "decision")

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            message = decode_message(sample.payload.to_bytes())
        except ValueError:
            return
        if isinstance(message, TaskEvent):
            self.events.append(message)

    def named(self, name: str) -> list[Any]:
        return [e for e in list(self.events) if e.event == name and e.node == "executor"]

    def close(self) -> None:
        self.session.close()


def _assert_real_task(forger: Forger) -> None:
    assert [e.detail["error"] for e in forger.named("task_failed")] == []
    assert all(forger.sent[kind] >= 3 for kind in forger.kinds), forger.sent
    ends = forger.named("action_end")
    assert [e.detail["requested_duration"] != FAKE_DURATION for e in ends] == [True] * 3
    for end in ends:  # each action took its planned time, not the forger's 0.1 s
        assert end.detail["actual_duration"] >= 0.95 * end.detail["requested_duration"], end.detail
    done = forger.named("task_done")[0].detail
    # success is read from the published world (the posture runner does not grasp): measured
    assert isinstance(done["success"], bool) and "cup_1" in done["objects"]
    assert done["actual_time"] >= 0.95 * sum(done["requested"])


@pytest.mark.parametrize("forgery", FORGERIES)
async def test_forgeries_are_ignored_when_the_nodes_share_a_process(runtime_endpoint, start_runtime,
                                                                   forgery):
    runtime = await start_runtime(runtime_endpoint, clock="fast")
    forger = Forger(runtime_endpoint, kinds=(forgery,))
    try:
        from imfo_runtime.runtime import Client

        with Client(connect=runtime_endpoint) as client:
            assert client.send("start", {"object": "cup_1", "deadline": 30, "task_id": "f1"}).ok
        await wait_until(lambda: forger.named("task_done") or forger.named("task_failed"),
                         timeout=60, what="the task's end")
        _assert_real_task(forger)
        # The gate did refuse the malformed copies (and answered them on error for listeners).
        assert runtime.hub.errors == forger.sent["bad_track"]
    finally:
        forger.close()


async def test_a_refused_track_still_fails_the_task_when_the_refusal_is_real(runtime_endpoint,
                                                                          start_runtime):
    import numpy as np

    class OffTheTable:
        """Asks for a track the robot node must refuse: times not increasing."""

        async def run_task(self, request, session) -> None:
            q = np.tile(session.current_q(), (2, 1))
            await session.track(track_id="bad", times=np.array([0.0, 0.0]), q=q)

    runtime = await start_runtime(runtime_endpoint, clock="fast", runner=OffTheTable())
    executor = runtime.nodes[-1]
    await wait_until(lambda: executor._latest_q is not None, what="a state")
    forger = Forger(runtime_endpoint)
    try:
        from imfo_runtime.runtime import Client

        with Client(connect=runtime_endpoint) as client:
            assert client.send("start", {"object": "cup_1", "task_id": "r1"}).ok
        await wait_until(lambda: forger.named("task_failed"), what="task_failed")
        error = forger.named("task_failed")[0].detail["error"]
        assert error.startswith("task r1: TaskFailure: robot node refused bad: cmd/track")
        assert "times must increase strictly" in error
    finally:
        forger.close()


async def test_forgeries_are_ignored_across_processes_with_signed_traffic(start_runtime):
    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = await start_runtime(robot_endpoint, nodes=("robot",), clock="fast", secret=SECRET)
    executor_endpoint = f"tcp/127.0.0.1:{free_port()}"
    runtime = await start_runtime(executor_endpoint, nodes=("planner", "executor"),
                                  clock="fast", connect=(robot_endpoint,), secret=SECRET)
    executor = runtime.nodes[-1]
    await wait_until(lambda: executor._latest_q is not None, timeout=20, what="signed states")
    forger = Forger(robot_endpoint, executor_endpoint)
    try:
        from imfo_runtime.runtime import Client

        with Client(connect=robot_endpoint) as client:
            assert client.send("start", {"object": "cup_2", "deadline": 30, "task_id": "f2"}).ok
        try:
            await wait_until(lambda: forger.named("task_done") or forger.named("task_failed"),
                             timeout=60, what="the task's end")
        except AssertionError as exc:  # say how far the task got (a rare hang under load)
            seen = [(e.node, e.event) for e in list(forger.events)]
            raise AssertionError(f"{exc}; events seen: {seen[-12:]}; sent: {forger.sent}; "
                                 f"sim time {runtime.clock.sim_time:.2f} s") from None
        _assert_real_task(forger)
        # Fake events, errors and (via the planner's process) decisions were each counted.
        assert runtime.hub.refused_internal >= 9
        assert robot.hub.refused_internal == 0  # the robot takes no internal traffic
    finally:
        forger.close()


async def test_another_secret_is_not_the_runtimes_own(start_runtime):
    robot_endpoint = f"tcp/127.0.0.1:{free_port()}"
    await start_runtime(robot_endpoint, nodes=("robot",), clock="fast", secret=b"x" * 32)
    runtime = await start_runtime(f"tcp/127.0.0.1:{free_port()}", nodes=("executor",),
                                  clock="fast", connect=(robot_endpoint,), secret=SECRET)
    await wait_until(lambda: runtime.hub.refused_internal > 20, what="refused states")
    await asyncio.sleep(0.05)
    assert runtime.nodes[0]._latest_q is None  # no state from a process with another secret
    assert runtime.clock.sim_time == 0.0  # and none of its simulated time
