"""Typed, versioned runtime messages (msgspec Structs) and their JSON codec.

Every message on the bus is one JSON object with Zenoh encoding ``application/json``. Published
messages share a header (``schema_version``, ``robot_id``, ``node``, ``seq``, ``sim_time``,
``wall_time``); readers must ignore fields they do not know, so fields can be added within a
schema version. Commands are strict (unknown fields, wrong types, out-of-range values and other
schema versions are refused). Units: rad, rad/s, m, s. See ``docs/messages.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Annotated, Any, Literal

import msgspec

from imfo_runtime.errors import InputError

__all__ = [
    "ENCODING",
    "MAX_PAYLOAD_BYTES",
    "MIN_SPEED_SCALE",
    "SCHEMA_VERSION",
    "ActionRef",
    "Command",
    "Decision",
    "ErrorReport",
    "GoTo",
    "HEARTBEAT_PERIOD_S",
    "Heartbeat",
    "JacoState",
    "LatentTrajectory",
    "Message",
    "PlaceObject",
    "PlanRequest",
    "SetDeadline",
    "SetSpeed",
    "StartTask",
    "TASK_EVENT_NAMES",
    "StatusReport",
    "StopTask",
    "TaskEvent",
    "Track",
    "COMMAND_TYPES",
    "decode_command",
    "decode_message",
    "encode",
    "finite_or_none",
    "json_safe",
]

SCHEMA_VERSION = 1
ENCODING = "application/json"
# Larger payloads are refused before parsing: a trajectory of 10,000 frames is ~1 MB.
MAX_PAYLOAD_BYTES = 2 * 1024 * 1024
MIN_SPEED_SCALE = 0.05
"""Smallest ``cmd/speed`` ``speed_scale`` (share of the JACO's joint speed limits)."""

Seconds = Annotated[float, msgspec.Meta(ge=0.0, le=86_400.0)]
Deadline = Annotated[float, msgspec.Meta(gt=0.0, le=86_400.0)]
Angle = Annotated[float, msgspec.Meta(ge=-100.0, le=100.0)]
Vector6 = Annotated[tuple[Angle, ...], msgspec.Meta(min_length=6, max_length=6)]
Identifier = Annotated[str, msgspec.Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:\-]+$")]
SpeedClass = Literal["low", "normal", "high"]
ObjectName = Literal["cup_1", "cup_2", "bowl"]
Pose7 = Annotated[tuple[float, ...], msgspec.Meta(min_length=7, max_length=7)]
"""An object's pose: x, y, z (m), then the unit quaternion qw, qx, qy, qz."""
ObjectKey = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
PlantKind = Literal["mujoco", "kinematic"]
TABLE_HALF_X_M = 0.8
TABLE_HALF_Y_M = 0.55
TABLE_CENTRE_Y_M = -0.35
"""The table top's half extents and centre (m, robot frame: ``robot.scene``'s table), the
bounds of ``cmd/object`` (kept here: messages import no MuJoCo)."""
MAX_FRAMES = 10_000


class Message(msgspec.Struct, kw_only=True, frozen=True):
    """Header shared by every published message."""

    schema_version: int = SCHEMA_VERSION
    robot_id: str
    node: str
    seq: int
    sim_time: float
    wall_time: float


class JacoState(Message, tag="jaco_state"):
    """The JACO's measured state at one control step (key ``jaco/state``).

    ``objects``: each movable scene object's pose at the same step, name -> (x, y, z, qw, qx,
    qy, qz) in the publisher's scene frame (the robot node's: the robot's own, like
    ``grip_pos``); None when the publisher's plant has no objects (and in states from runtimes
    older than the field). ``plant``: what produced the state — ``"mujoco"`` (the robot's
    physics world) or ``"kinematic"`` (joints set to the target, no physics, no objects).
    """

    q: tuple[float, ...]
    qd: tuple[float, ...]
    q_target: tuple[float, ...]
    fingers: tuple[float, ...]
    grip_pos: tuple[float, ...]
    tracking: bool
    track_id: str | None = None
    speed_scale: float = 1.0
    objects: dict[ObjectKey, Pose7] | None = None
    plant: PlantKind = "mujoco"


HEARTBEAT_PERIOD_S = 0.05
"""Seconds between two heartbeats of a node. Four beats fit in the robot's 200 ms dead-man
window, so one or two beats late on a loaded machine (Zenoh's TX task starved 100+ ms) do not
hold the arm, and a dead peer is still noticed well inside the executor's 500 ms; 20 small
messages a second per node cost nothing next to the 100 Hz state stream."""


class Heartbeat(Message, tag="heartbeat"):
    """A node's sign of life (key ``heartbeat``), every ``period_s`` while its process runs.

    ``session``: the sending process's session nonce (random per process start, also inside the
    signature), ``session_started``: the wall time that session began; a new ``session`` under
    the same ``node`` is a restarted process. Signed like all internal traffic: a peer that
    holds a dead node's liveliness token cannot keep it beating.
    """

    period_s: float
    session: str
    session_started: float


class Decision(Message, tag="decision"):
    """A planner decision for the next action (key ``planner/decision``)."""

    request_id: str
    task_id: str | None
    action_index: int
    kind: str
    target: str
    deadline: float
    elapsed: float
    speed: str
    duration: float
    requested_time: float | None = None
    feasible: bool = True
    expected_lateness: float | None = None
    detail: dict[str, Any] = msgspec.field(default_factory=dict)


class LatentTrajectory(Message, tag="latent_trajectory"):
    """One action's reproduction: latent path and the joint trajectory sent to the robot."""

    task_id: str | None
    action_index: int
    kind: str
    target: str
    times: tuple[float, ...]
    requested_duration: float
    achieved_duration: float
    speed: str | None = None
    source: str = "model"
    joints: tuple[tuple[float, ...], ...] = ()
    grasp: tuple[float, ...] = ()
    hls: tuple[tuple[float, ...], ...] = ()
    rls: tuple[tuple[float, ...], ...] = ()
    variance: tuple[float, ...] = ()


TASK_EVENT_NAMES: tuple[str, ...] = (
    # executor node
    "task_start", "task_stopped", "task_failed", "deadline_changed", "speed_changed",
    "executor_stuck", "robot_restarted",
    # robot node
    "track_started", "track_finished", "track_stopped", "track_replaced", "deadman_hold",
    # imfo_runtime.execution's executor (kinds of its events that go to task/event)
    "action_start", "action_end", "grasp", "disturbance", "retimed", "task_done", "tray_done",
)
"""The ``event`` names the runtime publishes on ``task/event`` (docs/messages.md). Readers must
still accept others (a newer runtime may add some); ``retimed``: the rest of a running action
was re-timed after a ``cmd/deadline`` or ``cmd/speed`` (docs/retiming.md)."""


class TaskEvent(Message, tag="task_event"):
    """Something happened to a task or a motion (key ``task/event``; ``event``: one of
    :data:`TASK_EVENT_NAMES`)."""

    event: str
    task_id: str | None = None
    action_index: int | None = None
    kind: str | None = None
    target: str | None = None
    detail: dict[str, Any] = msgspec.field(default_factory=dict)


class ErrorReport(Message, tag="error"):
    """The answer to a refused input (key ``error``)."""

    key: str
    error: str
    count: int
    payload_bytes: int
    command_id: str | None = None


class StatusReport(Message, tag="status"):
    """A node's status and model info (reply of the ``status/<node>`` queryable)."""

    clock: str
    rate_hz: float
    uptime_s: float
    published: int
    errors: int
    dropped: int
    nodes_in_process: tuple[str, ...]
    detail: dict[str, Any] = msgspec.field(default_factory=dict)


class ActionRef(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One action of a task: its kind and its target object."""

    kind: Literal["reach", "grasp", "place"]
    target: str


class PlanRequest(Message, tag="plan_request"):
    """Executor -> planner: choose the next action's duration (key ``planner/request``)."""

    request_id: str
    task_id: str | None
    action_index: int
    remaining: tuple[ActionRef, ...]
    deadline: float
    elapsed: float
    speed: str | None = None


class Command(msgspec.Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """Fields shared by every command (keys ``cmd/<verb>``)."""

    schema_version: int
    command_id: Identifier | None = None


class StartTask(Command):
    """``cmd/start``: reach, grasp and place ``object`` on the tray within ``deadline`` s."""

    object: ObjectName = "cup_1"
    deadline: Deadline = 30.0
    task_id: Identifier | None = None
    speed: SpeedClass | None = None


class StopTask(Command):
    """``cmd/stop``: abandon the running task; the arm holds where it is."""

    reason: Annotated[str, msgspec.Meta(max_length=200)] = ""


class SetDeadline(Command):
    """``cmd/deadline``: a new deadline (s from task start); the execution runner re-times the
    running action at once (event ``retimed``), the built-in runner replans at the next action."""

    deadline: Deadline


class SetSpeed(Command):
    """``cmd/speed``: force a speed class (null: the planner picks) and scale the joint speed
    limit; the execution runner re-times the running action at once (event ``retimed``)."""

    speed: SpeedClass | None = None
    # at least 5 % of the limits: a tiny scale (1e-320 was accepted) froze the arm until the
    # task timed out; above 1 the JACO's own limits would be exceeded
    speed_scale: Annotated[float, msgspec.Meta(ge=MIN_SPEED_SCALE, le=1.0)] = 1.0


class GoTo(Command):
    """``cmd/goto``: move the arm to joint positions ``q`` (rad) in at least ``duration`` s."""

    q: Vector6
    duration: Seconds = 0.0
    fingers: Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)] | None = None


class Track(Command):
    """``cmd/track``: follow a joint trajectory (times in s from now, q in rad).

    ``stream``: part of a stream of updates under one ``track_id``: each replaces the motion
    silently and the arm holds the last frame until a non-stream track with that id ends it.
    """

    track_id: Identifier
    times: Annotated[tuple[Seconds, ...], msgspec.Meta(min_length=1, max_length=MAX_FRAMES)]
    q: Annotated[tuple[Vector6, ...], msgspec.Meta(min_length=1, max_length=MAX_FRAMES)]
    fingers: Annotated[tuple[Angle, ...], msgspec.Meta(max_length=MAX_FRAMES)] = ()
    stream: bool = False


class PlaceObject(Command):
    """``cmd/object``: stand ``object`` upright at ``(x, y)`` on the table of the robot's world (m,
    robot frame), at rest; refused while a task runs the arm in that world. For trying what a
    task does with an object somewhere else (one out of reach: the task ends ``success: false``,
    ``grasp_missed``)."""

    object: ObjectName
    x: Annotated[float, msgspec.Meta(ge=-TABLE_HALF_X_M, le=TABLE_HALF_X_M)]
    y: Annotated[float, msgspec.Meta(ge=TABLE_CENTRE_Y_M - TABLE_HALF_Y_M,
                                     le=TABLE_CENTRE_Y_M + TABLE_HALF_Y_M)]


COMMAND_TYPES: dict[str, type[Command]] = {
    "start": StartTask,
    "stop": StopTask,
    "deadline": SetDeadline,
    "speed": SetSpeed,
    "goto": GoTo,
    "track": Track,
    "object": PlaceObject,
}

_ENCODER = msgspec.json.Encoder()


class _Envelope(msgspec.Struct):
    schema_version: int


_ENVELOPE = msgspec.json.Decoder(_Envelope)
_COMMAND_DECODERS = {verb: msgspec.json.Decoder(kind) for verb, kind in COMMAND_TYPES.items()}
_MESSAGE_DECODER = msgspec.json.Decoder(
    JacoState | Decision | LatentTrajectory | TaskEvent | ErrorReport | StatusReport | PlanRequest
    | Heartbeat
)


def encode(message: msgspec.Struct) -> bytes:
    """JSON bytes of a message or command."""
    return _ENCODER.encode(message)


def decode_command(verb: str, payload: bytes) -> Command:
    """Decode and check one command payload.

    Args:
        verb: the last chunk of the command key (``start``, ``stop``, ...).
        payload: the raw Zenoh payload.

    Returns:
        The typed command.

    Raises:
        InputError: no or an unknown verb, oversized payload, not JSON, a field given twice,
            another schema version, wrong field types, unknown fields or out-of-range values;
            the message is one line.
    """
    if verb == "":
        raise InputError(f"cmd: a command is put on cmd/<verb>, one of {', '.join(COMMAND_TYPES)}")
    if verb not in COMMAND_TYPES:
        raise InputError(f"cmd/{verb}: unknown verb; expected one of {', '.join(COMMAND_TYPES)}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise InputError(
            f"cmd/{verb}: payload of {len(payload)} bytes exceeds the limit of {MAX_PAYLOAD_BYTES}")
    try:
        version = _ENVELOPE.decode(payload).schema_version
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise InputError(f"cmd/{verb}: {_one_line(exc)}") from None
    _refuse_repeated_fields(verb, payload)
    if version != SCHEMA_VERSION:
        raise InputError(
            f"cmd/{verb}: schema_version {version} is not supported; this runtime speaks {SCHEMA_VERSION}")
    try:
        command = _COMMAND_DECODERS[verb].decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise InputError(f"cmd/{verb}: {_one_line(exc)}") from None
    if isinstance(command, Track):
        _check_track(command)
    return command


def decode_message(payload: bytes) -> Message:
    """Decode a published message by its ``type`` field.

    Raises:
        InputError: not JSON, an unknown ``type`` or a field of the wrong type.
    """
    try:
        return _MESSAGE_DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise InputError(f"message: {_one_line(exc)}") from None


class _RepeatedField(Exception):
    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name


def _unique_fields(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: set[str] = set()
    for name, _ in pairs:
        if name in seen:
            raise _RepeatedField(name)
        seen.add(name)
    return dict(pairs)


_PAIRS_DECODER = json.JSONDecoder(object_pairs_hook=_unique_fields)


def _refuse_repeated_fields(verb: str, payload: bytes) -> None:
    """Refuse a JSON object that gives a field twice: msgspec (like most decoders) keeps the last
    one, so ``{"schema_version": 2, "schema_version": 1}`` passed as version 1."""
    try:
        # one decoder for every call: json.loads builds a new one each time, a third of this
        # check's cost, paid per command of a flood (issue 26's burst)
        _PAIRS_DECODER.decode(payload.decode("utf-8"))
    except _RepeatedField as exc:
        raise InputError(f"cmd/{verb}: field {exc.name!r} is given twice; each field at most "
                         "once") from None
    except ValueError:  # not JSON: msgspec's decoder says why, in its own words
        return


def _check_track(command: Track) -> None:
    times = command.times
    if len(command.q) != len(times):
        raise InputError(f"cmd/track: q has {len(command.q)} frames but times has {len(times)}")
    if command.fingers and len(command.fingers) != len(times):
        raise InputError(f"cmd/track: fingers has {len(command.fingers)} frames, times {len(times)}")
    for index in range(1, len(times)):
        if not times[index] > times[index - 1]:
            raise InputError(
                f"cmd/track: times[{index}] = {times[index]} is not > times[{index - 1}] = "
                f"{times[index - 1]}; times must increase strictly")


def finite_or_none(value: Any) -> float | None:
    """``float(value)`` when finite, else None (JSON has no NaN or infinity)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def json_safe(value: Any) -> Any:
    """A JSON-ready copy of ``value``: arrays and tuples become lists, NaN and infinities None.

    Dataclasses, NamedTuples and objects with ``to_dict()`` become dicts, so planner records and
    executor events can be published as they are handed over.
    """
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "tolist") and callable(value.tolist):
        return json_safe(value.tolist())
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if hasattr(value, "_asdict"):
        return json_safe(value._asdict())
    if hasattr(value, "to_dict") and callable(value.to_dict):
        return json_safe(value.to_dict())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return json_safe({f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_safe(item) for item in value]
    if isinstance(value, msgspec.Struct):
        return json_safe(msgspec.to_builtins(value))
    return str(value)


def _one_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
