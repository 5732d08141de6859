"""The asyncio runtime over Zenoh: JACO states, planner decisions, latent trajectories, commands.

The only part of the project that touches Zenoh and asyncio. Key space and messages:
``docs/messages.md``. Modules: :mod:`.keys` (key space), :mod:`.messages` (typed, versioned
msgspec messages), :mod:`.bus` (Zenoh config + the asyncio bridge), :mod:`.commands` (the
command gate), :mod:`.robot_node` / :mod:`.planner_node` / :mod:`.executor_node` (the nodes),
:mod:`.tasks` (the executor's runner protocol), :mod:`.app` (assembly, clock, signals),
:mod:`.client` (other processes: send, follow, status), :mod:`.listen` (``imfo listen``),
:mod:`.freshness` (seals: signed and fresh internal traffic), :mod:`.heartbeat` (signed beats of
every node), :mod:`.split_launch` (``imfo runtime --split``: processes sharing a made secret).
:mod:`.recording` / :mod:`.replay` (MCAP recordings, ``imfo record`` / ``imfo replay``),
:mod:`.foxglove_view` / :mod:`.foxglove_live` (Foxglove schemas, live WebSocket view); those four
are imported from their modules, not re-exported here: they load mcap, the foxglove SDK and MuJoCo,
which ``import imfo_runtime.runtime`` does not need (docs/recording.md); so is :mod:`.ros2_bag`
(``Ros2BagSink``: rosbags and the JACO's kinematics).
"""

from imfo_runtime.runtime.app import Runtime, RuntimeConfig, check_signing, resolve_bus, run_runtime
from imfo_runtime.runtime.bus import (
    DEFAULT_ENDPOINT,
    BusConfig,
    BusError,
    JsonPublisher,
    Received,
    SampleQueue,
    open_session,
    subscribe_queue,
    zenoh_config,
)
from imfo_runtime.runtime.client import (
    Client,
    SendOutcome,
    build_command,
    send_deadline,
    subscribe_states,
    wait_for_consumer,
    wait_for_tokens,
)
from imfo_runtime.runtime.clock import Clock, ClockState, advance, init_clock, pacing_delay
from imfo_runtime.runtime.freshness import FreshnessGuard, Judgement, Seal, Sealer
from imfo_runtime.runtime.heartbeat import publish_heartbeat, run_heartbeats
from imfo_runtime.runtime.inbox import CommandInbox
from imfo_runtime.runtime.keys import (
    COMMAND_VERBS,
    DEFAULT_PREFIX,
    DEFAULT_ROBOT_ID,
    NODE_NAMES,
    KeySpace,
    make_key_space,
)
from imfo_runtime.runtime.messages import (
    ENCODING,
    HEARTBEAT_PERIOD_S,
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    ActionRef,
    Command,
    Decision,
    ErrorReport,
    GoTo,
    Heartbeat,
    JacoState,
    LatentTrajectory,
    Message,
    PlaceObject,
    PlanRequest,
    SetDeadline,
    SetSpeed,
    StartTask,
    StatusReport,
    StopTask,
    TaskEvent,
    Track,
    decode_command,
    decode_message,
    encode,
)
from imfo_runtime.runtime.motion import Motion, goto_motion, limit_target, sample_motion
from imfo_runtime.runtime.nodes import (
    BasePose,
    ExecutorNode,
    PlannerNode,
    RobotNode,
    TaskFailure,
    build_nodes,
    parse_base_pose,
)
from imfo_runtime.runtime.outbox import Outbox
from imfo_runtime.runtime.tasks import PlannedTaskRunner, PostureReproducer, TaskRunner, TaskSession
from imfo_runtime.runtime.world_postures import WorldPostureReproducer

__all__ = [
    "COMMAND_VERBS",
    "DEFAULT_ENDPOINT",
    "DEFAULT_PREFIX",
    "DEFAULT_ROBOT_ID",
    "ENCODING",
    "HEARTBEAT_PERIOD_S",
    "MAX_PAYLOAD_BYTES",
    "NODE_NAMES",
    "SCHEMA_VERSION",
    "ActionRef",
    "BusConfig",
    "BusError",
    "Client",
    "Clock",
    "ClockState",
    "Command",
    "CommandInbox",
    "Decision",
    "ErrorReport",
    "BasePose",
    "ExecutorNode",
    "FreshnessGuard",
    "GoTo",
    "Heartbeat",
    "JacoState",
    "JsonPublisher",
    "Judgement",
    "KeySpace",
    "LatentTrajectory",
    "Message",
    "Motion",
    "Outbox",
    "PlanRequest",
    "PlannedTaskRunner",
    "PlannerNode",
    "PostureReproducer",
    "Received",
    "PlaceObject",
    "RobotNode",
    "Runtime",
    "RuntimeConfig",
    "SampleQueue",
    "Seal",
    "Sealer",
    "SendOutcome",
    "SetDeadline",
    "SetSpeed",
    "StartTask",
    "StatusReport",
    "StopTask",
    "TaskEvent",
    "TaskFailure",
    "TaskRunner",
    "TaskSession",
    "Track",
    "WorldPostureReproducer",
    "advance",
    "build_command",
    "build_nodes",
    "check_signing",
    "parse_base_pose",
    "decode_command",
    "decode_message",
    "encode",
    "goto_motion",
    "init_clock",
    "limit_target",
    "make_key_space",
    "open_session",
    "pacing_delay",
    "publish_heartbeat",
    "resolve_bus",
    "run_heartbeats",
    "run_runtime",
    "sample_motion",
    "send_deadline",
    "subscribe_queue",
    "subscribe_states",
    "wait_for_consumer",
    "wait_for_tokens",
    "zenoh_config",
]
