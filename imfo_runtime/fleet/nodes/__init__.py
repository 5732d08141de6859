"""fleet.nodes: the fleet's process side over Zenoh (``docs/fleet.md``, ``docs/messages.md``).

- ``messages``: the fleet's key space, its messages (msgspec Structs) and the signed wire.
- ``state``: what the planner's process knows of one tray, as plain data (no bus).
- ``planner_process``: the planner's process (``python -m imfo_runtime.fleet.nodes.planner_process``).
- ``robot_process``: one robot's process (``python -m imfo_runtime.fleet.nodes.robot_process``).
- ``launch``: start a planner and N robots as processes or threads, watch them, stop them.

The face below is ``messages``' and ``state``'s names. ``planner_process``, ``robot_process`` and
``launch`` (which imports both) are not imported here: the first two are run as ``python -m``,
and a module imported by its package before runpy runs it makes Python warn on stderr, which
the members' one-line output must not carry.
"""

from imfo_runtime.fleet.nodes.messages import (
    FLEET_ID,
    HEARTBEAT_TIMEOUT_S,
    ROBOT_NODE,
    STEP_KINDS,
    FleetAssignment,
    FleetEvent,
    FleetHeartbeat,
    FleetKeys,
    FleetProgress,
    FleetWire,
    FleetWorldState,
    ObjectReport,
    RobotStatus,
    StepOrder,
    TrayClock,
    decode_as,
    fleet_bus,
    fleet_keys,
    query_nonce,
    unsigned_warning,
)
from imfo_runtime.fleet.nodes.state import FleetTaskSpec, FleetTaskState

__all__ = [
    "FLEET_ID",
    "HEARTBEAT_TIMEOUT_S",
    "ROBOT_NODE",
    "STEP_KINDS",
    "FleetAssignment",
    "FleetEvent",
    "FleetHeartbeat",
    "FleetKeys",
    "FleetProgress",
    "FleetTaskSpec",
    "FleetTaskState",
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
