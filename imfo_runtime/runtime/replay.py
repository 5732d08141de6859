"""Replaying a recording: its bus messages put on Zenoh again, in order, at their recorded spacing.

:func:`load_replay` reads the channels an :class:`~.recording.McapSink` wrote from the bus
(channel metadata ``imfo.source`` = ``bus``; the Foxglove views are derived, not replayed) in
log-time order (ties in the order they were recorded); commands (``cmd/*``) are left out unless
asked for, so replaying next to a live runtime does not drive its arm. :func:`replay` puts each
payload, byte for byte, with encoding ``application/json``, when ``(log_time - first log_time) /
speed`` has passed since the first; it sleeps until each message's time on the monotonic clock
(absolute targets, so delays do not add up) and returns the time each put was made.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any, NamedTuple

import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

from imfo_runtime.errors import InputError

__all__ = ["MAX_SPEED", "ReplayEntry", "ReplayReport", "check_speed", "load_replay", "replay"]

MAX_SPEED = 1000.0


class ReplayEntry(NamedTuple):
    """One message to put again: its key, payload and recorded log time (ns)."""

    key: str
    payload: bytes
    log_time_ns: int


class ReplayReport(NamedTuple):
    """What a replay did: for each entry, when it was put (monotonic ns)."""

    sent_ns: tuple[int, ...]
    matched: bool
    """A subscriber matched some replayed key before the first put."""


def check_speed(speed: float) -> float:
    """``speed`` if it is a finite number in (0, :data:`MAX_SPEED`].

    Raises:
        InputError: otherwise (one line naming the value).
    """
    if not (isinstance(speed, int | float) and math.isfinite(speed) and 0 < speed <= MAX_SPEED):
        raise InputError(f"--speed {speed!r}: must be a number > 0 and <= {MAX_SPEED:g} "
                         "(1 = recorded pace, 2 = twice as fast)")
    return float(speed)


def load_replay(path: str | Path, *, include_commands: bool = False) -> tuple[ReplayEntry, ...]:
    """The bus messages of an MCAP recording, in log-time order.

    Args:
        path: an MCAP file written by ``imfo record`` or ``imfo runtime --record``.
        include_commands: keep ``cmd/*`` keys too.

    Raises:
        InputError: the file is missing or not a readable MCAP file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"recording {str(path)!r} does not exist or is not a file")
    entries: list[tuple[int, int, ReplayEntry]] = []
    try:
        with open(path, "rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                if channel.metadata.get("imfo.source") != "bus":
                    continue
                if not include_commands and "/cmd/" in channel.topic + "/":
                    continue
                entries.append((message.log_time, message.sequence,
                                ReplayEntry(channel.topic, bytes(message.data), message.log_time)))
    except (McapError, ValueError, EOFError) as exc:
        raise InputError(f"recording {str(path)!r} is not a readable MCAP file: "
                         f"{str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}"
                         ) from None
    entries.sort(key=lambda item: (item[0], item[1]))
    return tuple(entry for _, _, entry in entries)


def replay(entries: Sequence[ReplayEntry], *, session: zenoh.Session, speed: float = 1.0,
           match_timeout_s: float = 3.0, stop: threading.Event | None = None,
           clock: Callable[[], int] = time.monotonic_ns, announce: IO[str] | None = None
           ) -> ReplayReport:
    """Put ``entries`` on the bus at their recorded spacing divided by ``speed``.

    Args:
        entries: from :func:`load_replay`.
        session: an open session (connected to the runtime's bus or a listener).
        speed: 1 = recorded pace; 2 = twice as fast.
        match_timeout_s: how long to wait for a subscriber before the first put (the replay
            goes on without one, with a line on ``announce``).
        stop: set it to end the replay early.
        clock: monotonic time in ns.
        announce: where notes go (default stderr).

    Returns:
        When each entry was put (fewer when stopped).
    """
    speed = check_speed(speed)
    publishers: dict[str, Any] = {}
    for entry in entries:
        if entry.key not in publishers:
            publishers[entry.key] = session.declare_publisher(
                entry.key, encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=True)
    stream = announce or sys.stderr
    ends = time.monotonic() + match_timeout_s
    matched = False
    while publishers and time.monotonic() < ends:
        if any(p.matching_status.matching for p in publishers.values()):
            matched = True
            break
        time.sleep(0.01)
    if publishers and not matched:
        print(f"imfo replay: no subscriber matched within {match_timeout_s:g} s; replaying anyway",
              file=stream, flush=True)
    sent: list[int] = []
    try:
        if entries:
            first = entries[0].log_time_ns
            start = clock()
            for entry in entries:
                if stop is not None and stop.is_set():
                    break
                target = start + round((entry.log_time_ns - first) / speed)
                # at most 0.1 s a sleep: a stop asked for during a long gap ends the replay soon
                while (wait := target - clock()) > 0 and not (stop is not None and stop.is_set()):
                    time.sleep(min(wait, 100_000_000) / 1e9)
                if stop is not None and stop.is_set():
                    break
                sent.append(clock())
                publishers[entry.key].put(entry.payload)
    finally:
        for publisher in publishers.values():
            publisher.undeclare()
    return ReplayReport(sent_ns=tuple(sent), matched=matched)
