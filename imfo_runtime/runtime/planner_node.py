"""The planner node: answers ``planner/request`` with a decision on ``planner/decision``.

Requests are internal traffic (:meth:`Hub.receive_internal`): from an executor node of this
process they are handed over in-process (the bus key is then not listened to); from another
process they are taken from the bus, signed when the runtime has a secret.

The decision itself comes from the time-informed planner of ``imfo_runtime.timing``
(:func:`plan_next_action` over fuzzy durations per action and speed class). The durations are
built from demonstration durations when a demo file is given, else from the nominal durations of
the paper's trained demonstrator (high ~5 s, normal ~10 s, low ~16 s per action).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from imfo_runtime.runtime.bus import SampleQueue
from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.messages import (
    Decision,
    PlanRequest,
    finite_or_none,
    json_safe,
)
from imfo_runtime.timing.durations import DurationTable
from imfo_runtime.timing.planner import plan_next_action

__all__ = [
    "NOMINAL_DURATIONS",
    "PlannerNode",
    "demo_duration_table",
    "nominal_duration_table",
    "timing_planner",
]

NOMINAL_DURATIONS: dict[str, tuple[float, ...]] = {
    "high": (4.2, 4.6, 5.0, 5.4, 5.8),
    "normal": (8.0, 9.0, 10.0, 11.0, 12.0),
    "low": (14.5, 15.2, 16.0, 16.8, 17.5),
}
"""Per-speed duration samples (s) used for every action kind when no demonstrations are given."""

PlanFunction = Callable[[PlanRequest], Mapping[str, Any]]


def nominal_duration_table() -> Any:
    """A ``timing.DurationTable`` with :data:`NOMINAL_DURATIONS` for reach, grasp and place."""

    return DurationTable.from_samples({(kind, speed): values for kind in ("reach", "grasp", "place")
                                       for speed, values in NOMINAL_DURATIONS.items()})


def demo_duration_table(path: str | Path) -> Any:
    """A ``timing.DurationTable`` from the durations of a demonstration file (``imfo demos``)."""
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.io import load_demos

    return DurationTable.from_actions(load_demos(path).actions)


def timing_planner(table: Any | None = None) -> PlanFunction:
    """A plan function over ``imfo_runtime.timing.plan_next_action``.

    Args:
        table: a ``timing.DurationTable`` (default :func:`nominal_duration_table`).

    A forced speed class (``request.speed``) restricts the remaining actions to that class; the
    planner still chooses the duration inside it.
    """

    durations = table if table is not None else nominal_duration_table()

    def plan(request: PlanRequest) -> Mapping[str, Any]:
        remaining = [dict(d) for d in durations.task([action.kind for action in request.remaining])]
        forced = request.speed
        if forced is not None and all(forced in options for options in remaining):
            # A forced class holds for the rest of the task (cmd/speed persists until changed).
            remaining = [{forced: options[forced]} for options in remaining]
        decision = plan_next_action(remaining=remaining, deadline=request.deadline,
                                    elapsed=request.elapsed, action_index=request.action_index)
        return decision.to_dict()

    return plan


class PlannerNode:
    """Serves plan requests; publishes every decision.

    Args:
        hub: the process hub.
        loop: the running event loop.
        plan: request -> decision record (keys ``speed``, ``duration`` and optionally
            ``requested_time``, ``feasible``, ``expected_lateness``); default :func:`timing_planner`.
    """

    name = "planner"
    verbs: tuple[str, ...] = ()

    def __init__(self, *, hub: Hub, loop: asyncio.AbstractEventLoop,
                 plan: PlanFunction | None = None, plan_info: Mapping[str, Any] | None = None) -> None:
        self.hub = hub
        self._plan = plan or timing_planner()
        self.plan_info = dict(plan_info or {"durations": "nominal" if plan is None else "configured"})
        self._requests = hub.watch_queue(SampleQueue(loop=loop, maxsize=64, policy="drop_oldest"))
        hub.receive_internal("plan_request", self._requests.push_threadsafe, producer="executor")
        self.decisions = 0
        self.failures = 0
        self.hub.publisher("decision")

    async def run(self) -> None:
        """Answer requests forever."""
        queue = self._requests
        while True:
            request = await queue.get()
            if isinstance(request, PlanRequest):
                self.answer(request)

    def answer(self, request: PlanRequest) -> Decision:
        """Plan the request's next action and publish the decision."""
        action = request.remaining[0]
        failure = None
        try:
            record = dict(self._plan(request))
        except Exception as exc:  # an impossible request is reported, never fatal
            self.failures += 1
            failure = f"planner: {type(exc).__name__}: {exc}".splitlines()[0]
            record = {"speed": request.speed or "normal", "duration": 10.0, "feasible": False,
                      "error": failure}
        speed = str(record.get("speed", "normal"))
        duration = finite_or_none(record.get("duration")) or 10.0
        decision = Decision(
            **self.hub.header("decision", node=self.name),
            request_id=request.request_id,
            task_id=request.task_id,
            action_index=request.action_index,
            kind=action.kind,
            target=action.target,
            deadline=request.deadline,
            elapsed=request.elapsed,
            speed=speed,
            duration=duration,
            requested_time=finite_or_none(record.get("requested_time")),
            feasible=bool(record.get("feasible", True)),
            expected_lateness=finite_or_none(record.get("expected_lateness")),
            detail=json_safe(record),
        )
        self.hub.publish("decision", decision)
        self.decisions += 1
        if failure is not None:
            self.hub.report_error(node=self.name, key=self.hub.keys.plan_request, error=failure,
                                  command_id=request.request_id)
        return decision

    def status_detail(self) -> dict[str, Any]:
        """Status for ``status/planner``."""
        return {"decisions": self.decisions, "failures": self.failures,
                "refused_internal": self.hub.refused_internal, **self.plan_info}
