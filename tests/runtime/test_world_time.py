"""A robot restarted between (or during) tasks is detected, and reports use world time
(issue 26: the second task took 36 s but reported actual 10.0 s, lateness 0).

Reproduced on today's code first: after a remote robot's seq and sim_time began again, the
executor's clock stood still (it ignored times lower than the old robot's) until the new robot
caught up, and nothing reported the restart.
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest
from _fixtures_runtime import Collector, wait_until

from imfo_runtime.robot.jaco import HOME_Q
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import JacoState, encode
from imfo_runtime.runtime.world_time import RobotTimeline, follow, world_report

KEYS = KeySpace()


def _run(timeline: RobotTimeline, states):
    out = []
    for seq, sim in states:
        followed = follow(timeline, seq=seq, sim_time=sim)
        timeline = followed.timeline
        out.append(followed)
    return timeline, out


def test_a_restart_is_confirmed_by_the_next_state_and_world_time_carries_on():
    timeline, out = _run(RobotTimeline(), [(0, 0.0), (1, 0.01), (500, 5.0), (0, 0.0), (1, 0.01),
                                           (2, 0.02)])
    assert [f.world_time for f in out[:3]] == [0.0, 0.01, 5.0]
    assert out[3].world_time is None and not out[3].restarted  # not yet confirmed
    assert out[4].restarted and out[4].previous_sim == 5.0
    assert out[4].world_time == pytest.approx(5.01) and out[5].world_time == pytest.approx(5.02)
    assert timeline.restarts == 1 and timeline.offset == 5.0


def test_one_old_state_replayed_alone_is_not_a_restart():
    timeline, out = _run(RobotTimeline(), [(100, 1.0), (101, 1.01), (3, 0.03), (102, 1.02),
                                           (101, 1.01), (103, 1.03)])
    assert not any(f.restarted for f in out) and timeline.restarts == 0
    assert out[2].world_time is None and out[4].world_time is None
    assert out[3].world_time == 1.02 and out[5].world_time == 1.03 and timeline.offset == 0.0


def test_a_task_report_is_in_world_time():
    runner = {"kind": "task_done", "actual_time": 10.0, "lateness": 0.0, "deadline": 25.0}
    report = world_report(runner, world_elapsed=36.0, deadline=25.0)
    assert report["actual_time"] == 36.0 and report["lateness"] == 11.0
    assert report["runner_actual_time"] == 10.0 and runner["actual_time"] == 10.0
    assert world_report(runner, world_elapsed=20.0, deadline=25.0)["lateness"] == 0.0
    other = {"kind": "action_end", "actual_duration": 3.0}
    assert world_report(other, world_elapsed=99.0, deadline=1.0) is other


class RobotStream:
    """A robot stand-in streaming states at 100 Hz from seq 0 / sim_time 0; ``restart()``
    begins both again, as a restarted robot process does."""

    def __init__(self, session) -> None:
        self.session = session
        self.seq = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._stream, daemon=True)
        self.thread.start()

    def restart(self) -> None:
        with self._lock:
            self.seq = 0

    def _stream(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                seq = self.seq
                self.seq += 1
            state = JacoState(schema_version=1, robot_id="jaco1", node="robot", seq=seq,
                              sim_time=round(seq * 0.01, 6), wall_time=time.time(),
                              q=tuple(HOME_Q.tolist()), qd=(0.0,) * 6,
                              q_target=tuple(HOME_Q.tolist()), fingers=(0.15,) * 3,
                              grip_pos=(0.2, -0.25, 0.5), tracking=False)
            self.session.put(KEYS.state, encode(state), encoding="application/json")
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2)


async def test_the_executor_reports_a_restarted_robot_and_its_clock_keeps_running(
        start_runtime, zenoh_peer, runtime_endpoint):
    runtime = await start_runtime(runtime_endpoint, nodes=("planner", "executor"))
    executor = runtime.nodes[-1]
    peer = zenoh_peer(runtime_endpoint)
    events = Collector(peer, KEYS.event)
    robot = RobotStream(peer)
    try:
        await wait_until(lambda: runtime.clock.sim_time > 1.0, timeout=20, what="1 s of states")
        before = runtime.clock.sim_time
        robot.restart()
        await wait_until(lambda: events.events("robot_restarted"), timeout=5,
                         what="robot_restarted")
        restarted = events.events("robot_restarted")[0]
        assert restarted.detail["restarts"] == 1
        assert restarted.detail["previous_sim_time"] >= before - 0.05
        assert restarted.detail["sim_time"] < 0.1
        at_restart = runtime.clock.sim_time
        await asyncio.sleep(0.5)
        advanced = runtime.clock.sim_time - at_restart
        assert advanced > 0.3, f"the executor's clock moved {advanced:.3f} s in 0.5 s"
        assert executor.status_detail()["robot_restarts"] == 1
    finally:
        robot.close()
