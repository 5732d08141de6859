"""Tray scenario view: run the tray-filling service scenario (paper Sec. 4.2) from a notebook,
watch the trays come in, read commanded vs actual times, and replay any tray's JACO motion.

The scenario itself is `imfo_runtime.execution.scenario.run_tray_scenario`; this module only
runs it in a thread, collects the events it hands out, and draws.
"""

from __future__ import annotations

import html
import threading
from collections.abc import Callable
from typing import Any

import ipywidgets as widgets
import numpy as np

from workbench._messages import MessageArea
from workbench._plots import new_figure, png_bytes

__all__ = ["TrayScenarioView"]

# A replayed tray is thinned to at most this many frames (the scrubber stays responsive).
_MAX_REPLAY_FRAMES = 400


class _Stopped(Exception):
    """Raised from the event callback to end a run early."""


class TrayScenarioView:
    """Run the tray scenario and show its trays.

    Args:
        model: the trained IMFO model (reproduces each action at the planner's duration).
        demos: the demonstrations (reference actions and the planner's fuzzy durations).
        reps: trays to fill.
        seed: seeds the customer queue and the disturbances.
        run_fn: the scenario function (default `run_tray_scenario` with the model's
            `LatentReproducer` and a `DurationTable` from ``demos``); called as
            ``run_fn(reps=, seed=, emit=)``.
        visualizer: Meshcat visualizer for the replay (default its own).
    """

    def __init__(self, *, model: Any = None, demos: Any = None, reps: int = 2, seed: int = 0,
                 run_fn: Callable[..., Any] | None = None, visualizer: Any = None) -> None:
        if run_fn is None and (model is None or demos is None):
            raise ValueError("model/demos: both are needed unless run_fn is given")
        self._run_fn = run_fn or _default_runner(model, demos)
        self.report: Any = None
        self.state = "idle"  # idle | running | done | stopped | failed
        self.tray_states: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.events_seen = 0
        self._buffer: list[Any] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._visualizer = visualizer
        self.replay: Any = None
        self.message = MessageArea()

        self.reps = widgets.BoundedIntText(value=int(reps), min=1, max=200, description="trays")
        self.seed = widgets.IntText(value=int(seed), description="seed")
        self.run_button = widgets.Button(description="Run", icon="play", button_style="primary")
        self.stop_button = widgets.Button(description="Stop", icon="stop", disabled=True)
        self.progress = widgets.IntProgress(value=0, min=0, max=int(reps), description="trays")
        self.status = widgets.HTML(value="idle")
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="640px"))
        self.summary = widgets.HTML(value="")
        self.table = widgets.HTML(value="")
        self.tray_pick = widgets.Dropdown(options=[], description="replay tray")
        self.replay_box = widgets.VBox([])
        self.widget = widgets.VBox([
            widgets.HBox([self.reps, self.seed, self.run_button, self.stop_button]),
            widgets.HBox([self.progress, self.status]),
            self.message.widget,
            widgets.HBox([self.plot, self.summary]),
            self.table,
            self.tray_pick,
            self.replay_box,
        ])
        self._figure = new_figure(width=8.0, height=3.0)
        self.run_button.on_click(lambda _b: self.run())
        self.stop_button.on_click(lambda _b: self.stop())
        self.tray_pick.observe(lambda change: self.show_tray(change["new"]), names="value")

    # -- running -----------------------------------------------------------------------------

    def run(self, *, background: bool = True) -> bool:
        """Run the scenario (in a thread unless ``background`` is False); False if refused."""
        if self.state == "running":
            self.message.show("already running: press Stop first", level="warning")
            return False
        self.message.clear()
        self._stop.clear()
        self._buffer, self.tray_states, self.events_seen = [], {}, 0
        self.report = None
        self.state = "running"
        reps, seed = int(self.reps.value), int(self.seed.value)
        self.progress.max, self.progress.value, self.progress.bar_style = reps, 0, "info"
        self.status.value = f"running {reps} trays (seed {seed})"
        self.run_button.disabled, self.stop_button.disabled = True, False
        if background:
            self._thread = threading.Thread(target=self._work, args=(reps, seed),
                                            name="imfo-tray-scenario", daemon=True)
            self._thread.start()
        else:
            self._work(reps, seed)
        return True

    def stop(self) -> None:
        """End a running scenario at its next event."""
        if self.state == "running":
            self._stop.set()
            self.status.value = "stopping..."

    def wait(self, timeout: float | None = None) -> str:
        """Block until a background run ends (scripts and tests); returns the state."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.state

    def _on_event(self, event: Any) -> None:
        if self._stop.is_set():
            raise _Stopped
        self.events_seen += 1
        kind = getattr(event, "kind", "")
        if kind == "jaco_state":
            self._buffer.append(event)
        elif kind == "tray_done":
            states, self._buffer = self._buffer, []
            if event.kept and states:
                self.tray_states[int(event.rep)] = _state_arrays(states)
            if event.kept:
                self.progress.value = min(self.progress.max, int(event.rep) + 1)
                self.status.value = (f"tray {event.rep + 1}: commanded {event.commanded_time:.1f}"
                                     f" s, actual {event.actual_time:.1f} s")

    def _work(self, reps: int, seed: int) -> None:
        try:
            report = self._run_fn(reps=reps, seed=seed, emit=self._on_event)
        except _Stopped:
            self._finish("stopped", "stopped before the last tray", level="warning")
            return
        except Exception as exc:  # noqa: BLE001 - shown in the widget, never a traceback
            lines = str(exc).strip().splitlines()
            self._finish("failed", f"scenario failed: {type(exc).__name__}: "
                                   f"{lines[0] if lines else ''}")
            return
        self.report = report
        self._show_report(report)
        self._finish("done", "")
        if self.tray_states:
            self.tray_pick.value = max(self.tray_states)

    def _finish(self, state: str, text: str, *, level: str = "error") -> None:
        self.state = state
        self.run_button.disabled, self.stop_button.disabled = False, True
        self.progress.bar_style = {"done": "success", "stopped": "warning"}.get(state, "danger")
        self.tray_pick.options = [(f"tray {rep + 1}", rep) for rep in sorted(self.tray_states)]
        if state == "done":
            self.status.value = (f"done: {self.report.reps} trays in "
                                 f"{getattr(self.report, 'runtime_s', 0.0):.1f} s wall")
        else:
            self.status.value = state
        if text:
            self.message.show(text, level=level)

    # -- showing -----------------------------------------------------------------------------

    def _show_report(self, report: Any) -> None:
        trays = list(report.trays)
        fig = self._figure
        fig.clear()
        axis = fig.subplots(1, 1)
        index = np.arange(1, len(trays) + 1)
        commanded = np.array([t.commanded for t in trays])
        actual = np.array([t.actual for t in trays])
        axis.bar(index - 0.2, commanded, width=0.4, label="commanded", color="#1f77b4")
        axis.bar(index + 0.2, actual, width=0.4, label="actual", color="#ff7f0e")
        axis.set_xlabel("tray")
        axis.set_ylabel("filling time [s]")
        axis.set_xticks(index)
        axis.legend(fontsize=8)
        fig.tight_layout()
        self.plot.value = png_bytes(fig)
        n = len(trays)
        self.summary.value = (
            f"<p><b>{report.within_10pct}</b> of {n} trays within 10 % "
            f"(the paper: 17 of 20)</p><p><b>{report.within_5pct}</b> of {n} within 5 %</p>"
            f"<p>grasp retries: {report.grasp_retries}</p>")
        pad = "style='padding:2px 10px'"
        head = "".join(f"<th {pad}>{h}</th>" for h in ("tray", "commanded [s]", "actual [s]",
                                                 "difference", "speeds", "retries",
                                                 "disturbances"))
        rows = "".join(
            f"<tr><td {pad}>{t.rep + 1}</td><td {pad}>{t.commanded:.1f}</td>"
            f"<td {pad}>{t.actual:.1f}</td><td {pad}>{100 * t.relative_difference:+.1f} %</td>"
            f"<td {pad}>{html.escape(', '.join(t.speeds))}</td><td {pad}>{t.grasp_retries}</td>"
            f"<td {pad}>{html.escape('; '.join(t.disturbances)) or '-'}</td></tr>" for t in trays)
        self.table.value = f"<table class='imfo-trays'><tr>{head}</tr>{rows}</table>"

    def show_tray(self, rep: int | None) -> None:
        """Replay the recorded JACO motion of tray ``rep`` in Meshcat."""
        if rep is None or rep not in self.tray_states:
            return
        times, joints, fingers = self.tray_states[rep]
        if self.replay is None:
            from workbench.replay import ReplayViewer

            self.replay = ReplayViewer(times=times, joints=joints, fingers=fingers,
                                       visualizer=self._visualizer,
                                       title="recorded JACO motion")
            self.replay_box.children = (self.replay.widget,)
        else:
            self.replay.load(times=times, joints=joints, fingers=fingers)


def _state_arrays(states: list[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, joints, fingers) of a tray's JACO states, strictly increasing, thinned."""
    times = np.array([float(s.t) for s in states])
    joints = np.array([list(s.q) for s in states], dtype=float)
    fingers = np.array([list(s.fingers) if len(s.fingers) == 3 else [0.0, 0.0, 0.0]
                        for s in states], dtype=float)
    keep = np.concatenate([[True], np.diff(times) > 0])
    times, joints, fingers = times[keep], joints[keep], fingers[keep]
    if len(times) > _MAX_REPLAY_FRAMES:
        pick = np.unique(np.linspace(0, len(times) - 1, _MAX_REPLAY_FRAMES).round().astype(int))
        times, joints, fingers = times[pick], joints[pick], fingers[pick]
    if len(times) < 2:  # a replay needs two frames
        times = np.array([times[0], times[0] + 0.1])
        joints, fingers = np.repeat(joints[:1], 2, axis=0), np.repeat(fingers[:1], 2, axis=0)
    return times - times[0], joints, fingers


def _default_runner(model: Any, demos: Any) -> Callable[..., Any]:
    def run(*, reps: int, seed: int, emit: Callable[[Any], None]) -> Any:
        from imfo_runtime.execution.reproducer import LatentReproducer
        from imfo_runtime.execution.scenario import run_tray_scenario
        from imfo_runtime.timing import DurationTable

        return run_tray_scenario(reps=reps, seed=seed,
                                 reproducer=LatentReproducer(model, demos),
                                 durations=DurationTable.from_actions(demos.actions), emit=emit)

    return run
