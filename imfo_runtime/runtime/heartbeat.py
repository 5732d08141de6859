"""Signed heartbeats: every node of a runtime process says it is alive on ``heartbeat``.

A liveliness token says a zenoh session holds a key, not who holds it: a peer that declares a
dead robot's token keeps it "alive" for anyone who trusts tokens. A heartbeat is a message,
signed (with the runtime's secret) and fresh (counter and session nonce in the signature,
``freshness``), so only a live process of the runtime can keep one going. Consumers (the robot's
dead-man hold on the executor's beats, the fleet planner on its robots') treat a node as gone
when no beat came for a few periods.

Key ``<prefix>/<robot_id>/heartbeat``, message :class:`~imfo_runtime.runtime.messages.Heartbeat`
(``node`` in its header says whose beat it is), period
:data:`~imfo_runtime.runtime.messages.HEARTBEAT_PERIOD_S` (50 ms: why there).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Sequence

from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.messages import HEARTBEAT_PERIOD_S, Heartbeat

__all__ = ["heartbeat_message", "publish_heartbeat", "run_heartbeats"]


def heartbeat_message(hub: Hub, *, node: str, period_s: float = HEARTBEAT_PERIOD_S) -> Heartbeat:
    """The next heartbeat of ``node`` (its own ``seq`` on the heartbeat key).

    Args:
        hub: the process hub (key space, clock, session nonce).
        node: the beating node's name.
        period_s: the period the beats are sent at (s).

    Returns:
        The message, not yet sent.
    """
    return Heartbeat(**hub.header("heartbeat", node=node), period_s=float(period_s),
                     session=hub.session_nonce, session_started=hub.session_started)


def publish_heartbeat(hub: Hub, *, node: str, period_s: float = HEARTBEAT_PERIOD_S) -> Heartbeat:
    """Send one heartbeat of ``node`` (signed when the hub has a secret) and hand it to this
    process's internal receivers of ``heartbeat``.

    Returns:
        The message sent.
    """
    message = heartbeat_message(hub, node=node, period_s=period_s)
    hub.publish("heartbeat", message)
    return message


async def run_heartbeats(hub: Hub, *, nodes: Sequence[str],
                         period_s: float = HEARTBEAT_PERIOD_S) -> None:
    """Beat for every node of ``nodes`` each ``period_s`` wall seconds, forever.

    Paced on the wall clock (``loop.time()``), not on simulated time: a peer's dead-man counts
    wall time. A beat that cannot be sent (the session closing) is skipped, never fatal.

    Args:
        hub: the process hub.
        nodes: the nodes of this process.
        period_s: seconds between beats (> 0).
    """
    if not period_s > 0:
        raise ValueError(f"heartbeat period_s {period_s!r} must be > 0")
    loop = asyncio.get_running_loop()
    next_beat = loop.time()
    while True:
        for node in nodes:
            with contextlib.suppress(Exception):
                publish_heartbeat(hub, node=node, period_s=period_s)
        next_beat += period_s
        # after a stall, beat at once and resume the grid (no burst of missed beats)
        next_beat = max(next_beat, loop.time())
        await asyncio.sleep(next_beat - loop.time())
