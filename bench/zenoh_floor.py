"""Zenoh's own latency floor on loopback, measured the way zenoh's ``z_ping``/``z_pong`` examples do.

Two processes on ``tcp/127.0.0.1`` (multicast scouting off, shared memory off): *pong* declares a
callback subscriber on ``bench/floor/ping`` whose only work is to put the received payload back on
``bench/floor/pong``; *ping* puts a payload on ``bench/floor/ping`` and blocks on its subscriber's
FIFO channel (``recv``) for the echo. Both publishers are reliable, ``express=True`` (no
batching) with congestion control BLOCK. One-way latency = round trip / 2, timed with
``time.perf_counter`` on the ping side only (no cross-process clocks, no JSON on the hot path,
payload bytes built once).

Each case is ``(payload bytes, period s, samples)``: period 0 sends back to back after the
previous echo (zenoh's example), period > 0 sends one ping per period on an absolute schedule,
so every round trip starts from idle threads like a 100 Hz state stream does.

    .venv/bin/python bench/zenoh_floor.py              # 64 B and 1 KiB, back to back and 100 Hz

Used by ``bench/runtime.py``; prints one JSON object and a short table when run alone.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime.errors import InputError  # noqa: E402

_CONFIG = r"""
import json, sys, time, zenoh
def open_session(listen, connect):
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("transport/shared_memory/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(config)
def publisher(session, key):
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     express=True, reliability=zenoh.Reliability.RELIABLE)
"""

# pong: listens on argv[1]; echoes every ping until stdin closes.
PONG = _CONFIG + r"""
session = open_session([sys.argv[1]], [])
pong = publisher(session, "bench/floor/pong")
ping = session.declare_subscriber("bench/floor/ping", lambda sample: pong.put(sample.payload))
print("ready", flush=True)
sys.stdin.read()
ping.undeclare()
session.close()
"""

# ping: connects to argv[1]; argv[2] = JSON {"warmup_s": w, "cases": [[bytes, period, n], ...]};
# prints {"rtt_s": [[rtt, ...] per case]} (or {"error": ...}).
PING = _CONFIG + r"""
spec = json.loads(sys.argv[2])
session = open_session([], [sys.argv[1]])
echoes = session.declare_subscriber("bench/floor/pong")
ping = publisher(session, "bench/floor/ping")
deadline = time.monotonic() + 20.0
while True:  # until pong's subscriber is known and one echo came back
    ping.put(b"hello")
    wait_until = time.monotonic() + 0.2
    while echoes.try_recv() is None and time.monotonic() < wait_until:
        time.sleep(0.002)
    if time.monotonic() < wait_until:
        break
    if time.monotonic() > deadline:
        print(json.dumps({"error": "no echo from pong in 20 s"}), flush=True)
        sys.exit(1)
time.sleep(0.2)
while echoes.try_recv() is not None:  # late echoes of the handshake
    pass
results = []
for size, period, samples in spec["cases"]:
    data = bytes(i % 251 for i in range(int(size)))
    warm_end = time.monotonic() + spec["warmup_s"]
    while time.monotonic() < warm_end:
        ping.put(data)
        echoes.recv()
    rtts = []
    clock = time.perf_counter
    next_send = clock()
    for _ in range(int(samples)):
        if period > 0:
            next_send += period
            delay = next_send - clock()
            if delay > 0:
                time.sleep(delay)
        sent = clock()
        ping.put(data)
        echoes.recv()
        rtts.append(clock() - sent)
    results.append(rtts)
print(json.dumps({"rtt_s": results}), flush=True)
ping.undeclare()
echoes.undeclare()
session.close()
"""


def free_endpoint() -> str:
    """A free loopback TCP endpoint (``tcp/127.0.0.1:PORT``)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def one_way(rtt_s: list[float]) -> dict[str, Any]:
    """Percentiles of the one-way latency (round trip / 2) in ms.

    Args:
        rtt_s: round trips in seconds, one per ping.

    Returns:
        ``samples``, ``min_ms``, ``p50_ms``, ``p99_ms``, ``max_ms`` (one-way, ms).
    """
    if not rtt_s:
        raise RuntimeError("no round trips measured")
    latency_ms = np.asarray(rtt_s, dtype=np.float64) * 1e3 / 2.0
    return {
        "samples": int(latency_ms.size),
        "min_ms": round(float(latency_ms.min()), 4),
        "p50_ms": round(float(np.percentile(latency_ms, 50)), 4),
        "p99_ms": round(float(np.percentile(latency_ms, 99)), 4),
        "max_ms": round(float(latency_ms.max()), 4),
    }


def ping_pong(cases: list[tuple[int, float, int]], *, warmup_s: float = 1.0,
              timeout_s: float = 120.0) -> list[dict[str, Any]]:
    """Run the ping/pong pair once over all cases (one pong process, one ping process).

    Args:
        cases: ``(payload bytes >= 1, period s >= 0 (0 = back to back), samples >= 1)`` each.
        warmup_s: back-to-back round trips before each case's measurement (s, >= 0).
        timeout_s: give up (subprocess.TimeoutExpired) when the ping process has not finished.

    Returns:
        Per case: ``payload_bytes``, ``period_s``, ``paced_hz`` (0 back to back) and the
        one-way figures of :func:`one_way`.

    Raises:
        InputError: a case out of range or a negative ``warmup_s``.
    """
    if warmup_s < 0:
        raise InputError(f"ping_pong warmup_s = {warmup_s!r}: allowed >= 0")
    for size, period, samples in cases:
        if int(size) < 1 or period < 0 or int(samples) < 1:
            raise InputError(f"ping_pong case (bytes, period, samples) = {(size, period, samples)}: "
                             "allowed bytes >= 1, period >= 0, samples >= 1")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    endpoint = free_endpoint()
    pong = subprocess.Popen([sys.executable, "-c", PONG, endpoint], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=ROOT)
    try:
        line = pong.stdout.readline()
        if "ready" not in line:
            raise RuntimeError(f"pong did not start: {line}{pong.stderr.read()}")
        threading.Thread(target=pong.stderr.read, daemon=True).start()
        spec = json.dumps({"warmup_s": warmup_s, "cases": [list(case) for case in cases]})
        ping = subprocess.run([sys.executable, "-c", PING, endpoint, spec], capture_output=True,
                              text=True, env=env, cwd=ROOT, timeout=timeout_s)
        lines = ping.stdout.strip().splitlines()
        reply = json.loads(lines[-1]) if lines else {"error": ping.stderr[-2000:]}
        if "error" in reply:
            raise RuntimeError(f"ping failed: {reply['error']}")
    finally:
        pong.stdin.close()
        try:
            pong.wait(10)
        except subprocess.TimeoutExpired:
            pong.kill()
    return [{"payload_bytes": int(size), "period_s": period,
             "paced_hz": round(1.0 / period, 3) if period > 0 else 0.0, **one_way(rtts)}
            for (size, period, _), rtts in zip(cases, reply["rtt_s"], strict=True)]


def floor_cases(sizes: list[int], rate: float, seconds: float,
                back_to_back: int = 2000) -> list[tuple[int, float, int]]:
    """The floor's cases: each size back to back, then paced.

    Args:
        sizes: payload bytes, one pair of cases each.
        rate: the paced case's rate (Hz).
        seconds: the paced case's length (s).
        back_to_back: round trips of the back-to-back case.

    Returns:
        ``(bytes, period s, samples)`` cases for :func:`ping_pong`.
    """
    paced = max(1, int(round(rate * seconds)))
    return [case for size in sizes for case in ((size, 0.0, back_to_back), (size, 1.0 / rate, paced))]


def print_table(rows: list[dict[str, Any]]) -> None:
    """Print a short table.

    Args:
        rows: :func:`ping_pong` rows.
    """
    print(f"{'ping-pong':<22} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'samples':>8}")
    for row in rows:
        label = f"{row['payload_bytes']} B " + (f"{row['paced_hz']:g} Hz" if row["paced_hz"]
                                                else "back-to-back")
        print(f"{label:<22} {row['p50_ms']:8.3f} {row['p99_ms']:8.3f} {row['max_ms']:8.3f} "
              f"{row['samples']:8d}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 1024], help="payload bytes")
    parser.add_argument("--rate", type=float, default=100.0, help="paced cases' rate (Hz)")
    parser.add_argument("--seconds", type=float, default=5.0, help="paced cases' length (s)")
    args = parser.parse_args()
    if min(args.sizes) < 1 or args.rate <= 0 or args.seconds <= 0:
        parser.error("--sizes >= 1, --rate > 0, --seconds > 0")
    load = os.getloadavg()[0]
    rows = ping_pong(floor_cases(args.sizes, args.rate, args.seconds))
    print(json.dumps({"bench": "zenoh_floor", "load_avg_1min_start": load, "cases": rows,
                      "load_avg_1min_end": os.getloadavg()[0]}, indent=2))
    print()
    print_table(rows)


if __name__ == "__main__":
    main()
