"""Robot joint logs read in: a CSV with a time column, or ROS 2 ``sensor_msgs/msg/JointState``.

A :class:`RobotLog` is the JACO's six arm joints over time, mapped by name to the RAS layout
(``joint_1`` .. ``joint_6`` = RAS columns ``j1`` .. ``j6``). Accepted inputs (docs/demos.md,
"pair"):

- **CSV** (header row required; ``,`` ``;`` or tab): a time column named ``t``, ``time``,
  ``timestamp``, ``stamp``, ``time_s`` or ``t_s`` (seconds) or ``time_ns``, ``timestamp_ns``,
  ``stamp_ns`` or ``%time`` (nanoseconds; ``%time`` is ``rostopic echo -p``'s); and one column
  per arm joint named ``joint_N``, ``jN`` or ``<prefix>joint_N`` (e.g. ``j2n6s300_joint_1``,
  ``jaco/joint_1``), in radians, or ``rostopic echo -p`` columns ``field.nameK`` +
  ``field.positionK``. Other columns are ignored (and listed).
- **ROS 2 bag** (a rosbag2 directory with ``metadata.yaml``, MCAP or SQLite storage), a bare
  ``.mcap`` written by a ROS 2 recorder, or a ROS 1 ``.bag``: the ``JointState`` messages of one
  topic, read with ``rosbags`` (the bag's own message definitions, else ROS 2 Humble's). Time:
  each message's ``header.stamp`` (its log time when the stamp is zero); joints by name as above.

Continuous joints (1, 4, 5, 6) are unwrapped along the log and shifted by whole turns so that
the log's median lies within pi of Kinova's Home pose (the model's limits are Home +/- 2 pi): a
driver reporting angles in [0, 2 pi) or (-pi, pi] gives the model's angles back.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_JOINT_NAMES, CONTINUOUS_JOINTS, HOME_Q

__all__ = [
    "CSV_TIME_COLUMNS",
    "JOINT_STATE_TYPES",
    "RobotLog",
    "arm_joint_indices",
    "read_robot_log",
    "read_robot_log_bag",
    "read_robot_log_csv",
    "unwrap_continuous",
]

CSV_TIME_COLUMNS: dict[str, float] = {
    "t": 1.0, "time": 1.0, "timestamp": 1.0, "stamp": 1.0, "time_s": 1.0, "t_s": 1.0,
    "time_ns": 1e-9, "timestamp_ns": 1e-9, "stamp_ns": 1e-9, "%time": 1e-9,
}
"""Accepted CSV time column names -> seconds per unit (case-insensitive)."""
JOINT_STATE_TYPES: tuple[str, ...] = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")
"""The message types read from a bag (ROS 2, ROS 1)."""

_JOINT_NAME = re.compile(r"^(?:.*[_/])?joint_?([1-6])$|^j([1-6])$", re.IGNORECASE)
_ROSTOPIC_NAME = re.compile(r"^field\.name(\d+)$")
_ROSTOPIC_POSITION = re.compile(r"^field\.position(\d+)$")


class RobotLog(NamedTuple):
    """The JACO's arm joints over time, from one log file.

    Attributes:
        times: (N,) strictly increasing time stamps (s, the log's own clock).
        joints: (N, 6) joint_1 .. joint_6 (rad, the model's convention).
        source: the file it came from.
        columns: where each joint came from (the CSV column or bag joint name), in joint order.
        ignored: CSV columns or bag joint names that are not arm joints.
        topic: the bag topic read ("" for a CSV).
    """

    times: Float[np.ndarray, " N"]
    joints: Float[np.ndarray, "N 6"]
    source: str
    columns: tuple[str, ...]
    ignored: tuple[str, ...] = ()
    topic: str = ""


def arm_joint_indices(names: Sequence[str], *, where: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Which of ``names`` are joint_1 .. joint_6, by name.

    Args:
        names: column or joint names.
        where: the file (and topic) for the error message.

    Returns:
        ``(indices of joint_1 .. joint_6 in names, indices of the other names)``.

    Raises:
        InputError: a joint given twice or missing (one line naming it and the accepted forms).
    """
    found: dict[int, int] = {}
    others: list[int] = []
    for index, name in enumerate(names):
        match = _JOINT_NAME.match(name.strip())
        if match is None:
            others.append(index)
            continue
        joint = int(match.group(1) or match.group(2)) - 1
        if joint in found:
            raise InputError(f"{where}: column '{name}' is {ARM_JOINT_NAMES[joint]} again "
                             f"(already '{names[found[joint]]}'); give each arm joint once")
        found[joint] = index
    for joint, name in enumerate(ARM_JOINT_NAMES):
        if joint not in found:
            raise InputError(
                f"{where}: no column for {name} (found {', '.join(map(repr, names))}); "
                f"accepted: '{name}', 'j{joint + 1}' or '<prefix>{name}', radians")
    return tuple(found[j] for j in range(6)), tuple(others)


def unwrap_continuous(joints: Float[np.ndarray, "N 6"]) -> Float[np.ndarray, "N 6"]:
    """Joints with the continuous ones unwrapped and shifted by whole turns to median ~ Home."""
    out = np.array(joints, dtype=np.float64, copy=True)
    for j in CONTINUOUS_JOINTS:
        unwrapped = np.unwrap(out[:, j])
        turns = np.round((HOME_Q[j] - np.median(unwrapped)) / (2.0 * np.pi))
        out[:, j] = unwrapped + 2.0 * np.pi * turns
    return out


def _checked(times: np.ndarray, joints: np.ndarray, where: str, rows: Sequence[str]) -> None:
    if len(times) < 2:
        raise InputError(f"{where}: {len(times)} sample(s); a joint log needs at least 2")
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise InputError(f"{where}: time {times[i]:.9g} s at {rows[i]} is not after "
                         f"{times[i - 1]:.9g} s at {rows[i - 1]} (time stamps must increase)")
    bad = ~np.isfinite(joints)
    if np.any(bad):
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise InputError(f"{where}: {ARM_JOINT_NAMES[j]} value {joints[i, j]} at {rows[i]} is "
                         "not finite")


def _number(text: str, where: str, column: str, line: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{where}: column '{column}' value {text!r} at line {line} is not a "
                         "number") from None


def read_robot_log_csv(path: str | os.PathLike[str]) -> RobotLog:
    """Read a CSV joint log (accepted headers: the module docstring).

    Raises:
        InputError: no header, no or several time columns, a missing or repeated joint column,
            a repeated column name, a non-number, or time stamps that do not increase.
    """
    path = Path(path)
    where = f"robot log '{path}'"
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputError(f"{where}: empty; a header row is required")
    delimiter = max((",", ";", "\t"), key=lines[0].count)
    table = [row for row in csv.reader(io.StringIO(text), delimiter=delimiter)]
    header = [name.strip() for name in table[0]]
    for index, name in enumerate(header):
        if name in header[:index]:
            raise InputError(f"{where}: column '{name}' appears twice in the header")
    time_columns = [i for i, name in enumerate(header) if name.lower() in CSV_TIME_COLUMNS]
    if len(time_columns) != 1:
        listed = ", ".join(repr(header[i]) for i in time_columns) or "none"
        raise InputError(f"{where}: {len(time_columns)} time columns ({listed}) in header "
                         f"{', '.join(map(repr, header))}; exactly one of "
                         f"{', '.join(CSV_TIME_COLUMNS)} is required")
    time_col = time_columns[0]
    scale = CSV_TIME_COLUMNS[header[time_col].lower()]
    body = [(number + 2, row) for number, row in enumerate(table[1:]) if any(c.strip() for c in row)]
    for line, row in body:
        if len(row) != len(header):
            raise InputError(f"{where}: line {line} has {len(row)} fields; the header has "
                             f"{len(header)}")
    if any(_ROSTOPIC_NAME.match(name) for name in header):
        joints, columns, ignored = _rostopic_joints(header, body, where)
    else:
        indices, others = arm_joint_indices(header, where=where)
        joints = np.array([[_number(row[i], where, header[i], line) for i in indices]
                           for line, row in body], dtype=np.float64).reshape(-1, 6)
        columns = tuple(header[i] for i in indices)
        ignored = tuple(header[i] for i in others if i != time_col)
    times = np.array([_number(row[time_col], where, header[time_col], line) for line, row in body],
                     dtype=np.float64) * scale
    _checked(times, joints, where, [f"line {line}" for line, _ in body])
    return RobotLog(times, unwrap_continuous(joints), str(path), columns, ignored)


def _rostopic_joints(header: list[str], body: list[tuple[int, list[str]]], where: str
                     ) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """``rostopic echo -p`` rows: the joint names in ``field.nameK``, positions in
    ``field.positionK``, looked up row by row (a driver may change the order)."""
    name_cols = {int(m.group(1)): i for i, n in enumerate(header) if (m := _ROSTOPIC_NAME.match(n))}
    pos_cols = {int(m.group(1)): i for i, n in enumerate(header)
                if (m := _ROSTOPIC_POSITION.match(n))}
    missing = sorted(set(name_cols) - set(pos_cols))
    if missing:
        raise InputError(f"{where}: column 'field.name{missing[0]}' has no "
                         f"'field.position{missing[0]}'")
    rows = []
    columns: tuple[str, ...] = ()
    ignored: tuple[str, ...] = ()
    for line, row in body:
        slots = sorted(name_cols)
        names = [row[name_cols[k]].strip() for k in slots]
        indices, others = arm_joint_indices(names, where=f"{where} line {line}")
        rows.append([_number(row[pos_cols[slots[i]]], where, header[pos_cols[slots[i]]], line)
                     for i in indices])
        columns = tuple(names[i] for i in indices)
        ignored = tuple(names[i] for i in others)
    return np.array(rows, dtype=np.float64).reshape(-1, 6), columns, ignored


def read_robot_log_bag(path: str | os.PathLike[str], *, topic: str | None = None) -> RobotLog:
    """Read the ``JointState`` messages of one topic of a bag (see the module docstring).

    Args:
        path: a rosbag2 directory, a bare ``.mcap`` / ``.db3`` file, or a ROS 1 ``.bag``.
        topic: the topic to read; None: the only JointState topic carrying the arm joints.

    Raises:
        InputError: unreadable bag, no (or several, with no ``topic``) JointState topic, a
            topic that is not JointState, missing arm joints, or time stamps that go back.
    """
    # late import: rosbags (and its MCAP / YAML readers) only for bag logs
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    where = f"robot log '{path}'"
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise InputError(f"{where}: a folder without metadata.yaml is not a rosbag2 directory "
                         "(give the bag folder, or its .mcap / .db3 file)")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except FileNotFoundError:
        raise
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{where}: not a readable ROS bag ({reason})") from None
    try:
        return _bag_joints(reader, where, path, topic)
    finally:
        reader.close()


def _bag_joints(reader: Any, where: str, path: Path, topic: str | None) -> RobotLog:
    states = [c for c in reader.connections if c.msgtype in JOINT_STATE_TYPES]
    if topic is not None:
        chosen = [c for c in reader.connections if c.topic == topic]
        if not chosen:
            raise InputError(f"--topic: value {topic!r} is not a topic of {where} (topics "
                             f"{', '.join(sorted({c.topic for c in reader.connections}))})")
        if any(c.msgtype not in JOINT_STATE_TYPES for c in chosen):
            raise InputError(f"--topic: {topic!r} in {where} is {chosen[0].msgtype}, not "
                             f"{JOINT_STATE_TYPES[0]}")
        states = chosen
    topics = sorted({c.topic for c in states})
    if not topics:
        found = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "none"
        raise InputError(f"{where}: no {JOINT_STATE_TYPES[0]} topic (topics: {found})")
    if len(topics) > 1:
        raise InputError(f"{where}: {len(topics)} JointState topics ({', '.join(topics)}); "
                         "choose one with --topic")
    times: list[float] = []
    rows: list[list[float]] = []
    columns: tuple[str, ...] = ()
    ignored: tuple[str, ...] = ()
    for number, (connection, log_time, raw) in enumerate(reader.messages(connections=states)):
        message = reader.deserialize(raw, connection.msgtype)
        names = [str(n) for n in message.name]
        position = np.asarray(message.position, dtype=np.float64)
        label = f"{where} message {number} on {topics[0]}"
        if len(position) != len(names):
            raise InputError(f"{label}: {len(position)} positions for {len(names)} names")
        indices, others = arm_joint_indices(names, where=label)
        stamp = message.header.stamp
        ns = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0)
                                                  or getattr(stamp, "nsec", 0))
        times.append((ns if ns > 0 else int(log_time)) * 1e-9)
        rows.append([float(position[i]) for i in indices])
        columns = tuple(names[i] for i in indices)
        ignored = tuple(names[i] for i in others)
    joints = np.array(rows, dtype=np.float64).reshape(-1, 6)
    stamps = np.array(times, dtype=np.float64)
    _checked(stamps, joints, where, [f"message {i}" for i in range(len(stamps))])
    return RobotLog(stamps, unwrap_continuous(joints), str(path), columns, ignored, topics[0])


def read_robot_log(path: str | os.PathLike[str], *, topic: str | None = None) -> RobotLog:
    """A joint log by its form: ``.csv`` / ``.tsv`` / ``.txt`` text, else a bag.

    Args:
        path: the log (see the module docstring for the forms).
        topic: a bag's JointState topic (None: the only one); not allowed with a CSV.

    Raises:
        FileNotFoundError: no such file or folder.
        InputError: as the readers say.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"robot log '{path}' does not exist")
    if path.is_file() and path.suffix.lower() in (".csv", ".tsv", ".txt"):
        if topic is not None:
            raise InputError(f"--topic: a CSV robot log ('{path}') has no topics; --topic is "
                             "for bags")
        return read_robot_log_csv(path)
    return read_robot_log_bag(path, topic=topic)
