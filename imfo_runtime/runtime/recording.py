"""Recording the runtime's traffic: a subscriber that hands every sample to a :class:`RecordSink`.

The :class:`McapSink` writes an MCAP file with the ``mcap`` library (chunked, zstd, indexed,
with a summary): one channel per key (topic = the Zenoh key, ``json`` encoding), each with the
JSON Schema of its message type (:mod:`.message_schemas`), the runtime's schema version in the
file's ``imfo`` metadata record, and log time = the message's own ``wall_time`` (publish time =
the time the recorder received it). With ``foxglove=True`` (the default) it also writes the
Foxglove views of :mod:`.foxglove_view`. A payload that does not decode as its key's type, or a
key the runtime does not publish on, goes to a channel of its own with no schema (channel
metadata ``imfo.valid`` = ``false``), so every schema'd message decodes against its schema and
nothing seen is left out. The file is written beside the target under a temporary name and
renamed at :meth:`McapSink.close`: a stopped or killed recorder never leaves a half-written
target. docs/recording.md lists every channel and field.

:class:`Recorder` subscribes on an open session; Zenoh's callback only copies the sample into a
queue (it never blocks the publisher: in-process the callback runs on the publishing thread), and
one writer thread drains it into the sink, so no sample is dropped while the sink keeps up
(~0.2 ms a state with the Foxglove views).
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import IO, Any, NamedTuple, Protocol

import msgspec
import zenoh
from mcap.writer import CompressionType, Writer

from imfo_runtime.atomic import atomic_path
from imfo_runtime.errors import InputError
from imfo_runtime.runtime.foxglove_view import (
    JOINTS_SCHEMA,
    JOINTS_SCHEMA_NAME,
    FoxgloveItem,
    foxglove_items,
)
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.message_schemas import KeyType, json_schema, key_type, message_stamp_ns
from imfo_runtime.runtime.messages import SCHEMA_VERSION, Message

__all__ = [
    "METADATA_NAME",
    "McapSink",
    "RecordSink",
    "Recorder",
    "RecordingSummary",
    "open_sink",
    "record",
]

METADATA_NAME = "imfo"
"""Name of the MCAP metadata record with the schema version and the recorder's settings."""
_CHUNK_BYTES = 1 << 20


class RecordSink(Protocol):
    """Where a recorder writes: one call per sample, then one ``close``."""

    def write(self, key: str, payload: bytes, stamp_ns: int) -> None:
        """Record ``payload`` seen on ``key``, stamped ``stamp_ns`` (ns since the epoch)."""

    def close(self) -> None:
        """Finish the recording (after this the file is complete at its final path)."""


def _version() -> str:
    try:
        return metadata.version("imfo-workbench")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown"


class McapSink:
    """An MCAP file of the runtime's keys, plus their Foxglove views.

    Args:
        path: the recording's final path (its folder is created; an existing file is replaced
            only at :meth:`close`).
        foxglove: also write the Foxglove channels (:mod:`.foxglove_view`).
        metadata: extra string fields for the ``imfo`` metadata record.
    """

    def __init__(self, path: str | Path, *, foxglove: bool = True,
                 metadata: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise InputError(f"--out {str(self.path)!r} is a folder; give a file name such as run.mcap")
        self.foxglove = foxglove
        self._stack = contextlib.ExitStack()
        temp = self._stack.enter_context(atomic_path(self.path))
        self._file: IO[bytes] = self._stack.enter_context(open(temp, "wb"))
        self._writer = Writer(self._file, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"imfo-workbench {_version()} (mcap {_mcap_version()})")
        fields = {"schema_version": str(SCHEMA_VERSION), "recorder": "imfo_runtime.runtime.recording",
                  "foxglove": str(foxglove).lower(), **dict(metadata or {})}
        self._writer.add_metadata(METADATA_NAME, fields)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, bool], int] = {}
        self._sequence = 0
        self.messages = 0
        self.closed = False

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[name]

    def _channel(self, key: str, found: KeyType | None, valid: bool) -> int:
        slot = (key, valid)
        if slot not in self._channels:
            meta = {"imfo.source": "bus", "imfo.valid": str(valid).lower(),
                    "imfo.schema_version": str(SCHEMA_VERSION)}
            if valid and found is not None:
                schema = json_schema(found.kind)
                schema_id = self._schema(found.kind.__name__, "jsonschema",
                                         msgspec.json.encode(schema))
                meta["imfo.type"] = found.kind.__name__
                encoding = "json"
            else:
                schema_id, encoding = 0, "application/octet-stream"
            self._channels[slot] = self._writer.register_channel(
                topic=key, message_encoding=encoding, schema_id=schema_id, metadata=meta)
        return self._channels[slot]

    def _foxglove_channel(self, item: FoxgloveItem) -> int:
        slot = (item.topic, True)
        if slot not in self._channels:
            if isinstance(item.message, dict):
                schema_id = self._schema(JOINTS_SCHEMA_NAME, "jsonschema",
                                         msgspec.json.encode(JOINTS_SCHEMA))
                encoding = "json"
            else:
                schema = type(item.message).get_schema()
                schema_id = self._schema(schema.name, schema.encoding, bytes(schema.data))
                encoding = schema.encoding
            self._channels[slot] = self._writer.register_channel(
                topic=item.topic, message_encoding=encoding, schema_id=schema_id,
                metadata={"imfo.source": "foxglove"})
        return self._channels[slot]

    def _add(self, channel_id: int, stamp_ns: int, received_ns: int, data: bytes) -> None:
        self._writer.add_message(channel_id=channel_id, log_time=stamp_ns, data=data,
                                 publish_time=received_ns, sequence=self._sequence)
        self._sequence += 1

    def write(self, key: str, payload: bytes, stamp_ns: int, *, received_ns: int | None = None) -> None:
        """Write one sample (and its Foxglove views).

        Args:
            key: the Zenoh key it came on (the channel's topic).
            payload: the raw payload, written as it came.
            stamp_ns: the log time (the message's own time stamp).
            received_ns: when it was received (the publish time); None: now.
        """
        if self.closed:
            raise InputError(f"recording {str(self.path)!r} is closed")
        received = time.time_ns() if received_ns is None else received_ns
        found = key_type(key)
        message: Any = None
        if found is not None:
            try:
                message = msgspec.json.decode(payload, type=found.kind)
            except (msgspec.DecodeError, msgspec.ValidationError):
                message = None
        self._add(self._channel(key, found, message is not None), stamp_ns, received, payload)
        self.messages += 1
        if self.foxglove and isinstance(message, Message) and found is not None:
            for item in foxglove_items(found.base, message, stamp_ns):
                data = (msgspec.json.encode(item.message) if isinstance(item.message, dict)
                        else item.message.encode())
                self._add(self._foxglove_channel(item), item.stamp_ns, received, data)

    def close(self) -> None:
        """Write the summary and index, then move the file to its final path."""
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())  # on disk before the rename makes it the recording
        self._stack.close()

    def abort(self) -> None:
        """Drop the recording: the temporary file is removed, the target is left as it was."""
        if self.closed:
            return
        self.closed = True
        self._stack.__exit__(InputError, InputError("recording aborted"), None)


def _mcap_version() -> str:
    try:
        return metadata.version("mcap")
    except metadata.PackageNotFoundError:
        return "unknown"


class RecordingSummary(NamedTuple):
    """What a recorder did: samples received and written, and the largest backlog it had."""

    received: int
    written: int
    failed: int
    """Samples the sink raised on (each is skipped; the recording goes on)."""
    max_backlog: int


_STOP = object()


class Recorder:
    """Subscribe to key expressions on an open session and write every sample to a sink.

    Args:
        session: an open Zenoh session (the runtime's own, or a client's).
        sink: where samples go (:class:`McapSink`, or any :class:`RecordSink`).
        key_exprs: what to record.
        settle_s: at :meth:`close`, wait up to this long for samples still being delivered
            (until none came for 20 ms): Zenoh hands even in-process samples over a moment
            after the put, and a loaded machine lost the runtime's last two states without it.
    """

    def __init__(self, *, session: zenoh.Session, sink: RecordSink, key_exprs: Sequence[str],
                 settle_s: float = 0.2) -> None:
        if not key_exprs:
            raise InputError("key_exprs: give at least one key expression to record")
        self.sink = sink
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._received = 0
        self._written = 0
        self._failed = 0
        self._max_backlog = 0
        self._settle_s = settle_s
        self._last_ns = time.monotonic_ns()
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._drain, name="imfo-recorder", daemon=True)
        self._thread.start()
        self._subscribers: list[Any] = []
        try:
            for key_expr in key_exprs:
                self._subscribers.append(session.declare_subscriber(key_expr, self._on_sample))
        except Exception:
            self.close()
            raise

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh's thread (or, in-process, the publisher's): copy and hand over, nothing more.
        received_ns = time.time_ns()
        with self._lock:
            if self._closed:
                return
            self._received += 1
            self._last_ns = time.monotonic_ns()
        self._queue.put((str(sample.key_expr), sample.payload.to_bytes(), received_ns))

    def _drain(self) -> None:
        while True:
            backlog = self._queue.qsize()
            self._max_backlog = max(self._max_backlog, backlog)
            item = self._queue.get()
            if item is _STOP:
                return
            key, payload, received_ns = item
            stamp_ns = message_stamp_ns(payload)
            try:
                if isinstance(self.sink, McapSink):
                    self.sink.write(key, payload, received_ns if stamp_ns is None else stamp_ns,
                                    received_ns=received_ns)
                else:
                    self.sink.write(key, payload, received_ns if stamp_ns is None else stamp_ns)
                self._written += 1
            except Exception as exc:  # a bad sample or sink hiccup must not end the recording
                self._failed += 1
                if self._failed == 1:
                    print(f"imfo record: a sample on {key} was not written: "
                          f"{type(exc).__name__}: {exc}".splitlines()[0], file=sys.stderr)

    @property
    def received(self) -> int:
        """Samples received so far."""
        return self._received

    def close(self) -> RecordingSummary:
        """Stop subscribing, write what is queued, close the sink (the file is complete)."""
        ends = time.monotonic_ns() + round(self._settle_s * 1e9)
        while time.monotonic_ns() < min(ends, self._last_ns + 20_000_000):
            time.sleep(0.005)
        with self._lock:
            already = self._closed
            self._closed = True
        if not already:
            for subscriber in self._subscribers:
                with contextlib.suppress(Exception):
                    subscriber.undeclare()
            self._queue.put(_STOP)
            self._thread.join()
            self.sink.close()
        return RecordingSummary(received=self._received, written=self._written,
                                failed=self._failed, max_backlog=self._max_backlog)


def open_sink(path: Path, *, ros2: bool, foxglove: bool, metadata: Mapping[str, str]) -> RecordSink:
    """The sink for ``path``: MCAP, or a rosbag2 (``ros2``, written by :mod:`.ros2_bag`)."""
    if ros2:
        try:
            # late import: the rosbag2 writer and its CDR dependencies load only for --ros2
            from imfo_runtime.runtime.ros2_bag import (  # type: ignore[import-not-found,unused-ignore]
                Ros2BagSink,
            )
        except ImportError as exc:
            raise InputError(f"--ros2: the rosbag2 writer is not available here ({exc})") from None
        sink: RecordSink = Ros2BagSink(path)
        return sink
    return McapSink(path, foxglove=foxglove, metadata=metadata)


def record(*, out: Path, key_exprs: Sequence[str] = (), keys: KeySpace, session: zenoh.Session,
           duration_s: float | None = None, ros2: bool = False, foxglove: bool = True,
           announce: IO[str] | None = None, stop: threading.Event | None = None) -> RecordingSummary:
    """Record until SIGINT/SIGTERM, ``duration_s`` wall seconds, or ``stop`` is set.

    Args:
        out: the recording's path (an MCAP file, or a rosbag2 with ``ros2``).
        key_exprs: what to record (default: every key of ``keys``' robot).
        keys: the key space (for the default and the metadata).
        session: an open session connected to the runtime.
        duration_s: stop after this many seconds (None: until a signal).
        ros2: write a rosbag2 instead of an MCAP file.
        foxglove: also write the Foxglove channels (MCAP only).
        announce: where the start and end lines go (default stderr).
        stop: set it to end the recording (signals are handled only in the main thread).

    Returns:
        The recorder's counts; the file is complete at ``out``.
    """
    if duration_s is not None and not duration_s > 0:
        raise InputError(f"--duration {duration_s!r}: must be > 0 seconds")
    selectors = tuple(key_exprs) or (keys.everything,)
    sink = open_sink(out, ros2=ros2, foxglove=foxglove,
                     metadata={"key_exprs": ",".join(selectors), "prefix": keys.prefix,
                               "robot_id": keys.robot_id})
    done = stop or threading.Event()
    in_main = threading.current_thread() is threading.main_thread()
    previous: dict[signal.Signals, Any] = {}
    if in_main:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: done.set())
    stream = announce or sys.stderr
    try:
        recorder = Recorder(session=session, sink=sink, key_exprs=selectors)
    except Exception:
        if isinstance(sink, McapSink):
            sink.abort()
        raise
    try:
        print(f"imfo record: recording {', '.join(selectors)} to {out}", file=stream, flush=True)
        ends = None if duration_s is None else time.monotonic() + duration_s
        # short waits: a signal handler sets `done` between them
        while not done.wait(0.05) and (ends is None or time.monotonic() < ends):
            pass
    finally:
        summary = recorder.close()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    print(f"imfo record: {summary.written} messages written to {out}"
          + (f" ({summary.failed} failed)" if summary.failed else ""), file=stream, flush=True)
    return summary
