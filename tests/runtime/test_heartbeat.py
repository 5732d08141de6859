"""Heartbeats: every node of a runtime process beats on ``heartbeat`` every 50 ms, signed."""

from __future__ import annotations

import asyncio
import time

from imfo_runtime.runtime.messages import HEARTBEAT_PERIOD_S, Heartbeat, decode_message
from tests._fixtures_runtime import free_port, wait_until

SECRET = b"h" * 32


async def test_each_node_beats_every_period_with_its_session(start_runtime, zenoh_peer):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    runtime = await start_runtime(endpoint, nodes=("robot", "executor"), clock="fast",
                                  secret=SECRET)
    peer = zenoh_peer(endpoint)
    beats: list[tuple[float, Heartbeat, bool]] = []
    peer.declare_subscriber(runtime.keys.heartbeat, lambda sample: beats.append(
        (time.monotonic(), decode_message(sample.payload.to_bytes()),
         sample.attachment is not None)))
    await wait_until(lambda: len(beats) >= 2, what="first beats")
    first = len(beats)
    await asyncio.sleep(0.5)
    window = beats[first:]
    for node in ("robot", "executor"):
        mine = [b for _, b, _ in window if b.node == node]
        # 0.5 s at 50 ms: ~10 beats; a loaded machine may be late, never many more
        assert 4 <= len(mine) <= 12, (node, len(mine))
        assert all(b.session == runtime.hub.session_nonce for b in mine)
        assert all(b.period_s == HEARTBEAT_PERIOD_S for b in mine)
        assert all(b.session_started == runtime.hub.session_started for b in mine)
    assert all(signed for _, _, signed in window)
    assert {b.node for _, b, _ in window} == {"robot", "executor"}
    seqs = [b.seq for _, b, _ in window]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # one counter on the key
