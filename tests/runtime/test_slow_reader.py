"""A slow reader slows only itself (issue 26, point 3).

Reported: a subscriber whose callback stopped returning made an honest subscriber see a
5,001 ms gap in ``jaco/state`` and the robot's control loop run 504 steps late. Now the robot
hands states to an outbox drained by its own thread, published with congestion control DROP:
the stalled link loses states, the others do not wait.

The pause is ``IMFO_SLOW_READER_PAUSE_S`` seconds (default 5 s in the CI suite); the issue's
60 s runs as ``@pytest.mark.slow`` and in ``bench/faults.py``.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

import pytest
from _fixtures_runtime import send_command, subprocess_env, wait_until

from imfo_runtime.runtime.keys import KeySpace

KEYS = KeySpace()
SLOW_READER = Path(__file__).with_name("_slow_reader.py")
CI_PAUSE_S = float(os.environ.get("IMFO_SLOW_READER_PAUSE_S", "5"))
MAX_GAP_S = 0.050


def small_send_buffers(tmp_path: Path) -> Path:
    """A Zenoh config whose TCP links have 8 KB kernel send buffers.

    Loopback's autotuned buffers absorb ~40 s of a stalled reader's 100 Hz stream before Zenoh's
    queue fills (a 40 s pause on the old code: a 5,002 ms gap, a 5 s pause: none); with small
    buffers a 5 s pause stalls the link as 60 s does with the defaults.
    """
    path = tmp_path / "small-buffers.json5"
    from imfo_runtime.runtime.bus import TX_QUEUE_BATCHES

    path.write_text('{ transport: { link: { tcp: { so_sndbuf: 8192, so_rcvbuf: 8192 }, '
                    f'tx: {{ queue: {{ size: {{ data: {TX_QUEUE_BATCHES} }} }} }} }} }} }}')
    return path


async def _paused_reader_leaves_others_on_time(start_runtime, zenoh_peer, runtime_endpoint,
                                               pause_s: float, config: Path | None) -> None:
    runtime = await start_runtime(runtime_endpoint, nodes=("robot", "planner", "executor"),
                                  zenoh_config=config)
    robot = runtime.nodes[0]
    arrivals: list[tuple[float, int]] = []

    def on_state(sample: object) -> None:
        import json

        arrivals.append((time.monotonic(), json.loads(sample.payload.to_bytes())["seq"]))  # type: ignore[attr-defined]

    honest = zenoh_peer(runtime_endpoint)
    subscriber = honest.declare_subscriber(KEYS.state, on_state)
    # A task in motion first (its planning and IK are not what is measured), long enough
    # that its first action outlasts the pause.
    send_command(honest, KEYS.command("start"), '{"schema_version": 1, "object": "cup_1", '
                 f'"deadline": {max(25.0, 6 * pause_s + 10)}, "task_id": "p1"}}')
    await wait_until(lambda: robot.motion is not None, timeout=30, what="the task's motion")
    reader = await asyncio.create_subprocess_exec(
        sys.executable, str(SLOW_READER), runtime_endpoint, "imfo/**", str(pause_s),
        stdout=asyncio.subprocess.PIPE, env=subprocess_env())
    try:
        assert reader.stdout is not None
        assert (await asyncio.wait_for(reader.stdout.readline(), 60)).strip() == b"ready"
        assert (await asyncio.wait_for(reader.stdout.readline(), 30)).strip() == b"paused"
        late_before = robot.late_steps
        arrivals.clear()
        events_before = runtime.hub.outbox.sent_reliable
        # events meanwhile (speed_changed, each BLOCKing on the stalled link): states must not wait
        for _ in range(int(pause_s)):
            send_command(honest, KEYS.command("speed"), '{"schema_version": 1, "speed_scale": 1.0}')
            await asyncio.sleep(1.0)
        await asyncio.sleep(pause_s - int(pause_s))
        window = list(arrivals)
        late = robot.late_steps - late_before
        await asyncio.wait_for(reader.wait(), pause_s + 30)
    finally:
        subscriber.undeclare()
        if reader.returncode is None:
            reader.kill()
            await reader.wait()
    assert len(window) >= 0.9 * 100 * pause_s, f"{len(window)} states in {pause_s:g} s"
    times = [t for t, _ in window]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    seqs = [s for _, s in window]
    missing = seqs[-1] - seqs[0] + 1 - len(seqs)
    assert missing == 0, (f"the honest subscriber lost {missing} states (outbox dropped "
                          f"{runtime.hub.outbox.dropped_states})")
    assert max(gaps) <= MAX_GAP_S, f"largest gap {1000 * max(gaps):.1f} ms while a reader paused"
    assert late == 0, f"{late} control steps late while a reader paused"
    executor = runtime.nodes[-1]
    assert executor.session is not None and executor.session.task_id == "p1", "the task ended"
    assert runtime.hub.outbox.sent_reliable > events_before, "no event was sent meanwhile"


async def test_a_paused_subscriber_leaves_the_others_stream_and_the_control_loop_on_time(
        start_runtime, zenoh_peer, runtime_endpoint, tmp_path):
    await _paused_reader_leaves_others_on_time(start_runtime, zenoh_peer, runtime_endpoint,
                                               CI_PAUSE_S, small_send_buffers(tmp_path))


@pytest.mark.slow
async def test_a_subscriber_paused_60_s_leaves_the_others_on_time(
        start_runtime, zenoh_peer, runtime_endpoint):
    await _paused_reader_leaves_others_on_time(start_runtime, zenoh_peer, runtime_endpoint, 60.0,
                                               None)
