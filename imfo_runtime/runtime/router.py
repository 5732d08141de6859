"""A Zenoh router for IMFO processes: zenoh's own router mode, held open by a thin run loop.

Robot (``imfo runtime``), planner and workbench processes connect to the router in client mode
(``docs/zenoh/client.json5``); the router forwards between them and, when its config file has
an ``access_control`` section, enforces it on every client's link (``docs/zenoh-router.md``).

The router is a plain ``zenoh.open()`` session with ``mode: "router"`` — no broker of our own.
Whatever the config file says, this module forces:

- multicast scouting off (from :func:`imfo_runtime.runtime.bus.zenoh_config`): routers and
  clients meet only through explicit endpoints;
- shared memory off (``transport/shared_memory/enabled: false``): a router only forwards, and a
  client process that sent through shared memory left its buffers mapped in the receiver;
- explicit listen endpoints: ``--listen``, else the file's, else ``tcp/127.0.0.1:7447`` — never
  zenoh's own router default ``tcp/[::]:7447``, which binds every interface.

An endpoint other machines can reach is refused unless ``allow_remote`` (``--allow-remote``), and
then gets a warning line (it should be TLS with client certificates and access control:
``docs/zenoh/router-tls.json5``).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from imfo_runtime.runtime.bus import (
    ZENOH_DEFAULT_LISTEN,
    BusConfig,
    BusError,
    non_loopback_endpoints,
    refuse_remote_listen,
    zenoh_config,
)

__all__ = [
    "DEFAULT_ROUTER_ENDPOINT",
    "RouterConfig",
    "open_router",
    "router_listen_endpoints",
    "router_zenoh_config",
    "run_router",
]

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class RouterConfig:
    """How the router process listens and what it loads.

    Attributes:
        listen: endpoints to listen on; None keeps the config file's, or ``tcp/127.0.0.1:7447``.
        connect: other routers to connect to (a router per machine, linked); None keeps the
            file's (or none).
        config_file: a Zenoh JSON5 config (access control, TLS, user/password) passed through;
            its ``mode`` must be ``"router"`` or absent.
        allow_remote: listen where other machines can connect (``--allow-remote``); refused
            otherwise, whether the endpoint comes from ``listen`` or the file.
    """

    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    config_file: Path | None = None
    allow_remote: bool = False


def router_zenoh_config(router: RouterConfig) -> zenoh.Config:
    """Build the router's Zenoh config: the file, router mode, explicit listen, scouting and shm off.

    Raises:
        BusError: the file is missing, not valid JSON5, says another mode, or an endpoint is
            malformed (one line naming the field and value).
    """
    config = zenoh_config(BusConfig(connect=router.connect, config_file=router.config_file))
    mode = json.loads(config.get_json("mode"))
    if router.config_file is not None and mode not in (None, "router"):
        raise BusError(f"zenoh config file {str(router.config_file)!r}: mode {mode!r} is not 'router' "
                       "(that file is for a client or a peer; give `imfo router` a router config)")
    file_listen = json.loads(config.get_json("listen/endpoints")) if router.config_file else None
    listen = router_listen_endpoints(listen=router.listen, file_listen=file_listen)
    refuse_remote_listen(listen, allow_remote=router.allow_remote, field="--listen" if (
        router.listen is not None or router.config_file is None) else (
        f"zenoh config {str(router.config_file)!r} listen/endpoints"))
    for key, value in (("mode", "router"), ("listen/endpoints", list(listen)),
                       ("transport/shared_memory/enabled", False)):
        try:
            config.insert_json5(key, json.dumps(value))
        except Exception as exc:  # zenoh's ZError text is multi-line
            raise BusError(f"zenoh config {key} = {value!r} refused: {_first_line(exc)}") from None
    return config


def router_listen_endpoints(*, listen: Sequence[str] | None, file_listen: Any) -> tuple[str, ...]:
    """The endpoints the router listens on.

    Args:
        listen: ``--listen`` endpoints (None: not given).
        file_listen: the loaded config's ``listen/endpoints`` (a list, or zenoh's per-mode
            mapping ``{"router": [...], "peer": [...]}`` when the file sets none); None: no file.

    Returns:
        ``listen`` if given; else the file's router endpoints, unless they are zenoh's
        all-interfaces default; else ``(DEFAULT_ROUTER_ENDPOINT,)``.

    Raises:
        BusError: an endpoint is malformed or the list is empty.
    """
    if listen is not None:
        chosen = tuple(listen)
    elif isinstance(file_listen, list) and file_listen:
        chosen = tuple(file_listen)
    elif isinstance(file_listen, dict) and file_listen.get("router") not in (
            None, [], ZENOH_DEFAULT_LISTEN["router"]):
        chosen = tuple(file_listen["router"])
    else:
        chosen = (DEFAULT_ROUTER_ENDPOINT,)
    if not chosen:
        raise BusError("router listen endpoints are empty: a router needs at least one, "
                       f"e.g. {DEFAULT_ROUTER_ENDPOINT}")
    for endpoint in chosen:
        protocol, _, address = str(endpoint).partition("/")
        if not protocol or not address or any(ch.isspace() for ch in str(endpoint)):
            raise BusError(f"router listen endpoint {endpoint!r} must look like {DEFAULT_ROUTER_ENDPOINT}")
    return chosen


def open_router(router: RouterConfig) -> zenoh.Session:
    """Open the router session; a port already in use becomes a one-line :class:`BusError`."""
    config = router_zenoh_config(router)
    try:
        return zenoh.open(config)
    except Exception as exc:
        text = str(exc)
        where = ", ".join(json.loads(config.get_json("listen/endpoints")))
        if "Address already in use" in text or "os error 98" in text:
            raise BusError(f"cannot listen on {where}: address already in use (another router or "
                           "`imfo runtime` holds it); stop that one or pass --listen "
                           "tcp/127.0.0.1:<port>") from None
        raise BusError(f"cannot open the zenoh router on {where}: {_first_line(exc)}") from None


def run_router(router: RouterConfig, *, announce: Callable[[str], None] | None = None,
               stop: threading.Event | None = None) -> int:
    """Hold a router session open until SIGINT/SIGTERM (or ``stop`` is set); return 0.

    Args:
        router: how to listen and what to load.
        announce: receives the warning lines and one line once the router is up (default: stderr).
        stop: set it to stop from another thread (None: only signals stop the router; signal
            handlers are installed only when called from the main thread).

    Raises:
        BusError: the config is refused or the session could not open.
    """
    say = announce or (lambda line: print(line, file=sys.stderr, flush=True))
    config = router_zenoh_config(router)
    listen = tuple(json.loads(config.get_json("listen/endpoints")))
    for endpoint in non_loopback_endpoints(listen):
        say(f"imfo router: warning: {endpoint} is reachable from other machines; use TLS with "
            "client certificates and access control there (docs/zenoh-router.md)")
    stopping = stop or threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: stopping.set())
    try:
        session = open_router(router)
        try:
            access = json.loads(config.get_json("access_control/enabled")) is True
            say(f"imfo router: up on {','.join(listen)} (zid {session.info.zid()}, access control "
                f"{'on' if access else 'off'}, multicast scouting off, shared memory off)")
            # A timed wait: the signal handler runs between waits even where a lock wait is not
            # interrupted by signals.
            while not stopping.wait(0.2):
                pass
        finally:
            session.close()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    say("imfo router: stopped")
    return 0


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
