"""Zenoh configuration (scouting off, pass-through files), sessions, and the asyncio bridge."""

from __future__ import annotations

import asyncio
import json
import threading

import pytest
import zenoh
from _fixtures_runtime import free_port, wait_until

from imfo_runtime.runtime.bus import (
    BusConfig,
    BusError,
    JsonPublisher,
    SampleQueue,
    open_session,
    subscribe_queue,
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
    loop.close()
    queue.push_threadsafe(1)  # must not raise on the (Zenoh) thread
    queue.push_threadsafe(2)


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
