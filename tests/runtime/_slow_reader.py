"""A subscriber process whose callback stops returning (issue 26's slow reader).

``python _slow_reader.py ENDPOINT KEYEXPR PAUSE_S``: connects to ENDPOINT, subscribes to KEYEXPR,
prints ``ready`` and, at the first sample, blocks its Zenoh callback for PAUSE_S seconds (the
process keeps its link open and reads nothing), then prints ``resumed`` and exits.
"""

from __future__ import annotations

import sys
import threading
import time

import zenoh

from imfo_runtime.runtime.bus import BusConfig, zenoh_config

# A small receive buffer: the kernel stops taking this link's bytes after a few KB, as a reader
# that stopped for minutes would (loopback's default buffers absorb ~40 s of a 100 Hz stream).
RECEIVE_BUFFER_BYTES = 4096


def main() -> None:
    endpoint, key_expr, pause = sys.argv[1], sys.argv[2], float(sys.argv[3])
    config = zenoh_config(BusConfig(listen=(), connect=(endpoint,)))
    config.insert_json5("transport/link/tcp/so_rcvbuf", str(RECEIVE_BUFFER_BYTES))
    session = zenoh.open(config)
    first = threading.Event()

    def on_sample(sample: object) -> None:
        if not first.is_set():
            first.set()
            print("paused", flush=True)
            time.sleep(pause)  # the whole point: this callback does not return

    subscriber = session.declare_subscriber(key_expr, on_sample)
    print("ready", flush=True)
    first.wait()
    time.sleep(pause + 0.5)
    print("resumed", flush=True)
    subscriber.undeclare()
    session.close()


if __name__ == "__main__":
    main()
