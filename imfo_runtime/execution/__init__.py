"""execution subpackage: time-informed execution of tasks on the simulated JACO (paper Sec. 3.3)
and the tray-filling service scenario (Sec. 4.2).

Nothing here publishes: the executor hands plain-data events to a callback (or yields them).
"""

from imfo_runtime.execution.config import RETIME_MODES
from imfo_runtime.execution.disturbances import (
    NO_DISTURBANCE,
    ActionDisturbance,
    DisturbanceConfig,
    draw_action_disturbances,
    draw_object_offsets,
)
from imfo_runtime.execution.events import (
    ActionEnded,
    ActionStarted,
    DecisionMade,
    DisturbanceApplied,
    Event,
    GraspChecked,
    JacoSampled,
    LatentReproduced,
    Retimed,
    TaskDone,
    TrayDone,
)
from imfo_runtime.execution.executor import (
    SPEED_CLASSES,
    ActionRecord,
    ExecutorConfig,
    SpeedOverride,
    SpeedView,
    TaskResult,
    duration_floors,
    execute_task,
    task_events,
)
from imfo_runtime.execution.grasp import GraspCheck, GraspCriteria, GraspObserver, finger_contacts
from imfo_runtime.execution.placement import Placements, check_displace, draw_placements
from imfo_runtime.execution.player import RealtimePacer
from imfo_runtime.execution.policy import DURATION_POLICIES, commanded_duration, matching_speed
from imfo_runtime.execution.reproducer import (
    LatentReproducer,
    ReproducedAction,
    Reproducer,
    as_reproduced_action,
)
from imfo_runtime.execution.retiming import (
    JunctionState,
    Remainder,
    RetimeLimits,
    RetimeReport,
    retime_remainder,
    stretch_remainder,
)
from imfo_runtime.execution.scenario import (
    ScenarioConfig,
    ScenarioReport,
    TrayRecord,
    format_report,
    latent_setup,
    run_tray_scenario,
)
from imfo_runtime.execution.sim import GraspPlan, TraySim
from imfo_runtime.execution.task import (
    ACTION_KINDS,
    OBJECTS,
    TRAY_ORDER,
    ActionStep,
    Deadline,
    Task,
    object_task,
    tray_task,
)

__all__ = [
    "ACTION_KINDS",
    "DURATION_POLICIES",
    "NO_DISTURBANCE",
    "OBJECTS",
    "RETIME_MODES",
    "SPEED_CLASSES",
    "TRAY_ORDER",
    "ActionDisturbance",
    "ActionEnded",
    "ActionRecord",
    "ActionStarted",
    "ActionStep",
    "Deadline",
    "DecisionMade",
    "DisturbanceApplied",
    "DisturbanceConfig",
    "Event",
    "ExecutorConfig",
    "GraspCheck",
    "GraspChecked",
    "GraspCriteria",
    "GraspObserver",
    "GraspPlan",
    "JacoSampled",
    "JunctionState",
    "LatentReproducer",
    "LatentReproduced",
    "Placements",
    "RealtimePacer",
    "Remainder",
    "ReproducedAction",
    "Reproducer",
    "RetimeLimits",
    "RetimeReport",
    "Retimed",
    "ScenarioConfig",
    "ScenarioReport",
    "SpeedOverride",
    "SpeedView",
    "Task",
    "TaskDone",
    "TaskResult",
    "TrayDone",
    "TrayRecord",
    "TraySim",
    "as_reproduced_action",
    "check_displace",
    "commanded_duration",
    "draw_action_disturbances",
    "draw_object_offsets",
    "draw_placements",
    "duration_floors",
    "execute_task",
    "finger_contacts",
    "format_report",
    "latent_setup",
    "matching_speed",
    "object_task",
    "retime_remainder",
    "run_tray_scenario",
    "stretch_remainder",
    "task_events",
    "tray_task",
]
