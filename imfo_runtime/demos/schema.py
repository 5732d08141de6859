"""The demonstration data model: paired human (HAS) and robot (RAS) trajectories of one action.

An :class:`Action` pairs, frame by frame, the human action space vector (paper Section 3.1.1:
shoulder, elbow and wrist centres, grasp id, timestamp; T x 11) with the robot action space vector
(JACO joint_1..joint_6, grasp id, timestamp; T x 8) of one primitive action (reach, grasp, place),
plus its target object and speed label. A :class:`DemoSet` is a tuple of actions with metadata
(schema version, seed, speed thresholds, label overrides, ...).

Every check raises :class:`~imfo_runtime.errors.InputError` with one line naming the action, the
field, the value and what is allowed.
"""

from __future__ import annotations

import json
import types
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import FrameError, InputError
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER

__all__ = [
    "GRASP_IDS",
    "HAS_COLUMNS",
    "KINDS",
    "NO_GRASP",
    "OBJECTS",
    "RAS_COLUMNS",
    "SCHEMA_VERSION",
    "SPEEDS",
    "TARGETS",
    "UNKNOWN_TARGET",
    "Action",
    "DemoSet",
    "check_schema_version",
    "validate_action",
    "validate_demoset",
]

SCHEMA_VERSION = 1
"""Version of the on-disk layout and of the meta keys; bumped on any incompatible change."""

HAS_COLUMNS: tuple[str, ...] = (
    "shoulder_x", "shoulder_y", "shoulder_z",
    "elbow_x", "elbow_y", "elbow_z",
    "wrist_x", "wrist_y", "wrist_z",
    "grasp", "t",
)
RAS_COLUMNS: tuple[str, ...] = ("j1", "j2", "j3", "j4", "j5", "j6", "grasp", "t")
HAS_GRASP, HAS_TIME = 9, 10
RAS_GRASP, RAS_TIME = 6, 7

SPEEDS: tuple[str, ...] = ("low", "normal", "high")
KINDS: tuple[str, ...] = ("reach", "grasp", "place")
OBJECTS: tuple[str, ...] = ("cup_1", "cup_2", "bowl")
UNKNOWN_TARGET = "unknown"
"""The target of an imported movement that ends near no object of the scene (it has no grasp)."""
TARGETS: tuple[str, ...] = (*OBJECTS, "tray", UNKNOWN_TARGET)
"""Allowed ``Action.target`` values; a generated ``place`` names the object carried to the tray."""
GRASP_IDS: tuple[int, ...] = (0, 1, 2)
NO_GRASP = -1
"""The grasp id of an action whose target is :data:`UNKNOWN_TARGET` (and only of those)."""

_TIME_TOLERANCE = 1e-9  # s: "starts at 0" and "HAS time == RAS time" allow float round-off only


def _frozen_array(values: Any) -> np.ndarray:
    array = np.array(values, dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Action:
    """One demonstrated primitive action: HAS and RAS paired frame by frame.

    Construction only copies the arrays to read-only float64; :func:`validate_action` (run by
    :class:`DemoSet`, the loaders and the generator) checks them.

    Attributes:
        has: (T, 11) shoulder xyz, elbow xyz, wrist xyz, grasp id, timestamp (m, s; robot frame).
        ras: (T, 8) joint_1..joint_6 (rad), grasp id, timestamp (s).
        kind: "reach", "grasp" or "place".
        target: the object acted on ("cup_1", "cup_2", "bowl"; "tray" allowed for imports;
            "unknown" for an imported movement that ends near no object, with grasp id -1).
        speed: "low", "normal" or "high".
        action_id: a non-negative integer, unique within a DemoSet.
    """

    has: Float[np.ndarray, "T 11"]
    ras: Float[np.ndarray, "T 8"]
    kind: str
    target: str
    speed: str
    action_id: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "has", _frozen_array(self.has))
        object.__setattr__(self, "ras", _frozen_array(self.ras))
        object.__setattr__(self, "kind", str(self.kind))
        object.__setattr__(self, "target", str(self.target))
        object.__setattr__(self, "speed", str(self.speed))
        if isinstance(self.action_id, bool) or not isinstance(self.action_id, int | np.integer):
            raise InputError(
                f"action {self.action_id!r}: field 'action_id' value {self.action_id!r} is not an "
                "integer >= 0"
            )
        object.__setattr__(self, "action_id", int(self.action_id))

    @property
    def frames(self) -> int:
        """Number of frames T."""
        return int(self.has.shape[0])

    @property
    def times(self) -> Float[np.ndarray, " T"]:
        """Timestamps (s), starting at 0."""
        return self.has[:, HAS_TIME]

    @property
    def duration(self) -> float:
        """Execution time (s): the last timestamp (the first one is 0)."""
        return float(self.has[-1, HAS_TIME] - self.has[0, HAS_TIME])

    @property
    def grasp(self) -> int:
        """The action's grasp id (0 / 1 / 2; -1 for an ``unknown`` target), from its first frame."""
        return int(round(self.has[0, HAS_GRASP]))

    @property
    def joints(self) -> Float[np.ndarray, "T 6"]:
        """The JACO joint angles (rad)."""
        return self.ras[:, :6]

    @property
    def hand_path(self) -> Float[np.ndarray, "T 3"]:
        """The human wrist-centre path (m, robot frame)."""
        return self.has[:, 6:9]

    def with_speed(self, speed: str) -> Action:
        """A copy with another speed label."""
        return Action(self.has, self.ras, self.kind, self.target, speed, self.action_id)


def _fail(action_id: object, field_name: str, message: str, *, frame: int | None = None
          ) -> InputError:
    """The one-line error for a field of an action; a :class:`FrameError` when at a frame."""
    text = f"action {action_id}: field '{field_name}' {message}"
    return InputError(text) if frame is None else FrameError(text, frame=frame)


def _check_matrix(action_id: int, name: str, values: np.ndarray, columns: tuple[str, ...]) -> None:
    if values.ndim != 2 or values.shape[1] != len(columns):
        raise _fail(action_id, name, f"shape {values.shape} is not (T, {len(columns)}) "
                    f"({len(columns)} columns: {', '.join(columns)})")
    if values.shape[0] < 2:
        raise _fail(action_id, name, f"has {values.shape[0]} frame(s); at least 2 are needed")
    bad = ~np.isfinite(values)
    if np.any(bad):
        frame, col = (int(i) for i in np.argwhere(bad)[0])
        raise _fail(action_id, name, f"column {col} ({columns[col]}): value {values[frame, col]} "
                    f"at frame {frame} is not finite", frame=frame)


def _check_time(action_id: int, name: str, times: np.ndarray, col: int) -> None:
    if abs(times[0]) > _TIME_TOLERANCE:
        raise _fail(action_id, name, f"column {col} (t): value {times[0]:.6g} at frame 0 is not 0 "
                    "(timestamps start at 0)", frame=0)
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        frame = int(np.argmax(steps <= 0.0)) + 1
        raise _fail(action_id, name, f"column {col} (t): value {times[frame]:.6g} at frame {frame} "
                    f"is not > {times[frame - 1]:.6g} at frame {frame - 1} (strictly increasing)",
                    frame=frame)


def _check_grasp(action_id: int, name: str, grasp: np.ndarray, col: int, target: str) -> None:
    # A movement toward no known object has no grasp: -1, never a real grasp id (and vice versa).
    unknown = target == UNKNOWN_TARGET
    allowed = (NO_GRASP,) if unknown else GRASP_IDS
    bad = ~np.isin(grasp, allowed)
    if np.any(bad):
        frame = int(np.argmax(bad))
        what = (f"not {NO_GRASP} (target {UNKNOWN_TARGET!r} has no grasp)" if unknown
                else "not a grasp id in {0, 1, 2}")
        raise _fail(action_id, name, f"column {col} (grasp): value {grasp[frame]:.6g} at frame "
                    f"{frame} is {what}", frame=frame)


def _check_label(action_id: int, name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise _fail(action_id, name, f"value {value!r} is not one of {', '.join(allowed)}")


def validate_action(
    action: Action,
    *,
    lower: Float[np.ndarray, "6"] | None = None,
    upper: Float[np.ndarray, "6"] | None = None,
) -> Action:
    """Check one action; return it unchanged or raise a one-line :class:`InputError`.

    Checks: labels (kind, target, speed, action_id), column counts, at least 2 frames, finite
    values, HAS/RAS frame counts equal, timestamps starting at 0 and strictly increasing, HAS and
    RAS timestamps equal, grasp ids in {0, 1, 2} (-1 for an ``unknown`` target) and equal in HAS
    and RAS, joint angles inside
    the JACO limits.

    Args:
        action: the action to check.
        lower: joint lower limits (rad); default the JACO's ``ARM_LOWER``.
        upper: joint upper limits (rad); default the JACO's ``ARM_UPPER``.

    Returns:
        ``action``.
    """
    aid = action.action_id
    if aid < 0:
        raise _fail(aid, "action_id", f"value {aid} is not an integer >= 0")
    _check_label(aid, "kind", action.kind, KINDS)
    _check_label(aid, "target", action.target, TARGETS)
    _check_label(aid, "speed", action.speed, SPEEDS)
    _check_matrix(aid, "has", action.has, HAS_COLUMNS)
    _check_matrix(aid, "ras", action.ras, RAS_COLUMNS)
    if action.has.shape[0] != action.ras.shape[0]:
        raise _fail(aid, "ras", f"has {action.ras.shape[0]} frames but 'has' has "
                    f"{action.has.shape[0]} (HAS and RAS are paired frame by frame)")
    _check_time(aid, "has", action.has[:, HAS_TIME], HAS_TIME)
    _check_time(aid, "ras", action.ras[:, RAS_TIME], RAS_TIME)
    gap = np.abs(action.has[:, HAS_TIME] - action.ras[:, RAS_TIME])
    if np.any(gap > _TIME_TOLERANCE):
        frame = int(np.argmax(gap))
        raise _fail(aid, "ras", f"column {RAS_TIME} (t): value {action.ras[frame, RAS_TIME]:.6g} "
                    f"at frame {frame} differs from the HAS timestamp "
                    f"{action.has[frame, HAS_TIME]:.6g}", frame=frame)
    _check_grasp(aid, "has", action.has[:, HAS_GRASP], HAS_GRASP, action.target)
    _check_grasp(aid, "ras", action.ras[:, RAS_GRASP], RAS_GRASP, action.target)
    mismatch = action.has[:, HAS_GRASP] != action.ras[:, RAS_GRASP]
    if np.any(mismatch):
        frame = int(np.argmax(mismatch))
        raise _fail(aid, "ras", f"column {RAS_GRASP} (grasp): value "
                    f"{action.ras[frame, RAS_GRASP]:.6g} at frame {frame} differs from the HAS "
                    f"grasp id {action.has[frame, HAS_GRASP]:.6g}", frame=frame)
    _check_joint_limits(action, lower, upper)
    return action


def _check_joint_limits(action: Action, lower: np.ndarray | None, upper: np.ndarray | None) -> None:
    if lower is None or upper is None:

        lower = ARM_LOWER if lower is None else lower
        upper = ARM_UPPER if upper is None else upper
    joints = action.ras[:, :6]
    bad = (joints < lower) | (joints > upper)
    if np.any(bad):
        frame, col = (int(i) for i in np.argwhere(bad)[0])
        raise _fail(action.action_id, "ras", f"column {col} ({RAS_COLUMNS[col]}): value "
                    f"{joints[frame, col]:.6g} rad at frame {frame} is outside the JACO limits "
                    f"[{lower[col]:.6g}, {upper[col]:.6g}]", frame=frame)


def check_schema_version(version: object, *, source: str = "meta") -> int:
    """Return ``version`` if it is the supported :data:`SCHEMA_VERSION`; else ``InputError``."""
    if isinstance(version, bool) or not isinstance(version, int) or version != SCHEMA_VERSION:
        raise InputError(f"{source}: field 'schema_version' value {version!r} is not supported "
                         f"(this version reads schema_version {SCHEMA_VERSION})")
    return version


def _freeze_meta(meta: Mapping[str, Any]) -> Mapping[str, Any]:
    # A JSON round trip both deep-copies and proves the meta can be saved.
    try:
        plain = json.loads(json.dumps(dict(meta), sort_keys=True, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InputError(f"demos: field 'meta' is not JSON-serialisable ({exc})") from None
    return types.MappingProxyType(plain)


@dataclass(frozen=True, eq=False)
class DemoSet:
    """A validated, immutable collection of actions plus metadata.

    Attributes:
        actions: the actions, in order (ids unique).
        meta: JSON-compatible metadata; always holds ``schema_version`` and ``thresholds``
            (``{"high_below": 7.0, "low_from": 14.0}``) and ``overrides`` (action id as a string
            -> speed label set by hand).
    """

    actions: tuple[Action, ...]
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        actions = tuple(self.actions)
        meta = {"schema_version": SCHEMA_VERSION,
                "thresholds": {"high_below": 7.0, "low_from": 14.0},
                "overrides": {}, **dict(self.meta)}
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "meta", _freeze_meta(meta))
        validate_demoset(self)

    def __len__(self) -> int:
        return len(self.actions)

    def __iter__(self) -> Iterator[Action]:
        return iter(self.actions)

    def __getitem__(self, index: int) -> Action:
        return self.actions[index]

    @property
    def action_ids(self) -> tuple[int, ...]:
        """The action ids, in order."""
        return tuple(a.action_id for a in self.actions)

    def by_id(self, action_id: int) -> Action:
        """The action with this id (``InputError`` if absent)."""
        for action in self.actions:
            if action.action_id == action_id:
                return action
        raise InputError(f"demos: field 'action_id' value {action_id!r} is not in this set "
                         f"(ids {min(self.action_ids, default=0)}..{max(self.action_ids, default=0)})")

    def has_matrix(self) -> Float[np.ndarray, "N 11"]:
        """All HAS frames stacked, action after action (N = total frames)."""
        return np.vstack([a.has for a in self.actions])

    def ras_matrix(self) -> Float[np.ndarray, "N 8"]:
        """All RAS frames stacked, action after action."""
        return np.vstack([a.ras for a in self.actions])

    def speeds_per_frame(self) -> np.ndarray:
        """The speed label of every stacked frame, (N,) str."""
        return np.concatenate([np.full(a.frames, a.speed) for a in self.actions])

    def action_ids_per_frame(self) -> np.ndarray:
        """The action id of every stacked frame, (N,) int64."""
        return np.concatenate([np.full(a.frames, a.action_id, dtype=np.int64)
                               for a in self.actions])

    def select(
        self,
        *,
        speed: str | Iterable[str] | None = None,
        kind: str | Iterable[str] | None = None,
        target: str | Iterable[str] | None = None,
        action_ids: Iterable[int] | None = None,
    ) -> DemoSet:
        """The subset whose speed, kind, target and id match (``None`` = any; a str or a set)."""
        def allowed(value: str | Iterable[str] | None, choices: tuple[str, ...],
                    name: str) -> set[str] | None:
            if value is None:
                return None
            wanted = {value} if isinstance(value, str) else set(value)
            unknown = sorted(wanted - set(choices))
            if unknown:
                raise InputError(f"select: field '{name}' value {unknown[0]!r} is not one of "
                                 f"{', '.join(choices)}")
            return wanted

        speeds = allowed(speed, SPEEDS, "speed")
        kinds = allowed(kind, KINDS, "kind")
        targets = allowed(target, TARGETS, "target")
        ids = None if action_ids is None else {int(i) for i in action_ids}
        chosen = tuple(
            a for a in self.actions
            if (speeds is None or a.speed in speeds) and (kinds is None or a.kind in kinds)
            and (targets is None or a.target in targets) and (ids is None or a.action_id in ids)
        )
        return DemoSet(chosen, self.meta)

    def replace_actions(self, actions: Iterable[Action], **meta_updates: Any) -> DemoSet:
        """A new set with these actions and the meta updated by keyword."""
        return DemoSet(tuple(actions), {**dict(self.meta), **meta_updates})


def validate_demoset(demos: DemoSet) -> DemoSet:
    """Check the schema version, every action, and that action ids are unique."""
    check_schema_version(demos.meta.get("schema_version"))
    seen: set[int] = set()
    for action in demos.actions:
        if not isinstance(action, Action):
            raise InputError(f"demos: field 'actions' holds a {type(action).__name__}, not an Action")
        validate_action(action)
        if action.action_id in seen:
            raise _fail(action.action_id, "action_id", f"value {action.action_id} is used twice "
                        "(ids are unique within a set)")
        seen.add(action.action_id)
    return demos
