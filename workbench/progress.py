"""Staged progress: every stage of a long job named, counted where it can be, timed where not.

The core is pure: a `Progress` (the stages and their states) changes only through
`start_stage` / `advance` / `end_stage`, each returning a new value; `bar_fraction` and
`describe` read it. `ProgressPanel` is the thin widget shell: a bar over all stages (its total
is the whole job from the start: each stage holds an equal share, filled by its own count, so
a stage without a count holds its share until it ends) and one line per stage with its count
or its running time, refreshed by a ticker thread while a stage runs. A counted stage that
has reported twice says about how long it has left, from its rate since its first report (the
first chunk, which includes JAX compiling, does not count against it).
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import ipywidgets as widgets

__all__ = [
    "BAR_UNITS",
    "Progress",
    "ProgressPanel",
    "Stage",
    "StageState",
    "advance",
    "bar_fraction",
    "describe",
    "end_stage",
    "init_progress",
    "remaining_seconds",
    "start_stage",
]

STATUSES = ("pending", "running", "done", "stopped", "skipped", "failed")
# Each stage's share of the bar, in IntProgress units (integer values only).
BAR_UNITS = 1000
_MARKS = {"pending": "&#9675;", "running": "&#9654;", "done": "&#10003;", "stopped": "&#9632;",
          "skipped": "&ndash;", "failed": "&#10007;"}
_TICK_S = 0.5


class Stage(NamedTuple):
    """One stage of a job.

    Attributes:
        key: how the code names it ("fit", "inverse", ...).
        label: how the screen names it ("joint GPLVM fit").
        total: its count known up front (steps, actions), or None when it reports none.
        unit: what it counts ("steps", "actions").
    """

    key: str
    label: str
    total: int | None = None
    unit: str = "steps"


class StageState(NamedTuple):
    """Where one stage stands: status, count done, start and end times (s, monotonic), note,
    and (time, count) of its first report (the base of its time estimate)."""

    status: str = "pending"
    done: int = 0
    started: float | None = None
    ended: float | None = None
    note: str = ""
    first_report: tuple[float, int] | None = None


class Progress(NamedTuple):
    """The stages of a job and their states (same order)."""

    stages: tuple[Stage, ...]
    states: tuple[StageState, ...]


def init_progress(stages: Sequence[Stage]) -> Progress:
    """Every stage pending.

    Raises:
        ValueError: no stage, two stages with one key, or a total below 1.
    """
    stages = tuple(stages)
    if not stages:
        raise ValueError("stages: empty; a job has at least one stage")
    keys = [s.key for s in stages]
    if len(set(keys)) != len(keys):
        raise ValueError(f"stages: keys {keys} repeat")
    for stage in stages:
        if stage.total is not None and stage.total < 1:
            raise ValueError(f"stage {stage.label!r}: total {stage.total} is not >= 1")
    return Progress(stages, tuple(StageState() for _ in stages))


def _index(progress: Progress, key: str) -> int:
    for i, stage in enumerate(progress.stages):
        if stage.key == key:
            return i
    raise ValueError(f"stage: {key!r} is not one of {[s.key for s in progress.stages]}")


def _replace(progress: Progress, index: int, state: StageState) -> Progress:
    states = list(progress.states)
    states[index] = state
    return progress._replace(states=tuple(states))


def start_stage(progress: Progress, key: str, *, now: float, note: str = "") -> Progress:
    """Stage ``key`` runs from ``now`` (earlier pending stages are marked skipped)."""
    index = _index(progress, key)
    for i in range(index):
        if progress.states[i].status == "pending":
            progress = _replace(progress, i, progress.states[i]._replace(status="skipped"))
    return _replace(progress, index, StageState("running", 0, now, None, note))


def advance(progress: Progress, key: str, done: int, *, now: float, note: str = "") -> Progress:
    """Stage ``key`` has ``done`` of its count (started at ``now`` if it was not running)."""
    index = _index(progress, key)
    if progress.states[index].status != "running":
        progress = start_stage(progress, key, now=now)
    state = progress.states[index]
    total = progress.stages[index].total
    done = max(0, int(done)) if total is None else min(max(0, int(done)), total)
    first = state.first_report if state.first_report is not None else (now, done)
    return _replace(progress, index, state._replace(done=done, note=note or state.note,
                                                    first_report=first))


def remaining_seconds(stage: Stage, state: StageState, *, now: float) -> float | None:
    """About how long a running counted stage has left, from its rate since its first report.

    Returns:
        Seconds, or None when it cannot be told yet (not running, no count, one report only).
    """
    if state.status != "running" or not stage.total or state.first_report is None:
        return None
    since, base = state.first_report
    if state.done <= base or now <= since:
        return None
    rate = (state.done - base) / (now - since)
    return (stage.total - state.done) / rate


def _about(seconds: float) -> str:
    if seconds < 60:
        return f"about {max(1, round(seconds))} s left"
    return f"about {round(seconds / 60)} min left" if seconds < 5940 else \
        f"about {seconds / 3600:.1f} h left"


def end_stage(progress: Progress, key: str, status: str = "done", *, now: float,
              note: str = "") -> Progress:
    """Stage ``key`` ended at ``now`` with ``status`` (done, stopped, skipped or failed)."""
    if status not in STATUSES[2:]:
        raise ValueError(f"status: {status!r} is not one of {', '.join(STATUSES[2:])}")
    index = _index(progress, key)
    state = progress.states[index]
    started = state.started if state.started is not None else now
    return _replace(progress, index, state._replace(status=status, started=started, ended=now,
                                                    note=note or state.note))


def bar_fraction(progress: Progress) -> float:
    """Share of the job done, in [0, 1]: each stage an equal share (module docstring)."""
    share = 0.0
    for stage, state in zip(progress.stages, progress.states, strict=True):
        if state.status in ("done", "stopped", "skipped", "failed"):
            share += 1.0
        elif state.status == "running" and stage.total:
            share += state.done / stage.total
    return share / len(progress.stages)


def _seconds(state: StageState, now: float) -> float | None:
    if state.started is None:
        return None
    return (state.ended if state.ended is not None else now) - state.started


def describe(progress: Progress, *, now: float) -> list[str]:
    """One plain-text line per stage: its mark, name, count or running time, and note."""
    lines = []
    for number, (stage, state) in enumerate(zip(progress.stages, progress.states, strict=True),
                                            start=1):
        parts = [f"{number}. {stage.label}"]
        if stage.total is not None and state.status != "pending":
            parts.append(f"{state.done}/{stage.total} {stage.unit}")
        seconds = _seconds(state, now)
        if seconds is not None:
            parts.append(f"{seconds:.1f} s" if state.status != "running" or stage.total
                         else f"running {seconds:.1f} s")
        left = remaining_seconds(stage, state, now=now)
        if left is not None:
            parts.append(_about(left))
        if state.status not in ("running", "pending", "done"):
            parts.append(state.status)
        if state.note:
            parts.append(state.note)
        lines.append(f"{state.status}|" + " · ".join(parts))
    return lines


class ProgressPanel:
    """A bar over a job's stages and one line per stage (see module docstring).

    Args:
        clock: the monotonic clock (tests pass their own).
        tick: refresh the lines every 0.5 s while a stage runs (False in tests).
    """

    def __init__(self, *, clock: Callable[[], float] = time.monotonic, tick: bool = True) -> None:
        self.progress: Progress | None = None
        self._clock = clock
        self._tick = tick
        self._lock = threading.Lock()
        self._ticker: threading.Thread | None = None
        self.bar = widgets.IntProgress(value=0, min=0, max=BAR_UNITS, description="progress",
                                       layout=widgets.Layout(width="320px"))
        self.lines = widgets.HTML(value="", layout=widgets.Layout(min_width="420px"))
        self.widget = widgets.VBox([self.bar, self.lines])

    # -- the job's life ---------------------------------------------------------------------

    def begin(self, stages: Sequence[Stage]) -> None:
        """A new job: every stage pending, the bar empty, its total the whole job."""
        with self._lock:
            self.progress = init_progress(stages)
            self.bar.max = BAR_UNITS * len(self.progress.stages)
            self.bar.bar_style = "info"
        self.render()

    def start(self, key: str, *, note: str = "") -> None:
        """Stage ``key`` starts now."""
        self._update(lambda p, now: start_stage(p, key, now=now, note=note))
        self._ensure_ticker()

    def advance(self, key: str, done: int, *, note: str = "") -> None:
        """Stage ``key`` has ``done`` of its count."""
        self._update(lambda p, now: advance(p, key, done, now=now, note=note))
        self._ensure_ticker()

    def end(self, key: str, status: str = "done", *, note: str = "") -> None:
        """Stage ``key`` ends with ``status``."""
        self._update(lambda p, now: end_stage(p, key, status, now=now, note=note))

    def finish(self, *, bar_style: str) -> None:
        """The job ended: stages still pending or running are marked skipped; bar coloured."""
        def close(p: Progress, now: float) -> Progress:
            for stage, state in zip(p.stages, p.states, strict=True):
                if state.status == "pending":
                    p = end_stage(p, stage.key, "skipped", now=now)
                elif state.status == "running":
                    p = end_stage(p, stage.key, "stopped", now=now)
            return p
        self._update(close)
        self.bar.bar_style = bar_style

    def status_of(self, key: str) -> StageState:
        """The state of stage ``key``."""
        if self.progress is None:
            raise ValueError("progress: no job has begun")
        return self.progress.states[_index(self.progress, key)]

    # -- drawing ----------------------------------------------------------------------------

    def _update(self, change: Callable[[Progress, float], Progress]) -> None:
        with self._lock:
            if self.progress is None:
                raise ValueError("progress: no job has begun (call begin first)")
            self.progress = change(self.progress, self._clock())
        self.render()

    def render(self) -> None:
        """Redraw the bar and the stage lines from the current state."""
        with self._lock:
            progress = self.progress
            if progress is None:
                return
            self.bar.value = int(round(bar_fraction(progress) * self.bar.max))
            rows = []
            for line in describe(progress, now=self._clock()):
                status, text = line.split("|", 1)
                colour = {"running": "#0b4f6c", "pending": "#888888", "failed": "#a40000",
                          "stopped": "#7a4d00"}.get(status, "#222222")
                rows.append(f"<div class='imfo-stage imfo-stage-{status}' style='color:{colour}'>"
                            f"{_MARKS[status]} {html.escape(text)}</div>")
            self.lines.value = "".join(rows)

    def running(self) -> bool:
        """Whether a stage is running now."""
        progress = self.progress
        return progress is not None and any(s.status == "running" for s in progress.states)

    def _ensure_ticker(self) -> None:
        if not self._tick or (self._ticker is not None and self._ticker.is_alive()):
            return

        def tick() -> None:
            while self.running():
                time.sleep(_TICK_S)
                self.render()

        self._ticker = threading.Thread(target=tick, name="imfo-progress-ticker", daemon=True)
        self._ticker.start()
