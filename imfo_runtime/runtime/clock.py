"""Simulated time, paced to real time or run as fast as possible.

The robot node owns simulated time: one control step advances it by ``1 / rate_hz``. The pure
core (:class:`ClockState`, :func:`advance`, :func:`pacing_delay`) says where time is and how long
to wait; :class:`Clock` is the thin shared shell every node reads its ``sim_time`` from.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Literal, NamedTuple

from imfo_runtime.errors import InputError

__all__ = ["CLOCK_MODES", "Clock", "ClockState", "advance", "init_clock", "pacing_delay"]

ClockMode = Literal["realtime", "fast"]
CLOCK_MODES: tuple[str, ...] = ("realtime", "fast")
MAX_RATE_HZ = 5_000.0


class ClockState(NamedTuple):
    """Simulated time as an integer step count (no drift from summing floats)."""

    step: int
    period: float

    @property
    def sim_time(self) -> float:
        """Seconds of simulated time."""
        return self.step * self.period


def init_clock(*, rate_hz: float) -> ClockState:
    """Clock at step 0 with period ``1 / rate_hz``.

    Raises:
        InputError: the rate is not a finite number in (0, 5000] Hz.
    """
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
        raise InputError(f"rate {rate_hz!r} Hz must be in (0, {MAX_RATE_HZ:g}]")
    return ClockState(step=0, period=1.0 / rate_hz)


def advance(state: ClockState) -> ClockState:
    """One control period later."""
    return state._replace(step=state.step + 1)


def pacing_delay(*, sim_time: float, wall_elapsed: float, mode: ClockMode) -> float:
    """Seconds to wait before simulating past ``sim_time`` (0 when unpaced or behind)."""
    if mode == "fast":
        return 0.0
    return max(0.0, sim_time - wall_elapsed)


class Clock:
    """The process's shared view of simulated time.

    Args:
        mode: ``"realtime"`` paces simulated time to the wall clock; ``"fast"`` does not.
        rate_hz: the robot's control rate.
        end: simulated time stops here (s; a run ``--for`` that long: what is left until the
            runtime closes simulates nothing more, however long closing takes); None: never.
    """

    def __init__(self, *, mode: ClockMode = "realtime", rate_hz: float = 100.0,
                 end: float | None = None) -> None:
        if mode not in CLOCK_MODES:
            raise InputError(f"clock mode {mode!r} must be one of {', '.join(CLOCK_MODES)}")
        self.mode: ClockMode = mode
        self.state = init_clock(rate_hz=rate_hz)
        self.rate_hz = float(rate_hz)
        self.end = end
        self.sim_time = 0.0
        self._wall_start = time.monotonic()
        self._started = False
        self.paced_s = 0.0
        """Seconds :meth:`pace` has waited for the wall clock (always 0 in ``fast`` mode)."""

    def start(self) -> None:
        """Anchor simulated time 0 to now."""
        self._wall_start = time.monotonic()
        self._started = True

    @property
    def at_end(self) -> bool:
        """Whether simulated time has reached :attr:`end` (half a period early: steps count)."""
        return self.end is not None and self.sim_time >= self.end - 0.5 * self.state.period

    def tick(self) -> float:
        """Advance one control period (robot node only; not past :attr:`end`); return the new
        simulated time."""
        if self.at_end:
            return self.sim_time
        self.state = advance(self.state)
        self.sim_time = self.state.sim_time
        return self.sim_time

    def observe(self, sim_time: float) -> None:
        """Follow a remote robot's simulated time (processes without a robot node)."""
        if sim_time > self.sim_time:
            self.sim_time = sim_time

    @staticmethod
    def wall_time() -> float:
        """Unix time in seconds (what every message's ``wall_time`` carries)."""
        return time.time()

    def wall_elapsed(self) -> float:
        """Seconds of wall time since :meth:`start`."""
        return time.monotonic() - self._wall_start

    async def pace(self) -> None:
        """Wait until the wall clock reaches the current simulated time (realtime), else yield;
        at :attr:`end`, a period (no time is left to simulate: the loop only turns)."""
        if self.at_end:
            await asyncio.sleep(self.state.period)
            return
        if self.mode == "fast":
            await asyncio.sleep(0)
            return
        delay = pacing_delay(sim_time=self.sim_time, wall_elapsed=self.wall_elapsed(), mode=self.mode)
        self.paced_s += delay
        await asyncio.sleep(delay)

    def block_until_due(self, wait: Callable[[float], bool], *, at_least: float = 0.0) -> bool:
        """Block the calling thread until the wall clock reaches the current simulated time
        (realtime; unpaced: only ``at_least``), the thread's own :meth:`pace`.

        Args:
            wait: blocks up to the given seconds and returns True to stop early (e.g.
                ``threading.Event.wait``).
            at_least: block at least this long even when behind (a real-time thread that
                never blocks would hold its core).

        Returns:
            True when ``wait`` said stop.
        """
        if self.at_end:  # nothing left to simulate: a period, not a spin at real-time priority
            return bool(wait(max(self.state.period, at_least)))
        delay = pacing_delay(sim_time=self.sim_time, wall_elapsed=self.wall_elapsed(), mode=self.mode)
        self.paced_s += delay
        return bool(wait(max(delay, at_least)))
