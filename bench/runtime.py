"""Runtime benchmark: JACO state stream latency/loss to another process, and unpaced sim speed.

For each rate (100 Hz, like Kinova's driver, and 500 Hz) the robot node runs paced to real time
for ``--seconds`` (default 60) while a plain Zenoh subscriber in another process stamps each
state on arrival; one-way latency = arrival wall time - the message's ``wall_time`` (same
machine clock). Side by side, in the same run, a raw Zenoh publisher sends a JSON payload of the
same size at the same rate (the transport's floor). Lost = states published in the window that
never arrived. Then the robot node runs unpaced (``--fast``) for ``--sim-seconds`` and reports
the real-time factor. Prints JSON, then a table.

    .venv/bin/python bench/runtime.py                  # 60 s per rate (about 4.5 minutes)
    .venv/bin/python bench/runtime.py --seconds 10     # shorter
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime.runtime import BusConfig, Runtime, RuntimeConfig, open_session  # noqa: E402
from imfo_runtime.runtime.keys import KeySpace  # noqa: E402

TARGETS = {"p50_ms": 0.5, "p99_ms": 2.0, "lost": 0, "realtime_factor": 10.0}
DONE_KEY = "bench/done"

# The subscriber process: plain Zenoh, stamps arrival first, parses afterwards.
SUBSCRIBER = r"""
import json, sys, threading, time, zenoh
endpoint, key = sys.argv[1], sys.argv[2]
config = zenoh.Config()
config.insert_json5("scouting/multicast/enabled", "false")
config.insert_json5("connect/endpoints", json.dumps([endpoint]))
session = zenoh.open(config)
arrivals, done = [], threading.Event()
last = {}
def on_state(sample):
    now = time.time()
    arrivals.append((now, sample.payload.to_bytes()))
def on_done(sample):
    last.update(json.loads(sample.payload.to_bytes()))
    done.set()
subscriber = session.declare_subscriber(key, on_state)
finisher = session.declare_subscriber("bench/done", on_done)
print("ready", flush=True)
done.wait()
time.sleep(0.5)
rows = []
for now, payload in arrivals:
    message = json.loads(payload)
    rows.append([message["seq"], message["wall_time"], now])
print(json.dumps(rows))
session.close()
"""


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def start_subscriber(endpoint: str, key: str) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, endpoint, key],
                               stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready"
    return process


def summarize(rows: list[list[float]], first_seq: int, last_seq: int) -> dict[str, float]:
    window = [r for r in rows if first_seq <= r[0] <= last_seq]
    latency_ms = np.array([(now - sent) * 1e3 for _, sent, now in window])
    received = {int(seq) for seq, _, _ in window}
    expected = last_seq - first_seq + 1
    return {
        "published": expected,
        "received": len(received),
        "lost": expected - len(received),
        "p50_ms": float(np.percentile(latency_ms, 50)),
        "p99_ms": float(np.percentile(latency_ms, 99)),
        "max_ms": float(latency_ms.max()),
    }


async def runtime_stream(rate: float, seconds: float) -> dict[str, float]:
    """The robot node, paced, to a subscriber process."""
    endpoint = free_endpoint()
    keys = KeySpace()
    runtime = Runtime(RuntimeConfig(nodes=("robot",), listen=(endpoint,), rate_hz=rate))
    await runtime.start()
    subscriber = start_subscriber(endpoint, keys.state)
    try:
        publisher = runtime.hub.publisher("state")
        while not publisher._publisher.matching_status.matching:
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.2)
        first = publisher.published
        await asyncio.sleep(seconds)
        last = publisher.published - 1
        late_steps = runtime.nodes[0].late_steps
        runtime.session.put(DONE_KEY, json.dumps({"last": last}))
        rows = json.loads(subscriber.communicate(timeout=60)[0])
    finally:
        await runtime.stop()
    result = summarize(rows, first, last)
    result["late_steps"] = late_steps
    return result


def raw_stream(rate: float, seconds: float, payload_size: int) -> dict[str, float]:
    """A raw Zenoh publisher of same-size JSON at the same rate (the transport's floor)."""
    import zenoh

    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=(endpoint,), connect=()))
    publisher = session.declare_publisher("bench/raw", encoding=zenoh.Encoding.APPLICATION_JSON,
                                          congestion_control=zenoh.CongestionControl.BLOCK,
                                          express=True)
    subscriber = start_subscriber(endpoint, "bench/raw")
    while not publisher.matching_status.matching:
        time.sleep(0.01)
    time.sleep(0.2)
    padding = "x" * max(0, payload_size - 60)
    period, start, seq = 1.0 / rate, time.monotonic(), 0
    total = int(round(seconds * rate))
    while seq < total:
        delay = start + seq * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publisher.put(json.dumps({"seq": seq, "wall_time": time.time(), "pad": padding}))
        seq += 1
    session.put(DONE_KEY, json.dumps({"last": total - 1}))
    rows = json.loads(subscriber.communicate(timeout=60)[0])
    session.close()
    return summarize(rows, 0, total - 1)


async def unpaced(rate: float, sim_seconds: float) -> dict[str, float]:
    """The robot node unpaced: simulated seconds per wall second."""
    runtime = Runtime(RuntimeConfig(nodes=("robot",), listen=(free_endpoint(),), clock="fast",
                                    rate_hz=rate, run_for=sim_seconds))
    await runtime.start()
    started = time.perf_counter()
    await runtime.wait()
    wall = time.perf_counter() - started
    sim = runtime.clock.sim_time
    await runtime.stop()
    return {"sim_seconds": sim, "wall_seconds": wall, "realtime_factor": sim / wall,
            "steps_per_second": sim * rate / wall}


def state_payload_size() -> int:
    from imfo_runtime.runtime.messages import JacoState, encode

    state = JacoState(robot_id="jaco1", node="robot", seq=123456, sim_time=1234.56,
                      wall_time=time.time(), q=(4.8046999999,) * 6, qd=(1e-13,) * 6,
                      q_target=(4.8046999999,) * 6, fingers=(0.15,) * 3,
                      grip_pos=(0.2118, -0.2563, 0.5072), tracking=False)
    return len(encode(state))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="stream duration per rate")
    parser.add_argument("--sim-seconds", type=float, default=60.0, help="unpaced simulated seconds")
    parser.add_argument("--rates", default="100,500", help="comma-separated rates in Hz")
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    size = state_payload_size()
    report: dict[str, object] = {"seconds": args.seconds, "payload_bytes": size, "targets": TARGETS,
                                 "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
                                 "stream": {}, "unpaced": {}}
    for rate in rates:
        raw = raw_stream(rate, args.seconds, size)
        ours = asyncio.run(runtime_stream(rate, args.seconds))
        report["stream"][f"{rate:g}"] = {"runtime": ours, "raw_zenoh": raw}  # type: ignore[index]
    for rate in rates:
        report["unpaced"][f"{rate:g}"] = asyncio.run(unpaced(rate, args.sim_seconds))  # type: ignore[index]
    report["load_avg_1min_end"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))
    print()
    print(f"state stream, {args.seconds:g} s per rate, {size}-byte JSON, subscriber in another process")
    print(f"{'rate':>6} {'source':<10} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'lost':>6} {'received':>9}")
    for rate, pair in report["stream"].items():  # type: ignore[union-attr]
        for name, row in (("runtime", pair["runtime"]), ("raw zenoh", pair["raw_zenoh"])):
            print(f"{rate:>6} {name:<10} {row['p50_ms']:8.3f} {row['p99_ms']:8.3f} "
                  f"{row['max_ms']:8.3f} {row['lost']:6d} {row['received']:9d}")
    print(f"targets: p50 <= {TARGETS['p50_ms']} ms, p99 <= {TARGETS['p99_ms']} ms, lost = 0")
    print()
    print(f"{'rate':>6} {'unpaced sim s':>14} {'wall s':>8} {'x real time':>12}  (target >= 10x)")
    for rate, row in report["unpaced"].items():  # type: ignore[union-attr]
        print(f"{rate:>6} {row['sim_seconds']:14.1f} {row['wall_seconds']:8.2f} {row['realtime_factor']:12.1f}")


if __name__ == "__main__":
    main()
