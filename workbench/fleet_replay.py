"""A fleet run replayed: the states its live view sent, shown again frame by frame in Meshcat.

`FleetReplay` drives a `MeshcatScene` of the fleet cell (every arm, the cups and the bowl) from
recorded ``qpos`` states with a scrub slider, play / pause and a speed choice; playback keeps
time by the kernel's clock (`workbench.playback.Player`, as the one-arm `ReplayViewer` of
notebooks 04 and 05 does). That viewer replays one JACO's joints; a fleet's state is the whole
cell's ``qpos``, so the scene is given those directly.
"""

from __future__ import annotations

import html
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import ipywidgets as widgets
import numpy as np
from jaxtyping import Float

from workbench._messages import MessageArea
from workbench.playback import Player, describe_rate
from workbench.replay import playback_controls, save_controls, save_replay_file

__all__ = ["FleetReplay"]


class FleetReplay:
    """Scrub and play a recorded fleet run in its Meshcat scene.

    Args:
        scene: the fleet cell's `MeshcatScene` (its ``show(qpos)`` draws a state).
        times: the states' simulated times in s, strictly increasing (T,), T >= 2.
        states: the cell's ``qpos`` at each time, (T, nq).
        title: a line above the controls.
        clock: the monotonic clock playback keeps time by (tests pass their own).
        save_to: the file "save replay" writes (a self-contained HTML animation); default
            ``out/fleet_replay.html`` (notebooks/out/ when run from a notebook).

    Raises:
        ValueError: fewer than two states, times not increasing, or shapes that disagree.
    """

    def __init__(self, scene: Any, times: Float[np.ndarray, " T"],
                 states: Float[np.ndarray, "T nq"] | Sequence[np.ndarray], *, title: str = "",
                 clock: Callable[[], float] = time.monotonic,
                 save_to: str | os.PathLike[str] | None = None) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.states = np.asarray(states, dtype=np.float64)
        if self.times.ndim != 1 or len(self.times) < 2:
            raise ValueError(f"times: {len(self.times)} states recorded; a replay needs >= 2")
        if self.states.shape[0] != len(self.times) or self.states.ndim != 2:
            raise ValueError(f"states: shape {self.states.shape} is not ({len(self.times)}, nq)")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("times: not strictly increasing")
        self.scene = scene
        self.shown = -1
        self._clock = clock
        self.player = Player(self.times, show=self._player_show, on_end=self._player_end,
                             clock=clock)
        self.header = widgets.HTML(value=f"<b>{html.escape(title)}</b>" if title else "")
        self.view = widgets.HTML(value=scene.iframe_html(), layout=widgets.Layout(
            flex="0 0 auto", overflow="hidden"))
        self.play_button, self.frame, self.speed, self.time_label = playback_controls(
            frames=len(self.times))
        self.rate_label = widgets.HTML(value="")
        self.save_path, self.save_button, self.save_note = save_controls(
            save_to or Path("out") / "fleet_replay.html")
        self.message = MessageArea()
        self.widget = widgets.VBox([
            self.header, self.view,
            widgets.HBox([self.play_button, self.frame, self.speed, self.time_label],
                         layout=widgets.Layout(align_items="center", flex_flow="row wrap",
                                               max_width="760px")),
            self.rate_label,
            widgets.HBox([self.save_path, self.save_button, self.save_note],
                         layout=widgets.Layout(flex_flow="row wrap", align_items="center")),
            self.message.widget])
        self.widget.add_class("imfo-replay")
        self.widget.add_class("imfo-fleet-replay")
        self._lock = threading.Lock()
        self._drawing_for_player = False
        self.frame.observe(lambda change: self.show(int(change["new"])), names="value")
        self.play_button.observe(self._on_play_button, names="value")
        self.speed.observe(self._on_speed, names="value")
        self.save_button.on_click(lambda _b: self.save_replay())
        self.show(0)

    def show(self, index: int) -> None:
        """Draw state ``index`` in the scene and say its time."""
        index = int(np.clip(index, 0, len(self.times) - 1))
        with self._lock:
            self.scene.show(self.states[index])
            self.shown = index
        self.time_label.value = (f"t = {self.times[index] - self.times[0]:.1f} s of "
                                 f"{self.times[-1] - self.times[0]:.1f} s")
        if self.player.playing and not self._drawing_for_player:
            self.player.seek(index)  # a drag while playing: carry on from there

    def _player_show(self, index: int) -> None:
        self._drawing_for_player = True
        try:
            self.frame.value = index  # observed: draws it
        finally:
            self._drawing_for_player = False
        if self.player.stats is not None:
            self.rate_label.value = describe_rate(self.player.stats,
                                                  speed=float(self.speed.value))

    def _player_end(self) -> None:
        self.play_button.value = False

    def _on_play_button(self, change: dict[str, Any]) -> None:
        self.play_button.icon = "pause" if change["new"] else "play"
        self.play_button.description = "pause" if change["new"] else "play"
        if change["new"] and not self.player.playing:
            start = 0 if self.frame.value >= len(self.times) - 1 else int(self.frame.value)
            self.player.start(frame=start, speed=float(self.speed.value))
        elif not change["new"] and self.player.playing:
            self.player.stop()

    def _on_speed(self, change: dict[str, Any]) -> None:
        if self.player.playing:
            self.player.set_speed(float(change["new"]))

    def save_replay(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Write the run as a self-contained HTML animation (Meshcat's export), atomically.

        The last state at each tick of `SAVED_REPLAY_FPS` is kept (the run's last always), keyed
        at its own time, every arm and object as recorded.

        Returns:
            The file written, or None (the reason is in the message).
        """
        return save_replay_file(
            self.scene, self.save_path.value if path is None else path, times=self.times,
            qpos_at=lambda i: self.states[i], message=self.message, note=self.save_note)

    def close(self) -> None:
        """Stop a playback."""
        self.player.stop()
