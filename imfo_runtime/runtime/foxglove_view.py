"""The runtime's messages as Foxglove's well-known schemas: arm and objects in 3D, joint plots, logs.

Pure conversion, shared by the MCAP recording (:mod:`.recording`) and the live WebSocket view
(:mod:`.foxglove_live`). For a message on ``<base>/<tail>`` it gives the Foxglove messages to log
(topics under ``<base>/foxglove/``; docs/recording.md lists them with every field):

- ``jaco/state`` -> ``transforms`` (``foxglove.FrameTransforms``: every arm and hand body and
  every scene object, parent frame ``<robot_id>``, the robot's own frame in which the runtime
  reports positions; body poses by forward kinematics of ``q`` and ``fingers``), ``scene``
  (``foxglove.SceneUpdate``: the arm as a line strip through its joints, the objects as
  cylinders) and ``joints`` (JSON with named numbers, for Foxglove's Plot panel);
- ``planner/decision``, ``task/event`` and ``error`` -> ``log`` (``foxglove.Log``).

The Foxglove messages are the ``foxglove-sdk``'s own types (protobuf encoding, schemas from the
SDK); the joints channel is JSON with :data:`JOINTS_SCHEMA`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import foxglove.messages as fox
import numpy as np

from imfo_runtime.robot.jaco import ARM_JOINT_NAMES
from imfo_runtime.robot.kinematics import link_poses
from imfo_runtime.robot.scene import SCENE_OBJECTS
from imfo_runtime.runtime.messages import Decision, ErrorReport, JacoState, Message, TaskEvent

__all__ = [
    "ARM_CHAIN",
    "FOXGLOVE_TOPICS",
    "JOINTS_SCHEMA",
    "JOINTS_SCHEMA_NAME",
    "FoxgloveItem",
    "foxglove_items",
    "foxglove_topic",
    "joint_fields",
]

FOXGLOVE_TOPICS = ("transforms", "scene", "joints", "log")
"""The topics' tails under ``<base>/foxglove/``."""
JOINTS_SCHEMA_NAME = "imfo.JacoJoints"
ARM_CHAIN = ("b_base", "b_1", "b_2", "b_3", "b_4", "b_5", "b_6", "hand/hand")
"""The bodies the arm's line strip joins, base to hand."""
_FINGER_CHAINS = tuple((f"hand/b_finger_{i}", f"hand/b_finger_tip_{i}") for i in (1, 2, 3))
_ARM_COLOUR = fox.Color(r=0.2, g=0.45, b=0.9, a=1.0)
_OBJECT_COLOUR = fox.Color(r=0.92, g=0.9, b=0.85, a=0.9)
_FAILED_EVENTS = frozenset({"task_failed"})
_WARNING_EVENTS = frozenset({"task_stopped", "disturbance", "track_stopped", "retimed"})


def _numbers(names: tuple[str, ...], description: str) -> dict[str, Any]:
    return {"type": "object", "description": description,
            "properties": {name: {"type": "number"} for name in names},
            "required": list(names), "additionalProperties": False}


_FINGER_NAMES = ("finger_1", "finger_2", "finger_3")
JOINTS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": JOINTS_SCHEMA_NAME,
    "description": "The JACO's joints at one control step, by name (rad, rad/s, m), for plotting.",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "sim_time": {"type": "number", "description": "simulated time (s)"},
        "q": _numbers(ARM_JOINT_NAMES, "measured joint angles (rad)"),
        "qd": _numbers(ARM_JOINT_NAMES, "joint velocities (rad/s)"),
        "q_target": _numbers(ARM_JOINT_NAMES, "servo targets (rad)"),
        "fingers": _numbers(_FINGER_NAMES, "finger angles (rad)"),
        "grip": _numbers(("x", "y", "z"), "grip site position in the robot frame (m)"),
        "speed_scale": {"type": "number"},
        "tracking": {"type": "boolean"},
    },
    "required": ["seq", "sim_time", "q", "qd", "q_target", "fingers", "grip", "speed_scale",
                 "tracking"],
    "additionalProperties": False,
}
"""JSON Schema of the ``joints`` topic's messages."""


class FoxgloveItem(NamedTuple):
    """One Foxglove message to log: its topic, the message, its log time (ns since the epoch).

    ``message`` is a ``foxglove.messages`` object (protobuf; ``message.encode()``,
    ``type(message).get_schema()``) or, for the joints topic, a dict matching
    :data:`JOINTS_SCHEMA`.
    """

    topic: str
    message: Any
    stamp_ns: int


def foxglove_topic(base: str, name: str) -> str:
    """``<base>/foxglove/<name>`` (``name`` one of :data:`FOXGLOVE_TOPICS`)."""
    return f"{base}/foxglove/{name}"


def _named(names: tuple[str, ...], values: tuple[float, ...]) -> dict[str, float]:
    return {name: float(value) for name, value in zip(names, values, strict=False)}


def joint_fields(state: JacoState) -> dict[str, Any]:
    """The joints topic's message for one state (see :data:`JOINTS_SCHEMA`)."""
    return {
        "seq": state.seq,
        "sim_time": state.sim_time,
        "q": _named(ARM_JOINT_NAMES, state.q),
        "qd": _named(ARM_JOINT_NAMES, state.qd),
        "q_target": _named(ARM_JOINT_NAMES, state.q_target),
        "fingers": _named(_FINGER_NAMES, state.fingers),
        "grip": _named(("x", "y", "z"), state.grip_pos),
        "speed_scale": state.speed_scale,
        "tracking": state.tracking,
    }


def _timestamp(stamp_ns: int) -> fox.Timestamp:
    return fox.Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def _transform(parent: str, child: str, stamp: fox.Timestamp, position: Any,
               wxyz: Any) -> fox.FrameTransform:
    return fox.FrameTransform(
        timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
        translation=fox.Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        rotation=fox.Quaternion(w=float(wxyz[0]), x=float(wxyz[1]), y=float(wxyz[2]),
                                z=float(wxyz[3])))


def _state_items(base: str, state: JacoState, stamp_ns: int) -> tuple[FoxgloveItem, ...]:
    stamp = _timestamp(stamp_ns)
    root = state.robot_id
    q = np.asarray(state.q, dtype=np.float64)
    fingers = np.asarray(state.fingers, dtype=np.float64) if len(state.fingers) == 3 else None
    poses = link_poses(q, fingers)
    transforms = [_transform(root, f"{root}/{name}", stamp, position, quat)
                  for name, position, quat in zip(poses.names, poses.positions, poses.quaternions,
                                                  strict=True)]
    objects = state.objects or {}
    transforms += [_transform(root, f"{root}/{name}", stamp, pose[:3], pose[3:])
                   for name, pose in objects.items()]
    index = {name: i for i, name in enumerate(poses.names)}

    def points(chain: tuple[str, ...]) -> list[fox.Point3]:
        return [fox.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                for p in (poses.positions[index[name]] for name in chain)]

    lines = [fox.LinePrimitive(type=fox.LinePrimitiveLineType.LineStrip, thickness=0.03,
                               points=points(ARM_CHAIN), color=_ARM_COLOUR)]
    lines += [fox.LinePrimitive(type=fox.LinePrimitiveLineType.LineStrip, thickness=0.01,
                                points=points(("hand/hand", *chain)), color=_ARM_COLOUR)
              for chain in _FINGER_CHAINS]
    entities = [fox.SceneEntity(timestamp=stamp, frame_id=root, id=f"{root}/arm", lines=lines)]
    for name in objects:
        shape = SCENE_OBJECTS.get(name)
        radius, height = (shape.radius, shape.height) if shape is not None else (0.04, 0.1)
        # the body origin is the centre of the object's base; the cylinder's pose is its centre
        cylinder = fox.CylinderPrimitive(
            pose=fox.Pose(position=fox.Vector3(x=0.0, y=0.0, z=height / 2),
                          orientation=fox.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
            size=fox.Vector3(x=2 * radius, y=2 * radius, z=height), bottom_scale=1.0,
            top_scale=1.0, color=_OBJECT_COLOUR)
        entities.append(fox.SceneEntity(timestamp=stamp, frame_id=f"{root}/{name}",
                                        id=f"{root}/{name}", frame_locked=True,
                                        cylinders=[cylinder]))
    return (
        FoxgloveItem(foxglove_topic(base, "transforms"), fox.FrameTransforms(transforms=transforms),
                     stamp_ns),
        FoxgloveItem(foxglove_topic(base, "scene"), fox.SceneUpdate(entities=entities), stamp_ns),
        FoxgloveItem(foxglove_topic(base, "joints"), joint_fields(state), stamp_ns),
    )


def _log(base: str, stamp_ns: int, level: Any, name: str, text: str) -> FoxgloveItem:
    return FoxgloveItem(foxglove_topic(base, "log"),
                        fox.Log(timestamp=_timestamp(stamp_ns), level=level, message=text, name=name),
                        stamp_ns)


def _decision_text(decision: Decision) -> str:
    text = (f"decision {decision.request_id}: {decision.kind} {decision.target} at speed "
            f"{decision.speed} in {decision.duration:.3f} s (action {decision.action_index}, "
            f"elapsed {decision.elapsed:.3f} s of deadline {decision.deadline:.3f} s)")
    if not decision.feasible:
        text += f"; infeasible, expected lateness {decision.expected_lateness} s"
    return text


def _event_text(event: TaskEvent) -> str:
    parts = [event.event]
    parts += [f"{label} {value}" for label, value in (("task", event.task_id),
                                                      ("action", event.action_index),
                                                      ("kind", event.kind),
                                                      ("target", event.target)) if value is not None]
    if event.detail:
        parts.append(", ".join(f"{key}={value}" for key, value in event.detail.items()))
    return "; ".join(parts)


def foxglove_items(base: str, message: Message, stamp_ns: int) -> tuple[FoxgloveItem, ...]:
    """The Foxglove messages that show one runtime message.

    Args:
        base: the message key's ``<prefix>/<robot_id>``.
        message: the decoded message.
        stamp_ns: its time stamp (ns since the epoch), the log time of what is returned.

    Returns:
        Nothing for a message type without a Foxglove view (plan requests, trajectories).
    """
    if isinstance(message, JacoState):
        if len(message.q) != 6 or not np.all(np.isfinite(message.q)):
            return ()  # a malformed state gets no 3D view; its raw channel still has it
        return _state_items(base, message, stamp_ns)
    if isinstance(message, Decision):
        level = fox.LogLevel.Info if message.feasible else fox.LogLevel.Warning
        return (_log(base, stamp_ns, level, f"{message.robot_id}/planner", _decision_text(message)),)
    if isinstance(message, TaskEvent):
        level = (fox.LogLevel.Error if message.event in _FAILED_EVENTS else
                 fox.LogLevel.Warning if message.event in _WARNING_EVENTS else fox.LogLevel.Info)
        return (_log(base, stamp_ns, level, f"{message.robot_id}/{message.node}",
                     _event_text(message)),)
    if isinstance(message, ErrorReport):
        return (_log(base, stamp_ns, fox.LogLevel.Error, f"{message.robot_id}/{message.node}",
                     f"{message.key}: {message.error}"),)
    return ()
