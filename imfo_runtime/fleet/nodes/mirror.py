"""What a fleet robot's world takes from the others' world states: their arms, and who has which
object (plain data and pure functions; the bus and MuJoCo stay in ``robot_world``).

Each robot process steps its own MuJoCo world and publishes :class:`FleetWorldState` samples
(its arm; the objects it is the authority for). Another robot's world

- mirrors that robot's arm at its own tray time, interpolated between the two samples around
  it (held at the newest one when it runs ahead: an arm never moves on a guess), from states
  that were signed and fresh (``FleetWire``); a robot whose states stopped for
  ``HEARTBEAT_TIMEOUT_S`` is *stale*: its arm stays where it was last seen;
- takes each object from its **authority** (:func:`object_authority`): the robot holding it if
  one does (it simulates the grasp; the others follow the pose kinematically), else the robot
  that set it down or moved it last (the latest ``since``), whose pose is the agreed rest pose.
  An object a stale robot still held is an *orphan*: no one's, simulated where it falls until a
  robot it is handed over to takes it.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.fleet.nodes.messages import HEARTBEAT_TIMEOUT_S, FleetWorldState, ObjectReport

__all__ = ["Authority", "MirrorBook", "PeerArm", "interpolate_pose", "object_authority",
           "peer_arm_at"]

HISTORY = 64
"""World states kept per peer (about 2.5 s of tray time at the 0.04 s publish period)."""


class PeerArm(NamedTuple):
    """A peer's arm at one tray time (interpolated) and the objects it held then."""

    q: Float[np.ndarray, "6"]
    qd: Float[np.ndarray, "6"]
    fingers: Float[np.ndarray, "3"]
    held: dict[str, Float[np.ndarray, "7"]]
    """Object -> its pose (x, y, z, qw, qx, qy, qz) in the peer's hand at that time."""


class Authority(NamedTuple):
    """Who an object's pose comes from: ``robot`` ("" for the tray's initial set-out) and its
    report; ``orphan``: the last word was a stale robot's hand (no one's)."""

    robot: str
    report: ObjectReport | None
    orphan: bool = False


def interpolate_pose(a: Float[np.ndarray, "7"], b: Float[np.ndarray, "7"],
                     w: float) -> Float[np.ndarray, "7"]:
    """Pose between ``a`` (w = 0) and ``b`` (w = 1): position linear, quaternion nlerp (the short
    way round)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    qa, qb = a[3:], b[3:]
    if float(np.dot(qa, qb)) < 0.0:
        qb = -qb
    quat = (1.0 - w) * qa + w * qb
    norm = float(np.linalg.norm(quat))
    return np.concatenate([(1.0 - w) * a[:3] + w * b[:3], quat / norm if norm > 0 else qa])


def peer_arm_at(states: list[FleetWorldState], tray_time: float) -> PeerArm | None:
    """A peer's arm at ``tray_time`` from its states (in tray-time order): interpolated between
    the two around it, the first before them, the newest after them (None: no state)."""
    if not states:
        return None
    if tray_time <= states[0].tray_time:
        a = b = states[0]
        w = 0.0
    elif tray_time >= states[-1].tray_time:
        a = b = states[-1]
        w = 0.0
    else:
        k = next(i for i in range(1, len(states)) if states[i].tray_time >= tray_time)
        a, b = states[k - 1], states[k]
        span = b.tray_time - a.tray_time
        w = 0.0 if span <= 0 else (tray_time - a.tray_time) / span

    def mix(x, y) -> np.ndarray:
        return (1.0 - w) * np.asarray(x, dtype=float) + w * np.asarray(y, dtype=float)

    held = {}
    for name, report in b.objects.items():
        if not report.held:
            continue
        before = a.objects.get(name)
        start = before.pose if before is not None and before.held else report.pose
        held[name] = interpolate_pose(np.asarray(start), np.asarray(report.pose), w)
    return PeerArm(mix(a.q, b.q), mix(a.qd, b.qd), mix(a.fingers, b.fingers), held)


def object_authority(reports: Mapping[str, Mapping[str, ObjectReport]], *,
                     fresh: frozenset[str] | set[str]) -> dict[str, Authority]:
    """Each reported object's authority (module docstring).

    Args:
        reports: robot -> its latest object reports (this robot's own included).
        fresh: robots whose states are fresh (this robot always is).

    Returns:
        Object -> :class:`Authority`: a fresh holder (the earliest ``since`` when several
        claim it; then by name), else the latest ``since`` (then by name); an orphan when that
        last word is a stale robot's hand.
    """
    names = sorted({name for objects in reports.values() for name in objects})
    out = {}
    for name in names:
        claims = [(r.since, robot, r) for robot, objects in reports.items()
                  if (r := objects.get(name)) is not None]
        holders = sorted((c for c in claims if c[2].held and c[1] in fresh),
                         key=lambda c: (c[0], c[1]))
        if holders:
            out[name] = Authority(holders[0][1], holders[0][2])
            continue
        since, robot, report = max(claims, key=lambda c: (c[0], c[1]))
        out[name] = Authority(robot, report, orphan=report.held)
    return out


class MirrorBook:
    """The peers' recent world states as this robot received them (thread-safe: zenoh's threads
    add, the world's thread reads).

    Args:
        me: this robot (its own states are not kept).
        timeout: seconds without a state after which a peer is stale.
    """

    def __init__(self, me: str, *, timeout: float = HEARTBEAT_TIMEOUT_S) -> None:
        self.me = me
        self.timeout = float(timeout)
        self._states: dict[str, deque[FleetWorldState]] = {}
        self._seen: dict[str, float] = {}
        self._lock = threading.Lock()
        self.received = 0
        """States taken (signed and fresh, of a peer, of the task)."""

    def add(self, state: FleetWorldState, *, now: float | None = None) -> None:
        """Keep a peer's state (its own robot's are ignored; one older than the newest kept is
        dropped: states are mirrored in their world's order)."""
        if state.robot == self.me:
            return
        with self._lock:
            track = self._states.setdefault(state.robot, deque(maxlen=HISTORY))
            if track and state.tray_time < track[-1].tray_time:
                return
            track.append(state)
            self._seen[state.robot] = time.monotonic() if now is None else now
            self.received += 1

    def forget(self) -> None:
        """Drop every state (a new task)."""
        with self._lock:
            self._states.clear()
            self._seen.clear()

    def peers(self) -> list[str]:
        """Robots heard from."""
        with self._lock:
            return sorted(self._states)

    def fresh(self, *, now: float | None = None) -> frozenset[str]:
        """Peers heard from within ``timeout`` seconds."""
        now = time.monotonic() if now is None else now
        with self._lock:
            return frozenset(r for r, seen in self._seen.items() if now - seen <= self.timeout)

    def arm_at(self, robot: str, tray_time: float) -> PeerArm | None:
        """``robot``'s arm at ``tray_time`` (:func:`peer_arm_at`)."""
        with self._lock:
            states = list(self._states.get(robot, ()))
        return peer_arm_at(states, tray_time)

    def latest(self) -> dict[str, FleetWorldState]:
        """Each peer's newest state."""
        with self._lock:
            return {r: s[-1] for r, s in self._states.items() if s}
