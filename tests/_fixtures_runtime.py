"""Shared fixtures for the runtime tests: free endpoints, in-process runtimes, zenoh_peer sessions,
and subprocess subscribers. Every Zenoh config here has multicast scouting off (built by
``imfo_runtime.runtime.bus``) and explicit loopback endpoints."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import sys
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
IMFO = [sys.executable, "-c", "from imfo_runtime.cli import main; main()"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def runtime_endpoint() -> str:
    """A fresh loopback endpoint for one test's runtime."""
    return f"tcp/127.0.0.1:{free_port()}"


def subprocess_env() -> dict[str, str]:
    """Environment for helper subprocesses (the repo importable, unbuffered output)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MUJOCO_GL", "egl")
    return env


@pytest.fixture
async def start_runtime() -> AsyncIterator[Callable[..., Any]]:
    """``await start_runtime(runtime_endpoint, **RuntimeConfig fields)`` -> a started ``Runtime``; all
    runtimes started through it are stopped at the end of the test. Without a ``secret`` the
    runtime is ``unsigned=True`` (the library refuses an unsigned subset of the nodes unless
    asked; these tests ask)."""
    from imfo_runtime.runtime import Runtime, RuntimeConfig

    started: list[Any] = []

    async def start(runtime_endpoint: str, **fields: Any) -> Any:
        fields.setdefault("unsigned", fields.get("secret") is None)
        runtime = Runtime(RuntimeConfig(listen=(runtime_endpoint,), **fields))
        await runtime.start()
        started.append(runtime)
        return runtime

    yield start
    for runtime in reversed(started):
        await runtime.stop()


@pytest.fixture
def zenoh_peer() -> Any:
    """``zenoh_peer(runtime_endpoint)`` -> an open Zenoh session connected to ``runtime_endpoint`` (closed after)."""
    from imfo_runtime.runtime import BusConfig, open_session

    sessions: list[Any] = []

    def connect(runtime_endpoint: str) -> Any:
        session = open_session(BusConfig(listen=(), connect=(runtime_endpoint,)))
        sessions.append(session)
        return session

    yield connect
    for session in sessions:
        session.close()


async def wait_until(predicate: Callable[[], bool], *, timeout: float = 10.0,
                     what: str = "condition") -> None:
    """Poll ``predicate`` on the event loop until true, or fail the test after ``timeout`` s."""
    ends = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > ends:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        await asyncio.sleep(0.01)


async def run_listener(runtime_endpoint: str, *key_exprs: str, count: int,
                       timeout: float = 60.0) -> list[dict[str, Any]]:
    """Run ``imfo listen KEYEXPR... --json --count N`` in a subprocess; return its parsed lines."""
    process = await asyncio.create_subprocess_exec(
        *IMFO, "listen", *key_exprs, "--json", "--count", str(count), "--connect", runtime_endpoint,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=subprocess_env())
    try:
        out, err = await asyncio.wait_for(process.communicate(), timeout)
    except TimeoutError:
        process.kill()
        await process.wait()
        raise AssertionError(f"imfo listen did not get {count} messages in {timeout:g} s") from None
    assert process.returncode == 0, err.decode()
    return [json.loads(line) for line in out.decode().splitlines()]


def runtime_cli(*args: str) -> list[str]:
    """The argv of ``imfo <args>`` run with this interpreter."""
    return [*IMFO, *args]


class Collector:
    """Decoded messages of one key expression, gathered on Zenoh's thread."""

    def __init__(self, session: Any, key_expr: str) -> None:
        from imfo_runtime.runtime.messages import decode_message

        self.messages: list[Any] = []
        self.raw: list[tuple[str, bytes]] = []

        def on_sample(sample: Any) -> None:
            payload = sample.payload.to_bytes()
            self.raw.append((str(sample.key_expr), payload))
            try:
                self.messages.append(decode_message(payload))
            except ValueError:
                pass

        self.subscriber = session.declare_subscriber(key_expr, on_sample)

    def of(self, kind: type, **fields: Any) -> list[Any]:
        """Messages of type ``kind`` whose attributes equal ``fields``."""
        return [m for m in list(self.messages) if isinstance(m, kind)
                and all(getattr(m, name) == value for name, value in fields.items())]

    def events(self, name: str) -> list[Any]:
        """Task events called ``name``."""
        from imfo_runtime.runtime.messages import TaskEvent

        return self.of(TaskEvent, event=name)


@pytest.fixture
def collect_messages() -> Any:
    """``collect_messages(session, key_expr)`` -> a :class:`Collector`."""
    return Collector


def send_command(session: Any, key: str, payload: bytes | str) -> None:
    """One reliable ``put`` (blocks rather than drops when congested)."""
    import zenoh

    session.put(key, payload, encoding="application/json",
                congestion_control=zenoh.CongestionControl.BLOCK)


async def wait_matching(session: Any, key: str, *, timeout: float = 10.0,
                        keys: Any = None) -> Any:
    """A publisher on ``key`` once some subscriber (the runtime) matches it and, for a command
    key, a node that takes the verb is reachable (every process's gate matches ``cmd/**``; in
    a split launch the taker may be a gossip hop away: ``wait_for_consumer``)."""
    import zenoh

    from imfo_runtime.runtime import wait_for_consumer
    from imfo_runtime.runtime.keys import COMMAND_VERBS, KeySpace

    keys = keys or KeySpace()
    verb = keys.verb_of(key)
    if verb in COMMAND_VERBS:
        taken = await asyncio.to_thread(wait_for_consumer, session, keys, str(verb),
                                        timeout_s=timeout)
        assert taken, f"no node takes {key} within {timeout:g} s"
    publisher = session.declare_publisher(key, encoding="application/json",
                                          congestion_control=zenoh.CongestionControl.BLOCK)
    await wait_until(lambda: publisher.matching_status.matching, timeout=timeout,
                     what=f"a subscriber on {key}")
    return publisher
