"""Strict command decoding at its boundaries: fields given twice, speed_scale's range, bare cmd."""

from __future__ import annotations

import pytest
from _fixtures_runtime import wait_until

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import (
    MIN_SPEED_SCALE,
    ErrorReport,
    SetSpeed,
    StopTask,
    decode_command,
)

KEYS = KeySpace()


@pytest.mark.parametrize("verb, payload, field", [
    ("stop", b'{"schema_version": 2, "schema_version": 1}', "schema_version"),
    ("speed", b'{"schema_version": 1, "speed": "low", "speed": "high"}', "speed"),
    ("goto", b'{"schema_version": 1, "q": [0,0,0,0,0,0], "duration": 1, "duration": 2}',
     "duration"),
    ("start", b'{"schema_version": 1, "object": "cup_1", "object": "bowl"}', "object"),
])
def test_a_field_given_twice_is_refused(verb, payload, field):
    """Reported: a decoder that keeps the last of two fields took these as valid commands."""
    with pytest.raises(InputError, match=rf"^cmd/{verb}: field '{field}' is given twice; each "
                                         r"field at most once$"):
        decode_command(verb, payload)


def test_the_same_names_in_different_objects_are_not_repeats():
    decode_command("track", b'{"schema_version": 1, "track_id": "a", "times": [0],'
                            b' "q": [[0,0,0,0,0,0]]}')


@pytest.mark.parametrize("scale, ok", [
    (1e-320, False), (0.0, False), (0.0499, False), (MIN_SPEED_SCALE, True), (0.5, True),
    (1.0, True), (1.0001, False), (4.0, False)])
def test_speed_scale_is_refused_outside_five_percent_to_the_full_limits(scale, ok):
    payload = b'{"schema_version": 1, "speed_scale": %r}' % scale
    if ok:
        command = decode_command("speed", payload)
        assert isinstance(command, SetSpeed) and command.speed_scale == scale
    else:
        with pytest.raises(InputError, match=r"^cmd/speed: .*at `\$\.speed_scale`$"):
            decode_command("speed", payload)


def test_a_bare_cmd_key_is_refused_with_the_verbs():
    assert KEYS.verb_of(f"{KEYS.base}/cmd") == ""
    with pytest.raises(InputError, match=r"^cmd: a command is put on cmd/<verb>, one of start, "):
        decode_command("", b'{"schema_version": 1}')
    assert isinstance(decode_command("stop", b'{"schema_version": 1}'), StopTask)


async def test_a_put_on_the_bare_cmd_key_is_answered_on_error(
        runtime_endpoint, start_runtime, zenoh_peer, collect_messages):
    await start_runtime(runtime_endpoint, nodes=("executor",), clock="fast")
    session = zenoh_peer(runtime_endpoint)
    errors = collect_messages(session, KEYS.error)
    publisher = session.declare_publisher(f"{KEYS.base}/cmd")
    await wait_until(lambda: publisher.matching_status.matching, what="the gate")
    publisher.put(b'{"schema_version": 1}')
    await wait_until(lambda: errors.of(ErrorReport), what="the answer")
    report = errors.of(ErrorReport)[0]
    assert report.key == f"{KEYS.base}/cmd" and report.error.startswith("cmd: a command is put")
