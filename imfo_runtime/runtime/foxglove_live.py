"""The runtime live in Foxglove: the ``foxglove-sdk`` WebSocket server fed from the bus.

``imfo runtime --foxglove 127.0.0.1:8765`` subscribes on the runtime's session and logs, for each
sample, the raw message on a JSON channel named after its key (schema from
:mod:`.message_schemas`) and its Foxglove views (:mod:`.foxglove_view`): the same channels a
recording has. Open Foxglove -> "Open connection" -> ``ws://127.0.0.1:8765``. The server binds
loopback unless the caller allows a remote host (:func:`parse_foxglove_address`). The server has
its own SDK context, so it never mixes with other SDK users in the process; samples are copied on
Zenoh's thread and logged by one worker thread, as in :class:`~.recording.Recorder`.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Sequence
from typing import Any, NamedTuple

import foxglove
import foxglove.channels as fox_channels
import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import is_loopback_host
from imfo_runtime.runtime.foxglove_view import JOINTS_SCHEMA, FoxgloveItem, foxglove_items
from imfo_runtime.runtime.message_schemas import json_schema, key_type, message_stamp_ns
from imfo_runtime.runtime.messages import Message

__all__ = ["DEFAULT_FOXGLOVE_PORT", "FoxgloveAddress", "FoxgloveLive", "parse_foxglove_address"]

DEFAULT_FOXGLOVE_PORT = 8765
_STOP = object()


class FoxgloveAddress(NamedTuple):
    """Where the WebSocket server binds."""

    host: str
    port: int


def parse_foxglove_address(text: str, *, allow_remote: bool = False) -> FoxgloveAddress:
    """``HOST:PORT`` (or ``HOST``, port 8765) for the Foxglove server; loopback unless allowed.

    Raises:
        InputError: not HOST:PORT, a port outside 0-65535 (0: any free port), or a host other
            than loopback without ``allow_remote`` (one line).
    """
    host, sep, port_text = text.rpartition(":") if ":" in text else (text, "", "")
    host = host.strip("[]") if sep else text.strip("[]")
    if not host:
        raise InputError(f"--foxglove {text!r}: give HOST:PORT, e.g. 127.0.0.1:8765")
    try:
        port = int(port_text) if sep else DEFAULT_FOXGLOVE_PORT
    except ValueError:
        raise InputError(f"--foxglove {text!r}: port {port_text!r} is not a number; give "
                         "HOST:PORT, e.g. 127.0.0.1:8765") from None
    if not 0 <= port <= 65535:
        raise InputError(f"--foxglove {text!r}: port {port} is outside 0-65535")
    if not (allow_remote or is_loopback_host(host)):
        raise InputError(f"--foxglove {text!r}: host {host} is not loopback (other machines could "
                         "connect); give --allow-remote to serve there, or use 127.0.0.1")
    return FoxgloveAddress(host=host, port=port)


_CHANNEL_TYPES: dict[str, Any] = {
    "FrameTransforms": fox_channels.FrameTransformsChannel,
    "SceneUpdate": fox_channels.SceneUpdateChannel,
    "Log": fox_channels.LogChannel,
}


class FoxgloveLive:
    """A Foxglove WebSocket server showing the samples of ``key_exprs`` on ``session``.

    Args:
        session: an open Zenoh session (the runtime's).
        key_exprs: what to show.
        address: where to serve (see :func:`parse_foxglove_address`).
    """

    def __init__(self, *, session: zenoh.Session, key_exprs: Sequence[str],
                 address: FoxgloveAddress) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="imfo runtime", host=address.host,
                                                port=address.port, context=self.context)
        except Exception as exc:
            raise InputError(f"--foxglove {address.host}:{address.port}: cannot serve there: "
                             f"{str(exc).strip().splitlines()[0] if str(exc).strip() else exc!r}"
                             ) from None
        self.address = FoxgloveAddress(host=address.host, port=int(self.server.port))
        self._channels: dict[str, Any] = {}
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.logged = 0
        self.failed = 0
        self._thread = threading.Thread(target=self._drain, name="imfo-foxglove", daemon=True)
        self._thread.start()
        self._subscribers = [session.declare_subscriber(key_expr, self._on_sample)
                             for key_expr in key_exprs]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._queue.put((str(sample.key_expr), sample.payload.to_bytes()))

    def _raw_channel(self, key: str) -> Any:
        if key not in self._channels:
            found = key_type(key)
            schema = json_schema(found.kind) if found is not None else None
            self._channels[key] = foxglove.Channel(key, schema=schema, message_encoding="json",
                                                   context=self.context)
        return self._channels[key]

    def _view_channel(self, item: FoxgloveItem) -> Any:
        if item.topic not in self._channels:
            if isinstance(item.message, dict):
                channel = foxglove.Channel(item.topic, schema=JOINTS_SCHEMA, message_encoding="json",
                                           context=self.context)
            else:
                channel = _CHANNEL_TYPES[type(item.message).__name__](item.topic, context=self.context)
            self._channels[item.topic] = channel
        return self._channels[item.topic]

    def _drain(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            key, payload = item
            try:
                self._show(key, payload)
                self.logged += 1
            except Exception:  # a bad sample must not end the live view
                self.failed += 1

    def _show(self, key: str, payload: bytes) -> None:
        stamp_ns = message_stamp_ns(payload)
        found = key_type(key)
        try:
            message: Any = msgspec.json.decode(payload, type=found.kind) if found else None
        except (msgspec.DecodeError, msgspec.ValidationError):
            message = None
        if found is not None and message is None:
            return  # not what the key carries: the JSON channel's schema would be wrong for it
        self._raw_channel(key).log(payload, log_time=stamp_ns)
        if isinstance(message, Message) and found is not None and stamp_ns is not None:
            for view in foxglove_items(found.base, message, stamp_ns):
                self._view_channel(view).log(view.message, log_time=view.stamp_ns)

    def close(self) -> None:
        """Stop subscribing and serving."""
        for subscriber in self._subscribers:
            with contextlib.suppress(Exception):
                subscriber.undeclare()
        self._queue.put(_STOP)
        self._thread.join(timeout=2.0)
        for channel in self._channels.values():
            with contextlib.suppress(Exception):
                channel.close()
        self.server.stop()
