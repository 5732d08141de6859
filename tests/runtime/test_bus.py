"""Zenoh configuration (scouting off, shared memory off, pass-through files, endpoint
warnings), signing, sessions, and the asyncio bridge."""

from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh
from _fixtures_runtime import free_port, subprocess_env, wait_until

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import (
    BusConfig,
    BusError,
    JsonPublisher,
    SampleQueue,
    is_loopback_host,
    is_signed_by,
    listen_endpoints,
    non_loopback_endpoints,
    open_session,
    put_json,
    read_secret,
    subscribe_queue,
    warn_non_loopback,
    zenoh_config,
)
from imfo_runtime.runtime.messages import TaskEvent, decode_message


def _get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def test_default_config_has_multicast_scouting_off_and_loopback_endpoints():
    config = zenoh_config(BusConfig(listen=("tcp/127.0.0.1:7447",), connect=()))
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(config, "mode") == "peer"


def test_config_file_is_passed_through_but_multicast_stays_off(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "router", // a JSON5 comment\n'
                    '  scouting: { multicast: { enabled: true } },\n'
                    '  listen: { endpoints: ["tcp/127.0.0.1:9999"] } }')
    config = zenoh_config(BusConfig(config_file=path))
    assert _get(config, "mode") == "router"
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:9999"]
    assert _get(config, "scouting/multicast/enabled") is False
    overridden = zenoh_config(BusConfig(config_file=path, listen=("tcp/127.0.0.1:1234",)))
    assert _get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:1234"]


def test_shared_memory_is_off_unless_asked_for_even_when_a_file_turns_it_on(tmp_path):
    assert _get(zenoh_config(BusConfig()), "transport/shared_memory/enabled") is False
    assert _get(zenoh.Config(), "transport/shared_memory/enabled") is True  # Zenoh's own default
    path = tmp_path / "shm.json5"
    path.write_text('{ transport: { shared_memory: { enabled: true } } }')
    assert _get(zenoh_config(BusConfig(config_file=path)), "transport/shared_memory/enabled") is False
    assert _get(zenoh_config(BusConfig(config_file=path, shared_memory=True)),
                "transport/shared_memory/enabled") is True


_SHM_SENDER = """
import sys, time, zenoh
from imfo_runtime.runtime.bus import BusConfig, open_session
session = open_session(BusConfig(listen=(), connect=(sys.argv[1],), shared_memory=True))
publisher = session.declare_publisher("test/shm", congestion_control=zenoh.CongestionControl.BLOCK)
while not publisher.matching_status.matching:
    time.sleep(0.01)
for _ in range(20):  # paced: Zenoh starts its shared-memory pool lazily, in the background
    publisher.put(bytes(100 * 1024))
    time.sleep(0.025)
time.sleep(0.3)
session.close()
"""


def _shm_mapped_bytes() -> int:
    ranges = set()
    for line in Path("/proc/self/maps").read_text().splitlines():
        parts = line.split(maxsplit=5)
        if len(parts) == 6 and parts[5].startswith("/dev/shm/"):
            ranges.add(tuple(int(x, 16) for x in parts[0].split("-")))
    return sum(end - start for start, end in ranges)


@pytest.mark.parametrize("receiver_shm", [False, True], ids=["default-off", "turned-on"])
def test_a_shared_memory_sender_maps_nothing_into_a_default_receiver(runtime_endpoint, receiver_shm):
    receiver = open_session(BusConfig(listen=(runtime_endpoint,), connect=(),
                                      shared_memory=receiver_shm))
    got: list[int] = []
    receiver.declare_subscriber("test/shm", lambda sample: got.append(len(sample.payload.to_bytes())))
    before = _shm_mapped_bytes()
    try:
        subprocess.run([sys.executable, "-c", _SHM_SENDER, runtime_endpoint], check=True,
                       timeout=30, env=subprocess_env())
        grown = _shm_mapped_bytes() - before
    finally:
        receiver.close()
    assert got == [100 * 1024] * 20
    if receiver_shm:  # the control: with it on, the sender's 16 MiB pool lands in this process
        assert grown >= 16 * 1024 * 1024
    else:
        assert grown == 0


def test_listen_endpoints_resolve_files_modes_and_the_no_listen_default(tmp_path):
    assert listen_endpoints(zenoh_config(BusConfig())) == ()  # not Zenoh's tcp/[::]:0
    assert listen_endpoints(zenoh_config(BusConfig(listen=("tcp/127.0.0.1:5",)))) == ("tcp/127.0.0.1:5",)
    bare = tmp_path / "bare.json5"
    bare.write_text("{ }")
    # a file that sets no listen endpoints listens nowhere, not on zenoh's every-interface default
    assert listen_endpoints(zenoh_config(BusConfig(config_file=bare))) == ()
    bare_router = tmp_path / "bare_router.json5"
    bare_router.write_text("{ mode: 'router' }")
    assert listen_endpoints(zenoh_config(BusConfig(config_file=bare_router))) == ()
    router = tmp_path / "router.json5"
    router.write_text('{ mode: "router", listen: { endpoints: { router: ["tcp/0.0.0.0:7447"], '
                      'peer: ["tcp/127.0.0.1:0"] } } }')
    assert listen_endpoints(zenoh_config(BusConfig(config_file=router))) == ("tcp/0.0.0.0:7447",)
    assert listen_endpoints(zenoh_config(BusConfig(mode="client", listen=("tcp/0.0.0.0:1",)))) == ()


def test_non_loopback_listen_endpoints_are_named_in_one_warning_line_each():
    endpoints = ("tcp/127.0.0.1:7447", "tcp/0.0.0.0:7447", "tcp/[::]:7448", "tcp/[::1]:7449",
                 "tcp/192.168.1.20:7450", "tcp/localhost:7451", "tls/lab-pc.example:7452",
                 "udp/127.0.0.2:7453", "unixsock-stream/tmp/imfo.sock", "tcp/127.0.0.1:7454#iface=lo")
    assert non_loopback_endpoints(endpoints) == (
        "tcp/0.0.0.0:7447", "tcp/[::]:7448", "tcp/192.168.1.20:7450", "tls/lab-pc.example:7452")
    out = io.StringIO()
    lines = warn_non_loopback(["tcp/0.0.0.0:7447", "tcp/127.0.0.1:1"], out=out)
    assert out.getvalue().splitlines() == lines and len(lines) == 1
    assert lines[0].startswith("imfo: warning: listen endpoint tcp/0.0.0.0:7447 is not loopback")
    assert warn_non_loopback(["tcp/127.0.0.1:7447"], out=out) == []


def test_opening_a_session_warns_before_it_binds_a_non_loopback_endpoint(capsys):
    # 192.0.2.1 (TEST-NET-1) is on no interface here: the bind fails, nothing is exposed.
    # Without allow_remote it is refused before anything (the next test).
    with pytest.raises(BusError, match="cannot open the zenoh session"):
        open_session(BusConfig(listen=("tcp/192.0.2.1:7447",), connect=(), allow_remote=True))
    err = capsys.readouterr().err.splitlines()
    assert err == ["imfo: warning: listen endpoint tcp/192.0.2.1:7447 is not loopback: it accepts "
                   "connections from other machines (use tcp/127.0.0.1:PORT to stay on this one)"]
    session = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=()))
    session.close()
    assert capsys.readouterr().err == ""


def test_secret_files_are_checked(tmp_path):
    good = tmp_path / "secret"
    good.write_text("  0123456789abcdef-xyz\n")
    assert read_secret(good) == b"0123456789abcdef-xyz"
    short = tmp_path / "short"
    short.write_text("tooshort")
    with pytest.raises(InputError, match="holds 8 bytes; give at least 16"):
        read_secret(short)
    with pytest.raises(InputError, match="cannot read it"):
        read_secret(tmp_path / "missing")


async def test_signed_puts_verify_and_forgeries_do_not(runtime_endpoint):
    secret = b"s" * 32
    server = open_session(BusConfig(listen=(runtime_endpoint,), connect=()))
    client = open_session(BusConfig(listen=(), connect=(runtime_endpoint,)))
    verdicts: list[tuple[bytes, bool]] = []
    try:
        client.declare_subscriber("test/signed/*", lambda sample: verdicts.append(
            (sample.payload.to_bytes(), is_signed_by(secret, sample))))
        publisher = JsonPublisher(server, "test/signed/a", drop_when_congested=False, secret=secret)
        await wait_until(lambda: publisher._publisher.matching_status.matching, what="match")
        event = TaskEvent(robot_id="r", node="robot", seq=0, sim_time=0.0, wall_time=0.0, event="x")
        publisher.put(event)
        put_json(server, "test/signed/b", event, secret=secret)
        put_json(server, "test/signed/c", event)  # unsigned
        put_json(server, "test/signed/d", event, secret=b"w" * 32)  # another secret
        # A seal copied from a signed sample onto another key or payload:
        from imfo_runtime.runtime.freshness import Sealer
        copied = Sealer(secret, sender="t").attachment("test/signed/a", b"{}")
        server.put("test/signed/e", b"{}", attachment=copied)
        server.put("test/signed/a", b"{ }", attachment=copied)
        await wait_until(lambda: len(verdicts) == 6, what="6 samples")
        assert [ok for _, ok in verdicts] == [True, True, False, False, False, False]
    finally:
        client.close()
        server.close()


def test_bad_config_files_and_endpoints_give_one_line_errors(tmp_path):
    with pytest.raises(BusError, match="does not exist"):
        zenoh_config(BusConfig(config_file=tmp_path / "missing.json5"))
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(BusError, match="is not valid") as info:
        zenoh_config(BusConfig(config_file=broken))
    assert "\n" not in str(info.value)
    with pytest.raises(BusError, match="must look like tcp/127.0.0.1:7447"):
        zenoh_config(BusConfig(listen=("127.0.0.1:7447",)))


def test_port_in_use_is_a_one_line_error():
    runtime_endpoint = f"tcp/127.0.0.1:{free_port()}"
    first = open_session(BusConfig(listen=(runtime_endpoint,), connect=()))
    try:
        with pytest.raises(BusError, match="address already in use") as info:
            open_session(BusConfig(listen=(runtime_endpoint,), connect=()))
        assert "\n" not in str(info.value) and runtime_endpoint in str(info.value)
    finally:
        first.close()


async def test_drop_oldest_keeps_the_newest_and_counts_drops():
    queue = SampleQueue(loop=asyncio.get_running_loop(), maxsize=3, policy="drop_oldest")
    thread = threading.Thread(target=lambda: [queue.push_threadsafe(i) for i in range(10)])
    thread.start()
    thread.join()
    await wait_until(lambda: queue.delivered == 10)
    assert [queue.get_nowait() for _ in range(3)] == [7, 8, 9]
    assert queue.dropped == 7


async def test_drop_newest_keeps_arrival_order_and_reports_each_drop():
    dropped: list[int] = []
    queue = SampleQueue(loop=asyncio.get_running_loop(), maxsize=2, policy="drop_newest",
                        on_drop=dropped.append)
    for item in range(5):
        queue.push_threadsafe(item)
    await wait_until(lambda: len(dropped) == 3)
    assert [queue.get_nowait(), queue.get_nowait()] == [0, 1]
    assert dropped == [2, 3, 4] and queue.dropped == 3


def test_queue_settings_are_checked():
    loop = asyncio.new_event_loop()
    try:
        with pytest.raises(ValueError, match="maxsize 0 must be >= 1"):
            SampleQueue(loop=loop, maxsize=0)
        with pytest.raises(ValueError, match="policy 'lifo'"):
            SampleQueue(loop=loop, policy="lifo")  # type: ignore[arg-type]
    finally:
        loop.close()


def test_a_closed_loop_does_not_break_zenoh_threads():
    loop = asyncio.new_event_loop()
    queue = SampleQueue(loop=loop, maxsize=4)
    calls: list[object] = []
    handoff = loop.call_soon_threadsafe

    def counted(*args):
        calls.append(args[1])
        return handoff(*args)

    loop.call_soon_threadsafe = counted  # type: ignore[method-assign]
    loop.close()
    errors: list[BaseException] = []

    def zenoh_thread():
        try:
            queue.push_threadsafe(1)  # must not raise on the (Zenoh) thread
            queue.push_threadsafe(2)
        except BaseException as error:  # noqa: BLE001 - what the thread would die of
            errors.append(error)

    thread = threading.Thread(target=zenoh_thread)
    thread.start()
    thread.join()
    assert errors == []
    # the first push found the loop closed; the second was dropped without asking it again
    assert calls == [1]
    assert queue.delivered == 0 and queue.dropped == 0 and queue.qsize() == 0


async def test_loopback_bridge_delivers_every_sample_in_order(runtime_endpoint):
    loop = asyncio.get_running_loop()
    server = open_session(BusConfig(listen=(runtime_endpoint,), connect=()))
    client = open_session(BusConfig(listen=(), connect=(runtime_endpoint,)))
    try:
        subscription = subscribe_queue(client, "test/bridge/*", loop=loop, maxsize=1024,
                                       transform=lambda r: (r.key, decode_message(r.payload)))
        publisher = JsonPublisher(server, "test/bridge/event", drop_when_congested=False)
        await wait_until(lambda: publisher._publisher.matching_status.matching, what="match")
        for seq in range(500):
            publisher.put(TaskEvent(robot_id="r", node="n", seq=seq, sim_time=seq * 0.01,
                                    wall_time=0.0, event="tick"))
        received = [await asyncio.wait_for(subscription.queue.get(), 10) for _ in range(500)]
        assert [message.seq for _, message in received] == list(range(500))
        assert {key for key, _ in received} == {"test/bridge/event"}
        assert subscription.queue.dropped == 0 and publisher.published == 500
        subscription.close()
    finally:
        client.close()
        server.close()


async def test_slow_consumer_drops_oldest_samples_not_the_session(runtime_endpoint):
    loop = asyncio.get_running_loop()
    server = open_session(BusConfig(listen=(runtime_endpoint,), connect=()))
    client = open_session(BusConfig(listen=(), connect=(runtime_endpoint,)))
    try:
        subscription = subscribe_queue(client, "test/slow", loop=loop, maxsize=8)
        publisher = JsonPublisher(server, "test/slow", drop_when_congested=False)
        await wait_until(lambda: publisher._publisher.matching_status.matching, what="match")
        for seq in range(200):
            publisher.put(TaskEvent(robot_id="r", node="n", seq=seq, sim_time=0.0, wall_time=0.0,
                                    event="tick"))
        queue = subscription.queue
        await wait_until(lambda: queue.delivered == 200, what="all samples")
        kept = [decode_message(queue.get_nowait().payload).seq for _ in range(queue.qsize())]
        assert kept == list(range(192, 200))
        assert queue.dropped == 192
        subscription.close()
    finally:
        client.close()
        server.close()


def test_a_config_files_remote_listen_endpoint_is_refused_without_allow_remote(tmp_path):
    wide = tmp_path / "wide.json5"
    wide.write_text('{ listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    with pytest.raises(InputError, match=(
            r"^zenoh config '.*wide\.json5' listen/endpoints: endpoint tcp/0\.0\.0\.0:7447 is "
            r"not loopback .*give --allow-remote")):
        open_session(BusConfig(config_file=wide))
    with pytest.raises(InputError, match=r"^--listen: endpoint tcp/\[::\]:1 is not loopback"):
        open_session(BusConfig(listen=("tcp/[::]:1",)))
    # --listen wins over the file: a loopback one opens (the file's 0.0.0.0 is not used)
    port = free_port()
    session = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",), config_file=wide))
    session.close()


@pytest.mark.parametrize(("host", "local"), [
    ("127.0.0.1", True), ("127.3.2.1", True), ("::1", True), ("::1%lo", True),
    ("localhost", True), ("LOCALHOST", True), ("0.0.0.0", False), ("::", False),
    ("192.168.1.20", False), ("lab-pc.example", False)])
def test_loopback_hosts_are_this_machine_only(host, local):
    assert is_loopback_host(host) is local
