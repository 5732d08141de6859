"""Zenoh configuration, session opening, and the bridge from Zenoh's threads into asyncio.

Zenoh's Python API is synchronous: subscriber callbacks run on Zenoh's own threads. The bridge
turns each sample into a plain :class:`Received` record on that thread, then hands it to the
event loop with ``loop.call_soon_threadsafe`` into a bounded ``asyncio.Queue``.

Full-queue policy (stated, counted, never blocking Zenoh's thread):
- ``"drop_oldest"`` (state streams, listeners): the oldest queued sample is discarded so the
  consumer always sees the newest; ``dropped`` counts them.
- ``"drop_newest"`` (when order of arrival matters more than freshness): the new sample is
  discarded and counted; the consumer gets an ``on_drop`` call to answer it.

Multicast scouting is forced OFF in every configuration this module builds, including ones
loaded from a user's JSON5 file: peers meet only through explicit endpoints. Zenoh shared memory
is OFF too unless the caller asks for it (``BusConfig(shared_memory=True)``, ``--shared-memory``),
whatever a config file says: with it on, every peer *process* that sends large payloads leaves
its 16 MiB shared-memory pool mapped in the receiver until the receiver exits
(``bench/shared_memory.py``). A listen endpoint that is not loopback gets a one-line warning on
stderr when the session opens.

Internal traffic between the runtime's own processes is signed: with a shared secret, every
put carries a seal as Zenoh attachment, an HMAC-SHA256 of its key, payload, sender, session
nonce and counter (``freshness``: receivers drop replays and reorders; :func:`is_signed_by`
checks the signature alone); see ``docs/messages.md``, "Internal traffic".
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import ipaddress
import json
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.freshness import Sealer, default_sealer, open_seal
from imfo_runtime.runtime.messages import ENCODING, encode

__all__ = [
    "DEFAULT_ENDPOINT",
    "ZENOH_DEFAULT_LISTEN",
    "BusConfig",
    "BusError",
    "JsonPublisher",
    "MIN_SECRET_BYTES",
    "QueueSubscription",
    "Received",
    "SampleQueue",
    "is_signed_by",
    "listen_endpoints",
    "is_loopback_host",
    "non_loopback_endpoints",
    "refuse_remote_listen",
    "open_session",
    "put_json",
    "read_secret",
    "received_from",
    "sign",
    "subscribe_into",
    "subscribe_queue",
    "warn_non_loopback",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
TX_QUEUE_BATCHES = 16
MIN_SECRET_BYTES = 16
# Protocols whose address is a host: the others (unixsock-stream, unixpipe, serial, vsock) never
# reach another machine's network stack.
_NETWORK_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws", "wss"})
QueuePolicy = Literal["drop_oldest", "drop_newest"]


class BusError(InputError):
    """The Zenoh session could not be opened as configured (one-line message)."""


ZENOH_DEFAULT_LISTEN: dict[str, list[str]] = {"router": ["tcp/[::]:7447"], "peer": ["tcp/[::]:0"]}
"""Zenoh's own ``listen/endpoints`` when nothing sets them: every interface, which
:func:`zenoh_config` never keeps."""


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    Attributes:
        listen: endpoints to listen on; None keeps the config file's (or none: never zenoh's
            all-interfaces default, :data:`ZENOH_DEFAULT_LISTEN`).
        connect: endpoints to connect to; None keeps the config file's (or none).
        mode: ``"peer"`` (default), ``"client"`` or ``"router"``; None keeps the file's.
        config_file: a Zenoh JSON5 config (TLS, access control, router mode) passed through.
        shared_memory: turn Zenoh's shared-memory transport on. Off by default, and a config
            file cannot turn it on (its default and an explicit ``true`` read the same through
            Zenoh's API): each peer process that sends large payloads leaves ~17 MB mapped in
            the receiver until the receiver exits.
        allow_remote: let :func:`open_session` listen where other machines can connect (from
            ``listen`` or the file); refused otherwise (``--allow-remote``).
    """

    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    mode: Literal["peer", "client", "router"] | None = None
    config_file: Path | None = None
    shared_memory: bool = False
    allow_remote: bool = False


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """Build the Zenoh config: the file (if any), then our overrides, multicast scouting off,
    shared memory as ``bus.shared_memory`` says (off by default).

    Raises:
        BusError: the config file is missing or not valid Zenoh JSON5, or an endpoint is malformed.
    """
    if bus.config_file is not None:
        path = Path(bus.config_file)
        if not path.is_file():
            raise BusError(f"zenoh config file {str(path)!r} does not exist")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError with a multi-line text
            raise BusError(f"zenoh config file {str(path)!r} is not valid: {_first_line(exc)}") from None
    else:
        config = zenoh.Config()
    # Gossip stays as configured: it is unicast over links already open, and lets peers that
    # reach one hub find each other's listen endpoints.
    overrides: list[tuple[str, Any]] = [("scouting/multicast/enabled", False),
                                        ("transport/shared_memory/enabled", bool(bus.shared_memory))]
    if bus.config_file is None:
        # A deeper data queue absorbs bursts while Zenoh's TX task is starved on a loaded
        # machine, so publishers block less often and states (DROP, express: one batch each)
        # are dropped only after ~160 ms of starvation at 100 Hz, not 80 ms (16: zenoh's most).
        overrides.append(("transport/link/tx/queue/size/data", TX_QUEUE_BATCHES))
    mode = bus.mode or ("peer" if bus.config_file is None else None)
    if mode is not None:
        overrides.append(("mode", mode))
    if bus.listen is not None:
        overrides.append(("listen/endpoints", list(_check_endpoints("listen", bus.listen))))
    elif bus.config_file is None or _config_value(config, "listen/endpoints") == ZENOH_DEFAULT_LISTEN:
        # Zenoh's own default (a file that sets no listen endpoints keeps it) is every
        # interface: tcp/[::]:0 for a peer, tcp/[::]:7447 for a router. None means none here.
        overrides.append(("listen/endpoints", []))
    if bus.connect is not None:
        overrides.append(("connect/endpoints", list(_check_endpoints("connect", bus.connect))))
    for key, value in overrides:
        try:
            config.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise BusError(f"zenoh config {key} = {value!r} refused: {_first_line(exc)}") from None
    return config


def open_session(bus: BusConfig, *, warn_to: IO[str] | None = None) -> zenoh.Session:
    """Open a Zenoh session; a port already in use becomes a one-line :class:`BusError`.

    Args:
        bus: how to join the bus.
        warn_to: where the one-line warning for each non-loopback listen endpoint goes
            (default stderr).

    Raises:
        InputError: a listen endpoint other machines can reach (from ``bus.listen`` or the
            config file) without ``bus.allow_remote``.
    """
    config = zenoh_config(bus)
    endpoints = listen_endpoints(config)
    field = "--listen" if bus.listen is not None or bus.config_file is None else (
        f"zenoh config {str(bus.config_file)!r} listen/endpoints")
    refuse_remote_listen(endpoints, allow_remote=bus.allow_remote, field=field)
    warn_non_loopback(endpoints, out=warn_to)
    try:
        return zenoh.open(config)
    except Exception as exc:
        text = str(exc)
        if "Address already in use" in text or "os error 98" in text:
            where = ", ".join(bus.listen or ()) or "the configured endpoint"
            raise BusError(
                f"cannot listen on {where}: address already in use (another `imfo runtime` or a "
                "notebook session holds it); stop that one or pass --listen tcp/127.0.0.1:<port>"
            ) from None
        raise BusError(f"cannot open the zenoh session: {_first_line(exc)}") from None


@dataclass(frozen=True)
class Received:
    """One sample, copied off Zenoh's thread: key, payload bytes, encoding, arrival wall time."""

    key: str
    payload: bytes
    encoding: str
    wall_time: float


def received_from(sample: zenoh.Sample) -> Received:
    """Copy what a consumer needs from a Zenoh sample (on the Zenoh thread)."""
    return Received(
        key=str(sample.key_expr),
        payload=sample.payload.to_bytes(),
        encoding=str(sample.encoding),
        wall_time=time.time(),
    )


class SampleQueue:
    """A bounded asyncio queue fed from Zenoh's threads, with a stated full-queue policy.

    Args:
        loop: the event loop that consumes the queue.
        maxsize: capacity (>= 1).
        policy: ``"drop_oldest"`` or ``"drop_newest"`` (see the module docstring).
        on_drop: called on the loop with each discarded record (e.g. to answer it on an error key).
    """

    def __init__(
        self,
        *,
        loop: asyncio.AbstractEventLoop,
        maxsize: int = 1024,
        policy: QueuePolicy = "drop_oldest",
        on_drop: Callable[[Any], None] | None = None,
    ) -> None:
        if maxsize < 1:
            raise InputError(f"maxsize {maxsize} must be >= 1")
        if policy not in ("drop_oldest", "drop_newest"):
            raise InputError(f"policy {policy!r} must be 'drop_oldest' or 'drop_newest'")
        self._loop = loop
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=maxsize)
        self._policy = policy
        self._on_drop = on_drop
        self._lock = threading.Lock()
        self._closed = False
        self.dropped = 0
        self.delivered = 0  # records put into the queue (some may be dropped later)

    def push_threadsafe(self, item: Any) -> None:
        """Hand ``item`` to the loop from any thread; a closed loop drops it silently."""
        if self._closed:
            return
        try:
            self._loop.call_soon_threadsafe(self._push, item)
        except RuntimeError:  # the loop closed while Zenoh was still delivering
            self._closed = True

    def _push(self, item: Any) -> None:
        if self._queue.full():
            if self._policy == "drop_oldest":
                discarded = self._queue.get_nowait()
            else:
                discarded = item
            self.dropped += 1
            if self._on_drop is not None:
                self._on_drop(discarded)
            if discarded is item:
                return
        self._queue.put_nowait(item)
        self.delivered += 1

    async def get(self) -> Any:
        """Wait for the next record."""
        return await self._queue.get()

    def get_nowait(self) -> Any:
        """The next record, or raise ``asyncio.QueueEmpty``."""
        return self._queue.get_nowait()

    def qsize(self) -> int:
        """Records waiting."""
        return self._queue.qsize()

    def close(self) -> None:
        """Stop accepting records (already queued ones stay readable)."""
        self._closed = True

    def __aiter__(self) -> SampleQueue:
        return self

    async def __anext__(self) -> Any:
        return await self._queue.get()


class QueueSubscription:
    """A Zenoh subscriber whose samples land in a :class:`SampleQueue`; ``close()`` undeclares."""

    def __init__(self, subscriber: Any, queue: SampleQueue) -> None:
        self._subscriber = subscriber
        self.queue = queue

    def close(self) -> None:
        """Undeclare the subscriber and close the queue."""
        self.queue.close()
        with contextlib.suppress(Exception):
            self._subscriber.undeclare()


def subscribe_queue(
    session: zenoh.Session,
    key_expr: str,
    *,
    loop: asyncio.AbstractEventLoop,
    maxsize: int = 1024,
    policy: QueuePolicy = "drop_oldest",
    transform: Callable[[Received], Any] | None = None,
) -> QueueSubscription:
    """Subscribe to ``key_expr`` and bridge its samples into an asyncio queue.

    Args:
        session: an open Zenoh session.
        key_expr: the key expression.
        loop: the consuming event loop.
        maxsize: queue capacity.
        policy: the full-queue policy.
        transform: run on Zenoh's thread on each :class:`Received` (e.g. decoding); an exception
            drops the sample. None keeps the :class:`Received` itself.

    Returns:
        The subscription; iterate ``subscription.queue`` with ``async for``.
    """
    queue = SampleQueue(loop=loop, maxsize=maxsize, policy=policy)
    return QueueSubscription(subscribe_into(session, key_expr, queue, transform=transform), queue)


def subscribe_into(session: zenoh.Session, key_expr: str, queue: SampleQueue, *,
                   transform: Callable[[Received], Any] | None = None) -> Any:
    """Declare a subscriber feeding an existing :class:`SampleQueue` (several keys, one queue).

    Returns:
        The Zenoh subscriber (``undeclare()`` it when done).
    """
    def on_sample(sample: zenoh.Sample) -> None:
        record = received_from(sample)
        if transform is not None:
            try:
                record = transform(record)
            except Exception:
                return
        queue.push_threadsafe(record)

    return session.declare_subscriber(key_expr, on_sample)


class JsonPublisher:
    """A declared Zenoh publisher that sends msgspec Structs as ``application/json``.

    Args:
        session: an open session.
        key_expr: the key.
        drop_when_congested: True drops a message Zenoh cannot queue in time for a link (the
            runtime's states: a stalled reader loses them, the others do not wait); False
            blocks until it is queued, so nothing is lost (commands, events).
        express: send at once instead of batching (lower latency for small, frequent messages).
        secret: seal every put with it (this process's default sender); None sends unsigned.
        sealer: seal every put with it (sender, session and counters of its own); wins over
            ``secret``.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, *, drop_when_congested: bool,
                 express: bool = False, secret: bytes | None = None,
                 sealer: Sealer | None = None) -> None:
        control = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        # zenoh's default publisher reliability here is best effort: a blocking stream was still
        # losing a sample now and then (a `jaco/state` seq missing at 500 Hz). Reliable on every
        # key: a dropping key then loses samples only on a link whose queue is full (that
        # reader's own), never at random on the others.
        reliability = zenoh.Reliability.RELIABLE
        self._publisher = session.declare_publisher(
            key_expr,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=control,
            express=express,
            reliability=reliability,
        )
        self.key_expr = key_expr
        self._sealer = sealer if sealer is not None else (
            None if secret is None else default_sealer(secret))
        self.published = 0

    def put(self, message: msgspec.Struct, *, signed: bool = True) -> None:
        """Encode and send one message (signed when the publisher has a secret and ``signed``)."""
        payload = encode(message)
        if self._sealer is None or not signed:
            self._publisher.put(payload)
        else:
            self._publisher.put(payload, attachment=self._sealer.attachment(self.key_expr, payload))
        self.published += 1

    def close(self) -> None:
        """Undeclare the publisher."""
        with contextlib.suppress(Exception):
            self._publisher.undeclare()


def put_json(session: zenoh.Session, key_expr: str, message: msgspec.Struct | bytes, *,
             secret: bytes | None = None, remote_only: bool = False,
             sealer: Sealer | None = None, drop_when_congested: bool = False) -> None:
    """Send one message (or raw bytes) on ``key_expr`` as ``application/json``, blocking if
    congested (unless ``drop_when_congested``).

    Args:
        session: an open session.
        key_expr: the key.
        message: a message or its encoded bytes.
        secret: seal the put with it (this process's default sender); None: unsigned.
        remote_only: deliver to other sessions only (this one got the message in-process).
        sealer: seal the put with it (wins over ``secret``).
        drop_when_congested: drop the put rather than block when Zenoh cannot queue it (a
            heartbeat: the next one follows).
    """
    payload = message if isinstance(message, bytes) else encode(message)
    if sealer is None and secret is not None:
        sealer = default_sealer(secret)
    attachment = None if sealer is None else sealer.attachment(key_expr, payload)
    destination = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
    control = (zenoh.CongestionControl.DROP if drop_when_congested
               else zenoh.CongestionControl.BLOCK)
    session.put(key_expr, payload, encoding=ENCODING, congestion_control=control,
                attachment=attachment, allowed_destination=destination)


def listen_endpoints(config: zenoh.Config) -> tuple[str, ...]:
    """The endpoints a session opened with ``config`` listens on (per-mode lists resolved)."""
    mode = _config_value(config, "mode") or "peer"
    if mode == "client":  # a client never listens
        return ()
    value = _config_value(config, "listen/endpoints")
    if isinstance(value, dict):
        value = value.get(mode, [])
    return tuple(str(endpoint) for endpoint in value or ())


def non_loopback_endpoints(endpoints: Sequence[str]) -> tuple[str, ...]:
    """The endpoints among ``endpoints`` that bind more than the loopback interface.

    ``tcp/0.0.0.0:P``, ``tcp/[::]:P``, a LAN address or any host name but ``localhost`` count;
    ``127.0.0.0/8``, ``::1`` and non-network protocols (``unixsock-stream/...``) do not.
    """
    return tuple(endpoint for endpoint in endpoints if not _is_local_endpoint(endpoint))


def refuse_remote_listen(endpoints: Sequence[str], *, allow_remote: bool,
                         field: str = "--listen") -> None:
    """Refuse a listen endpoint other machines can reach unless it is asked for by name.

    Args:
        endpoints: the listen endpoints.
        allow_remote: ``--allow-remote`` was given.
        field: where the endpoints came from, named in the error.

    Raises:
        InputError: the first such endpoint, when ``allow_remote`` is False (one line).
    """
    remote = non_loopback_endpoints(endpoints)
    if remote and not allow_remote:
        raise InputError(f"{field}: endpoint {remote[0]} is not loopback (other machines could "
                         "connect); give --allow-remote to listen there, or use "
                         "tcp/127.0.0.1:PORT")


def warn_non_loopback(endpoints: Sequence[str], *, out: IO[str] | None = None) -> list[str]:
    """Print one warning line per non-loopback listen endpoint; return the lines."""
    lines = [f"imfo: warning: listen endpoint {endpoint} is not loopback: it accepts connections "
             "from other machines (use tcp/127.0.0.1:PORT to stay on this one)"
             for endpoint in non_loopback_endpoints(endpoints)]
    stream = out if out is not None else sys.stderr
    for line in lines:
        print(line, file=stream, flush=True)
    return lines


def _is_local_endpoint(endpoint: str) -> bool:
    protocol, _, address = endpoint.partition("/")
    if protocol.lower() not in _NETWORK_PROTOCOLS:
        return True
    address = address.split("#", 1)[0].split("?", 1)[0]
    if address.startswith("["):
        host = address[1:].split("]", 1)[0]
    else:
        host = address.rsplit(":", 1)[0] if ":" in address else address
    return is_loopback_host(host)


def is_loopback_host(host: str) -> bool:
    """Whether ``host`` (an IP address, ``localhost``, or a host name) is this machine only.

    ``127.0.0.0/8``, ``::1`` (with or without a ``%zone``) and ``localhost`` are; ``0.0.0.0``,
    ``::`` (every interface), LAN addresses and other host names (which may resolve to any
    interface) are not.
    """
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%", 1)[0]).is_loopback
    except ValueError:  # a host name: it may resolve to any interface
        return False


def _config_value(config: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except Exception:
        return None


def sign(secret: bytes, key_expr: str, payload: bytes) -> bytes:
    """The bare HMAC-SHA256 of ``key_expr`` and ``payload``: proves who wrote them, not when.

    No traffic carries it any more (a recording of it replays as well as the original):
    puts and replies carry a ``freshness`` seal, which :func:`is_signed_by` requires.
    """
    return hmac.new(secret, key_expr.encode() + b"\n" + payload, hashlib.sha256).digest()


def is_signed_by(secret: bytes, sample: zenoh.Sample) -> bool:
    """True when ``sample`` carries a valid ``freshness`` seal for its key and payload under
    ``secret`` (the signature only: whether it is fresh is a receiver's
    ``freshness.FreshnessGuard``'s call)."""
    attachment = sample.attachment
    return open_seal(secret, str(sample.key_expr), sample.payload.to_bytes(),
                     None if attachment is None else attachment.to_bytes()) is not None


def read_secret(path: Path) -> bytes:
    """The shared secret of a runtime's processes from a file (surrounding whitespace dropped).

    Raises:
        InputError: the file is missing or holds fewer than :data:`MIN_SECRET_BYTES` bytes.
    """
    try:
        secret = Path(path).read_bytes().strip()
    except OSError as exc:
        raise InputError(f"--secret-file {str(path)!r}: cannot read it ({exc.strerror})") from None
    if len(secret) < MIN_SECRET_BYTES:
        raise InputError(f"--secret-file {str(path)!r}: holds {len(secret)} bytes; give at least "
                         f"{MIN_SECRET_BYTES} (e.g. `head -c 32 /dev/urandom | base64 > FILE`)")
    return secret


def _check_endpoints(name: str, endpoints: Sequence[str]) -> tuple[str, ...]:
    for endpoint in endpoints:
        protocol, _, address = endpoint.partition("/")
        if not protocol or not address or any(ch.isspace() for ch in endpoint):
            raise BusError(f"{name} endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
    return tuple(endpoints)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
