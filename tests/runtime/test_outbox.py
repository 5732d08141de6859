"""The outbox (publishing off the control loop) and the command inbox (bounded, latest-wins),
at their rules' boundaries (issue 26, point 3)."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.inbox import CommandInbox, enqueue
from imfo_runtime.runtime.messages import SetSpeed, StopTask
from imfo_runtime.runtime.outbox import Outbox, admit_state


def test_a_state_enters_a_full_lane_by_pushing_out_the_oldest():
    assert admit_state(pending=0, capacity=1).drop_oldest == 0
    assert admit_state(pending=3, capacity=4).drop_oldest == 0
    assert admit_state(pending=4, capacity=4).drop_oldest == 1


def _gate() -> tuple[threading.Event, threading.Event, list[str], callable]:
    entered, release = threading.Event(), threading.Event()
    sent: list[str] = []

    def blocking(name: str):
        def send() -> None:
            entered.set()
            release.wait(10)
            sent.append(name)
        return send

    return entered, release, sent, blocking


def _recorder(sent: list[str], name: str):
    return lambda: sent.append(name)


def test_a_stalled_state_lane_keeps_the_newest_states_and_counts_the_rest():
    outbox = Outbox(state_capacity=3)
    entered, release, sent, blocking = _gate()
    outbox.post_state(blocking("s0"))
    assert entered.wait(5)
    for index in range(1, 8):  # s1..s7 while s0's put hangs: only the 3 newest may wait
        outbox.post_state(_recorder(sent, f"s{index}"))
    assert outbox.dropped_states == 4
    release.set()
    assert _wait(lambda: len(sent) == 4)
    assert sent == ["s0", "s5", "s6", "s7"]
    outbox.close(timeout=1)


def test_a_blocked_reliable_put_holds_no_state_back_and_loses_nothing():
    outbox = Outbox(state_capacity=8, reliable_capacity=2)
    entered, release, sent, blocking = _gate()
    outbox.post_reliable(blocking("e0"))  # Zenoh waits on a stalled link for this event
    assert entered.wait(5)
    outbox.post_reliable(_recorder(sent, "e1"))
    outbox.post_reliable(_recorder(sent, "e2"))
    for index in range(5):
        outbox.post_state(_recorder(sent, f"s{index}"))
    assert _wait(lambda: sent.count("s4") == 1), "states waited for the blocked event"
    assert [name for name in sent if name.startswith("e")] == []
    late = threading.Thread(target=outbox.post_reliable, args=(_recorder(sent, "e3"),))
    late.start()  # the lane is full (e1, e2): the producer waits, nothing is dropped
    assert _wait(lambda: outbox.producer_waits == 1)
    assert late.is_alive()
    release.set()
    late.join(5)
    assert outbox.flush(timeout=5)
    assert [name for name in sent if name.startswith("e")] == ["e0", "e1", "e2", "e3"]
    assert outbox.dropped_states == 0
    outbox.close(timeout=1)


def test_an_unpaced_producer_waits_for_room_instead_of_dropping_states():
    outbox = Outbox(state_capacity=1)
    entered, release, sent, blocking = _gate()
    outbox.post_state(blocking("s0"))
    assert entered.wait(5)
    outbox.post_state(_recorder(sent, "s1"), wait=True)
    late = threading.Thread(target=outbox.post_state, args=(_recorder(sent, "s2"),),
                            kwargs={"wait": True})
    late.start()
    assert _wait(lambda: outbox._states.producer_waits == 1)
    release.set()
    late.join(5)
    assert outbox.flush(timeout=5) and _wait(lambda: len(sent) == 3)
    assert sent == ["s0", "s1", "s2"] and outbox.dropped_states == 0
    outbox.close(timeout=1)


def test_a_failing_put_is_counted_and_the_lane_goes_on():
    outbox = Outbox()
    sent: list[str] = []

    def broken() -> None:
        raise RuntimeError("session closed")

    outbox.post_reliable(broken)
    outbox.post_reliable(_recorder(sent, "after"))
    assert outbox.flush(timeout=5)
    assert sent == ["after"] and outbox.failed == 1
    outbox.close(timeout=1)


def test_lane_capacities_are_checked():
    with pytest.raises(InputError, match="capacity 0 must be >= 1"):
        Outbox(state_capacity=0)


SPEED = (SetSpeed,)


def test_a_latest_wins_command_replaces_the_waiting_one_even_in_a_full_queue():
    waiting = [StopTask(schema_version=1), SetSpeed(schema_version=1, speed_scale=0.5)]
    assert enqueue(waiting, SetSpeed(schema_version=1, speed_scale=0.9), maxsize=2,
                   latest_wins=SPEED) == (True, 1)
    # no speed waiting: a full queue refuses it like any command
    assert enqueue(waiting[:1], SetSpeed(schema_version=1), maxsize=1,
                   latest_wins=SPEED) == (False, None)
    assert enqueue(waiting[:1], StopTask(schema_version=1), maxsize=2,
                   latest_wins=SPEED) == (True, None)
    assert enqueue(waiting, StopTask(schema_version=1), maxsize=2,
                   latest_wins=SPEED) == (False, None)
    # not latest-wins: a stop never replaces a stop
    assert enqueue(waiting, StopTask(schema_version=1), maxsize=3,
                   latest_wins=SPEED) == (True, None)


async def test_a_speed_flood_leaves_one_command_and_wakes_the_loop_once_per_batch():
    loop = asyncio.get_running_loop()
    refused: list[object] = []
    inbox = CommandInbox(loop=loop, maxsize=4, latest_wins=SPEED, on_drop=refused.append)
    wakes = 0
    original = inbox._wake

    def counting_wake() -> None:
        nonlocal wakes
        wakes += 1
        original()

    inbox._wake = counting_wake  # type: ignore[method-assign]

    def flood() -> None:
        inbox.push_threadsafe(StopTask(schema_version=1, reason="first"))
        for index in range(10_000):
            inbox.push_threadsafe(SetSpeed(schema_version=1, speed_scale=0.05 + index * 9e-5))
        for index in range(4):  # 2 wait already: 2 enter, 2 are refused and answered
            inbox.push_threadsafe(StopTask(schema_version=1, reason=f"s{index}"))

    await asyncio.to_thread(flood)
    await asyncio.sleep(0.05)
    assert wakes < 10_000 // 10  # one per loop turn that found commands, not one per command
    assert inbox.coalesced == 9_999 and inbox.dropped == 2
    assert [command.reason for command in refused] == ["s2", "s3"]
    taken = inbox.take(8)
    assert [type(command).__name__ for command in taken] == ["StopTask", "SetSpeed", "StopTask",
                                                              "StopTask"]
    assert taken[1].speed_scale == pytest.approx(0.05 + 9_999 * 9e-5)
    getter = asyncio.ensure_future(inbox.get())
    await asyncio.sleep(0.01)
    assert not getter.done()
    await asyncio.to_thread(inbox.push_threadsafe, StopTask(schema_version=1, reason="late"))
    assert (await asyncio.wait_for(getter, 2)).reason == "late"


def _wait(predicate, timeout: float = 5.0) -> bool:
    ends = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > ends:
            return False
        time.sleep(0.005)
    return True
