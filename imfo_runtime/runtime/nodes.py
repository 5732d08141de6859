"""The runtime's nodes (robot, planner, executor) and how one process builds the ones it runs.

Each node is an object with ``name``, ``async run()`` (run forever as an asyncio task) and
``status_detail()``; the app declares its ``status/<node>`` queryable and ``alive/<node>``
liveliness token. Nodes meet only over the bus, so any subset can run in a process.

Each runtime is one robot: its key space is ``<prefix>/<robot_id>/...`` (``imfo runtime --robot
ID``) and its base pose (:class:`BasePose`, ``--base X,Y,YAW``) is part of its configuration,
reported by ``status/robot``; with several arms on one table, each runtime says where its arm
stands in the shared world frame.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.base_pose import BASE_LIMIT_M, BasePose, parse_base_pose
from imfo_runtime.runtime.commands import CommandGate
from imfo_runtime.runtime.executor_node import ExecutorNode, TaskFailure
from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.keys import NODE_NAMES
from imfo_runtime.runtime.planner_node import PlanFunction, PlannerNode
from imfo_runtime.runtime.realtime import CONTROL_PRIORITY
from imfo_runtime.runtime.robot_node import RobotNode
from imfo_runtime.runtime.tasks import TaskRunner

__all__ = [
    "BASE_LIMIT_M",
    "BasePose",
    "ExecutorNode",
    "Node",
    "PlannerNode",
    "RobotNode",
    "TaskFailure",
    "build_nodes",
    "parse_base_pose",
    "parse_node_list",
]

class Node(Protocol):
    """What the app needs of a node."""

    name: str

    async def run(self) -> None:  # pragma: no cover - protocol
        ...

    def status_detail(self) -> dict[str, Any]:  # pragma: no cover - protocol
        ...


def parse_node_list(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"robot,planner"`` -> ``("robot", "planner")`` in canonical order, checked.

    Raises:
        InputError: an unknown or repeated name, or an empty list.
    """
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in NODE_NAMES]
    if unknown or not names or len(set(names)) != len(names):
        raise InputError(f"nodes {','.join(names) or '(none)'!r}: give distinct names among "
                         f"{','.join(NODE_NAMES)}")
    return tuple(n for n in NODE_NAMES if n in names)


def build_nodes(
    *,
    names: Sequence[str],
    hub: Hub,
    gate: CommandGate,
    loop: asyncio.AbstractEventLoop,
    runner: TaskRunner | None = None,
    runner_info: Mapping[str, Any] | None = None,
    plan: PlanFunction | None = None,
    plan_info: Mapping[str, Any] | None = None,
    base: BasePose | None = None,
    plant: str = "mujoco",
    control_priority: int | None = CONTROL_PRIORITY,
) -> list[Node]:
    """Build the named nodes, robot first (it owns simulated time).

    Args:
        names: the nodes to build (canonical names).
        hub, gate, loop: the process's hub, command gate and event loop.
        runner, runner_info: the executor's task runner and its description.
        plan, plan_info: the planner's decision function and its description.
        base: the robot's base pose (None: at the world origin).
        plant: the robot node's plant (``runtime.plant.PLANT_KINDS``).
        control_priority: the robot's real-time control thread's ``SCHED_FIFO`` priority
            (``runtime.realtime``; None: time-shared).

    Returns:
        The nodes, robot first.
    """
    nodes: list[Node] = []
    robot = None
    if "robot" in names:
        robot = RobotNode(hub=hub, gate=gate, loop=loop, base=base, plant=plant,
                          control_priority=control_priority)
        nodes.append(robot)
    if "planner" in names:
        nodes.append(PlannerNode(hub=hub, loop=loop, plan=plan, plan_info=plan_info))
    if "executor" in names:
        nodes.append(ExecutorNode(hub=hub, gate=gate, loop=loop, runner=runner,
                                  runner_info=runner_info, robot=robot))
    return nodes
