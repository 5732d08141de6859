"""Real-time scheduling for the robot's control thread: ``SCHED_FIFO`` where the OS allows it,
the default time-sharing policy where it does not, and a record of which one the thread got.

Why (issue 26): on a loaded machine a time-shared thread that wakes for its next control step
waits behind every other runnable task of its core (10k ``cmd/speed`` in a second beside the
other processes of a split runtime: steps up to 100 ms late). A ``SCHED_FIFO`` thread runs as
soon as it wakes, ahead of every time-shared task, as real robot stacks run their control loops
(ros2_control's default: FIFO at 50). Linux grants it to root or to a process whose
``RLIMIT_RTPRIO`` allows it; elsewhere (CI containers, macOS) the request is refused and the
thread runs time-shared, as before.

A FIFO thread must block every period: with the kernel's real-time throttling off
(``/proc/sys/kernel/sched_rt_runtime_us`` = period, as on this project's shared machine) one
that never sleeps holds its core for good. Threads it creates inherit its policy, so it must
create none (the outbox's sending threads and the publishers exist before the loop starts).
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

from imfo_runtime.errors import InputError

__all__ = ["CONTROL_PRIORITY", "REALTIME_BEHIND_S", "SchedulingPolicy", "check_priority",
           "leave_realtime_priority", "parse_priority", "take_realtime_priority"]

CONTROL_PRIORITY = 40
"""The control thread's ``SCHED_FIFO`` priority: below Linux's threaded interrupt handlers (50),
so the network's interrupts still preempt it, above every time-shared task."""
REALTIME_BEHIND_S = 0.5
"""How far (s) a FIFO control loop may fall behind its clock before it leaves FIFO: a step whose
work outlasts its period would otherwise run back to back ahead of every time-shared task of its
core (the zenoh threads, the event loop, other processes) for as long as it stays behind."""
FIFO_PRIORITIES = (1, 99)
"""The ``SCHED_FIFO`` priorities Linux defines (``sched_get_priority_min/max``)."""


class SchedulingPolicy(NamedTuple):
    """How a thread is scheduled, as reported by ``status/robot``."""

    policy: str
    """``"SCHED_FIFO"`` or ``"SCHED_OTHER"`` (time-shared)."""
    priority: int
    """The FIFO priority (0 when time-shared)."""
    refused: str | None = None
    """Why FIFO was not taken (None: it was, or it was not asked for)."""

    def as_dict(self) -> dict[str, Any]:
        """The policy as a status reply carries it."""
        return {"policy": self.policy, "priority": self.priority, "refused": self.refused}


def check_priority(priority: int | None, *, field: str = "control_priority") -> int | None:
    """Refuse a ``SCHED_FIFO`` priority Linux does not define.

    Args:
        priority: 1..99, or None (no real-time priority asked).
        field: the name the error gives the value.

    Returns:
        ``priority``, checked.

    Raises:
        InputError: not an integer in 1..99 (one line naming the field and value).
    """
    low, high = FIFO_PRIORITIES
    if priority is not None and (isinstance(priority, bool) or not isinstance(priority, int)
                                 or not low <= priority <= high):
        raise InputError(f"{field} {priority!r}: give an integer SCHED_FIFO priority in "
                         f"{low}..{high}, or None for the default time-shared policy")
    return priority


def parse_priority(text: str, *, field: str = "--control-priority") -> int | None:
    """``"40"`` -> 40, ``"off"`` -> None (time-shared), checked like :func:`check_priority`.

    Raises:
        InputError: neither ``off`` nor an integer in 1..99 (one line naming the field).
    """
    if text.strip().lower() == "off":
        return None
    low, high = FIFO_PRIORITIES
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not low <= value <= high:
        raise InputError(f"{field} {text!r}: give an integer SCHED_FIFO priority in "
                         f"{low}..{high}, or off for the default time-shared policy")
    return value


def take_realtime_priority(priority: int | None) -> SchedulingPolicy:
    """Ask ``SCHED_FIFO`` at ``priority`` for the calling thread (Linux applies the policy to
    the thread, not the process); fall back to the time-shared policy when refused.

    Args:
        priority: the FIFO priority (1..99), or None to stay time-shared.

    Returns:
        The policy the calling thread runs under now; ``refused`` says why FIFO was not taken.
    """
    if priority is None:
        return SchedulingPolicy("SCHED_OTHER", 0)
    check_priority(priority)
    setscheduler = getattr(os, "sched_setscheduler", None)
    if setscheduler is None or not hasattr(os, "SCHED_FIFO"):
        return SchedulingPolicy("SCHED_OTHER", 0, "SCHED_FIFO is not available on this platform")
    try:
        setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:  # PermissionError without CAP_SYS_NICE or an RLIMIT_RTPRIO that allows it
        return SchedulingPolicy("SCHED_OTHER", 0,
                                f"SCHED_FIFO {priority} refused by the OS ({exc.strerror or exc})")
    return SchedulingPolicy("SCHED_FIFO", priority)


def leave_realtime_priority(reason: str) -> SchedulingPolicy:
    """Put the calling thread back on the time-shared policy (always allowed), saying why.

    Args:
        reason: why the thread leaves FIFO (carried in ``refused``, as ``status/robot`` shows).

    Returns:
        The time-shared policy, ``refused`` = ``reason``.
    """
    setscheduler = getattr(os, "sched_setscheduler", None)
    if setscheduler is not None and hasattr(os, "SCHED_OTHER"):
        setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return SchedulingPolicy("SCHED_OTHER", 0, reason)
