"""fleet subpackage: N JACOs around one tray, one planner, one deadline (``docs/fleet.md``).

Modules, by what they are:

- ``planner``: the pure planner (which robot places which object, and when; shared-zone
  reservations; re-assignment after a drop-out), plain data in and out.
- ``plan``: what the planner is told about each robot (its steps' durations from its own pose,
  which steps reach into the tray zone), a tray's plan and the cell for a layout.
- ``scene``, ``extras``: the fleet model (base poses, layouts, stations, arm-arm contacts) and
  the fleet-only objects (``cup_3``, the serving shelf).
- ``cell``: N arms in one MuJoCo model, stepped in lockstep; ``zones``: the live tray-zone
  reservation; ``serving``: the serving line of objects that share a station spot.
- ``tray_run``: :class:`TrayRun`, one tray filled by the fleet in the cell; ``scenario``: the
  tray-filling scenario's queue of customers, one fleet tray each; ``layout_choice``: the
  layout whose tray the planner finds fastest (the scenario's default).
- ``nodes``: the process side over Zenoh (messages, the planner's state, the planner's process, a
  robot's process, launching them); the only fleet code that opens a bus.

Import cost. The planner's names are imported here at once. The others load MuJoCo and SciPy
(about 3 s here), which the fleet's processes (``fleet.nodes``: importing any of them runs this
file) do not need to start; they are imported on first use (:func:`__getattr__`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from imfo_runtime.fleet.planner import (
    TRAY_ZONE,
    FleetPlan,
    PlannedStep,
    RobotWork,
    StepTimes,
    ZoneUse,
    assign_objects,
    plan_fleet,
    reassign,
    schedule_fleet,
    zone_overlaps,
)

if TYPE_CHECKING:  # the names __getattr__ gives, for type checkers and editors
    from imfo_runtime.fleet.cell import ArmCell, ArmStopped, FleetCell
    from imfo_runtime.fleet.extras import EXTRA_OBJECTS, object_role, tray_objects
    from imfo_runtime.fleet.layout_choice import LayoutChoice, choose_layout
    from imfo_runtime.fleet.plan import fleet_setup, plan_tray, robot_work, tray_spots
    from imfo_runtime.fleet.scenario import (
        FleetScenarioReport,
        knocked_at_end,
        run_fleet_scenario,
    )
    from imfo_runtime.fleet.scene import (
        FLEET_LAYOUTS,
        RobotBase,
        build_fleet_spec,
        fleet_bases,
        fleet_layout,
        slot_reach,
        station_spots,
    )
    from imfo_runtime.fleet.serving import ServingLine
    from imfo_runtime.fleet.tray_run import FleetTrayResult, TrayRun, park_arm
    from imfo_runtime.fleet.zones import ZoneBoard

_ON_FIRST_USE = {
    "imfo_runtime.fleet.cell": ("ArmCell", "ArmStopped", "FleetCell"),
    "imfo_runtime.fleet.extras": ("EXTRA_OBJECTS", "object_role", "tray_objects"),
    "imfo_runtime.fleet.plan": ("fleet_setup", "plan_tray", "robot_work", "tray_spots"),
    "imfo_runtime.fleet.layout_choice": ("LayoutChoice", "choose_layout"),
    "imfo_runtime.fleet.scenario": ("FleetScenarioReport", "knocked_at_end",
                                    "run_fleet_scenario"),
    "imfo_runtime.fleet.scene": ("FLEET_LAYOUTS", "RobotBase", "build_fleet_spec", "fleet_bases",
                                 "fleet_layout", "slot_reach", "station_spots"),
    "imfo_runtime.fleet.serving": ("ServingLine",),
    "imfo_runtime.fleet.tray_run": ("FleetTrayResult", "TrayRun", "park_arm"),
    "imfo_runtime.fleet.zones": ("ZoneBoard",),
}
_MODULE_OF = {name: module for module, names in _ON_FIRST_USE.items() for name in names}

__all__ = [
    "EXTRA_OBJECTS",
    "FLEET_LAYOUTS",
    "TRAY_ZONE",
    "ArmCell",
    "ArmStopped",
    "FleetCell",
    "FleetPlan",
    "FleetScenarioReport",
    "LayoutChoice",
    "FleetTrayResult",
    "PlannedStep",
    "RobotBase",
    "RobotWork",
    "ServingLine",
    "StepTimes",
    "TrayRun",
    "ZoneBoard",
    "ZoneUse",
    "assign_objects",
    "build_fleet_spec",
    "fleet_bases",
    "fleet_layout",
    "fleet_setup",
    "object_role",
    "park_arm",
    "plan_fleet",
    "plan_tray",
    "reassign",
    "robot_work",
    "choose_layout",
    "knocked_at_end",
    "run_fleet_scenario",
    "schedule_fleet",
    "slot_reach",
    "station_spots",
    "tray_objects",
    "tray_spots",
    "zone_overlaps",
]


def __getattr__(name: str) -> Any:
    """A simulation-side name of :data:`__all__`, imported from its module on first use.

    Raises:
        AttributeError: ``name`` is not one of the fleet's names.
    """
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'imfo_runtime.fleet' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names and the ones :func:`__getattr__` gives."""
    return sorted({*globals(), *__all__})
