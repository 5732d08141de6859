"""Which message type each runtime key carries, its JSON Schema, and a message's own time stamp.

The JSON Schemas are derived from the msgspec types in :mod:`.messages` with
``msgspec.json.schema_components``, so they cannot drift from the codec: the top-level object is
inlined (viewers such as Foxglove read its ``properties`` directly) and nested types stay under
``$defs``. Published messages allow unknown fields (readers must ignore them); commands do not.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, NamedTuple

import msgspec

from imfo_runtime.runtime.messages import (
    COMMAND_TYPES,
    SCHEMA_VERSION,
    Decision,
    ErrorReport,
    JacoState,
    LatentTrajectory,
    PlanRequest,
    TaskEvent,
)

__all__ = [
    "JSON_SCHEMA_DIALECT",
    "KeyType",
    "PUBLISHED_TYPES",
    "json_schema",
    "key_type",
    "message_stamp_ns",
]

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

PUBLISHED_TYPES: dict[str, type[msgspec.Struct]] = {
    "jaco/state": JacoState,
    "planner/decision": Decision,
    "planner/request": PlanRequest,
    "latent/trajectory": LatentTrajectory,
    "task/event": TaskEvent,
    "error": ErrorReport,
}
"""A key's tail under ``<prefix>/<robot_id>/`` -> the type published on it (docs/messages.md);
commands (``cmd/<verb>``) are :data:`~.messages.COMMAND_TYPES`."""


class KeyType(NamedTuple):
    """The message type of one key and where the key splits into base and tail."""

    base: str
    """``<prefix>/<robot_id>`` of the key."""
    tail: str
    """The rest: ``jaco/state``, ``cmd/start``, ..."""
    kind: type[msgspec.Struct]


def key_type(key: str) -> KeyType | None:
    """The message type of a runtime key, or None for a key the runtime does not publish on.

    Args:
        key: a full Zenoh key, e.g. ``imfo/jaco1/jaco/state`` (any prefix of one or more chunks).

    Returns:
        The base, tail and msgspec type; None when no known tail ends the key.
    """
    for tail, kind in PUBLISHED_TYPES.items():
        if key.endswith("/" + tail) and len(key) > len(tail) + 1:
            return KeyType(base=key[: -len(tail) - 1], tail=tail, kind=kind)
    head, _, verb = key.rpartition("/")
    if head.endswith("/cmd") and verb in COMMAND_TYPES and len(head) > len("/cmd"):
        return KeyType(base=head[: -len("/cmd")], tail=f"cmd/{verb}", kind=COMMAND_TYPES[verb])
    return None


@lru_cache(maxsize=32)
def _schema_of(kind: type[msgspec.Struct]) -> str:
    (top,), components = msgspec.json.schema_components((kind,), ref_template="#/$defs/{name}")
    name = top["$ref"].rsplit("/", 1)[-1]
    schema: dict[str, Any] = {"$schema": JSON_SCHEMA_DIALECT, **components.pop(name)}
    schema["description"] = (schema.get("description", "") + f" (imfo schema_version "
                             f"{SCHEMA_VERSION})").strip()
    if components:
        schema["$defs"] = components
    return msgspec.json.encode(schema).decode()


def json_schema(kind: type[msgspec.Struct]) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one message or command type, as a fresh dict."""
    result: dict[str, Any] = msgspec.json.decode(_schema_of(kind))
    return result


class _Stamp(msgspec.Struct):
    wall_time: float


_STAMP = msgspec.json.Decoder(_Stamp)


def message_stamp_ns(payload: bytes) -> int | None:
    """A published message's own time stamp, ``round(wall_time * 1e9)`` ns since the epoch.

    Returns:
        None when the payload is not a JSON object with a finite, non-negative ``wall_time``
        (commands carry none).
    """
    try:
        wall_time = _STAMP.decode(payload).wall_time
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    if not 0.0 <= wall_time < 1e11:  # also refuses NaN; 1e11 s is past the year 5000
        return None
    return round(wall_time * 1e9)
