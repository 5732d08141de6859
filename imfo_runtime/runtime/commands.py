"""One command gate per process: decode and check ``cmd/<verb>`` payloads, route good ones.

Checking happens on Zenoh's thread, before anything reaches the event loop: every refused
payload (not JSON, another schema version, wrong types, unknown fields, out-of-range values,
oversized garbage, an unknown verb) is answered on the error key and counted at once, so a flood
of bad commands can neither fill a queue nor push a good command out. Good commands go to the
queue of each local node that consumes their verb; that queue (:class:`~imfo_runtime.runtime.inbox.CommandInbox`)
drops the *newest* when full (commands are acted on in order of arrival) and answers the
dropped command on the error key; a ``cmd/speed`` replaces the one still waiting (latest wins).

A node of this process hands its own commands to the gate with :meth:`CommandGate.submit` (the
executor's ``cmd/track`` to a robot node here): same checks and queues, and the refusal comes
back to the caller instead of through the error key, where any peer could fake one. When the
runtime has a shared secret, the answer to a refused command from the bus is signed only if the
command itself was signed: a runtime process never vouches for a stranger's command.

Which keys a gate subscribes (:func:`command_subscriptions`, issue 26's burst): a process that
runs the executor, or no robot, subscribes ``cmd/**`` once with a callback (every payload of its
nodes' verbs checked and answered, unknown verbs answered). The robot's own process in a split
runtime (the robot without the executor) keeps its control loop free of a command flood: it
subscribes its nodes' verbs one by one, and a latest-wins verb (``cmd/speed``) through a one-slot
ring that Zenoh fills without a Python call per sample; the control loop reads the newest once a
step (:meth:`CommandGate.poll_latest`), checks it and acts on it. A speed superseded before that
read is never decoded: neither acted on nor answered by that process. Every payload is still
answered in a split runtime, by the executor's process (it takes ``cmd/speed`` too) and the
planner's (``cmd/**``: unknown verbs); a robot-only runtime on its own answers neither unknown
verbs nor superseded speeds. Stops, starts and motions are never read from a ring.

Signed commands are also checked for freshness (``freshness.FreshnessGuard``, like internal
traffic; issue 26): a signed ``cmd/<verb>`` recorded off the bus and put back (its seal's
counter already taken), one out of order, one of an earlier session of its sender, or one sent
more than 10 s from this clock is refused, not acted on, and answered on the error key with
one line naming the seal's field and value. That answer is unsigned: it speaks of a message
the runtime did not take, so a replay of the executor's own ``cmd/track`` cannot end the
executor's wait with a signed refusal. Unsigned commands stay the public interface (taken when
valid, as before).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.freshness import Judgement
from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.inbox import CommandInbox
from imfo_runtime.runtime.messages import (
    COMMAND_TYPES,
    MAX_PAYLOAD_BYTES,
    Command,
    SetSpeed,
    decode_command,
    encode,
)

__all__ = ["LATEST_WINS", "CommandGate", "CommandRoute", "CommandSubscriptions",
           "command_subscriptions"]

_PEEK_LIMIT = 64 * 1024
LATEST_WINS: tuple[type, ...] = (SetSpeed,)
"""Commands of which only the newest waits in a node's queue: a speed setting supersedes the
one before it, so a flood of them costs a node one command per turn (issue 26)."""


class CommandSubscriptions(NamedTuple):
    """The command keys one process's gate subscribes, and how."""

    everything: bool
    """One callback subscriber on ``cmd/**``: every verb, unknown ones answered."""
    callbacks: tuple[str, ...]
    """Verbs subscribed one by one, each payload checked and routed from Zenoh's thread."""
    latest: tuple[str, ...]
    """Latest-wins verbs read from a one-slot ring, newest first, once per consumer step."""


def command_subscriptions(*, nodes: Iterable[str], verbs: Iterable[str]) -> CommandSubscriptions:
    """The gate's subscriptions for a process running ``nodes`` that take ``verbs``.

    The robot's process without the executor reads its latest-wins verbs from a ring and its
    other verbs one by one (no ``cmd/**``: its control loop must not pay for a flood); any
    other process subscribes ``cmd/**`` and answers everything.

    Args:
        nodes: the node names of the process.
        verbs: the verbs its nodes take.

    Returns:
        What to subscribe.
    """
    names, taken = set(nodes), sorted(set(verbs))
    if "robot" not in names or "executor" in names:
        return CommandSubscriptions(True, (), ())
    latest = tuple(verb for verb in taken if COMMAND_TYPES.get(verb) in LATEST_WINS)
    return CommandSubscriptions(False, tuple(v for v in taken if v not in latest), latest)


@dataclass
class CommandRoute:
    """Where one node takes its commands: the verbs it consumes, a check, and its queue."""

    node: str
    verbs: frozenset[str]
    queue: CommandInbox
    check: Callable[[Command], None] = field(default=lambda command: None)


class CommandGate:
    """Subscribes to ``cmd/**`` once and routes checked commands to the local nodes.

    Args:
        hub: the process hub (session, keys, error reporting).
        gate_node: the name reported as ``node`` on error answers (e.g. ``"robot+executor"``).
    """

    def __init__(self, *, hub: Hub, gate_node: str) -> None:
        self._hub = hub
        self._gate_node = gate_node
        self._routes: list[CommandRoute] = []
        self._verbs: frozenset[str] = frozenset()  # kept with the routes: read per sample
        self.accepted = 0
        self.stale_refused = 0
        """Signed commands refused as replayed, reordered, of an earlier session or too old."""
        self._guard = hub.freshness_guard()
        self._subscribers: list[Any] = []
        self._rings: list[Any] = []  # the latest-wins verbs' ring subscribers
        self.subscriptions = CommandSubscriptions(True, (), ())
        """What :meth:`start` subscribed."""
        self.latest_read = 0
        """Latest-wins samples read from the rings (the rest were superseded unread)."""

    def add_route(self, *, node: str, verbs: tuple[str, ...], loop: asyncio.AbstractEventLoop,
                  check: Callable[[Command], None] | None = None, maxsize: int = 256,
                  polled: bool = False) -> CommandInbox:
        """Register a node's verbs; return the queue its commands arrive on (bounded; a
        ``cmd/speed`` replaces the one still waiting: :data:`LATEST_WINS`; ``polled``: the
        node takes them with ``take()`` and its loop is never woken for them)."""
        unknown = set(verbs) - set(COMMAND_TYPES)
        if unknown:
            raise InputError(f"node {node}: unknown command verbs {sorted(unknown)}")

        def on_full(command: Command) -> None:
            self._hub.report_error(node=node, key=self._hub.keys.command(_verb_of(command)),
                                   error=f"{node}: command queue full ({maxsize}); command dropped",
                                   command_id=command.command_id)

        queue = self._hub.watch_queue(
            CommandInbox(loop=loop, maxsize=maxsize, latest_wins=LATEST_WINS, on_drop=on_full,
                         wakes=not polled))
        self._routes.append(CommandRoute(node, frozenset(verbs), queue, check or (lambda c: None)))
        self._verbs = frozenset().union(*(route.verbs for route in self._routes))
        return queue

    @property
    def verbs(self) -> frozenset[str]:
        """Every verb some local node consumes."""
        return self._verbs

    def start(self) -> None:
        """Declare the command subscribers (call after every route is added:
        :func:`command_subscriptions`), then one ``consumes/<verb>/<node>`` liveliness token per
        verb a local node takes.

        A process subscribed to ``cmd/**`` (to answer unknown verbs) matches a sender's
        publisher as soon as the sender reaches it, even when its nodes drop that verb. The
        tokens say which process takes it; they follow the subscribers on the same links, so
        a sender that sees one also routes to that subscriber
        (:func:`imfo_runtime.runtime.client.wait_for_consumer`).
        """
        hub = self._hub
        plan = command_subscriptions(nodes=hub.nodes_in_process, verbs=self.verbs)
        self.subscriptions = plan
        session = hub.session
        if plan.everything:
            self._subscribers.append(hub.keep(
                session.declare_subscriber(hub.keys.commands, self._on_sample)))
        for verb in plan.callbacks:
            self._subscribers.append(hub.keep(
                session.declare_subscriber(hub.keys.command(verb), self._on_sample)))
        for verb in plan.latest:
            ring = hub.keep(session.declare_subscriber(hub.keys.command(verb),
                                                       zenoh.handlers.RingChannel(1)))
            self._subscribers.append(ring)
            self._rings.append(ring)
        liveliness = session.liveliness()
        for route in self._routes:
            for verb in sorted(route.verbs):
                hub.keep(liveliness.declare_token(hub.keys.consumer(verb, route.node)))

    def poll_latest(self) -> int:
        """Read the newest sample of each latest-wins ring, if one came since the last call,
        and check and route it like a callback's (call from the consuming node's loop, once a
        step; nothing to read without rings).

        Returns:
            How many samples were read (0 or 1 per ring).
        """
        read = 0
        for ring in self._rings:
            sample = ring.try_recv()
            if sample is not None:
                read += 1
                self._on_sample(sample)
        self.latest_read += read
        return read

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        guard = self._guard
        if guard is None or not self._consumes(key):
            self.handle(key, payload)
            return
        attachment = sample.attachment
        judgement = guard.judge(key, payload, None if attachment is None else attachment.to_bytes())
        if judgement.verdict == "unsigned":
            self.handle(key, payload, vouch=False)
        elif judgement.taken:
            self.handle(key, payload)
        else:
            self.refuse_stale(key, payload, judgement)

    def _consumes(self, key: str) -> bool:
        """Whether a local node acts on this key's verb (an unknown verb is answered too)."""
        verb = self._hub.keys.verb_of(key)
        return verb is not None and (verb not in COMMAND_TYPES or verb in self._verbs)

    def refuse_stale(self, key: str, payload: bytes, judgement: Judgement) -> str:
        """Refuse a signed command the freshness guard dropped: not acted on, answered (unsigned)
        on the error key with the seal's field and value (runs on Zenoh's thread).

        Args:
            key: the command key.
            payload: the command's bytes.
            judgement: the guard's verdict, with its reason.

        Returns:
            The one-line refusal.
        """
        verb = self._hub.keys.verb_of(key)
        error = (f"cmd/{verb}: signed command refused ({judgement.verdict}), not acted on: "
                 f"{judgement.reason}; send a new command")
        self.stale_refused += 1
        self._hub.report_error(node=self._gate_node, key=key, error=error,
                               payload_bytes=len(payload), command_id=_peek_command_id(payload),
                               signed=False)
        return error

    def handle(self, key: str, payload: bytes, *, vouch: bool = True) -> str | None:
        """Check one command payload and route it (runs on Zenoh's thread).

        Args:
            key: the command key.
            payload: the command's bytes.
            vouch: sign the refusal (when the hub has a secret); False for an unsigned command.

        Returns:
            The one-line refusal (also answered on the error key), or None when accepted or
            not for this process.
        """
        verb = self._hub.keys.verb_of(key)
        if verb is None or not self._consumes(key):
            return None  # not a command, or another process's node consumes this verb
        try:
            command = decode_command(verb, payload)
            routes = [route for route in self._routes if verb in route.verbs]
            for route in routes:
                route.check(command)
        except Exception as exc:  # a check must never take the gate down
            error = str(exc) if isinstance(exc, InputError) else (
                f"cmd/{verb}: refused ({type(exc).__name__}: {exc})")
            self._hub.report_error(node=self._gate_node, key=key, error=error,
                                   payload_bytes=len(payload), command_id=_peek_command_id(payload),
                                   signed=vouch)
            return error
        self.accepted += 1
        for route in routes:
            route.queue.push_threadsafe(command)
        return None

    def submit(self, verb: str, command: Command) -> str | None:
        """A local node's own command: checked and routed like one from the bus.

        Returns:
            The refusal (one line) or None. Only the caller learns which of its commands was
            refused; the error key still carries the answer for listeners.
        """
        return self.handle(self._hub.keys.command(verb), encode(command))

    def close(self) -> None:
        """Stop routing (the subscriber is undeclared by the hub)."""
        for route in self._routes:
            route.queue.close()
        self._rings.clear()
        for subscriber in self._subscribers:
            with contextlib.suppress(Exception):
                subscriber.undeclare()
        self._subscribers.clear()


def _verb_of(command: Command) -> str:
    for verb, kind in COMMAND_TYPES.items():
        if type(command) is kind:
            return verb
    return "unknown"


class _IdOnly(msgspec.Struct):
    command_id: str | None = None


_ID_DECODER = msgspec.json.Decoder(_IdOnly)


def _peek_command_id(payload: bytes) -> str | None:
    """The ``command_id`` of a refused payload, when it has a readable one (echoed in errors)."""
    if len(payload) > min(_PEEK_LIMIT, MAX_PAYLOAD_BYTES):
        return None
    try:
        value = _ID_DECODER.decode(payload).command_id
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    return value[:64] if isinstance(value, str) else None
