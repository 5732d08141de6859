"""A node's bounded command queue, fed from Zenoh's threads without waking the event loop per
command, with latest-wins verbs.

Issue 26: 10k valid ``cmd/speed`` in a second stalled the robot's control loop up to 464 ms (a
loop callback per command, every one applied, an event published per command by the executor).
Here a command is appended under a lock on the Zenoh thread; the loop is woken once per batch
(never by a command that replaces a waiting one: a wake is already on its way; never at all for a
consumer that polls, like the robot's control loop);
a *latest-wins* command (``cmd/speed``) replaces the one of its kind still waiting, so a flood
of them costs the consumer one command per turn; an ordered command that finds the queue full
is refused (the newest is dropped and answered, as before: commands run in order of arrival).

The coalescing rule is the pure :func:`enqueue`; :class:`CommandInbox` is the locked shell.
"""

from __future__ import annotations

import asyncio
import collections
import threading
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from imfo_runtime.errors import InputError

__all__ = ["CommandInbox", "Enqueued", "enqueue"]


class Enqueued(NamedTuple):
    """Where a new command goes in a pending queue."""

    accepted: bool
    """False: the queue is full (the command is refused)."""
    replaces: int | None
    """Index of the waiting command of the same latest-wins kind it replaces (None: none)."""


def enqueue(pending: Sequence[Any], command: Any, *, maxsize: int,
            latest_wins: tuple[type, ...]) -> Enqueued:
    """The inbox's rule for a new command.

    A latest-wins command replaces the waiting one of its type (the newest wins; it then waits
    at the end, in its own order of arrival) and is never refused for room; any other command
    enters when fewer than ``maxsize`` wait, else it is refused.

    Args:
        pending: the commands waiting, oldest first.
        command: the new command.
        maxsize: the queue's bound.
        latest_wins: command types of which at most one waits.

    Returns:
        Whether it enters and which waiting command it replaces.
    """
    if isinstance(command, latest_wins):
        for index, waiting in enumerate(pending):
            if type(waiting) is type(command):
                return Enqueued(True, index)
    if len(pending) >= maxsize:
        return Enqueued(False, None)
    return Enqueued(True, None)


class CommandInbox:
    """The commands one node has yet to act on.

    Args:
        loop: the event loop that consumes them.
        maxsize: how many may wait (>= 1).
        latest_wins: command types of which only the newest waits.
        on_drop: called (on the producing thread) with each refused command, to answer it.
        wakes: wake ``loop`` for :meth:`get` (False: the consumer polls with :meth:`take`, and a
            command costs its producer no write to the loop's wake-up pipe: a speed flood made
            ~5,000 of them a second, 0.1 ms each, all under the GIL).
    """

    def __init__(self, *, loop: asyncio.AbstractEventLoop, maxsize: int = 256,
                 latest_wins: tuple[type, ...] = (),
                 on_drop: Callable[[Any], None] | None = None, wakes: bool = True) -> None:
        if maxsize < 1:
            raise InputError(f"maxsize {maxsize} must be >= 1")
        self._loop = loop
        self.maxsize = maxsize
        self.latest_wins = latest_wins
        self._on_drop = on_drop
        self._wakes = wakes
        self._pending: collections.deque[Any] = collections.deque()
        self._lock = threading.Lock()
        self._ready = asyncio.Event()
        self._wake_scheduled = False
        self._closed = False
        self.dropped = 0
        self.coalesced = 0
        """Latest-wins commands replaced by a newer one before the node took them."""
        self.delivered = 0

    def push_threadsafe(self, command: Any) -> None:
        """Queue ``command`` from any thread (a closed inbox ignores it)."""
        refused = False
        wake = False
        with self._lock:
            if self._closed:
                return
            place = enqueue(self._pending, command, maxsize=self.maxsize,
                            latest_wins=self.latest_wins)
            if not place.accepted:
                self.dropped += 1
                refused = True
            else:
                if place.replaces is not None:
                    del self._pending[place.replaces]
                    self.coalesced += 1
                self._pending.append(command)
                self.delivered += 1
                # a replaced command was waiting: its wake is scheduled or the consumer is up
                if self._wakes and place.replaces is None and not self._wake_scheduled:
                    self._wake_scheduled = wake = True
        if refused:
            if self._on_drop is not None:
                self._on_drop(command)
            return
        if wake:
            try:
                self._loop.call_soon_threadsafe(self._wake)
            except RuntimeError:  # the loop closed while Zenoh was still delivering
                self._closed = True

    def _wake(self) -> None:
        with self._lock:
            self._wake_scheduled = False
        self._ready.set()

    def take(self, limit: int) -> list[Any]:
        """Up to ``limit`` waiting commands, oldest first (never waits)."""
        with self._lock:
            count = min(limit, len(self._pending))
            return [self._pending.popleft() for _ in range(count)]

    def get_nowait(self) -> Any:
        """The oldest waiting command, or raise ``asyncio.QueueEmpty``."""
        with self._lock:
            if not self._pending:
                raise asyncio.QueueEmpty
            return self._pending.popleft()

    async def get(self) -> Any:
        """Wait for the oldest waiting command (on the consuming loop; only with ``wakes``)."""
        while True:
            with self._lock:
                if self._pending:
                    return self._pending.popleft()
                self._ready.clear()
            await self._ready.wait()

    def qsize(self) -> int:
        """Commands waiting."""
        with self._lock:
            return len(self._pending)

    def close(self) -> None:
        """Take no more commands (waiting ones stay readable)."""
        with self._lock:
            self._closed = True
