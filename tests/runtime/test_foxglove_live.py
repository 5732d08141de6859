"""The live Foxglove view (``imfo runtime --foxglove``): loopback only unless allowed, and a
WebSocket client gets the same channels a recording has (issue 28, point 2)."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from pathlib import Path

import pytest
import websockets
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from imfo_runtime.cli import main
from imfo_runtime.errors import InputError
from imfo_runtime.runtime import BusConfig, open_session
from imfo_runtime.runtime.foxglove_live import (
    DEFAULT_FOXGLOVE_PORT,
    FoxgloveAddress,
    FoxgloveLive,
    parse_foxglove_address,
)
from imfo_runtime.runtime.keys import KeySpace

KEYS = KeySpace()
HOME = [4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233]


@pytest.mark.parametrize(("text", "expected"), [
    ("127.0.0.1:8765", FoxgloveAddress("127.0.0.1", 8765)),
    ("127.0.0.1", FoxgloveAddress("127.0.0.1", DEFAULT_FOXGLOVE_PORT)),
    ("localhost:0", FoxgloveAddress("localhost", 0)),
    ("[::1]:65535", FoxgloveAddress("::1", 65535)),
    ("127.8.0.1:1", FoxgloveAddress("127.8.0.1", 1)),
])
def test_loopback_addresses_are_taken(text, expected):
    assert parse_foxglove_address(text) == expected


@pytest.mark.parametrize(("text", "needle"), [
    ("0.0.0.0:8765", "not loopback"),
    ("192.168.1.20:8765", "not loopback"),
    ("robot.local:8765", "not loopback"),
    ("127.0.0.1:65536", "outside 0-65535"),
    ("127.0.0.1:-1", "outside 0-65535"),
    ("127.0.0.1:web", "is not a number"),
    (":8765", "HOST:PORT"),
])
def test_other_addresses_are_refused_in_one_line(text, needle):
    with pytest.raises(InputError, match=needle) as caught:
        parse_foxglove_address(text)
    assert len(str(caught.value).splitlines()) == 1 and text in str(caught.value)


def test_a_remote_host_needs_allow_remote():
    assert parse_foxglove_address("0.0.0.0:8765", allow_remote=True) == FoxgloveAddress("0.0.0.0", 8765)


def test_the_runtime_cli_refuses_a_remote_foxglove_host_and_a_folder_to_record_to(capsys, tmp_path):
    assert main(["runtime", "--foxglove", "0.0.0.0:8765"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--allow-remote" in err and "0.0.0.0:8765" in err
    assert main(["runtime", "--record", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a folder" in err


def _listening_hosts(port: int) -> set[str]:
    """The local addresses listening on ``port`` (IPv4 and IPv6), from /proc/net/tcp*."""
    hosts = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            address, state = fields[1], fields[3]
            host, port_hex = address.rsplit(":", 1)
            if state == "0A" and int(port_hex, 16) == port:
                hosts.add(host)
    return hosts


def _state(seq: int) -> bytes:
    return json.dumps({"type": "jaco_state", "schema_version": 1, "robot_id": "jaco1",
                       "node": "robot", "seq": seq, "sim_time": seq / 100,
                       "wall_time": time.time(), "q": HOME, "qd": [0.0] * 6, "q_target": HOME,
                       "fingers": [0.2] * 3, "grip_pos": [0.2, -0.25, 0.5], "tracking": False,
                       "objects": {"cup_1": [0.28, -0.58, 0.0, 1.0, 0.0, 0.0, 0.0]}}).encode()


async def test_a_websocket_client_sees_the_runtime_channels_on_loopback():
    session = open_session(BusConfig(listen=(), connect=()))
    live = FoxgloveLive(session=session, key_exprs=(KEYS.everything,),
                        address=parse_foxglove_address("127.0.0.1:0"))
    try:
        assert _listening_hosts(live.address.port) == {"0100007F"}  # 127.0.0.1 only
        session.put(KEYS.state, _state(0))
        async with websockets.connect(f"ws://127.0.0.1:{live.address.port}",
                                      subprotocols=["foxglove.sdk.v1"]) as client:
            channels: dict[str, dict] = {}
            info = json.loads(await asyncio.wait_for(client.recv(), 10))
            assert info["op"] == "serverInfo"
            wanted = {KEYS.state, *(f"{KEYS.base}/foxglove/{name}"
                                    for name in ("transforms", "scene", "joints"))}
            while not wanted <= set(channels):
                message = json.loads(await asyncio.wait_for(client.recv(), 10))
                if message["op"] == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
            transforms = channels[f"{KEYS.base}/foxglove/transforms"]
            assert transforms["schemaName"] == "foxglove.FrameTransforms"
            assert channels[KEYS.state]["schemaName"] == "JacoState"
            assert channels[f"{KEYS.base}/foxglove/joints"]["encoding"] == "json"
            await client.send(json.dumps({"op": "subscribe",
                                          "subscriptions": [{"id": 7, "channelId": transforms["id"]}]}))
            frames = None
            for seq in range(1, 200):  # states until one arrives on the subscription
                session.put(KEYS.state, _state(seq))
                try:
                    data = await asyncio.wait_for(client.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(data, bytes) and data[0] == 1:
                    subscription, log_time = struct.unpack_from("<IQ", data, 1)
                    assert subscription == 7 and log_time > 1.7e18
                    frames = FrameTransforms.FromString(data[13:])
                    break
        assert frames is not None, "no message arrived on the subscription"
        children = {t.child_frame_id for t in frames.transforms}
        assert {"jaco1/hand/hand", "jaco1/b_base", "jaco1/cup_1"} <= children
        assert live.failed == 0
    finally:
        live.close()
        session.close()
    ends = time.monotonic() + 5  # the server's listener closes on its own thread
    while _listening_hosts(live.address.port) and time.monotonic() < ends:
        time.sleep(0.02)
    assert _listening_hosts(live.address.port) == set()
