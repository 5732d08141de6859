"""Replay viewer: a JACO trajectory in Meshcat with play / pause / scrub / playback speed.

Beside the 3-D view the latent trajectories (HLS and RLS) are drawn with the current frame
marked; without latents the joint angles over time are drawn instead. A live mode follows a
running runtime's ``jaco/state`` stream instead of a recorded trajectory.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import ipywidgets as widgets
import mujoco
import numpy as np
from jaxtyping import Float

from workbench._messages import MessageArea
from workbench._plots import new_figure, png_bytes
from workbench.meshcat_scene import MeshcatScene, new_visualizer, stop_visualizer

__all__ = ["PLAYBACK_SPEEDS", "ReplayViewer"]

PLAYBACK_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)
# The browser cannot usefully draw frames faster than this; faster playback skips frames.
_MIN_INTERVAL_MS = 40
# While playing, the latent plot (about 50 ms a render) is refreshed at most this often.
_PLOT_PERIOD_S = 0.25
# Live states arrive at 100 Hz; drawing a third of them is plenty for the eye.
_LIVE_PERIOD_S = 0.03


def _check_trajectory(times: np.ndarray, joints: np.ndarray) -> None:
    if times.ndim != 1 or len(times) < 2:
        raise ValueError(f"times: shape {times.shape} is not (T,) with T >= 2")
    if joints.shape != (len(times), 6):
        raise ValueError(f"joints: shape {joints.shape} is not ({len(times)}, 6)")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(joints))):
        raise ValueError("times/joints: contain NaN or inf")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times: not strictly increasing")


class ReplayViewer:
    """A reproduced (or recorded) JACO trajectory replayed in Meshcat.

    Args:
        times: frame times in s, strictly increasing (T,).
        joints: arm joint angles in rad (T, 6).
        hls: human latent trajectory (T, 2), optional.
        rls: robot latent trajectory (T, 2), optional.
        fingers: finger closure in rad, (T,) or (T, 3); open fingers when None.
        model: the MuJoCo model; default `build_jaco_model(scene=True)`.
        visualizer: a Meshcat Visualizer; default a new one of its own (its server stops with
            `close()` or when the kernel exits), so two viewers never move each other's arm.
        static_view: embed a static snapshot instead of the live viewer iframe (for pages
            rendered away from the kernel's machine).
        title: a line above the viewer.
    """

    def __init__(self, *, times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"],
                 hls: Float[np.ndarray, "T 2"] | None = None,
                 rls: Float[np.ndarray, "T 2"] | None = None,
                 fingers: Float[np.ndarray, "T ..."] | None = None,
                 model: mujoco.MjModel | None = None, visualizer: Any = None,
                 static_view: bool = False, title: str = "") -> None:
        from imfo_runtime.robot import build_jaco_model, jaco_indices

        self.model = model if model is not None else build_jaco_model(scene=True)
        self.indices = jaco_indices(self.model)
        self._owns_visualizer = visualizer is None
        self.scene = MeshcatScene(self.model,
                                  visualizer=new_visualizer() if visualizer is None else visualizer)
        self.message = MessageArea()
        self._lock = threading.Lock()
        self._live: Any = None
        self._last_live_draw = 0.0
        self.live_states = 0
        self.plot_renders = 0
        self.plotted_frame = -1
        self._last_plot = 0.0
        self._base_qpos = np.array(self.model.qpos0, dtype=np.float64)

        self.play = widgets.Play(value=0, min=0, max=1, step=1, interval=100,
                                 description="play", show_repeat=True)
        self.frame = widgets.IntSlider(value=0, min=0, max=1, description="frame",
                                       continuous_update=True,
                                       layout=widgets.Layout(width="360px"))
        widgets.link((self.play, "value"), (self.frame, "value"))
        self.speed = widgets.SelectionSlider(options=[(f"{s:g}x", s) for s in PLAYBACK_SPEEDS],
                                             value=1.0, description="speed")
        self.time_label = widgets.HTML(value="")
        self.mode = widgets.ToggleButtons(options=["replay", "live"], value="replay",
                                          description="mode")
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="520px"))
        self.view = widgets.HTML(value=self.scene.iframe_html(static=False),
                                 layout=widgets.Layout(width="560px"))
        self._static_view = static_view
        header = widgets.HTML(value=f"<b>{title}</b>" if title else "")
        self.widget = widgets.VBox([
            header,
            widgets.HBox([self.view, self.plot]),
            widgets.HBox([self.play, self.frame, self.speed, self.time_label]),
            self.mode,
            self.message.widget,
        ])

        self._figure = new_figure(width=6.5, height=3.0)
        self._markers: list[Any] = []
        self.frame.observe(self._on_frame, names="value")
        self.speed.observe(lambda _change: self._update_timing(), names="value")
        self.play.observe(self._on_playing, names="playing")
        self.mode.observe(self._on_mode, names="value")
        self.load(times=times, joints=joints, hls=hls, rls=rls, fingers=fingers)

    @classmethod
    def from_reproduction(cls, reproduction: Any, **kwargs: Any) -> ReplayViewer:
        """A viewer for a `Reproduction` (times, joints, hls, rls) from `reproduce`."""
        return cls(times=np.asarray(reproduction.times), joints=np.asarray(reproduction.joints),
                   hls=np.asarray(reproduction.hls), rls=np.asarray(reproduction.rls), **kwargs)

    # -- trajectory -------------------------------------------------------------------------

    def load(self, *, times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"],
             hls: Float[np.ndarray, "T 2"] | None = None,
             rls: Float[np.ndarray, "T 2"] | None = None,
             fingers: Float[np.ndarray, "T ..."] | None = None) -> None:
        """Replace the replayed trajectory (frame 0 is shown)."""
        times = np.asarray(times, dtype=np.float64)
        joints = np.asarray(joints, dtype=np.float64)
        _check_trajectory(times, joints)
        for name, latent in (("hls", hls), ("rls", rls)):
            if latent is not None and np.shape(latent) != (len(times), 2):
                raise ValueError(f"{name}: shape {np.shape(latent)} is not ({len(times)}, 2)")
        self.times, self.joints = times, joints
        self.hls = None if hls is None else np.asarray(hls, dtype=np.float64)
        self.rls = None if rls is None else np.asarray(rls, dtype=np.float64)
        self.fingers = self._finger_track(fingers, len(times))
        self._build_plot()
        self.play.max = self.frame.max = len(times) - 1
        self._update_timing()
        if self.frame.value != 0:
            self.frame.value = 0  # fires _on_frame
        else:
            self._show_frame(0, plot=True)
        if self._static_view:
            self.view.value = self.scene.iframe_html(static=True)

    def _finger_track(self, fingers: np.ndarray | None, frames: int) -> np.ndarray:
        from imfo_runtime.robot import FINGER_LOWER

        if fingers is None:
            return np.broadcast_to(np.asarray(FINGER_LOWER, dtype=float) * np.ones(3), (frames, 3))
        fingers = np.asarray(fingers, dtype=np.float64)
        if fingers.shape == (frames,):
            fingers = np.repeat(fingers[:, None], 3, axis=1)
        if fingers.shape != (frames, 3):
            raise ValueError(f"fingers: shape {fingers.shape} is not ({frames},) or ({frames}, 3)")
        return fingers

    def qpos_at(self, q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"]) -> np.ndarray:
        """The full model qpos with the arm at ``q`` and the fingers at ``fingers``."""
        qpos = self._base_qpos.copy()
        qpos[self.indices.arm_qpos] = q
        qpos[self.indices.finger_qpos] = fingers
        return qpos

    # -- widgets ----------------------------------------------------------------------------

    def _update_timing(self) -> None:
        frame_s = float(self.times[-1] - self.times[0]) / (len(self.times) - 1)
        interval = 1000.0 * frame_s / float(self.speed.value)
        step = max(1, math.ceil(_MIN_INTERVAL_MS / interval))
        self.play.step = step
        self.play.interval = max(1, int(round(interval * step)))

    def _on_frame(self, change: dict[str, Any]) -> None:
        if self.mode.value != "replay":
            return
        index = int(change["new"])
        playing = bool(self.play.playing)
        due = (not playing or index >= len(self.times) - 1
               or time.monotonic() - self._last_plot >= _PLOT_PERIOD_S)
        self._show_frame(index, plot=due)

    def _on_playing(self, change: dict[str, Any]) -> None:
        if not change["new"]:
            self._render_plot(int(self.frame.value))

    def _show_frame(self, index: int, *, plot: bool) -> None:
        self.scene.show(self.qpos_at(self.joints[index], self.fingers[index]))
        self.time_label.value = (f"t = {self.times[index] - self.times[0]:.2f} s / "
                                 f"{self.times[-1] - self.times[0]:.2f} s")
        if plot:
            self._render_plot(index)

    def _build_plot(self) -> None:
        fig = self._figure
        fig.clear()
        self._markers = []
        if self.hls is not None and self.rls is not None:
            for axis, (name, latent) in zip(fig.subplots(1, 2), (("HLS", self.hls),
                                                               ("RLS", self.rls)), strict=True):
                axis.plot(latent[:, 0], latent[:, 1], "-", color="#555555", lw=1.2)
                axis.plot(latent[0, 0], latent[0, 1], "o", color="#999999", ms=4)
                (marker,) = axis.plot([latent[0, 0]], [latent[0, 1]], "o", color="#d62728", ms=8)
                axis.set_title(name)
                axis.set_xlabel("x1")
                axis.set_ylabel("x2")
                self._markers.append(("latent", marker, latent))
        else:
            axis = fig.subplots(1, 1)
            t = self.times - self.times[0]
            for j in range(6):
                axis.plot(t, self.joints[:, j], lw=1.0, label=f"joint_{j + 1}")
            marker = axis.axvline(0.0, color="#d62728")
            axis.set_xlabel("t [s]")
            axis.set_ylabel("angle [rad]")
            axis.legend(fontsize=6, ncol=3)
            self._markers.append(("time", marker, t))
        fig.tight_layout()
        self._last_plot = 0.0

    def _render_plot(self, index: int) -> None:
        with self._lock:
            for kind, marker, track in self._markers:
                if kind == "latent":
                    marker.set_data([track[index, 0]], [track[index, 1]])
                else:
                    marker.set_xdata([track[index], track[index]])
            self.plot.value = png_bytes(self._figure)
            self.plotted_frame = index
            self.plot_renders += 1
            self._last_plot = time.monotonic()

    # -- live mode --------------------------------------------------------------------------

    def show_state(self, q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"] | None = None,
                   *, sim_time: float | None = None) -> None:
        """Draw one live JACO state (joint angles in rad; fingers in rad)."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            self.message.show(f"live state: q {np.shape(q)} is not 6 finite angles", level="warning")
            return
        finger_q = self.fingers[0] if fingers is None or len(fingers) != 3 else np.asarray(fingers)
        self.live_states += 1
        now = time.monotonic()
        if now - self._last_live_draw < _LIVE_PERIOD_S:
            return
        self._last_live_draw = now
        self.scene.show(self.qpos_at(q, finger_q))
        stamp = f"sim t = {sim_time:.2f} s, " if sim_time is not None else ""
        self.time_label.value = f"live: {stamp}{self.live_states} states"

    def follow(self, subscribe: Callable[[Callable[[Any], None]], Any]) -> None:
        """Follow a live state stream.

        Args:
            subscribe: called with a callback taking one `JacoState`-like message (fields
                ``q``, ``fingers``, ``sim_time``); returns a handle with ``close()``.
        """
        self.stop_following()

        def on_state(state: Any) -> None:
            self.show_state(np.asarray(state.q), np.asarray(getattr(state, "fingers", ())),
                            sim_time=getattr(state, "sim_time", None))

        self._live = subscribe(on_state)
        if self.mode.value != "live":
            self.mode.value = "live"

    def stop_following(self) -> None:
        """Stop the live stream (if any) and go back to replay."""
        live, self._live = self._live, None
        if live is not None:
            live.close()

    def _on_mode(self, change: dict[str, Any]) -> None:
        if change["new"] == "replay":
            self.stop_following()
            self.play.playing = False
            self._show_frame(int(self.frame.value), plot=True)
        elif self._live is None:
            self.message.show("live mode: no state stream; call follow(...) or "
                              "follow_runtime(...) first", level="info")

    def close(self) -> None:
        """Stop following and stop this viewer's own Meshcat server (if it started one)."""
        self.stop_following()
        self.play.playing = False
        if self._owns_visualizer:
            stop_visualizer(self.scene.visualizer)

    def follow_runtime(self, **connect: Any) -> None:
        """Follow a running runtime's ``jaco/state`` over Zenoh (the runtime's client API)."""
        from workbench._runtime_link import subscribe_states

        with self.message.catching(ValueError, OSError, RuntimeError):
            self.follow(lambda callback: subscribe_states(callback, **connect))
            self.message.show("live: following jaco/state", level="info")
