"""What the nodes of one process share: the session, key space, clock, publishers and counters.

Publishing and error reporting are safe from any thread (Zenoh callbacks answer bad commands
on the error key directly, without going through the event loop).

Internal traffic (robot -> executor states, track events and refused-track errors; planner ->
executor decisions; executor -> planner requests) is taken with :meth:`Hub.receive_internal`:
when the producing node runs in this process the message is handed over in-process as it is
published, and the same key on the bus is not listened to, so no other peer can forge it; when
the producer runs in another process, only samples signed with the runtime's shared secret are
accepted, and only once, in order, from the producer's newest session (``freshness``: a
replayed or reordered sample is dropped and counted, :meth:`Hub.freshness_summary`, under
``freshness`` in every status reply); unsigned ones too when no secret is configured (see
``docs/messages.md``).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import secrets
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import JsonPublisher, put_json
from imfo_runtime.runtime.clock import Clock
from imfo_runtime.runtime.freshness import FreshnessGuard, Sealer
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
# see a 5 s gap under BLOCK); heartbeats DROP too (a beat stalled behind a slow reader is worth
# nothing, the next one comes a period later) but leave from the reliable lane, so a burst of
# states never pushes one out; everything else (commands, task events, decisions, errors)
# BLOCKs and is never lost. Puts leave from the outbox's threads, never from a node's loop.
_DROPPING_KEYS: tuple[str, ...] = ("state", "heartbeat")
_EXPRESS_KEYS = ("state", "heartbeat")
CLOSE_FLUSH_S = 0.5


class Hub:
    """Shared services for the nodes of one process.

    Args:
        session: the open Zenoh session.
        keys: the key space.
        clock: the process clock.
        nodes_in_process: the node names running here (reported in status replies).
        secret: the runtime's shared secret: every put is signed with it, and internal traffic
            from another process is accepted only when signed with it and fresh (None:
            unsigned).
        log: receives the freshness log lines (sessions joined, drops); default stderr.
    """

    def __init__(self, *, session: zenoh.Session, keys: KeySpace, clock: Clock,
                 nodes_in_process: tuple[str, ...], secret: bytes | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.session = session
        self.keys = keys
        self.clock = clock
        self.nodes_in_process = nodes_in_process
        self.secret = secret
        self.started_wall = time.monotonic()
        self.session_nonce = secrets.token_hex(8)
        """Random per process start: a peer tells a restarted process by it (heartbeats)."""
        self.session_started = time.time()
        self._log = log or (lambda line: print(f"imfo runtime: {line}", file=sys.stderr,
                                               flush=True))
        self.sealer = None if secret is None else Sealer(
            secret, sender="+".join(nodes_in_process), session=self.session_nonce,
            started_ns=int(self.session_started * 1e9))
        """Seals this process's puts: sender (its nodes), session nonce, a counter per key."""
        self._guards: list[FreshnessGuard] = []  # one per internal subscription: each sees all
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

    def log(self, line: str) -> None:
        """Say one line on the runtime's log (``log`` of the constructor; default stderr)."""
        self._log(line)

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
                    sealer=self.sealer)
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
        if name == "state":
            self.outbox.post_state(lambda: publisher.put(message), wait=not self._drops(name))
        else:
            self.outbox.post_reliable(lambda: publisher.put(message))
        self._hand_over(name, message)

    def _drops(self, name: str) -> bool:
        # An unpaced clock has no step deadline to protect: its states block (none lost, the
        # simulation runs as fast as they can be sent), as every key did before issue 26.
        return name == "heartbeat" or (name in _DROPPING_KEYS and self.clock.mode == "realtime")

    def send_command(self, key: str, command: msgspec.Struct, *, remote_only: bool = False) -> None:
        """Queue a command put on ``key`` (sealed with :attr:`sealer`, when there is a secret) on
        the outbox's reliable lane: the caller never waits on the network."""
        sealer, session = self.sealer, self.session
        self.outbox.post_reliable(lambda: put_json(session, key, command, sealer=sealer,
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
        when signed with :attr:`secret` and fresh (if one is set). ``handler`` may run on any
        thread.

        Args:
            name: a key of the key space (``"state"``, ``"event"``, ``"error"``, ``"decision"``,
                ``"plan_request"``).
            handler: called with each decoded message.
            producer: the node that publishes the internal messages (``"robot"``, ...).
        """
        if producer in self.nodes_in_process:
            self._local.setdefault(name, []).append(handler)
            return
        guard = self.freshness_guard()

        def on_sample(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            if guard is not None and not self._admits(guard, sample, payload):
                return
            try:
                message = decode_message(payload)
            except InputError:
                return
            handler(message)

        # the producer runs in another process: this session's own puts on the key (its own
        # heartbeats) are never the producer's, so they are not even delivered
        self.keep(self.session.declare_subscriber(getattr(self.keys, name), on_sample,
                                                  allowed_origin=zenoh.Locality.REMOTE))

    def freshness_guard(self) -> FreshnessGuard | None:
        """A new receiver-side freshness guard under :attr:`secret`, its counts part of
        :meth:`freshness_summary` (one per subscription: each sees every sample); None
        without a secret."""
        if self.secret is None:
            return None
        guard = FreshnessGuard(self.secret, log=self._log)
        with self._lock:
            self._guards.append(guard)
        return guard

    def _admits(self, guard: FreshnessGuard, sample: zenoh.Sample, payload: bytes) -> bool:
        attachment = sample.attachment
        verdict = guard.check(str(sample.key_expr), payload,
                              None if attachment is None else attachment.to_bytes())
        if verdict == "unsigned":
            with self._lock:
                self.refused_internal += 1
        return verdict in ("fresh", "new_session")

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
            detail=json_safe({**detail, "freshness": self.freshness_summary()}),
        )

    def freshness_summary(self) -> dict[str, Any]:
        """Internal traffic taken and dropped, by verdict (``freshness.FreshnessGuard``), with
        this process's own session; ``signed`` False when the runtime has no secret."""
        summary: dict[str, Any] = {"signed": self.secret is not None,
                                   "session": self.session_nonce,
                                   "session_started": self.session_started}
        totals: dict[str, int] = {}
        senders: dict[str, str] = {}
        for guard in self._guards:
            part = guard.summary()
            senders.update(part.pop("sessions"))
            for name, count in part.items():
                totals[name] = totals.get(name, 0) + count
        return {**summary, **totals, "senders": senders}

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
        """Answer ``status/<node>`` queries with :meth:`status_report` (on Zenoh's thread).

        With a secret the reply is sealed with the query's ``nonce`` parameter (``""`` when it
        has none), so a querier that sent one can tell this answer from a recorded one.
        """
        key = self.keys.status(node)

        def on_query(query: zenoh.Query) -> None:
            with contextlib.suppress(Exception):
                payload = encode(self.status_report(node=node, detail=detail()))
                attachment = None
                if self.sealer is not None:
                    nonce = query.parameters.get("nonce")
                    attachment = self.sealer.attachment(key, payload, reply_to=str(nonce or ""))
                query.reply(key, payload, encoding=ENCODING, attachment=attachment)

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
