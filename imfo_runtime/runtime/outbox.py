"""Publishing decoupled from control: a process's outgoing messages leave from bounded lanes,
each drained by its own thread, so no node's loop ever waits on the network.

Two lanes, because Zenoh's congestion control is chosen per key and one stalled link must not
hold back the keys that may drop:

- the **state lane** (``jaco/state``, published with ``CongestionControl.DROP``): holds at most
  ``state_capacity`` states; when a new state finds it full, the *oldest* pending state is
  discarded and counted (:attr:`Outbox.dropped_states`): a reader that cannot keep up gets the
  newest pose, never a stale backlog.
- the **reliable lane** (commands, task events, decisions, errors, ...; ``BLOCK``): never drops.
  Its thread may wait inside Zenoh while a stalled link's queue is full (until Zenoh closes that
  link, ``block/wait_before_close``); states keep flowing on their own thread meanwhile. The lane
  holds ``reliable_capacity`` messages; a producer that finds it full waits for room (counted in
  :attr:`Outbox.producer_waits`) rather than lose a task event; at the runtime's rates (a few
  events a second) this needs Zenoh stalled for minutes.

An unpaced robot (clock ``fast``) has no deadline to keep: its states wait for room instead of
being dropped (``post_state(wait=True)``), so a fast simulation still streams every state and
runs no faster than they can be sent, as before.

The drop rule is the pure :func:`admit_state`; :class:`Outbox` is the thin threaded shell.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from imfo_runtime.errors import InputError

__all__ = ["DEFAULT_RELIABLE_CAPACITY", "DEFAULT_STATE_CAPACITY", "Admission", "Outbox",
           "admit_state"]

DEFAULT_STATE_CAPACITY = 32
DEFAULT_RELIABLE_CAPACITY = 4096

Send = Callable[[], None]
"""One put, ready to run on a lane's thread (encoding, signing and the Zenoh call)."""


class Admission(NamedTuple):
    """What a full-or-not state lane does with a new state."""

    drop_oldest: int
    """How many of the oldest pending states to discard first (0 or 1)."""


def admit_state(*, pending: int, capacity: int) -> Admission:
    """The state lane's rule: a new state always enters; the oldest goes when the lane is full.

    Args:
        pending: states waiting in the lane now.
        capacity: the lane's bound (>= 1).

    Returns:
        How many of the oldest pending states to discard before appending the new one.
    """
    return Admission(drop_oldest=1 if pending >= capacity else 0)


class _Lane:
    """A bounded FIFO of sends and the daemon thread that runs them."""

    def __init__(self, *, name: str, capacity: int, latest: bool) -> None:
        if capacity < 1:
            raise InputError(f"outbox {name} capacity {capacity} must be >= 1")
        self.name = name
        self.capacity = capacity
        self.latest = latest
        self.pending: collections.deque[Send] = collections.deque()
        self.condition = threading.Condition()
        self.busy = False
        self.closed = False
        self.sent = 0
        self.failed = 0
        self.dropped = 0
        self.producer_waits = 0
        self.thread = threading.Thread(target=self._drain, name=f"imfo-outbox-{name}", daemon=True)
        self.thread.start()

    def post(self, send: Send, *, wait: bool = False) -> None:
        with self.condition:
            if self.closed:
                return
            if self.latest and wait and len(self.pending) >= self.capacity:
                self.producer_waits += 1
                self.condition.wait_for(lambda: len(self.pending) < self.capacity or self.closed)
                if self.closed:
                    return
            if self.latest:
                for _ in range(admit_state(pending=len(self.pending), capacity=self.capacity).drop_oldest):
                    self.pending.popleft()
                    self.dropped += 1
            elif len(self.pending) >= self.capacity:
                self.producer_waits += 1
                self.condition.wait_for(lambda: len(self.pending) < self.capacity or self.closed)
                if self.closed:
                    return
            self.pending.append(send)
            self.condition.notify_all()

    def _drain(self) -> None:
        while True:
            with self.condition:
                self.condition.wait_for(lambda: bool(self.pending) or self.closed)
                if not self.pending:
                    return
                send = self.pending.popleft()
                self.busy = True
                self.condition.notify_all()
            try:
                send()
                ok = True
            except Exception:  # a closing session or a refused put must not end the lane
                ok = False
            with self.condition:
                self.busy = False
                if ok:
                    self.sent += 1
                else:
                    self.failed += 1
                self.condition.notify_all()

    def flush(self, deadline: float) -> bool:
        with self.condition:
            return self.condition.wait_for(lambda: not self.pending and not self.busy,
                                           timeout=max(0.0, deadline - time.monotonic()))

    def close(self, deadline: float) -> None:
        self.flush(deadline)
        with self.condition:
            self.closed = True
            self.pending.clear()
            self.condition.notify_all()
        self.thread.join(timeout=max(0.0, deadline - time.monotonic()))


class Outbox:
    """A process's outgoing messages: a dropping state lane and a reliable lane, each with its
    own sending thread.

    Args:
        state_capacity: states that may wait (the oldest is dropped beyond it).
        reliable_capacity: other messages that may wait (a producer waits beyond it).
    """

    def __init__(self, *, state_capacity: int = DEFAULT_STATE_CAPACITY,
                 reliable_capacity: int = DEFAULT_RELIABLE_CAPACITY) -> None:
        self._states = _Lane(name="states", capacity=state_capacity, latest=True)
        self._reliable = _Lane(name="reliable", capacity=reliable_capacity, latest=False)

    def post_state(self, send: Send, *, wait: bool = False) -> None:
        """Queue a state's put: the oldest pending state is dropped when the lane is full, or,
        with ``wait`` (an unpaced clock, which has no deadline to keep), the producer waits
        for room and nothing is dropped."""
        self._states.post(send, wait=wait)

    def post_reliable(self, send: Send) -> None:
        """Queue a command's, event's or other message's put; never dropped."""
        self._reliable.post(send)

    @property
    def dropped_states(self) -> int:
        """States discarded because a newer one found the state lane full."""
        return self._states.dropped

    @property
    def producer_waits(self) -> int:
        """Times a producer found the reliable lane full and waited for room."""
        return self._reliable.producer_waits

    @property
    def failed(self) -> int:
        """Puts that raised (a closing session)."""
        return self._states.failed + self._reliable.failed

    @property
    def sent(self) -> int:
        """Puts run to completion, both lanes."""
        return self._states.sent + self._reliable.sent

    def pending(self) -> int:
        """Messages waiting in both lanes."""
        return len(self._states.pending) + len(self._reliable.pending)

    @property
    def sent_reliable(self) -> int:
        """Puts the reliable lane ran to completion."""
        return self._reliable.sent

    def unsent_reliable(self) -> bool:
        """Whether the reliable lane holds or is sending a message."""
        with self._reliable.condition:
            return bool(self._reliable.pending) or self._reliable.busy

    def flush(self, *, timeout: float) -> bool:
        """Wait until the reliable lane is empty and idle (True) or ``timeout`` s pass (False).

        States are a stream, not a backlog: a running robot keeps adding them, and only the
        newest matters, so a flush does not wait for them."""
        return self._reliable.flush(time.monotonic() + timeout)

    def close(self, *, timeout: float) -> None:
        """Send what is pending (up to ``timeout`` s), then stop both threads."""
        deadline = time.monotonic() + timeout
        with contextlib.suppress(Exception):
            self._reliable.close(deadline)
        with contextlib.suppress(Exception):
            self._states.close(deadline)

    def counters(self) -> dict[str, Any]:
        """What status replies report of the outbox."""
        return {"dropped_states": self.dropped_states, "producer_waits": self.producer_waits,
                "failed": self.failed, "pending": self.pending()}
