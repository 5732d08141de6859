"""The fleet's key space and messages over Zenoh (see ``docs/fleet.md``).

Each robot has its own key space ``<prefix>/<robot>/...`` (the single-robot runtime's
layout); the fleet planner's keys live under ``<prefix>/fleet/...`` (so ``fleet`` is not a
robot name). Messages are msgspec Structs sent as ``application/json``; readers ignore fields
they do not know. Times called ``tray time`` are seconds since the tray's start, on the clock
every process derives from ``tray_start_wall`` (Unix time) and ``time_scale`` (simulated
seconds per wall second): ``tray = (time.time() - tray_start_wall) * time_scale``.

Signing: with a shared secret every put and every status reply carries an HMAC-SHA256 of its
key and payload as Zenoh attachment (``runtime.bus.sign``), and a member takes fleet messages
only when they carry a valid one (:class:`FleetWire`); see ``docs/fleet.md``, "Signing".
"""

from __future__ import annotations

import threading
import time
from typing import Annotated, Any, Literal, NamedTuple

import msgspec

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import BusConfig, is_signed_by, put_json, sign
from imfo_runtime.runtime.keys import DEFAULT_PREFIX, make_key_space
from imfo_runtime.runtime.messages import ENCODING, encode

__all__ = [
    "FLEET_ID",
    "ROBOT_NODE",
    "STEP_KINDS",
    "FleetAssignment",
    "FleetEvent",
    "FleetKeys",
    "FleetProgress",
    "FleetWire",
    "RobotStatus",
    "StepOrder",
    "TrayClock",
    "decode_as",
    "fleet_bus",
    "fleet_keys",
    "unsigned_warning",
]

FLEET_ID = "fleet"
"""The key chunk of the planner's key space (reserved: no robot may be called so)."""
ROBOT_NODE = "fleet_robot"
"""Node name of a fleet robot in its key space (``<prefix>/<robot>/alive/fleet_robot``)."""
STEP_KINDS = ("reach", "grasp", "place")
MAX_PAYLOAD_BYTES = 1024 * 1024
MAX_AGE_S = 60.0
"""A signed fleet message stamped further than this from the receiver's wall clock is stale."""

Name = Annotated[str, msgspec.Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$")]
Kind = Literal["reach", "grasp", "place"]


class FleetKeys(NamedTuple):
    """Keys of one fleet under one prefix."""

    prefix: str = DEFAULT_PREFIX

    def assignment(self, robot: str) -> str:
        """Planner -> robot: the robot's steps in the plan in force (:class:`FleetAssignment`)."""
        return f"{self.prefix}/{robot}/fleet/assignment"

    def progress(self, robot: str) -> str:
        """Robot -> planner: step started / finished, robot ready (:class:`FleetProgress`)."""
        return f"{self.prefix}/{robot}/fleet/progress"

    def robot_status(self, robot: str) -> str:
        """Queryable of a robot: its copy of the task and its own record (:class:`RobotStatus`)."""
        return f"{self.prefix}/{robot}/fleet/status"

    @property
    def robot_status_all(self) -> str:
        """Selector for every robot's status."""
        return f"{self.prefix}/*/fleet/status"

    @property
    def progress_all(self) -> str:
        """Every robot's progress."""
        return f"{self.prefix}/*/fleet/progress"

    def robot_alive(self, robot: str) -> str:
        """Liveliness token of a robot process."""
        return f"{self.prefix}/{robot}/alive/{ROBOT_NODE}"

    @property
    def robot_alive_all(self) -> str:
        """Liveliness key expression for every fleet robot."""
        return f"{self.prefix}/*/alive/{ROBOT_NODE}"

    @property
    def plan(self) -> str:
        """Planner: the whole plan after every (re)plan (:class:`FleetEvent` ``plan``)."""
        return f"{self.prefix}/{FLEET_ID}/plan"

    @property
    def event(self) -> str:
        """Planner: task events (:class:`FleetEvent`)."""
        return f"{self.prefix}/{FLEET_ID}/event"

    @property
    def planner_alive(self) -> str:
        """Liveliness token of the planner process."""
        return f"{self.prefix}/{FLEET_ID}/alive/planner"

    @property
    def planner_status(self) -> str:
        """Queryable of the planner: its task state."""
        return f"{self.prefix}/{FLEET_ID}/status"

    def robot_of(self, key: str) -> str | None:
        """The robot chunk of one of this fleet's robot keys (None for another key)."""
        head = f"{self.prefix}/"
        if not key.startswith(head):
            return None
        robot = key[len(head):].split("/", 1)[0]
        return None if robot == FLEET_ID else robot


def fleet_keys(*, prefix: str = DEFAULT_PREFIX, robots: tuple[str, ...] = ()) -> FleetKeys:
    """Check ``prefix`` and the robot names (one key chunk each, not ``fleet``, distinct).

    Raises:
        InputError: a bad chunk, a robot called ``fleet`` or a repeated name.
    """
    make_key_space(prefix=prefix, robot_id=FLEET_ID)
    for i, robot in enumerate(robots):
        make_key_space(prefix=prefix, robot_id=robot)
        if robot == FLEET_ID:
            raise InputError(f"robots[{i}] value {robot!r} is reserved for the planner's keys")
    if len(set(robots)) != len(robots):
        raise InputError(f"robots {list(robots)!r}: give distinct names")
    return FleetKeys(prefix)


class StepOrder(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """One planned step of a robot (tray times, s; durations as speed -> (p, m, n, q))."""

    object: Name
    kind: Kind
    start: float
    end: float
    due: float
    """When the step's segment should end (the robot's ``plan_next_action`` deadline)."""
    segment: tuple[Kind, ...]
    """Kinds of the rest of the segment after this step (their durations follow)."""
    durations: dict[str, tuple[float, float, float, float]]
    segment_durations: tuple[dict[str, tuple[float, float, float, float]], ...]
    fastest: float
    hold_until: float | None = None
    zone: str | None = None


class FleetAssignment(msgspec.Struct, frozen=True, tag="fleet_assignment"):
    """Planner -> robot: the task and this robot's steps in plan ``plan_seq``."""

    task_id: Name
    plan_seq: int
    robot: Name
    tray_start_wall: float
    time_scale: float
    deadline: float
    objects: tuple[Name, ...]
    assignment: dict[str, tuple[str, ...]]
    placed: dict[str, tuple[str, float]]
    """Object -> (robot, tray time) of every placement known to the planner."""
    steps: tuple[StepOrder, ...]
    sent_wall: float = 0.0
    reason: str = ""


class FleetProgress(msgspec.Struct, frozen=True, tag="fleet_progress"):
    """Robot -> planner: ``ready`` (up, with its floors), ``step_started``, ``step_finished``."""

    robot: Name
    event: Literal["ready", "step_started", "step_finished"]
    task_id: str | None = None
    plan_seq: int = -1
    object: str | None = None
    kind: str | None = None
    tray_time: float = 0.0
    start: float | None = None
    ends_at: float | None = None
    duration: float | None = None
    speed: str | None = None
    zone: str | None = None
    zone_release: float | None = None
    """For a finished zone step: tray time the hand is out of the zone (end + exit hold)."""
    wall_time: float = 0.0


class RobotStatus(msgspec.Struct, frozen=True, tag="fleet_robot_status"):
    """A robot's status reply: its copy of the task (the last assignment) and its own record."""

    robot: Name
    floors: dict[str, dict[str, float]]
    """Object -> kind -> the fastest this arm can do that step (s)."""
    assignment: FleetAssignment | None
    done: tuple[tuple[str, str, float, float], ...]
    """(object, kind, start, end) of every step this process finished in the task."""
    current: tuple[str, str, float, float] | None
    """(object, kind, start, ends_at) of the step under way."""
    seen_placed: dict[str, tuple[str, float]] = {}
    """Placements by other robots this process saw (object -> (robot, tray time))."""
    plant: str = "timed"
    wall_time: float = 0.0
    signed: bool = False
    """This robot signs its messages and takes only signed ones."""
    refused: int = 0
    """Fleet messages this robot dropped for a missing or wrong signature."""
    stale: int = 0
    """Signed fleet messages this robot dropped as replays (``FleetWire``)."""


class FleetEvent(msgspec.Struct, frozen=True, tag="fleet_event"):
    """Planner events: ``task_started``, ``plan``, ``robot_joined``, ``robot_lost``,
    ``reassigned``, ``planner_resumed``, ``object_placed``, ``task_finished``."""

    event: str
    task_id: str | None
    plan_seq: int
    tray_time: float
    wall_time: float
    detail: dict[str, Any] = {}


def decode_as(kind: type, payload: bytes) -> Any:
    """Decode ``payload`` as message type ``kind``.

    Raises:
        InputError: oversized, not JSON, or fields of the wrong type (one line).
    """
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise InputError(f"fleet message of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        return msgspec.json.decode(payload, type=kind)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        text = str(exc).strip().splitlines()
        raise InputError(f"fleet message: {text[0] if text else type(exc).__name__}") from None


class FleetWire:
    """How one fleet member signs what it sends and checks what it takes.

    With a secret, a message is taken only when signed with it and *fresh*: its wall stamp
    (``sent_wall`` or ``wall_time``, the sender's clock) within ``max_age`` s of this clock and
    later than that of the last message taken on the same key (each key has one sender), so a
    recorded signed message replayed later is dropped too.

    Args:
        session: the member's open Zenoh session (None when only :meth:`take` is used).
        secret: the fleet's shared secret (``--secret-file``); None sends unsigned and takes
            unsigned messages (any peer on the bus can then forge them).
        max_age: the freshness window (wall s).
    """

    def __init__(self, session: Any, secret: bytes | None, *,
                 max_age: float = MAX_AGE_S) -> None:
        self.session = session
        self.secret = secret
        self.max_age = float(max_age)
        self.refused = 0
        """Samples and replies dropped for a missing or wrong signature."""
        self.stale = 0
        """Signed messages dropped as replays: older than the last one on their key, or
        outside the freshness window."""
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    @property
    def signed(self) -> bool:
        """True when this member signs and checks."""
        return self.secret is not None

    def put(self, key: str, message: msgspec.Struct) -> None:
        """Send ``message`` on ``key`` (signed with the secret, blocking if congested)."""
        put_json(self.session, key, message, secret=self.secret)

    def reply(self, query: Any, key: str, message: msgspec.Struct) -> None:
        """Answer ``query`` with ``message`` on ``key`` (signed with the secret)."""
        payload = encode(message)
        attachment = None if self.secret is None else sign(self.secret, key, payload)
        query.reply(key, payload, encoding=ENCODING, attachment=attachment)

    def accepts(self, sample: Any) -> bool:
        """True when ``sample`` (a subscriber's or a reply's) may be taken: signed by the
        secret, or any sample when there is none. Refusals are counted in :attr:`refused`."""
        if self.secret is None or is_signed_by(self.secret, sample):
            return True
        with self._lock:
            self.refused += 1
        return False

    def take(self, kind: type, sample: Any) -> Any:
        """``sample`` decoded as ``kind`` when :meth:`accepts` it, else None (also for a
        malformed payload)."""
        if not self.accepts(sample):
            return None
        try:
            message = decode_as(kind, sample.payload.to_bytes())
        except InputError:
            return None
        stamp = getattr(message, "sent_wall", 0.0) or getattr(message, "wall_time", 0.0)
        if not self.fresh(str(sample.key_expr), stamp):
            return None
        return message

    def fresh(self, key: str, stamp: Any) -> bool:
        """True when a message on ``key`` stamped ``stamp`` (sender's wall s) is no replay
        (always without a secret); a stale one is counted in :attr:`stale`."""
        if self.secret is None:
            return True
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            stamp = 0.0
        with self._lock:
            if abs(time.time() - stamp) > self.max_age or stamp <= self._last.get(key, -1.0):
                self.stale += 1
                return False
            self._last[key] = stamp
        return True


def unsigned_warning(member: str) -> str:
    """The one-line warning of a fleet member running without a secret."""
    return (f"{member}: warning: fleet messages from other processes are accepted unsigned: any "
            "peer on the bus could forge them; give every fleet process the same --secret-file")


class TrayClock(NamedTuple):
    """The tray's clock: tray time from the wall clock (module docstring)."""

    start_wall: float
    scale: float

    def now(self) -> float:
        """Tray time now (s)."""
        return (time.time() - self.start_wall) * self.scale

    def wall_of(self, tray_time: float) -> float:
        """The Unix time at which the tray clock reads ``tray_time``."""
        return self.start_wall + tray_time / self.scale


def fleet_bus(listen_port: int, peer_ports: tuple[int, ...] | list[int] = ()):
    """The bus of one fleet process: listen on ``tcp/127.0.0.1:<listen_port>`` and connect to
    every other process's port (a full mesh on loopback: a restarted process dials the others
    itself). Multicast scouting and shared memory stay off (``runtime.bus.zenoh_config``).

    Returns:
        A ``runtime.bus.BusConfig``.

    Raises:
        InputError: a port outside 1..65535.
    """
    for name, port in [("listen_port", listen_port)] + [("peer_ports", p) for p in peer_ports]:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise InputError(f"fleet: {name} value {port!r} is not a TCP port in 1..65535")
    return BusConfig(listen=(f"tcp/127.0.0.1:{listen_port}",),
                     connect=tuple(f"tcp/127.0.0.1:{p}" for p in peer_ports if p != listen_port))
