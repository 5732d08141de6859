"""The fleet's key space and messages over Zenoh (see ``docs/fleet.md``).

Each robot has its own key space ``<prefix>/<robot>/...`` (the single-robot runtime's
layout); the fleet planner's keys live under ``<prefix>/fleet/...`` (so ``fleet`` is not a
robot name). Messages are msgspec Structs sent as ``application/json``; readers ignore fields
they do not know. Times called ``tray time`` are seconds since the tray's start, on the clock
every process derives from ``tray_start_wall`` (Unix time) and ``time_scale`` (simulated
seconds per wall second): ``tray = (time.time() - tray_start_wall) * time_scale``.

Signing: with a shared secret every put and every status reply carries a seal as Zenoh
attachment (``runtime.freshness``: an HMAC-SHA256 of key, payload, sender, session nonce and a
counter per key; a reply also of the querier's nonce), and a member takes fleet messages only
when sealed with the secret and fresh (:class:`FleetWire`); see ``docs/fleet.md``, "Signing".
Bad input (malformed puts, queries with a bad nonce) is answered with a one-line
:class:`~imfo_runtime.runtime.messages.ErrorReport` on the member's ``error`` key, as the
runtime does.
"""

from __future__ import annotations

import contextlib
import re
import threading
import time
from typing import Annotated, Any, Literal, NamedTuple

import msgspec
import zenoh

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import BusConfig, put_json
from imfo_runtime.runtime.freshness import FreshnessGuard, Sealer, new_nonce
from imfo_runtime.runtime.keys import DEFAULT_PREFIX, make_key_space
from imfo_runtime.runtime.messages import (
    ENCODING,
    HEARTBEAT_PERIOD_S,
    SCHEMA_VERSION,
    ErrorReport,
    encode,
)

__all__ = [
    "FLEET_ID",
    "ROBOT_NODE",
    "STEP_KINDS",
    "HEARTBEAT_TIMEOUT_S",
    "FleetAssignment",
    "FleetEvent",
    "FleetHeartbeat",
    "FleetKeys",
    "FleetProgress",
    "FleetWire",
    "FleetWorldState",
    "ObjectReport",
    "RobotStatus",
    "StepOrder",
    "TrayClock",
    "decode_as",
    "fleet_bus",
    "fleet_keys",
    "query_nonce",
    "unsigned_warning",
]

FLEET_ID = "fleet"
"""The key chunk of the planner's key space (reserved: no robot may be called so)."""
ROBOT_NODE = "fleet_robot"
"""Node name of a fleet robot in its key space (``<prefix>/<robot>/alive/fleet_robot``)."""
STEP_KINDS = ("reach", "grasp", "place")
MAX_PAYLOAD_BYTES = 1024 * 1024
MAX_AGE_S = 60.0
"""A signed fleet message sent further than this from the receiver's wall clock is stale."""
HEARTBEAT_TIMEOUT_S = 1.0
"""The planner takes a robot for lost when no signed heartbeat of it came for this long (20
beats of ``HEARTBEAT_PERIOD_S``: members are threads or processes on shared cores, and a
false loss reassigns a robot's objects), whatever its liveliness token says."""
_NONCE = re.compile(r"^[0-9a-f]{8,64}$")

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

    def world(self, robot: str) -> str:
        """Robot -> the others: its MuJoCo world's state (:class:`FleetWorldState`): its arm,
        the objects it is the authority for (held, or set down last by it)."""
        return f"{self.prefix}/{robot}/fleet/world"

    @property
    def world_all(self) -> str:
        """Every robot's world state."""
        return f"{self.prefix}/*/fleet/world"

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

    def heartbeat(self, robot: str) -> str:
        """Robot -> planner: signed heartbeats (:class:`FleetHeartbeat`), every 50 ms."""
        return f"{self.prefix}/{robot}/fleet/heartbeat"

    @property
    def heartbeat_all(self) -> str:
        """Every robot's heartbeats."""
        return f"{self.prefix}/*/fleet/heartbeat"

    def error(self, member: str) -> str:
        """A member's answers to bad input (``ErrorReport``; ``member``: a robot or ``fleet``):
        the runtime's ``<prefix>/<robot>/error`` key."""
        return f"{self.prefix}/{member}/error"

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
    reason: str = ""
    """A finished step that failed as the robot's world shows it (``execution.outcome``'s
    ``grasp_missed``, ``object_dropped``, ``not_on_tray``, ``knocked:<name>``); "" when it
    succeeded (and always for the timed plant)."""
    outcome: dict[str, Any] = {}
    """For a finished place on MuJoCo: the object's ``execution.outcome.ObjectOutcome`` as plain
    data (pose, slot distance, tilt, rise, on_slot) in the placing robot's world."""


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
    failed: dict[str, str] = {}
    """Object -> the reason its step failed in this robot's world (a resumed planner reports
    it as the killed one would have)."""
    plant: str = "timed"
    """``"mujoco"`` (the robot steps its own MuJoCo world) or ``"timed"`` (a step takes its
    decided duration on the tray clock; no physics, no objects)."""
    world: dict[str, Any] = {}
    """MuJoCo plant: what its world counted (``RobotWorld.report``: arm-arm contacts, object
    conflicts, mirrored peers, lag behind the tray clock, each object's outcome); timed: {}."""
    wall_time: float = 0.0
    signed: bool = False
    """This robot signs its messages and takes only signed ones."""
    refused: int = 0
    """Fleet messages this robot dropped for a missing or wrong signature."""
    stale: int = 0
    """Signed fleet messages this robot dropped as replays (``FleetWire``)."""


class ObjectReport(msgspec.Struct, frozen=True):
    """One object as the robot that is its authority sees it in its world."""

    pose: tuple[float, float, float, float, float, float, float]
    """World (x, y, z, qw, qx, qy, qz)."""
    held: bool
    """In this robot's hand (it simulates it; the others follow it kinematically)."""
    since: float
    """Tray time this robot became its authority (took it, set it down, moved it)."""


class FleetWorldState(msgspec.Struct, frozen=True, tag="fleet_world"):
    """Robot -> the others (``<prefix>/<robot>/fleet/world``): its arm at one instant of its
    MuJoCo world and the objects it is the authority for; the others mirror the arm
    (kinematically, interpolated at their own tray time) and the held objects."""

    robot: Name
    task_id: str
    tray_time: float
    """The world's own time on the tray clock (s) when this was read."""
    q: tuple[float, float, float, float, float, float]
    qd: tuple[float, float, float, float, float, float]
    fingers: tuple[float, float, float]
    objects: dict[str, ObjectReport] = {}
    plant: Literal["mujoco"] = "mujoco"
    wall_time: float = 0.0


class FleetHeartbeat(msgspec.Struct, frozen=True, tag="fleet_heartbeat"):
    """Robot -> planner: still here (key ``<prefix>/<robot>/fleet/heartbeat``, every
    ``period_s``); ``session``: the robot process's session nonce (new after a restart)."""

    robot: Name
    session: str
    period_s: float = HEARTBEAT_PERIOD_S
    wall_time: float = 0.0
    tray_time: float | None = None
    """A MuJoCo robot's world time on the tray clock (None: timed, or no task yet): where its
    physics is, which a loaded machine leaves behind the clock."""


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
    """How one fleet member signs what it sends, checks what it takes, and answers bad input.

    With a secret, a put is taken only when sealed with it and fresh (``runtime.freshness``:
    once, in order, from the sender's newest session, sent within ``max_age`` s of this clock),
    and a status reply only when it answers this member's own query (:meth:`query`: the reply
    seals the query's nonce). A malformed message is answered on the member's error key
    (:meth:`report_error`).

    Args:
        session: the member's open Zenoh session (None when only :meth:`take` is used).
        secret: the fleet's shared secret (``--secret-file``); None sends unsigned and takes
            unsigned messages (any peer on the bus can then forge them).
        max_age: the freshness window (wall s).
        member: this member's name (a robot, or ``fleet``): the seals' sender, the error key.
        prefix: the key prefix (for the error key).
        answer: answer refused input on the error key (False for a mere observer).
    """

    def __init__(self, session: Any, secret: bytes | None, *, max_age: float = MAX_AGE_S,
                 member: str = FLEET_ID, prefix: str = DEFAULT_PREFIX,
                 answer: bool = True) -> None:
        self.session = session
        self.answer = answer
        self.secret = secret
        self.member = member
        self.error_key = FleetKeys(prefix).error(member)
        self.sealer = None if secret is None else Sealer(secret, sender=member)
        self.guard = None if secret is None else FreshnessGuard(secret, max_age_s=max_age)
        self.errors = 0
        """Bad input answered on the error key."""
        self._seq = 0
        self._lock = threading.Lock()

    @property
    def signed(self) -> bool:
        """True when this member signs and checks."""
        return self.secret is not None

    @property
    def refused(self) -> int:
        """Samples and replies dropped for a missing or wrong signature."""
        return 0 if self.guard is None else self.guard.counts["unsigned"]

    @property
    def stale(self) -> int:
        """Signed messages dropped as replays: seen before, out of order, of an earlier session,
        too old, or a reply to someone else's query."""
        return 0 if self.guard is None else self.guard.dropped

    def put(self, key: str, message: msgspec.Struct, *, drop_when_congested: bool = False) -> None:
        """Send ``message`` on ``key`` (sealed with the secret; blocking if congested unless
        ``drop_when_congested``)."""
        put_json(self.session, key, message, sealer=self.sealer,
                 drop_when_congested=drop_when_congested)

    def reply(self, query: Any, key: str, message: msgspec.Struct) -> None:
        """Answer ``query`` with ``message`` on ``key``, sealing the query's ``nonce``
        parameter; a malformed nonce is answered with a one-line error instead."""
        nonce = query_nonce(query)
        if nonce is not None and not _NONCE.match(nonce):
            error = (f"fleet query {key}: nonce {nonce[:80]!r} must be 8 to 64 lowercase hex "
                     "digits")
            self.report_error(key, error, payload_bytes=len(nonce))
            query.reply_err(error)
            return
        payload = encode(message)
        attachment = None if self.sealer is None else self.sealer.attachment(
            key, payload, reply_to=nonce or "")
        query.reply(key, payload, encoding=ENCODING, attachment=attachment)

    def admits(self, sample: Any) -> bool:
        """True when a subscriber's ``sample`` may be taken: sealed with the secret and fresh,
        or any sample when there is none (refusals counted in :attr:`refused` / :attr:`stale`)."""
        if self.guard is None:
            return True
        attachment = sample.attachment
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        verdict = self.guard.check(key, payload,
                                   None if attachment is None else attachment.to_bytes())
        if verdict == "unsigned":  # answered like the runtime's refused input, never vouched for
            self.report_error(key, f"fleet message on {key}: not sealed with the fleet's "
                              "secret (signed and fresh messages only); dropped",
                              payload_bytes=len(payload), signed=False)
        return verdict in ("fresh", "new_session")

    def take(self, kind: type, sample: Any) -> Any:
        """``sample`` decoded as ``kind`` when :meth:`admits` it, else None; a malformed payload
        is answered on the error key (signed only when the sample was) and gives None."""
        if not self.admits(sample):
            return None
        payload = sample.payload.to_bytes()
        try:
            return decode_as(kind, payload)
        except InputError as exc:
            self.report_error(str(sample.key_expr), str(exc), payload_bytes=len(payload),
                              signed=self.guard is not None)
            return None

    def query(self, kind: type, selector: str, *, timeout: float) -> list[tuple[str, Any]]:
        """Ask ``selector`` with a fresh nonce; return (key, message) of each reply that answers
        this very query (sealed with the nonce when signed) and decodes as ``kind``."""
        nonce = new_nonce()
        out = []
        # no consolidation: zenoh would keep one reply per key (the latest), and a stranger's
        # reply on a robot's key could then hide the robot's own
        for reply in self.session.get(f"{selector}?nonce={nonce}", timeout=timeout,
                                      consolidation=zenoh.ConsolidationMode.NONE):
            sample = reply.ok
            if sample is None:
                continue
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            if self.guard is not None:
                attachment = sample.attachment
                verdict = self.guard.check_reply(
                    key, payload, None if attachment is None else attachment.to_bytes(),
                    nonce=nonce)
                if verdict != "fresh":
                    continue
            try:
                out.append((key, decode_as(kind, payload)))
            except InputError:
                continue
        return out

    def report_error(self, key: str, error: str, *, payload_bytes: int = 0,
                     signed: bool = True) -> ErrorReport | None:
        """Count a refused input and answer it on this member's error key (one line; signed
        only when ``signed`` and the member has a secret: never vouch for a stranger).

        Returns:
            The report sent (None when this wire does not answer)."""
        with self._lock:
            self.errors += 1
            count, seq = self.errors, self._seq
            self._seq += 1
        if not self.answer:
            return None
        now = time.time()
        report = ErrorReport(schema_version=SCHEMA_VERSION, robot_id=self.member,
                             node=ROBOT_NODE if self.member != FLEET_ID else "fleet_planner",
                             seq=seq, sim_time=0.0, wall_time=now, key=key,
                             error=error.splitlines()[0] if error else "refused", count=count,
                             payload_bytes=payload_bytes)
        if self.session is not None:
            with contextlib.suppress(Exception):  # a closing session must not raise into zenoh
                put_json(self.session, self.error_key, report,
                         sealer=self.sealer if signed else None)
        return report


def query_nonce(query: Any) -> str | None:
    """The ``nonce`` parameter of a Zenoh query (None when it has none)."""
    try:
        value = query.parameters.get("nonce")
    except Exception:
        return None
    return None if value is None else str(value)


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
