"""The runtime's messages as a ROS 2 bag (rosbag2, MCAP storage, CDR) written with ``rosbags``.

:class:`Ros2BagSink` takes what a recorder receives (key, JSON payload, stamp) and writes a
rosbag2 directory that ``ros2 bag info`` and ``rosbags`` read (docs/ros2.md). Per ``jaco_state``
message (:class:`~imfo_runtime.runtime.messages.JacoState`), under the key's namespace
``/<prefix>/<robot_id>``:

- ``.../joint_states`` ``sensor_msgs/msg/JointState``: the model's joint names (``joint_1`` ..
  ``joint_6``, ``hand/finger_1`` .. ``hand/finger_3``), positions ``q`` + ``fingers`` (rad),
  velocities ``qd`` and NaN for the fingers (the runtime does not measure finger speeds), no
  efforts;
- ``.../grip_pose`` ``geometry_msgs/msg/PoseStamped``: ``grip_pos`` (m) and the grip site's
  orientation from forward kinematics of ``q``, in frame ``<robot_id>/base``;
- ``/tf`` ``tf2_msgs/msg/TFMessage``: one transform ``<robot_id>/base`` -> ``<robot_id>/<object>``
  per scene object (none when the state carries no objects).

Every other message is written as ``std_msgs/msg/String`` holding its JSON, on ``/<key>``.
Header stamps are the message's own ``wall_time``; the bag's log time is the ``stamp_ns`` the
caller gives. A payload that is not a runtime message is skipped and counted (``skipped``),
never raised: a recorder must survive a bad message. The bag is written under a hidden temporary
directory beside ``path`` and renamed into place by :meth:`Ros2BagSink.close`, so ``path`` is
never a half-written bag.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_JOINT_NAMES, FINGER_JOINT_NAMES
from imfo_runtime.robot.kinematics import forward_kinematics
from imfo_runtime.runtime.messages import JacoState, Message, decode_message

__all__ = [
    "JOINT_STATE_TYPE",
    "POSE_TYPE",
    "ROS2_JOINT_NAMES",
    "ROS2_STORE",
    "STRING_TYPE",
    "TF_TYPE",
    "Ros2BagSink",
    "base_frame",
    "ros2_topic",
]

ROS2_STORE = Stores.ROS2_HUMBLE
"""The message definitions the bag embeds (Humble's; JointState, PoseStamped, TFMessage and
String are the same in every ROS 2 release since)."""
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
STRING_TYPE = "std_msgs/msg/String"
ROS2_JOINT_NAMES: tuple[str, ...] = (*ARM_JOINT_NAMES, *FINGER_JOINT_NAMES)
"""JointState ``name``: the project's robot model's joint names, arm then fingers."""

_STATE_SUFFIX = "/jaco/state"
_NOT_IN_TOPIC = re.compile(r"[^A-Za-z0-9_/]")


def ros2_topic(key: str) -> str:
    """The ROS 2 topic of a Zenoh key: ``/`` + the key, characters ROS forbids as ``_``."""
    chunks = [_NOT_IN_TOPIC.sub("_", chunk) for chunk in key.split("/") if chunk]
    # a ROS name token may not start with a digit
    return "/" + "/".join(f"_{c}" if c[:1].isdigit() else c for c in chunks)


def base_frame(robot_id: str) -> str:
    """The TF frame of a robot's base (its scene frame): ``<robot_id>/base``."""
    return f"{_NOT_IN_TOPIC.sub('_', robot_id)}/base"


def _stamp(seconds: float) -> tuple[int, int]:
    if not (math.isfinite(seconds) and seconds > 0):
        return 0, 0
    # split before scaling: seconds * 1e9 of an epoch time would round to 256 ns
    whole = math.floor(seconds)
    nanosec = int(round((seconds - whole) * 1e9))
    return (whole + 1, 0) if nanosec == 1_000_000_000 else (whole, nanosec)


class Ros2BagSink:
    """A rosbag2 (MCAP storage) being written from runtime messages; see the module docstring.

    Args:
        path: the bag directory to create (replaced atomically at :meth:`close` if it exists).

    Attributes:
        counts: messages written per topic.
        skipped: payloads that were not runtime messages (or a state whose pose failed).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"--ros2: path '{self.path}' is a file; a rosbag2 is a directory")
        parent = self.path.parent
        if not parent.is_dir():
            raise InputError(f"--ros2: folder '{parent}' of '{self.path}' does not exist")
        self._staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                              dir=parent))
        self._store = get_typestore(ROS2_STORE)
        self._types = self._store.types
        try:
            self._writer = Writer(self._staging / self.path.name, version=Writer.VERSION_LATEST,
                                  storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except BaseException:
            shutil.rmtree(self._staging, ignore_errors=True)
            raise
        self._connections: dict[tuple[str, str], Any] = {}
        self.counts: dict[str, int] = {}
        self.skipped = 0
        self._closed = False

    def __enter__(self) -> Ros2BagSink:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 trace: TracebackType | None) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    def write(self, key: str, payload: bytes, stamp_ns: int) -> None:
        """Write one received message (see the module docstring for what goes where).

        Args:
            key: the Zenoh key it came on.
            payload: its JSON bytes.
            stamp_ns: the bag's log time (ns).
        """
        if self._closed:
            raise RuntimeError(f"rosbag2 '{self.path}' is closed")
        try:
            message = decode_message(bytes(payload))
        except InputError:
            self.skipped += 1
            return
        stamp = max(int(stamp_ns), 0)
        if isinstance(message, JacoState):
            try:
                records = self._state_records(key, message)
            except (InputError, ValueError):
                self.skipped += 1
                return
        else:
            records = [(ros2_topic(key), STRING_TYPE,
                        self._types[STRING_TYPE](data=bytes(payload).decode("utf-8")))]
        for topic, msgtype, ros_message in records:
            self._put(topic, msgtype, ros_message, stamp)

    def close(self) -> None:
        """Finish the bag and rename it onto ``path`` (a bag already there is replaced)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
            old = None
            if self.path.exists():
                old = self._staging / ".replaced"
                os.rename(self.path, old)
            os.rename(self._staging / self.path.name, self.path)
        finally:
            shutil.rmtree(self._staging, ignore_errors=True)

    def abort(self) -> None:
        """Drop the bag being written; ``path`` is left as it was."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except Exception:  # noqa: BLE001 - the bag is being thrown away whatever failed
            pass
        shutil.rmtree(self._staging, ignore_errors=True)

    def _put(self, topic: str, msgtype: str, ros_message: object, stamp: int) -> None:
        connection = self._connections.get((topic, msgtype))
        if connection is None:
            if any(t == topic for t, _ in self._connections):
                topic = f"{topic}/{msgtype.rsplit('/', 1)[-1].lower()}"
                connection = self._connections.get((topic, msgtype))
            if connection is None:
                connection = self._writer.add_connection(topic, msgtype, typestore=self._store)
                self._connections[(topic, msgtype)] = connection
        self._writer.write(connection, stamp, self._store.serialize_cdr(ros_message, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _header(self, message: Message, frame_id: str) -> Any:
        sec, nanosec = _stamp(message.wall_time)
        return self._types["std_msgs/msg/Header"](
            stamp=self._types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=frame_id)

    def _state_records(self, key: str, state: JacoState) -> list[tuple[str, str, object]]:
        if len(state.q) != 6 or len(state.qd) != 6 or len(state.fingers) != 3 \
                or len(state.grip_pos) != 3:
            raise InputError(f"{key}: jaco_state with {len(state.q)} joint angles, "
                             f"{len(state.fingers)} fingers, {len(state.grip_pos)} grip coordinates")
        ns = ros2_topic(key.removesuffix(_STATE_SUFFIX) if key.endswith(_STATE_SUFFIX)
                        else key.rsplit("/", 1)[0])
        base = base_frame(state.robot_id)
        types = self._types
        joints = types[JOINT_STATE_TYPE](
            header=self._header(state, ""), name=list(ROS2_JOINT_NAMES),
            position=np.array([*state.q, *state.fingers], dtype=np.float64),
            velocity=np.array([*state.qd, math.nan, math.nan, math.nan], dtype=np.float64),
            effort=np.zeros(0, dtype=np.float64))
        _, rotation = forward_kinematics(np.asarray(state.q, dtype=np.float64))
        qx, qy, qz, qw = Rotation.from_matrix(rotation).as_quat()
        pose = types[POSE_TYPE](
            header=self._header(state, base),
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](*map(float, state.grip_pos)),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=float(qx), y=float(qy), z=float(qz), w=float(qw))))
        records: list[tuple[str, str, object]] = [
            (f"{ns}/joint_states", JOINT_STATE_TYPE, joints),
            (f"{ns}/grip_pose", POSE_TYPE, pose),
        ]
        if state.objects:
            transforms = [
                types["geometry_msgs/msg/TransformStamped"](
                    header=self._header(state, base),
                    child_frame_id=f"{base.rsplit('/', 1)[0]}/{name}",
                    transform=types["geometry_msgs/msg/Transform"](
                        translation=types["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                        rotation=types["geometry_msgs/msg/Quaternion"](
                            x=p[4], y=p[5], z=p[6], w=p[3])))
                for name, p in sorted(state.objects.items())]
            records.append(("/tf", TF_TYPE, types[TF_TYPE](transforms=transforms)))
        return records

