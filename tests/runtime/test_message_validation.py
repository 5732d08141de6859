"""Edges of command validation and of json_safe that mutation testing found unpinned
(bench/mutation.py, group ``messages``; docs/testing.md)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import msgspec
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.messages import (
    COMMAND_TYPES,
    MAX_PAYLOAD_BYTES,
    StopTask,
    Track,
    _one_line,
    decode_command,
    json_safe,
)

_Q = [0.0] * 6


def _track(times, *, fingers=None, frames=None) -> bytes:
    body = {"schema_version": 1, "track_id": "a", "times": times,
            "q": [_Q] * (len(times) if frames is None else frames)}
    if fingers is not None:
        body["fingers"] = fingers
    return msgspec.json.encode(body)


def test_an_unknown_verb_names_every_verb_comma_separated():
    with pytest.raises(InputError) as info:
        decode_command("fly", b"{}")
    assert str(info.value) == f"cmd/fly: unknown verb; expected one of {', '.join(COMMAND_TYPES)}"
    assert "start, stop, deadline, speed, goto, track" in str(info.value)


def test_a_payload_of_exactly_the_limit_is_parsed_not_refused_for_size():
    head = b'{"schema_version": 1}'
    payload = head + b" " * (MAX_PAYLOAD_BYTES - len(head))
    assert len(payload) == MAX_PAYLOAD_BYTES
    assert decode_command("stop", payload) == StopTask(schema_version=1)
    with pytest.raises(InputError, match="exceeds the limit"):
        decode_command("stop", payload + b" ")


def test_fingers_must_have_one_value_per_frame():
    good = decode_command("track", _track([0.0, 0.5], fingers=[0.1, 0.2]))
    assert isinstance(good, Track) and good.fingers == (0.1, 0.2)
    with pytest.raises(InputError) as info:
        decode_command("track", _track([0.0, 0.5], fingers=[0.1]))
    assert str(info.value) == "cmd/track: fingers has 1 frames, times 2"


def test_the_first_two_times_must_increase_too():
    with pytest.raises(InputError) as info:
        decode_command("track", _track([0.5, 0.5, 1.0]))
    assert str(info.value) == ("cmd/track: times[1] = 0.5 is not > times[0] = 0.5; "
                               "times must increase strictly")


def test_a_late_fold_back_names_the_two_times():
    with pytest.raises(InputError) as info:
        decode_command("track", _track([0.0, 0.5, 1.0, 0.75]))
    assert str(info.value) == ("cmd/track: times[3] = 0.75 is not > times[2] = 1.0; "
                               "times must increase strictly")


class _Pair(NamedTuple):
    a: float
    b: tuple[float, float]


@dataclasses.dataclass
class _Record:
    name: str
    value: float


class _Struct(msgspec.Struct):
    x: int
    y: float


class _Opaque:
    def __str__(self) -> str:
        return "opaque!"


def test_json_safe_turns_named_tuples_dataclasses_and_structs_into_dicts():
    assert json_safe(_Pair(1.0, (2.0, float("nan")))) == {"a": 1.0, "b": [2.0, None]}
    assert json_safe(_Record("r", float("inf"))) == {"name": "r", "value": None}
    assert json_safe(_Struct(x=1, y=2.5)) == {"x": 1, "y": 2.5}


def test_json_safe_writes_a_dataclass_type_and_other_objects_as_text():
    assert json_safe(_Record) == str(_Record)
    assert json_safe(_Opaque()) == "opaque!"


def test_one_line_of_an_exception_without_text_is_its_type_name():
    assert _one_line(ValueError()) == "ValueError"
    assert _one_line(ValueError("  first\nsecond ")) == "first"
