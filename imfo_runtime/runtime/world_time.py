"""World time as the executor sees it: the robot's simulated time, carried across a robot
restart (issue 26: a robot restarted between two tasks; the second took 36 s but reported
10.0 s, lateness 0 — the executor's clock ignored the restarted robot's times, lower than the
old ones, so its reports came from a stalled clock).

The robot's states carry ``seq`` and ``sim_time``; both start again from 0 when the robot
process restarts. :func:`follow` detects that — both fell, and the next state continues the
new sequence (one old state replayed alone is not a restart) — and keeps world time running:
``world = sim_time + offset``, the offset growing by the old robot's last time at each restart,
so durations measured across it are the world's, never negative and never stalled.
"""

from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["Followed", "RobotTimeline", "follow", "world_report"]


class RobotTimeline(NamedTuple):
    """What the executor knows of the robot's clock."""

    offset: float = 0.0
    """World time minus the robot's ``sim_time`` (grows at each restart)."""
    last_seq: int | None = None
    last_sim: float | None = None
    candidate: tuple[int, float] | None = None
    """A state whose ``seq`` and ``sim_time`` both fell, waiting for the next to confirm it."""
    restarts: int = 0


class Followed(NamedTuple):
    """The timeline after one state, the world time it gives, and whether the robot restarted."""

    timeline: RobotTimeline
    world_time: float | None
    """None while a fall awaits confirmation (the state says nothing of world time yet)."""
    restarted: bool
    previous_sim: float | None = None
    """The old robot's last ``sim_time`` (when ``restarted``)."""


def follow(timeline: RobotTimeline, *, seq: int, sim_time: float) -> Followed:
    """Take one robot state into the timeline.

    Args:
        timeline: the timeline so far.
        seq: the state's sequence number.
        sim_time: the state's simulated time (s).

    Returns:
        The new timeline, the state's world time, and whether it confirmed a restart.
    """
    if timeline.last_seq is None or timeline.last_sim is None:
        return Followed(timeline._replace(last_seq=seq, last_sim=sim_time),
                        sim_time + timeline.offset, False)
    if seq > timeline.last_seq and sim_time >= timeline.last_sim:
        # on the current timeline (a pending candidate was a replay)
        return Followed(timeline._replace(last_seq=seq, last_sim=sim_time, candidate=None),
                        sim_time + timeline.offset, False)
    candidate = timeline.candidate
    if candidate is not None and seq > candidate[0] and sim_time >= candidate[1]:
        offset = timeline.offset + timeline.last_sim
        confirmed = RobotTimeline(offset=offset, last_seq=seq, last_sim=sim_time,
                                  restarts=timeline.restarts + 1)
        return Followed(confirmed, sim_time + offset, True, previous_sim=timeline.last_sim)
    if seq < timeline.last_seq and sim_time < timeline.last_sim:
        return Followed(timeline._replace(candidate=(seq, sim_time)), None, False)
    return Followed(timeline, None, False)  # a duplicate or a reordered old state


def world_report(fields: dict[str, Any], *, world_elapsed: float, deadline: float) -> dict[str, Any]:
    """A ``task_done`` record with its time and lateness measured in world time.

    A runner's own figure (``actual_time``: e.g. the execution runner's work-cell time, which
    runs unpaced when the robot's clock stalls) is kept as ``runner_actual_time``; the record's
    ``actual_time`` and ``lateness`` become the world's, from the task's start.

    Args:
        fields: the record's fields (``kind`` ``task_done``).
        world_elapsed: world seconds since the task started.
        deadline: the task's deadline in force (s).

    Returns:
        A new dict; other kinds are returned unchanged.
    """
    if fields.get("kind") != "task_done":
        return fields
    report = dict(fields)
    if "actual_time" in fields:
        report["runner_actual_time"] = fields["actual_time"]
    report["actual_time"] = world_elapsed
    report["lateness"] = max(0.0, world_elapsed - deadline)
    return report
