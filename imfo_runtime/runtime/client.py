"""A client of a running runtime from another process: send commands, follow streams, ask status.

Used by ``imfo send`` / ``imfo listen``, by the notebook widgets (``send_deadline``,
``subscribe_states``) and by tests. The client is a Zenoh peer that connects to the runtime's
endpoint (``tcp/127.0.0.1:7447`` by default) and listens on nothing; multicast scouting is off.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from imfo_runtime.runtime.keys import (
    COMMAND_VERBS,
    DEFAULT_PREFIX,
    DEFAULT_ROBOT_ID,
    KeySpace,
    make_key_space,
)
from imfo_runtime.runtime.messages import (
    SCHEMA_VERSION,
    Command,
    ErrorReport,
    JacoState,
    Message,
    SetDeadline,
    StatusReport,
    decode_command,
    decode_message,
    encode,
)

__all__ = [
    "Client",
    "SendOutcome",
    "build_command",
    "send_deadline",
    "subscribe_states",
    "wait_for_consumer",
    "wait_for_tokens",
]

MATCH_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class SendOutcome:
    """What became of a sent command: its id and the runtime's error answer, if any."""

    key: str
    command_id: str | None
    error: str | None

    @property
    def ok(self) -> bool:
        """No error came back within the wait."""
        return self.error is None


def build_command(verb: str, fields: Mapping[str, Any]) -> Command:
    """A typed command from plain fields (``schema_version`` added when missing), checked.

    Raises:
        InputError: unknown verb or fields the runtime would refuse (one line).
    """

    payload = {"schema_version": SCHEMA_VERSION, **dict(fields)}
    return decode_command(verb, msgspec.json.encode(payload))


class Client:
    """A connection to a runtime.

    Args:
        connect: the runtime's endpoint(s) (default ``tcp/127.0.0.1:7447``).
        prefix, robot_id: the key space.
        zenoh_config: a Zenoh JSON5 file (TLS, access control) passed through.
        shared_memory: turn Zenoh's shared-memory transport on (off by default: see
            ``BusConfig``).
    """

    def __init__(self, *, connect: Sequence[str] | str | None = None, prefix: str = DEFAULT_PREFIX,
                 robot_id: str = DEFAULT_ROBOT_ID, zenoh_config: str | Path | None = None,
                 shared_memory: bool = False) -> None:
        endpoints: tuple[str, ...] | None
        if connect:
            endpoints = (connect,) if isinstance(connect, str) else tuple(connect)
        else:  # a config file brings its own endpoints
            endpoints = None if zenoh_config is not None else (DEFAULT_ENDPOINT,)
        self.endpoints = endpoints or ("(config file)",)
        self.keys = make_key_space(prefix=prefix, robot_id=robot_id)
        self.session = open_session(BusConfig(
            listen=() if zenoh_config is None else None, connect=endpoints,
            config_file=None if zenoh_config is None else Path(zenoh_config),
            shared_memory=shared_memory))
        self._declared: list[Any] = []

    def send(self, verb: str, command: Command | Mapping[str, Any] | bytes | str, *,
             wait_s: float = 0.3, match_timeout_s: float = MATCH_TIMEOUT_S) -> SendOutcome:
        """Send one command (typed, plain fields, or raw JSON text/bytes sent as they are).

        Waits until a runtime subscribes to the key, sends, then waits ``wait_s`` for an answer
        on the error key carrying this command's id.

        Raises:
            InputError: the command is malformed (typed/plain forms are checked before sending).
            TimeoutError: no runtime subscribes to ``cmd/<verb>`` within ``match_timeout_s``.
        """
        key = f"{self.keys.base}/cmd/{verb}"
        if isinstance(command, Mapping):
            command = build_command(verb, command)
        if isinstance(command, Command):
            if command.command_id is None:
                command = msgspec.structs.replace(command, command_id=f"send-{uuid.uuid4().hex[:10]}")
            payload, command_id = encode(command), command.command_id
        else:
            payload = command.encode() if isinstance(command, str) else bytes(command)
            command_id = _raw_command_id(payload)
        answers: list[ErrorReport] = []
        answered = threading.Event()

        def on_error(sample: zenoh.Sample) -> None:
            with contextlib.suppress(InputError):
                report = decode_message(sample.payload.to_bytes())
                if isinstance(report, ErrorReport) and report.key == key and (
                        command_id is None or report.command_id == command_id):
                    answers.append(report)
                    answered.set()

        subscriber = self.session.declare_subscriber(self.keys.error, on_error)
        publisher = self.session.declare_publisher(
            key, encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            self._wait_for_match(publisher, key, match_timeout_s)
            publisher.put(payload)
            answered.wait(wait_s)
        finally:
            publisher.undeclare()
            subscriber.undeclare()
        return SendOutcome(key=key, command_id=command_id,
                           error=answers[0].error if answers else None)

    def _wait_for_match(self, publisher: Any, key: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        verb = self.keys.verb_of(key)
        while not publisher.matching_status.matching:
            if time.monotonic() > deadline:
                if verb in COMMAND_VERBS and self.alive_nodes(timeout_s=0.2):
                    # the robot's own process subscribes only its nodes' verbs (commands.py)
                    raise TimeoutError(
                        f"no runtime node takes cmd/{verb} at {', '.join(self.endpoints)} "
                        f"(waited {timeout_s:g} s): a runtime is there, but not the process "
                        "that runs it")
                raise TimeoutError(f"no runtime subscribes to {key} at {', '.join(self.endpoints)} "
                                   f"(waited {timeout_s:g} s); is `imfo runtime` running?")
            time.sleep(0.01)
        if verb in COMMAND_VERBS:  # a runtime is there; is the one that takes the verb?
            left = max(0.0, deadline - time.monotonic())
            if not wait_for_consumer(self.session, self.keys, str(verb), timeout_s=left):
                raise TimeoutError(
                    f"no runtime node takes cmd/{verb} at {', '.join(self.endpoints)} (waited "
                    f"{timeout_s:g} s): a runtime is there, but not the process that runs it")

    def subscribe(self, key_expr: str, callback: Callable[[str, bytes], None]) -> Any:
        """Call ``callback(key, payload)`` for each sample (on Zenoh's thread); returns a handle."""
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        subscriber = self.session.declare_subscriber(key_expr, on_sample)
        self._declared.append(subscriber)
        return subscriber

    def subscribe_messages(self, key_expr: str, callback: Callable[[Message], None]) -> Any:
        """Like :meth:`subscribe`, with decoded messages (undecodable samples are skipped)."""
        def on_payload(_key: str, payload: bytes) -> None:
            with contextlib.suppress(InputError):
                callback(decode_message(payload))

        return self.subscribe(key_expr, on_payload)

    def status(self, *, timeout_s: float = 2.0, nodes: Sequence[str] = ()) -> list[StatusReport]:
        """Every node's :class:`StatusReport` (query ``status/**``).

        Args:
            timeout_s: how long the query (and the wait for ``nodes``) may take.
            nodes: nodes whose answer is wanted: the query waits (within ``timeout_s``) until
                their liveliness tokens are seen. A fresh client reaches the other processes of a
                split runtime only through gossip a moment after it connects, and a query sent
                before then is answered by the process it connected to alone.
        """
        if nodes:
            wait_for_tokens(self.session, [self.keys.alive(node) for node in nodes],
                            timeout_s=timeout_s)
        reports = []
        for reply in self.session.get(self.keys.status_all, timeout=timeout_s):
            if reply.ok is None:
                continue
            with contextlib.suppress(InputError):
                message = decode_message(reply.ok.payload.to_bytes())
                if isinstance(message, StatusReport):
                    reports.append(message)
        return reports

    def alive_nodes(self, *, timeout_s: float = 2.0) -> list[str]:
        """Names of the nodes whose liveliness tokens are up."""
        names = []
        for reply in self.session.liveliness().get(self.keys.alive_all, timeout=timeout_s):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(names)

    def close(self) -> None:
        """Undeclare subscribers and close the session."""
        for entity in self._declared:
            with contextlib.suppress(Exception):
                entity.undeclare()
        self._declared.clear()
        with contextlib.suppress(Exception):
            self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class _ClosingHandle:
    """A subscription that also closes its client."""

    def __init__(self, client: Client) -> None:
        self.client = client

    def close(self) -> None:
        self.client.close()


def wait_for_consumer(session: zenoh.Session, keys: KeySpace, verb: str, *,
                      timeout_s: float = MATCH_TIMEOUT_S) -> bool:
    """Wait until some runtime node that takes ``cmd/<verb>`` is reachable from ``session``.

    A publisher's matching status is not enough: a runtime process subscribed to ``cmd/**``
    matches as soon as the sender reaches it, and in a split launch a command sent then
    reaches only a process that drops it (peers meet through gossip a moment later). Each
    runtime's command gate declares a ``consumes/<verb>/<node>`` liveliness token after its
    subscriber; once the sender sees one, its commands reach that node.

    Args:
        session: the sender's Zenoh session.
        keys: the robot's key space.
        verb: one of ``COMMAND_VERBS``.
        timeout_s: how long to wait.

    Returns:
        True once a taker is present, False after ``timeout_s`` without one.
    """
    return wait_for_tokens(session, [keys.consumers(verb)], timeout_s=timeout_s)


def wait_for_tokens(session: zenoh.Session, keys: Sequence[str], *, timeout_s: float) -> bool:
    """Wait until a liveliness token is seen on each of ``keys`` (True), or ``timeout_s`` passes
    (False)."""
    deadline = time.monotonic() + timeout_s
    for key in keys:
        seen = threading.Event()

        def on_token(sample: zenoh.Sample, seen: threading.Event = seen) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.set()

        subscriber = session.liveliness().declare_subscriber(key, on_token, history=True)
        try:
            if not seen.wait(max(0.0, deadline - time.monotonic())):
                return False
        finally:
            subscriber.undeclare()
    return True


def send_deadline(deadline: float, **connect: Any) -> SendOutcome:
    """Send ``cmd/deadline`` (s from task start) to a running runtime.

    Args:
        deadline: the new deadline in seconds.
        **connect: :class:`Client` arguments (``connect``, ``prefix``, ``robot_id``, ``zenoh_config``).

    Raises:
        InputError: the deadline is not a finite positive number, or the runtime refused it.
        TimeoutError: no runtime is reachable.
    """
    command = SetDeadline(schema_version=SCHEMA_VERSION, deadline=_checked_deadline(deadline))
    with Client(**connect) as client:
        outcome = client.send("deadline", command)
    if outcome.error is not None:
        raise InputError(outcome.error)
    return outcome


def subscribe_states(callback: Callable[[JacoState], None], **connect: Any) -> _ClosingHandle:
    """Call ``callback`` with each :class:`JacoState` of a running runtime; ``close()`` the handle."""
    client = Client(**connect)

    def on_message(message: Message) -> None:
        if isinstance(message, JacoState):
            callback(message)

    client.subscribe_messages(client.keys.state, on_message)
    return _ClosingHandle(client)


def _checked_deadline(deadline: float) -> float:
    try:
        return build_command("deadline", {"deadline": deadline}).deadline  # type: ignore[attr-defined]
    except InputError:
        raise InputError(f"deadline {deadline!r} s must be a finite number in (0, 86400]") from None


class _IdOnly(msgspec.Struct):
    command_id: Any = None


def _raw_command_id(payload: bytes) -> str | None:
    try:
        value = msgspec.json.decode(payload, type=_IdOnly).command_id
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    return value if isinstance(value, str) else None

