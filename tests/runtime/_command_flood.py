"""Send a flood of valid ``cmd/speed`` from another process (issue 26's 10k-in-a-second burst).

``python _command_flood.py ENDPOINT KEY COUNT SECONDS``: connects to ENDPOINT, waits until a
subscriber matches KEY, then puts COUNT speed commands spread evenly over SECONDS (scales
cycling through 0.5 .. 0.99, the last one 0.77), and prints ``sent COUNT in S s``.
"""

from __future__ import annotations

import sys
import time

import zenoh

from imfo_runtime.runtime.bus import BusConfig, open_session

LAST_SCALE = 0.77
BATCHES_PER_SECOND = 100


def main() -> None:
    endpoint, key, count, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    session = open_session(BusConfig(listen=(), connect=(endpoint,)))
    publisher = session.declare_publisher(key, encoding="application/json",
                                          congestion_control=zenoh.CongestionControl.BLOCK,
                                          reliability=zenoh.Reliability.RELIABLE)
    ends = time.monotonic() + 30
    while not publisher.matching_status.matching:
        if time.monotonic() > ends:
            raise SystemExit("no subscriber on " + key)
        time.sleep(0.01)
    print("matched", flush=True)
    batches = max(1, int(seconds * BATCHES_PER_SECOND))
    per_batch = -(-count // batches)
    started = time.monotonic()
    sent = 0
    for batch in range(batches):
        for _ in range(min(per_batch, count - sent)):
            scale = LAST_SCALE if sent == count - 1 else 0.5 + 0.01 * (sent % 50)
            publisher.put(f'{{"schema_version": 1, "speed_scale": {scale}}}')
            sent += 1
        pause = started + (batch + 1) * seconds / batches - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    print(f"sent {sent} in {time.monotonic() - started:.3f} s", flush=True)
    time.sleep(0.5)  # let the last puts leave before the session closes
    session.close()


if __name__ == "__main__":
    main()
