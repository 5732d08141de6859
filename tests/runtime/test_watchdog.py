"""The executor's watchdog (issue 26): a task that makes no progress for longer than its plan
allows publishes ``executor_stuck``, fails cleanly (the robot is told to stop) and leaves the
executor ready.

Reproduced on today's code first: against a robot that takes tracks but never finishes them,
the task waited the track's duration + 30 s (TRACK_MARGIN_S) with nothing reported.
"""

from __future__ import annotations

import json
import threading
import time

import pytest
from _fixtures_runtime import Collector, wait_until

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import HOME_Q
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import JacoState, encode
from imfo_runtime.runtime.watchdog import Expectation, overdue, track_allowance

KEYS = KeySpace()


def test_overdue_only_beyond_the_allowance():
    waiting = Expectation("robot to finish t", since=10.0, allowance=3.0)
    assert overdue(waiting, now=13.0) is None
    assert overdue(waiting, now=13.5) == pytest.approx(0.5)
    assert overdue(None, now=1e9) is None


def test_a_scaled_robot_is_allowed_longer():
    assert track_allowance(4.0, speed_scale=1.0, grace=2.0) == 6.0
    assert track_allowance(4.0, speed_scale=0.5, grace=2.0) == 10.0
    with pytest.raises(InputError, match="speed_scale 0 must be in"):
        track_allowance(4.0, speed_scale=0, grace=2.0)
    with pytest.raises(InputError, match="must be >= 0"):
        track_allowance(-1.0, speed_scale=1.0, grace=2.0)


class StalledRobot:
    """A robot stand-in that streams states at 50 Hz and takes tracks without moving."""

    def __init__(self, session) -> None:
        self.session = session
        self.stops: list[dict] = []
        self.tracks: list[dict] = []
        self._stop = threading.Event()
        self.subscriber = session.declare_subscriber(KEYS.commands, self._on_command)
        self.thread = threading.Thread(target=self._stream, daemon=True)
        self.thread.start()

    def _on_command(self, sample) -> None:
        key = str(sample.key_expr)
        body = json.loads(sample.payload.to_bytes())
        (self.stops if key.endswith("/stop") else self.tracks if key.endswith("/track")
         else []).append(body)

    def _stream(self) -> None:
        seq = 0
        while not self._stop.is_set():
            state = JacoState(schema_version=1, robot_id="jaco1", node="robot", seq=seq,
                              sim_time=seq * 0.02, wall_time=time.time(), q=tuple(HOME_Q.tolist()),
                              qd=(0.0,) * 6, q_target=tuple(HOME_Q.tolist()), fingers=(0.15,) * 3,
                              grip_pos=(0.2, -0.25, 0.5), tracking=False, track_id=None,
                              speed_scale=1.0)
            self.session.put(KEYS.state, encode(state), encoding="application/json")
            seq += 1
            time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2)
        self.subscriber.undeclare()


async def test_a_stalled_track_is_reported_stuck_and_the_executor_recovers(
        start_runtime, zenoh_peer, runtime_endpoint):
    runtime = await start_runtime(runtime_endpoint, nodes=("planner", "executor"))
    executor = runtime.nodes[-1]
    executor.watchdog_grace_s = 0.5
    peer = zenoh_peer(runtime_endpoint)
    robot = StalledRobot(peer)
    events = Collector(peer, KEYS.event)
    try:
        await wait_until(lambda: executor._latest_q is not None, timeout=20, what="states")
        from _fixtures_runtime import send_command, wait_matching

        await wait_matching(peer, KEYS.command("start"))  # the executor's gate is reachable

        send_command(peer, KEYS.command("start"),
                     '{"schema_version": 1, "object": "cup_1", "deadline": 6, "task_id": "w1"}')
        await wait_until(lambda: robot.tracks, timeout=30, what="a track sent")
        sent_at = time.monotonic()
        duration = robot.tracks[0]["times"][-1]
        await wait_until(lambda: events.events("executor_stuck"), timeout=duration + 10,
                         what="executor_stuck")
        stuck_after = time.monotonic() - sent_at
        stuck = events.events("executor_stuck")[0]
        assert stuck.task_id == "w1" and stuck.detail["waiting_for"].startswith("robot to finish w1-0")
        assert stuck.detail["allowance"] == pytest.approx(duration + 0.5)
        assert duration + 0.5 - 0.1 <= stuck_after < duration + 0.5 + 1.5, (stuck_after, duration)
        await wait_until(lambda: events.events("task_failed"), what="task_failed")
        assert "executor_stuck" in events.events("task_failed")[0].detail["error"]
        await wait_until(lambda: robot.stops, what="the robot told to stop")
        assert robot.stops[0]["reason"] == "task w1 failed"
        await wait_until(lambda: executor.session is None, what="executor ready")
        assert executor.stuck == 1 and executor.tasks_failed == 1
        executor.check(__import__("imfo_runtime.runtime.messages", fromlist=["StartTask"])
                       .StartTask(schema_version=1, object="cup_1", deadline=6))  # not refused
    finally:
        robot.close()
