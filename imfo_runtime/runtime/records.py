"""Turn the plain records a task runner emits into published messages.

The vocabulary is ``imfo_runtime.execution.events``'s ``kind`` tags: ``decision`` -> a
:class:`Decision` on ``planner/decision``; ``latent`` -> a :class:`LatentTrajectory` on
``latent/trajectory``; ``jaco_state`` is skipped (the robot node owns the state stream); any other
kind -> a :class:`TaskEvent` on ``task/event`` with ``event = kind`` and the remaining fields in
``detail``.
"""

from __future__ import annotations

from typing import Any

from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.messages import Decision, LatentTrajectory, finite_or_none, json_safe

__all__ = ["publish_record", "record_dict"]


def record_dict(record: Any) -> dict[str, Any]:
    """A JSON-ready dict of a record (dict, dataclass, or object with ``to_dict()``)."""
    value = json_safe(record)
    if not isinstance(value, dict):
        raise TypeError(f"record {type(record).__name__} is not a mapping or a to_dict() object")
    return value


def publish_record(hub: Hub, *, node: str, record: Any) -> str:
    """Publish one record; return the key name it went to (``"decision"``, ..., or ``"skipped"``)."""
    fields = record_dict(record)
    kind = str(fields.pop("kind", "event"))
    task_id = _text(fields.pop("task_id", None))
    step = fields.pop("step", None)
    action = _text(fields.pop("action", None))
    target = _text(fields.pop("target", None))
    index = int(step) if isinstance(step, int | float) else None
    if kind == "jaco_state":
        return "skipped"
    if kind == "decision":
        decision = dict(fields.get("decision") or fields)
        hub.publish("decision", Decision(
            **hub.header("decision", node=node),
            request_id=f"{task_id}:{index}",
            task_id=task_id,
            action_index=index or 0,
            kind=action or "",
            target=target or "",
            deadline=finite_or_none(fields.get("deadline")) or 0.0,
            elapsed=finite_or_none(fields.get("elapsed")) or 0.0,
            speed=str(decision.get("speed", "")),
            duration=finite_or_none(decision.get("duration")) or 0.0,
            requested_time=finite_or_none(decision.get("requested_time")),
            feasible=bool(decision.get("feasible", True)),
            expected_lateness=finite_or_none(decision.get("expected_lateness")),
            detail=decision,
        ))
        return "decision"
    if kind == "latent":
        times = tuple(float(t) for t in fields.get("times") or ())
        hub.publish("trajectory", LatentTrajectory(
            **hub.header("trajectory", node=node),
            task_id=task_id,
            action_index=index or 0,
            kind=action or "",
            target=target or "",
            times=times,
            requested_duration=finite_or_none(fields.get("requested_duration")) or 0.0,
            achieved_duration=finite_or_none(fields.get("achieved_duration")) or 0.0,
            speed=_text(fields.get("speed")),
            source=str(fields.get("source") or "model"),
            joints=_rows(fields.get("joints")),
            grasp=_row(fields.get("grasp")),
            hls=_rows(fields.get("hls")),
            rls=_rows(fields.get("rls")),
            variance=_row(fields.get("variance")),
        ))
        return "trajectory"
    hub.publish_event(node=node, event=kind, task_id=task_id, action_index=index, kind=action,
                      target=target, detail=fields)
    return "event"


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def _row(value: Any) -> tuple[float, ...]:
    return tuple(float(v) if v is not None else 0.0 for v in (value or ()))


def _rows(value: Any) -> tuple[tuple[float, ...], ...]:
    return tuple(_row(row) for row in (value or ()))
