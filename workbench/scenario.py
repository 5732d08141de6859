"""Tray scenario view: run the tray-filling service scenario (paper Sec. 4.2) from a notebook,
watch it action by action, read commanded vs actual times, and replay any tray in Meshcat with
the cups and the bowl carried to the tray.

The scenario itself is `imfo_runtime.execution.scenario.run_tray_scenario`; this module only
runs it in a thread, collects the events it hands out, and draws. Each recorded state is a
`StateRecord`: time, arm, fingers and the objects' poses ``{name: [x, y, z, qw, qx, qy, qz]}``,
taken from the event's own ``objects`` field when it has one, else from the simulation the
default runner lends the scenario (read at the moment the state is handed out, so pose and
arm are the same physics step). A run that yields neither replays the arm alone, and says so.
"""

from __future__ import annotations

import html
import re
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np

from workbench._messages import MessageArea
from workbench.downloads import table_links
from workbench.plot_view import LEGEND_FONT, PlotView
from workbench.progress import ProgressPanel, Stage

__all__ = ["DISTURBANCE_WORDS", "StateRecord", "TrayRecording", "TrayScenarioView",
           "disturbance_words", "object_poses", "tray_recording", "tray_rows"]

DISTURBANCE_WORDS = {
    "object_handed_late": "object handed over late",
    "action_runs_long": "action ran slow",
    "action_runs_short": "action ran fast",
    "object_bumped": "object bumped off its spot",
    "early_customer": "customer came early",
    "grasp_failed": "grasp failed (repeated)",
}
"""The scenario's disturbance names (imfo_runtime.execution.disturbances) in words."""


def disturbance_words(names: Any) -> str:
    """A tray's disturbances for people: names in words, joined by '; '.

    Args:
        names: the tray record's ``disturbances`` (strings that may carry a size after the name).

    Returns:
        e.g. ``object handed over late 2.1 s; cup 1 ...``: known names from
        `DISTURBANCE_WORDS`, any other snake_case word with spaces.
    """
    def words(match: re.Match[str]) -> str:
        return DISTURBANCE_WORDS.get(match[0], match[0].replace("_", " "))

    return "; ".join(re.sub(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)+", words, str(n)) for n in names)


def tray_rows(trays: Any) -> list[dict[str, Any]]:
    """The trays table as rows for download (times in s, the difference as a fraction)."""
    return [{"tray": int(t.rep) + 1, "commanded_s": float(t.commanded), "actual_s": float(t.actual),
             "relative_difference": float(t.relative_difference), "speeds": " ".join(t.speeds),
             "grasp_retries": int(t.grasp_retries), "disturbances": disturbance_words(t.disturbances)}
            for t in trays]

# A replayed tray keeps at most this many frames (about 1200 states a tray at 0.1 s).
_MAX_REPLAY_FRAMES = 1500
ACTIONS_PER_TRAY = 9  # reach, grasp and place of the bowl and the two cups
NO_POSES_NOTE = ("this recording has no object poses (its states carry none): "
                 "only the arm moves in the replay")


class StateRecord(NamedTuple):
    """One recorded JACO state: sim time (s), arm (6,), fingers (3,), object poses."""

    t: float
    q: tuple[float, ...]
    fingers: tuple[float, ...]
    objects: Mapping[str, tuple[float, ...]]


class TrayRecording(NamedTuple):
    """A tray's replay: times from 0 (T,), joints (T, 6), fingers (T, 3), per object (T, 7)."""

    times: np.ndarray
    joints: np.ndarray
    fingers: np.ndarray
    objects: dict[str, np.ndarray]


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


class _Stopped(Exception):
    """Raised from the event callback to end a run early."""


def object_poses(sim: Any) -> dict[str, tuple[float, ...]]:
    """Each movable object's free-joint pose in ``sim`` now: (x, y, z, qw, qx, qy, qz)."""
    return {name: tuple(float(v) for v in sim.data.qpos[adr:adr + 7])
            for name, adr in sim.indices.object_qpos.items()}


def tray_recording(states: list[StateRecord], *,
                   max_frames: int = _MAX_REPLAY_FRAMES) -> TrayRecording:
    """The replay of a tray's states: strictly increasing times from 0, thinned evenly to at
    most ``max_frames``; object tracks only for objects every state has a pose of."""
    times = np.array([s.t for s in states], dtype=float)
    joints = np.array([list(s.q) for s in states], dtype=float)
    fingers = np.array([list(s.fingers) if len(s.fingers) == 3 else [0.0, 0.0, 0.0]
                        for s in states], dtype=float)
    names = set.intersection(*(set(s.objects) for s in states)) if states else set()
    objects = {name: np.array([list(s.objects[name]) for s in states], dtype=float)
               for name in sorted(names)}
    keep = np.concatenate([[True], np.diff(times) > 0])
    pick = np.flatnonzero(keep)
    if len(pick) > max_frames:
        pick = pick[np.unique(np.linspace(0, len(pick) - 1, max_frames).round().astype(int))]
    times, joints, fingers = times[pick], joints[pick], fingers[pick]
    objects = {name: track[pick] for name, track in objects.items()}
    if len(times) < 2:  # a replay needs two frames
        times = np.array([times[0], times[0] + 0.1])
        joints, fingers = np.repeat(joints[:1], 2, axis=0), np.repeat(fingers[:1], 2, axis=0)
        objects = {name: np.repeat(track[:1], 2, axis=0) for name, track in objects.items()}
    return TrayRecording(times - times[0], joints, fingers, objects)


class TrayScenarioView:
    """Run the tray scenario and show its trays.

    Args:
        model: the trained IMFO model (reproduces each action at the planner's duration).
        demos: the demonstrations (reference actions and the planner's fuzzy durations).
        reps: trays to fill.
        seed: seeds the customer queue and the disturbances.
        run_fn: the scenario function (default `run_tray_scenario` with the model's
            `LatentReproducer` and a `DurationTable` from ``demos``); called as
            ``run_fn(reps=, seed=, emit=)``; an attribute ``sim`` (the work cell it runs in)
            lets states without object poses get them from there.
        actions_per_tray: actions in one tray (the progress count).
        visualizer: Meshcat visualizer for the replay (default its own).
    """

    def __init__(self, *, model: Any = None, demos: Any = None, reps: int = 2, seed: int = 0,
                 run_fn: Callable[..., Any] | None = None, actions_per_tray: int = ACTIONS_PER_TRAY,
                 visualizer: Any = None) -> None:
        if run_fn is None and (model is None or demos is None):
            raise ValueError("model/demos: both are needed unless run_fn is given")
        self._run_fn = run_fn or LatentScenario(model, demos)
        self.actions_per_tray = int(actions_per_tray)
        self.report: Any = None
        self.state = "idle"  # idle | running | done | stopped | failed
        self.tray_states: dict[int, TrayRecording] = {}
        self.events_seen = 0
        self.actions_done = 0
        self.run_started = ""
        self._buffer: list[StateRecord] = []
        self._attempt_actions = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._visualizer = visualizer
        self.replay: Any = None
        self.message = MessageArea()

        self.reps = widgets.BoundedIntText(value=int(reps), min=1, max=200, description="trays")
        self.seed = widgets.IntText(value=int(seed), description="seed")
        self.run_button = widgets.Button(description="Run", icon="play", button_style="primary")
        self.stop_button = widgets.Button(description="Stop", icon="stop", disabled=True)
        self.progress_panel = ProgressPanel()
        self.status = widgets.HTML(value="idle")
        self.plot_view = PlotView(width=560, height=260,
                                  placeholder="commanded vs actual filling times appear here "
                                              "when the run ends", name="trays")
        self.summary = widgets.HTML(value="")
        self.table = widgets.HTML(value="")
        self.table_downloads = widgets.HTML(value="")
        self.tray_pick = widgets.Dropdown(options=[], description="replay tray")
        self.replay_box = widgets.VBox([])
        self.widget = widgets.VBox([
            widgets.HBox([self.reps, self.seed, self.run_button, self.stop_button]),
            widgets.HBox([self.progress_panel.widget, self.status],
                         layout=widgets.Layout(align_items="flex-start")),
            self.message.widget,
            widgets.HBox([self.plot_view.widget, self.summary],
                         layout=widgets.Layout(align_items="flex-start")),
            self.table,
            self.table_downloads,
            self.tray_pick,
            self.replay_box,
        ])
        self.widget.add_class("imfo-scenario")
        self.run_button.on_click(lambda _b: self.run())
        self.stop_button.on_click(lambda _b: self.stop())
        self.tray_pick.observe(lambda change: self.show_tray(change["new"]), names="value")

    @property
    def progress(self) -> widgets.IntProgress:
        """The progress bar (its total is every action of every tray from the start)."""
        return self.progress_panel.bar

    @property
    def plot(self) -> widgets.Image:
        """The chart's image widget."""
        return self.plot_view.image

    # -- running -----------------------------------------------------------------------------

    def run(self, *, background: bool = True) -> bool:
        """Run the scenario (in a thread unless ``background`` is False); False if refused.

        The previous run's chart, table, summary and replay are cleared at once.
        """
        if self.state == "running":
            self.message.show("already running: press Stop first", level="warning")
            return False
        self.message.clear()
        self._stop.clear()
        self._buffer, self.tray_states, self.events_seen = [], {}, 0
        self.actions_done = self._attempt_actions = 0
        self.report = None
        self.state = "running"
        reps, seed = int(self.reps.value), int(self.seed.value)
        self.run_started = time.strftime("%H:%M:%S")
        self._clear_results(f"running {reps} trays (seed {seed}, started {self.run_started})")
        self.progress_panel.begin([
            Stage("setup", "setting up: reproducer, work cell, first plan"),
            Stage("actions", f"{_count(reps, 'tray')} x {_count(self.actions_per_tray, 'action')}",
                  total=reps * self.actions_per_tray, unit="actions"),
            Stage("report", "report and chart")])
        self.progress_panel.start("setup")
        self.status.value = f"running {reps} trays (seed {seed})"
        self.run_button.disabled, self.stop_button.disabled = True, False
        if background:
            self._thread = threading.Thread(target=self._work, args=(reps, seed),
                                            name="imfo-tray-scenario", daemon=True)
            self._thread.start()
        else:
            self._work(reps, seed)
        return True

    def _clear_results(self, why: str) -> None:
        self.plot_view.clear(f"{why}: the chart appears when it ends")
        self.summary.value = ""
        self.table.value = ""
        self.table_downloads.value = ""
        self.tray_pick.options = []
        self.replay_box.children = ()
        if self.replay is not None:
            self.replay.play_button.value = False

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

    def _record(self, event: Any) -> StateRecord:
        poses = getattr(event, "objects", None)
        if not poses:
            sim = getattr(self._run_fn, "sim", None)
            poses = object_poses(sim) if sim is not None else {}
        return StateRecord(float(event.t), tuple(event.q), tuple(event.fingers),
                           {k: tuple(v) for k, v in poses.items()})

    def _on_event(self, event: Any) -> None:
        if self._stop.is_set():
            raise _Stopped
        self.events_seen += 1
        kind = getattr(event, "kind", "")
        panel = self.progress_panel
        if kind == "jaco_state":
            self._buffer.append(self._record(event))
        elif kind == "action_start":
            if panel.status_of("setup").status == "running":
                panel.end("setup")
            tray = self.tray_number()
            self.status.value = (
                f"tray {tray} of {int(self.reps.value)}, action {int(event.step) + 1} of "
                f"{self.actions_per_tray}: {html.escape(event.action)} "
                f"{html.escape(event.target)} ({html.escape(event.speed)}, "
                f"{event.commanded_duration:.1f} s)")
        elif kind == "action_end":
            self.actions_done += 1
            self._attempt_actions += 1
            panel.advance("actions", self.actions_done)
        elif kind == "tray_done":
            states, self._buffer = self._buffer, []
            if event.kept:
                if states:
                    self.tray_states[int(event.rep)] = tray_recording(states)
                self._attempt_actions = 0
                self.status.value = (f"tray {event.rep + 1}: commanded {event.commanded_time:.1f}"
                                     f" s, actual {event.actual_time:.1f} s")
            else:
                # a failed grasp drops the attempt: its actions no longer count
                self.actions_done -= self._attempt_actions
                dropped, self._attempt_actions = self._attempt_actions, 0
                panel.advance("actions", self.actions_done,
                              note=f"tray {event.rep + 1} repeated after a failed grasp "
                                   f"({_count(dropped, 'action')} dropped)")

    def tray_number(self) -> int:
        """The tray being filled now (1-based)."""
        return len(self.tray_states) + 1

    def _work(self, reps: int, seed: int) -> None:
        try:
            report = self._run_fn(reps=reps, seed=seed, emit=self._on_event)
        except _Stopped:
            self._finish("stopped", f"stopped in tray {self.tray_number()}: "
                                    f"{len(self.tray_states)} of {_count(reps, 'tray')} filled",
                         level="warning")
            return
        except Exception as exc:  # noqa: BLE001 - shown in the widget, never a traceback
            lines = str(exc).strip().splitlines()
            self._finish("failed", f"scenario failed: {type(exc).__name__}: "
                                   f"{lines[0] if lines else ''}")
            return
        self.report = report
        if self.progress_panel.status_of("setup").status == "running":
            self.progress_panel.end("setup")
        self.progress_panel.end("actions")
        self.progress_panel.start("report")
        self._show_report(report)
        self.progress_panel.end("report")
        self._finish("done", "")
        if self.tray_states:
            self.tray_pick.value = max(self.tray_states)

    def _finish(self, state: str, text: str, *, level: str = "error") -> None:
        self.state = state
        self.run_button.disabled, self.stop_button.disabled = False, True
        self.progress_panel.finish(
            bar_style={"done": "success", "stopped": "warning"}.get(state, "danger"))
        self.tray_pick.options = [(f"tray {rep + 1}", rep) for rep in sorted(self.tray_states)]
        if state == "done":
            self.status.value = (f"done: {self.report.reps} trays in "
                                 f"{getattr(self.report, 'runtime_s', 0.0):.1f} s wall")
        else:
            self.status.value = state
            self.plot_view.clear(f"no chart: the run {state}")
        if text:
            self.message.show(text, level=level)

    # -- showing -----------------------------------------------------------------------------

    def _show_report(self, report: Any) -> None:
        trays = list(report.trays)
        fig = self.plot_view.figure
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
        # above the axes, never over a tray's bars
        axis.legend(fontsize=LEGEND_FONT, loc="lower center", bbox_to_anchor=(0.5, 1.0),
                    ncol=2, frameon=False)
        fig.tight_layout()
        self.plot_view.draw()
        n = len(trays)
        self.summary.value = (
            f"<p><b>{report.within_10pct}</b> of {n} trays within 10 % "
            f"(the paper: 17 of 20)</p><p><b>{report.within_5pct}</b> of {n} within 5 %</p>"
            f"<p>grasp retries: {report.grasp_retries}</p>"
            f"<p style='color:#666'>seed {int(self.seed.value)}, run started "
            f"{self.run_started}</p>")
        pad = "style='padding:2px 10px'"
        head = "".join(f"<th {pad}>{h}</th>" for h in ("tray", "commanded [s]", "actual [s]",
                                                 "difference", "speeds", "retries",
                                                 "disturbances"))
        rows = "".join(
            f"<tr><td {pad}>{t.rep + 1}</td><td {pad}>{t.commanded:.1f}</td>"
            f"<td {pad}>{t.actual:.1f}</td><td {pad}>{100 * t.relative_difference:+.1f} %</td>"
            f"<td {pad}>{html.escape(', '.join(t.speeds))}</td><td {pad}>{t.grasp_retries}</td>"
            f"<td {pad}>{html.escape(disturbance_words(t.disturbances)) or '-'}</td></tr>"
            for t in trays)
        self.table.value = f"<table class='imfo-trays'><tr>{head}</tr>{rows}</table>"
        self.table_downloads.value = table_links(tray_rows(trays), name="trays")

    def show_tray(self, rep: int | None) -> None:
        """Replay tray ``rep`` in Meshcat: the JACO, and the objects where it recorded them."""
        if rep is None or rep not in self.tray_states:
            return
        recording = self.tray_states[rep]
        note = "" if recording.objects else NO_POSES_NOTE
        if self.replay is None:
            from workbench.replay import ReplayViewer

            self.replay = ReplayViewer(times=recording.times, joints=recording.joints,
                                       fingers=recording.fingers, objects=recording.objects,
                                       visualizer=self._visualizer)
            self.replay.scene_note.value = f"<i>{note}</i>" if note else ""
        else:
            self.replay.load(times=recording.times, joints=recording.joints,
                             fingers=recording.fingers, objects=recording.objects, note=note)
        self.replay.header.value = (f"<b>tray {rep + 1} as recorded (seed "
                                    f"{int(self.seed.value)}, run started {self.run_started})</b>")
        self.replay_box.children = (self.replay.widget,)


class LatentScenario:
    """The default runner: `run_tray_scenario` with the model's `LatentReproducer` and fuzzy
    durations from the demonstrations, in a work cell (``sim``) the view can read poses from."""

    def __init__(self, model: Any, demos: Any) -> None:
        self.model, self.demos = model, demos
        self.sim: Any = None

    def __call__(self, *, reps: int, seed: int, emit: Callable[[Any], None]) -> Any:
        from imfo_runtime.execution.scenario import latent_setup, run_tray_scenario
        from imfo_runtime.execution.sim import TraySim

        reproducer, durations = latent_setup(self.model, self.demos)
        self.sim = TraySim()
        return run_tray_scenario(reps=reps, seed=seed, reproducer=reproducer,
                                 durations=durations, sim=self.sim, emit=emit)
