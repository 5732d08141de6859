"""``imfo listen``: print a runtime's messages, pretty (one line each) or as JSON lines.

Samples come through the asyncio bridge (``drop_oldest`` queue): a terminal slower than the
stream drops the oldest lines rather than stalling, and the count of dropped samples is reported
on stderr at exit. SIGINT/SIGTERM end it with status 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from imfo_runtime.runtime.bus import Received, SampleQueue, subscribe_into
from imfo_runtime.runtime.client import Client

__all__ = ["format_line", "listen"]

_SUMMARY_SKIP = {"schema_version", "robot_id", "type", "seq", "sim_time", "wall_time"}


def format_line(key: str, payload: bytes, *, as_json: bool, received: float) -> str:
    """One output line for one sample."""
    try:
        message: Any = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError):
        message = None
    if as_json:
        body = message if message is not None else payload[:200].decode("utf-8", "replace")
        return json.dumps({"key": key, "received": received, "message": body}, separators=(",", ":"))
    if not isinstance(message, dict):
        return f"{key}  <{len(payload)} bytes, not a JSON object>"
    head = f"{key}  {message.get('type', '?')} seq={message.get('seq', '?')}"
    if isinstance(message.get("sim_time"), int | float):
        head += f" sim={message['sim_time']:.3f}"
    parts = [f"{name}={_short(value)}" for name, value in message.items() if name not in _SUMMARY_SKIP]
    return head + "  " + " ".join(parts)


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        if len(value) > 8 or (value and isinstance(value[0], list)):
            return f"[{len(value)} items]"
        return "[" + ",".join(_short(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{_short(v)}" for k, v in list(value.items())[:6]) + (
            ",..." if len(value) > 6 else "") + "}"
    return json.dumps(value) if isinstance(value, str) else str(value)


def listen(*, key_exprs: Sequence[str] = (), as_json: bool = False, count: int | None = None,
           duration_s: float | None = None, connect: Sequence[str] | None = None,
           prefix: str = "imfo", robot_id: str = "jaco1", zenoh_config: Path | None = None,
           out: IO[str] = sys.stdout) -> int:
    """Print messages of ``key_exprs`` (default: all of the robot's keys) until ``count`` lines,
    ``duration_s`` seconds, or SIGINT/SIGTERM; return 0."""
    return asyncio.run(_listen(key_exprs=key_exprs, as_json=as_json, count=count,
                               duration_s=duration_s, connect=connect, prefix=prefix,
                               robot_id=robot_id, zenoh_config=zenoh_config, out=out))


async def _listen(*, key_exprs: Sequence[str], as_json: bool, count: int | None,
                  duration_s: float | None, connect: Sequence[str] | None, prefix: str,
                  robot_id: str, zenoh_config: Path | None, out: IO[str]) -> int:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    client = Client(connect=connect, prefix=prefix, robot_id=robot_id, zenoh_config=zenoh_config)
    selectors = tuple(key_exprs) or (client.keys.everything,)
    queue = SampleQueue(loop=loop, maxsize=4096, policy="drop_oldest")
    subscribers = [subscribe_into(client.session, selector, queue) for selector in selectors]
    printed = 0
    ends = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.is_set() and (count is None or printed < count):
            timeout = 0.1 if ends is None else min(0.1, ends - time.monotonic())
            if timeout <= 0:
                break
            try:
                record: Received = await asyncio.wait_for(queue.get(), timeout)
            except TimeoutError:
                continue
            out.write(format_line(record.key, record.payload, as_json=as_json,
                                  received=record.wall_time) + "\n")
            out.flush()
            printed += 1
    except BrokenPipeError:
        # The reader left (e.g. `| head`): point stdout at /dev/null so the exit flush is quiet.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())
    finally:
        queue.close()
        for subscriber in subscribers:
            with contextlib.suppress(Exception):
                subscriber.undeclare()
        client.close()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
    if queue.dropped:
        print(f"imfo listen: dropped {queue.dropped} samples (output too slow)", file=sys.stderr)
    return 0

