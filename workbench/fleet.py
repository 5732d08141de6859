"""The fleet in the workbench: N JACOs in Meshcat, live, and the planner's timeline beside them.

:class:`FleetLiveView` mirrors a :class:`~imfo_runtime.fleet.cell.FleetCell` in
Meshcat while it runs (every arm, the cups and the bowl; a frame every ``every`` simulated
seconds); :func:`timeline_figure` draws the planner's timeline per robot (planned actions, the
tray-zone reservations) with what each robot really did over it. :func:`run_fleet_tray` is what
notebook 07 calls: plan a tray for the fleet, optionally run it with the live view, return the
figures. Logic only here; the notebook holds none.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["REPLAY_TAIL_S", "FleetLiveView", "FleetTrayRun", "figure_png", "run_fleet_tray",
           "timeline_figure", "timeline_view"]

_COLOURS = {"reach": "#4C72B0", "grasp": "#DD8452", "place": "#55A868"}
# The replay after a run ends this long after the tray is full: the last place's release is
# seen, the arms' parking at home after it (~16 s on notebook 07's tray) is not replayed.
REPLAY_TAIL_S = 1.0


class FleetLiveView:
    """Meshcat mirror of a fleet cell: ``attach`` it and every arm moves live as the cell steps.

    Args:
        cell: the fleet cell.
        visualizer: a Meshcat visualizer (default: the process's shared one).
        every: simulated seconds between frames sent.
    """

    def __init__(self, cell: Any, *, visualizer: Any = None, every: float = 0.1) -> None:
        from workbench.meshcat_scene import MeshcatScene

        self.cell = cell
        self.scene = MeshcatScene(cell.model, visualizer=visualizer, root="imfo_fleet")
        self.every = float(every)
        self.frames = 0
        # every frame sent, (simulated time, qpos): what the replay after the run shows again
        self.recorded: list[tuple[float, np.ndarray]] = []
        self._next = -np.inf
        self.scene.show(cell.data.qpos.copy())

    def __call__(self, cell: Any) -> None:
        """A fleet-cell watcher: send a frame when ``every`` s have passed."""
        if cell.time + 1e-12 >= self._next:
            self._next = cell.time + self.every
            state = cell.data.qpos.copy()
            self.scene.show(state)
            self.frames += 1
            if not self.recorded or cell.time > self.recorded[-1][0]:
                self.recorded.append((float(cell.time), state))

    def restart(self) -> None:
        """Show the cell as it is now and send frames from its (reset) clock on (the last
        run's recording is dropped)."""
        self._next = -np.inf
        self.recorded = []
        self.scene.show(self.cell.data.qpos.copy())

    def replay(self, *, title: str = "", until: float | None = None,
               save_to: str | os.PathLike[str] | None = None) -> Any:
        """The frames sent so far as a `FleetReplay` (scrub slider, play) in this scene.

        Args:
            title: the line above its controls.
            until: the last simulated time replayed (the first frame after it closes the
                replay, so its end is shown); None: every frame.
            save_to: the file its "save replay" writes (default ``out/fleet_replay.html``).

        Returns:
            The `FleetReplay`, or None with fewer than two frames to replay.
        """
        from workbench.fleet_replay import FleetReplay

        frames = self.recorded
        if until is not None:
            # the frames up to ``until`` and the first one after: the end is on screen
            kept = sum(t <= until + 1e-9 for t, _state in frames)
            frames = frames[:kept + 1]
        if len(frames) < 2:
            return None
        times = np.array([t for t, _state in frames])
        return FleetReplay(self.scene, times, np.stack([s for _t, s in frames]), title=title,
                           save_to=save_to)

    def attach(self) -> None:
        """Start following the cell (a watcher on each physics step)."""
        if self not in self.cell.watchers:
            self.cell.watchers.append(self)

    def detach(self) -> None:
        """Stop following the cell."""
        if self in self.cell.watchers:
            self.cell.watchers.remove(self)


def timeline_figure(plan: Any, result: Any = None):
    """The planner's timeline: per robot its planned actions (light bars, upper half), the
    tray-zone reservations (hatched) and, with ``result``, the actions as run (solid, lower).

    Args:
        plan: a :class:`~imfo_runtime.fleet.planner.FleetPlan`.
        result: a :class:`~imfo_runtime.fleet.tray_run.FleetTrayResult` or None.

    Returns:
        A matplotlib Figure.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    robots = list(plan.assignment)
    fig = Figure(figsize=(9, 1.2 + 0.9 * len(robots)))
    ax = fig.add_subplot(1, 1, 1)
    for row, robot in enumerate(robots):
        for step in plan.steps.get(robot, ()):
            ax.barh(row + 0.2, step.end - step.start, left=step.start, height=0.35,
                    color=_COLOURS[step.kind], alpha=0.45)
        for use in plan.reservations:
            if use.robot == robot:
                ax.barh(row + 0.2, use.end - use.start, left=use.start, height=0.35,
                        fill=False, hatch="//", edgecolor="0.3", linewidth=0.0)
        if result is not None:
            for done in result.timeline:
                if done["robot"] == robot:
                    ax.barh(row - 0.2, done["end"] - done["start"], left=done["start"],
                            height=0.35, color=_COLOURS[done["kind"]])
    ax.axvline(plan.deadline, color="crimson", linestyle="--", linewidth=1.2)
    ax.set_yticks(range(len(robots)))
    ax.set_yticklabels([f"{r}: {', '.join(plan.assignment[r]) or '-'}" for r in robots])
    ax.set_xlabel("tray time (s)")
    ax.set_title("fleet plan (light: planned, hatched: tray zone held) and run (solid)",
                 pad=26)
    handles = [Patch(color=c, label=k) for k, c in _COLOURS.items()]
    handles.append(Patch(facecolor="none", hatch="//", edgecolor="0.3", label="tray zone"))
    # above the axes, between them and the title: never over a robot's bars
    ax.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8,
              ncols=4, frameon=False)
    fig.tight_layout()
    return fig


def figure_png(fig) -> bytes:
    """PNG bytes of a matplotlib figure."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    return buffer.getvalue()


def timeline_view(fig, *, name: str = "fleet_timeline") -> Any:
    """The timeline figure as a widget: its PNG and, under it, PNG / SVG download links.

    Args:
        fig: from :func:`timeline_figure`.
        name: the downloaded files' stem.

    Returns:
        An ``ipywidgets.VBox`` (class ``imfo-fleet-timeline``).
    """
    import ipywidgets as widgets

    from workbench.downloads import figure_links

    png = figure_png(fig)
    links = widgets.HTML(value=figure_links(fig, name=name, png=png))
    links.add_class("imfo-downloads")
    box = widgets.VBox([widgets.Image(value=png, format="png",
                                      layout=widgets.Layout(width="auto", max_width="100%")),
                        links])
    box.add_class("imfo-fleet-timeline")
    return box


@dataclass
class FleetTrayRun:
    """A planned fleet tray (:func:`run_fleet_tray`); :meth:`run` fills it."""

    cell: Any
    plan: Any
    view: FleetLiveView | None
    figure: Any
    reproducer: Any
    durations: Any
    objects: tuple[str, ...]
    result: Any = None
    replay: Any = None  # a FleetReplay of the last live run (scrub slider, play)

    def run(self) -> Any:
        """Fill the tray as planned (live in Meshcat with a view); redraw the timeline; keep
        the frames up to the tray being full (+ `REPLAY_TAIL_S`) as the replay.

        A second run starts where the first did: the cell is reset (arms at rest, the objects
        back on their planned spots, the clock at 0) and the view shows it before it moves.

        Returns:
            The :class:`~imfo_runtime.fleet.tray_run.FleetTrayResult`.
        """
        from imfo_runtime.fleet import TrayRun

        if self.result is not None:
            self.cell.reset()
            if self.view is not None:
                self.view.restart()
        if self.replay is not None:
            self.replay.close()
            self.replay = None
        if self.view is not None:
            self.view.attach()
        started = float(self.cell.time)  # the tray's clock starts here (TrayRun's t0)
        try:
            self.result = TrayRun(self.cell, self.objects, deadline=self.plan.deadline,
                                  reproducer=self.reproducer, durations=self.durations,
                                  plan=self.plan, reset=False).run()
        finally:
            if self.view is not None:
                self.view.detach()
        self.figure = timeline_figure(self.plan, self.result)
        if self.view is not None:
            self.replay = self.view.replay(
                title=f"the run again, to the tray full at {self.result.actual:.1f} s (deadline "
                      f"{self.result.deadline:.1f} s; scrub the frame slider, or play)",
                until=started + float(self.result.actual) + REPLAY_TAIL_S)
        return self.result

    def timeline(self) -> Any:
        """The timeline figure (planned, and as run once run) with its download links."""
        return timeline_view(self.figure)


def run_fleet_tray(
    reproducer: Any,
    durations: Any,
    *,
    objects: Sequence[str] = ("cup_1", "bowl"),
    robots: int = 2,
    slack: float = 1.15,
    reach: Mapping[str, Sequence[str]] | None = None,
    live: bool = True,
    visualizer: Any = None,
    layout: str = "ring",
) -> FleetTrayRun:
    """Plan one tray for a fleet of ``robots`` JACOs at ``slack`` x its fastest (not run yet).

    Args:
        reproducer, durations: the latent model's reproducer and the fuzzy durations
            (``imfo_runtime.execution.latent_setup``).
        objects: the tray's objects (in their landing order).
        robots: how many JACOs.
        slack: deadline = slack x the planner's fastest tray (>= 1).
        reach: robot -> objects it may take (default: any).
        live: mirror the cell in Meshcat (both arms), from now on.
        visualizer: the Meshcat visualizer (default: the shared one).
        layout: where the arms stand, one of ``fleet.FLEET_LAYOUTS`` ("ring": around the tray,
            any arm any object; "sides": r1 across cup_2's slot, takes cup_2 only; "across":
            the same about cup_1's slot; docs/fleet.md).

    Returns:
        A :class:`FleetTrayRun`: the plan, its timeline figure; call ``run()`` to fill it.
    """
    from imfo_runtime.errors import InputError
    from imfo_runtime.fleet import FLEET_LAYOUTS, fleet_setup, plan_tray, tray_spots

    if not slack >= 1.0:
        raise InputError(f"fleet: slack {slack!r} is not a number >= 1")
    if layout not in FLEET_LAYOUTS:
        raise InputError(f"fleet: layout {layout!r} is not one of {', '.join(FLEET_LAYOUTS)}")
    cell, layout_options = fleet_setup(robots, layout, reproducer=reproducer, objects=objects)
    if reach is not None:
        layout_options["reach"] = {r: frozenset(o) for r, o in reach.items()}
    options = dict(reproducer=reproducer, durations=durations, **layout_options)
    fastest = plan_tray(cell, objects, deadline=1e6, **options).fastest_makespan
    plan = plan_tray(cell, objects, deadline=slack * fastest, **options)
    cell.reset_objects(spots=tray_spots(cell, plan.assignment))
    view = FleetLiveView(cell, visualizer=visualizer) if live else None
    return FleetTrayRun(cell, plan, view, timeline_figure(plan), reproducer, durations,
                        tuple(objects))
