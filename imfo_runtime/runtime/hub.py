"""What the nodes of one process share: the session, key space, clock, publishers and counters.

Publishing and error reporting are safe from any thread (Zenoh callbacks answer bad commands
on the error key directly, without going through the event loop).

Internal traffic (robot -> executor states, track events and refused-track errors; planner ->
executor decisions; executor -> planner requests) is taken with :meth:`Hub.receive_internal`:
when the producing node runs in this process the message is handed over in-process as it is
published, and the same key on the bus is not listened to, so no other peer can forge it; when
the producer runs in another process, only samples signed with the runtime's shared secret are
accepted (unsigned ones too when no secret is configured; see ``docs/messages.md``).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import JsonPublisher, is_signed_by, put_json
from imfo_runtime.runtime.clock import Clock
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import (
    ENCODING,
    SCHEMA_VERSION,
    ErrorReport,
    StatusReport,
    TaskEvent,
    decode_message,
    encode,
    json_safe,
)
from imfo_runtime.runtime.outbox import Outbox

__all__ = ["Hub"]

# Congestion control per key (docs/messages.md, "Publishing"): states DROP — a reader whose
# link is full loses states and nobody waits for it (issue 26: one stalled reader made everyone
# see a 5 s gap under BLOCK); everything else (commands, task events, decisions, errors) BLOCKs
# and is never lost. Puts leave from the outbox's threads, never from a node's loop.
_DROPPING_KEYS: tuple[str, ...] = ("state",)
_EXPRESS_KEYS = ("state",)
CLOSE_FLUSH_S = 0.5


class Hub:
    """Shared services for the nodes of one process.

    Args:
        session: the open Zenoh session.
        keys: the key space.
        clock: the process clock.
        nodes_in_process: the node names running here (reported in status replies).
        secret: the runtime's shared secret: every put is signed with it, and internal traffic
            from another process is accepted only when signed with it (None: unsigned).
    """

    def __init__(self, *, session: zenoh.Session, keys: KeySpace, clock: Clock,
                 nodes_in_process: tuple[str, ...], secret: bytes | None = None) -> None:
        self.session = session
        self.keys = keys
        self.clock = clock
        self.nodes_in_process = nodes_in_process
        self.secret = secret
        self.started_wall = time.monotonic()
        self.errors = 0
        self.refused_internal = 0  # internal-key samples from other processes without a valid signature
        self._local: dict[str, list[Callable[[Any], None]]] = {}
        self._queues: list[Any] = []
        self._lock = threading.Lock()
        self._publishers: dict[str, JsonPublisher] = {}
        self._seqs: dict[str, itertools.count[int]] = {}
        self._declared: list[Any] = []
        self.outbox = Outbox()
        self._error_publisher = self.publisher("error")

    def watch_queue(self, queue: Any) -> Any:
        """Count a bridge queue's drops in :attr:`dropped` (status replies)."""
        self._queues.append(queue)
        return queue

    @property
    def dropped(self) -> int:
        """Samples dropped by this process's full bridge queues and states its outbox dropped
        for a newer one (a stalled link)."""
        return sum(queue.dropped for queue in self._queues) + self.outbox.dropped_states

    def publisher(self, name: str) -> JsonPublisher:
        """The (shared) publisher of one key of the key space, e.g. ``"state"`` or ``"event"``."""
        with self._lock:
            if name not in self._publishers:
                self._publishers[name] = JsonPublisher(
                    self.session, getattr(self.keys, name),
                    drop_when_congested=self._drops(name), express=name in _EXPRESS_KEYS,
                    secret=self.secret)
                self._seqs[name] = itertools.count()
            return self._publishers[name]

    def header(self, name: str, *, node: str) -> dict[str, Any]:
        """Header fields for the next message on key ``name`` (its own ``seq`` counter)."""
        self.publisher(name)
        return {
            "schema_version": SCHEMA_VERSION,
            "robot_id": self.keys.robot_id,
            "node": node,
            "seq": next(self._seqs[name]),
            "sim_time": self.clock.sim_time,
            "wall_time": self.clock.wall_time(),
        }

    def publish(self, name: str, message: msgspec.Struct) -> None:
        """Queue ``message`` for key ``name`` on the outbox (never waits on the network) and hand
        it to this process's internal receivers now."""
        publisher = self.publisher(name)
        if name in _DROPPING_KEYS:
            self.outbox.post_state(lambda: publisher.put(message), wait=not self._drops(name))
        else:
            self.outbox.post_reliable(lambda: publisher.put(message))
        self._hand_over(name, message)

    def _drops(self, name: str) -> bool:
        # An unpaced clock has no step deadline to protect: its states block (none lost, the
        # simulation runs as fast as they can be sent), as every key did before issue 26.
        return name in _DROPPING_KEYS and self.clock.mode == "realtime"

    def send_command(self, key: str, command: msgspec.Struct, *, remote_only: bool = False) -> None:
        """Queue a command put on ``key`` (signed with :attr:`secret`) on the outbox's reliable
        lane: the caller never waits on the network."""
        secret, session = self.secret, self.session
        self.outbox.post_reliable(lambda: put_json(session, key, command, secret=secret,
                                                   remote_only=remote_only))

    def flush(self, *, timeout: float) -> bool:
        """Wait until the outbox has sent everything queued (True) or ``timeout`` s pass."""
        return self.outbox.flush(timeout=timeout)

    def _hand_over(self, name: str, message: Any) -> None:
        for handler in self._local.get(name, ()):
            handler(message)

    def receive_internal(self, name: str, handler: Callable[[Any], None], *, producer: str) -> None:
        """Take the internal messages of key ``name`` that node ``producer`` publishes.

        In-process when ``producer`` runs here (the bus key is not subscribed: a forged sample
        from another peer never reaches ``handler``); else from the bus, decoded, and only
        when signed with :attr:`secret` (if one is set). ``handler`` may run on any thread.

        Args:
            name: a key of the key space (``"state"``, ``"event"``, ``"error"``, ``"decision"``,
                ``"plan_request"``).
            handler: called with each decoded message.
            producer: the node that publishes the internal messages (``"robot"``, ...).
        """
        if producer in self.nodes_in_process:
            self._local.setdefault(name, []).append(handler)
            return
        secret = self.secret

        def on_sample(sample: zenoh.Sample) -> None:
            if secret is not None and not is_signed_by(secret, sample):
                with self._lock:
                    self.refused_internal += 1
                return
            try:
                message = decode_message(sample.payload.to_bytes())
            except InputError:
                return
            handler(message)

        self.keep(self.session.declare_subscriber(getattr(self.keys, name), on_sample))

    def publish_event(self, *, node: str, event: str, **fields: Any) -> TaskEvent:
        """Build, send and return a :class:`TaskEvent`."""
        detail = json_safe(fields.pop("detail", {}) or {})
        message = TaskEvent(**self.header("event", node=node), event=event, detail=detail, **fields)
        self.publish("event", message)
        return message

    def report_error(self, *, node: str, key: str, error: str, payload_bytes: int = 0,
                     command_id: str | None = None, signed: bool = True) -> ErrorReport:
        """Count a refused input and answer it on the error key (any thread).

        ``signed=False`` sends the answer without the runtime's signature: the refused input
        was not signed, and the runtime's signature must not vouch for a stranger's message.
        """
        with self._lock:
            self.errors += 1
            count = self.errors
        message = ErrorReport(**self.header("error", node=node), key=key, error=error, count=count,
                              payload_bytes=payload_bytes, command_id=command_id)
        publisher = self._error_publisher
        # from the outbox: a Zenoh callback answering a bad command never waits on a full link
        self.outbox.post_reliable(lambda: publisher.put(message, signed=signed))
        self._hand_over("error", message)
        return message

    def status_report(self, *, node: str, detail: dict[str, Any]) -> StatusReport:
        """A :class:`StatusReport` for ``node`` with the process counters."""
        published = sum(p.published for p in self._publishers.values())
        return StatusReport(
            **self._status_header(node),
            clock=self.clock.mode,
            rate_hz=self.clock.rate_hz,
            uptime_s=time.monotonic() - self.started_wall,
            published=published,
            errors=self.errors,
            dropped=self.dropped,
            nodes_in_process=self.nodes_in_process,
            detail=json_safe(detail),
        )

    def _status_header(self, node: str) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "robot_id": self.keys.robot_id,
            "node": node,
            "seq": 0,
            "sim_time": self.clock.sim_time,
            "wall_time": self.clock.wall_time(),
        }

    def declare_status(self, node: str, detail: Callable[[], dict[str, Any]]) -> None:
        """Answer ``status/<node>`` queries with :meth:`status_report` (on Zenoh's thread)."""
        key = self.keys.status(node)

        def on_query(query: zenoh.Query) -> None:
            with contextlib.suppress(Exception):
                report = self.status_report(node=node, detail=detail())
                query.reply(key, encode(report), encoding=ENCODING)

        self._declared.append(self.session.declare_queryable(key, on_query))

    def declare_liveliness(self, node: str) -> None:
        """Declare this node's liveliness token (withdrawn by :meth:`close`)."""
        self._declared.append(self.session.liveliness().declare_token(self.keys.alive(node)))

    def watch_peer(self, node: str, *, on_drop: Callable[[str], None],
                   loop: asyncio.AbstractEventLoop) -> None:
        """Call ``on_drop(node)`` on ``loop`` when another process's ``node`` liveliness token
        goes (its process stopped, was killed or lost the link: zenoh sees the link close).

        A node of this process is never watched (its token lives as long as this hub).
        """
        if node in self.nodes_in_process:
            return

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                with contextlib.suppress(RuntimeError):  # the loop already closed: nothing to stop
                    loop.call_soon_threadsafe(on_drop, node)

        self._declared.append(self.session.liveliness().declare_subscriber(
            self.keys.alive(node), on_sample))

    def watch_presence(self, node: str, *, on_change: Callable[[bool], None],
                       loop: asyncio.AbstractEventLoop) -> None:
        """Call ``on_change(True)`` on ``loop`` when another process's ``node`` liveliness token
        is (or already was) present, ``on_change(False)`` when it goes.

        A node of this process is never watched (its token lives as long as this hub).
        """
        if node in self.nodes_in_process:
            return

        def on_sample(sample: zenoh.Sample) -> None:
            present = sample.kind != zenoh.SampleKind.DELETE
            with contextlib.suppress(RuntimeError):  # the loop already closed
                loop.call_soon_threadsafe(on_change, present)

        self._declared.append(self.session.liveliness().declare_subscriber(
            self.keys.alive(node), on_sample, history=True))

    def keep(self, declared: Any) -> Any:
        """Keep a subscriber/queryable declared until :meth:`close`."""
        self._declared.append(declared)
        return declared

    def close(self) -> None:
        """Send what the outbox holds (briefly), withdraw tokens, undeclare everything this hub
        declared (newest first)."""
        self.outbox.close(timeout=CLOSE_FLUSH_S)
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):
                entity.undeclare()
        self._declared.clear()
        for publisher in self._publishers.values():
            publisher.close()
