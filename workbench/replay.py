"""Replay viewer: a JACO trajectory, and the objects it moves, in Meshcat with play / pause /
scrub / playback speed.

Beside the 3-D view the latent trajectories (HLS and RLS) are drawn with the current frame
marked; without latents the joint angles over time are drawn instead. Playback keeps time by
the kernel's clock (`workbench.playback`): frames that cannot be drawn in time are dropped and
the real rate is shown. With object poses (``objects``: per object a (T, 7) track of position
and quaternion, as the tray scenario records them) the cups and the bowl move too; objects
carry labels. A live mode follows a running runtime's ``jaco/state`` stream instead.
"""

from __future__ import annotations

import html
import os
import re
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import ipywidgets as widgets
import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.atomic import atomic_write_text
from workbench._messages import MessageArea
from workbench.meshcat_scene import MeshcatScene, new_visualizer, stop_visualizer
from workbench.playback import Player, describe_rate
from workbench.plot_view import LEGEND_FONT, PlotView

__all__ = ["OBJECT_LABELS", "PLAYBACK_SPEEDS", "SAVED_REPLAY_FPS", "PlaybackControls",
           "ReplayViewer", "check_object_tracks", "frames_per_tick", "playback_controls",
           "save_controls", "save_replay_file"]

PLAYBACK_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
OBJECT_LABELS = {"cup_1": "cup 1", "cup_2": "cup 2", "bowl": "bowl", "tray": "tray"}
# While playing, the latent plot (about 50 ms a render) is refreshed at most this often.
_PLOT_PERIOD_S = 0.25
# Live states arrive at 100 Hz; drawing a third of them is plenty for the eye.
_LIVE_PERIOD_S = 0.03
VIEW_WIDTH, VIEW_HEIGHT = 560, 420
PLOT_WIDTH, PLOT_HEIGHT = 480, 300
# A saved replay's animation rate: enough for the eye, and the page stays a few MB.
SAVED_REPLAY_FPS = 25.0


class PlaybackControls(NamedTuple):
    """A replay's play button, frame and speed sliders and time label."""

    play_button: widgets.ToggleButton
    frame: widgets.IntSlider
    speed: widgets.SelectionSlider
    time_label: widgets.HTML


def frames_per_tick(elapsed: Float[np.ndarray, " T"], *, fps: float) -> np.ndarray:
    """The frames a saved animation keeps: the last frame at each tick of a ``fps`` clock.

    Args:
        elapsed: each frame's time from the start (s, non-decreasing).
        fps: the animation clock's ticks per second.

    Returns:
        Increasing frame indices, the replay's last frame always among them.
    """
    ticks = np.rint(np.asarray(elapsed, dtype=np.float64) * fps).astype(int)
    _, last_at_tick = np.unique(ticks[::-1], return_index=True)
    return np.sort(len(ticks) - 1 - last_at_tick)


def save_controls(path: str | os.PathLike[str]) -> tuple[widgets.Text, widgets.Button,
                                                        widgets.HTML]:
    """The "save replay" row's widgets: the file's name (``path`` at first), the button, the
    note that says what was written."""
    box = widgets.Text(value=str(path), description="replay file",
                       layout=widgets.Layout(width="auto", min_width="300px"))
    button = widgets.Button(description="save replay", icon="download",
                            tooltip="write a self-contained HTML animation",
                            layout=widgets.Layout(width="auto", min_width="120px"))
    return box, button, widgets.HTML(value="")


def save_replay_file(scene: MeshcatScene, path: str | os.PathLike[str], *,
                     times: Float[np.ndarray, " T"], qpos_at: Callable[[int], np.ndarray],
                     message: MessageArea, note: widgets.HTML) -> Path | None:
    """Write a replay as a self-contained HTML animation (Meshcat's export), atomically, and
    say so: "saved N frames (D s) to PATH" in ``note``, or the reason in ``message``.

    Args:
        scene: the replay's scene (its model's qpos are the frames).
        path: the file to write (.html or .htm).
        times: every frame's time (s, increasing).
        qpos_at: frame index -> that frame's full qpos.
        message: where a refusal or a failed write is said (cleared on success).
        note: the save row's note.

    Returns:
        The file written, or None.
    """
    target = Path(str(path).strip())
    if not str(path).strip() or target.suffix.lower() not in (".html", ".htm"):
        message.show(f"replay file: {str(path).strip()!r} is not an .html file name")
        return None
    elapsed = np.asarray(times, dtype=np.float64) - float(times[0])
    picks = frames_per_tick(elapsed, fps=SAVED_REPLAY_FPS)
    try:
        page = scene.animation_html(np.array([qpos_at(int(i)) for i in picks]),
                                    times=elapsed[picks], fps=SAVED_REPLAY_FPS)
        written = atomic_write_text(target, page)
    except (OSError, ValueError) as exc:
        message.show(f"save replay: {exc}")
        return None
    note.value = html.escape(f"saved {len(picks)} frames ({elapsed[-1]:.1f} s) to {written}")
    message.clear()
    return written


def playback_controls(*, frames: int) -> PlaybackControls:
    """The controls of a replay of ``frames`` frames, with minimum widths: a narrow column
    wraps their row, never squeezes a control below its label."""
    return PlaybackControls(
        play_button=widgets.ToggleButton(value=False, description="play", icon="play",
                                         tooltip="play / pause",
                                         layout=widgets.Layout(width="90px", flex="0 0 auto")),
        frame=widgets.IntSlider(value=0, min=0, max=max(1, frames - 1), description="frame",
                                continuous_update=True,
                                layout=widgets.Layout(width="auto", min_width="260px",
                                                      flex="1 1 260px")),
        speed=widgets.SelectionSlider(options=[(f"{s:g}x", s) for s in PLAYBACK_SPEEDS],
                                      value=1.0, description="speed",
                                      layout=widgets.Layout(width="auto", min_width="240px",
                                                            flex="0 0 240px")),
        time_label=widgets.HTML(value="", layout=widgets.Layout(min_width="150px",
                                                                flex="0 0 auto")))


def _check_trajectory(times: np.ndarray, joints: np.ndarray) -> None:
    if times.ndim != 1 or len(times) < 2:
        raise ValueError(f"times: shape {times.shape} is not (T,) with T >= 2")
    if joints.shape != (len(times), 6):
        raise ValueError(f"joints: shape {joints.shape} is not ({len(times)}, 6)")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(joints))):
        raise ValueError("times/joints: contain NaN or inf")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times: not strictly increasing")


def check_object_tracks(objects: Mapping[str, Any] | None, frames: int,
                        known: Mapping[str, int]) -> dict[str, np.ndarray]:
    """Object tracks as float arrays, each (frames, 7): x, y, z, qw, qx, qy, qz.

    Raises:
        ValueError: an object the model does not have, a wrong shape, NaN, or a zero quaternion.
    """
    out: dict[str, np.ndarray] = {}
    for name, track in (objects or {}).items():
        if name not in known:
            raise ValueError(f"objects: {name!r} is not one of {', '.join(sorted(known))}")
        array = np.asarray(track, dtype=np.float64)
        if array.shape != (frames, 7):
            raise ValueError(f"objects[{name!r}]: shape {array.shape} is not ({frames}, 7)")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"objects[{name!r}]: contains NaN or inf")
        norms = np.linalg.norm(array[:, 3:], axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"objects[{name!r}]: a quaternion is zero")
        array[:, 3:] /= norms[:, None]
        out[name] = array
    return out


class ReplayViewer:
    """A reproduced (or recorded) JACO trajectory replayed in Meshcat.

    Args:
        times: frame times in s, strictly increasing (T,).
        joints: arm joint angles in rad (T, 6).
        hls: human latent trajectory (T, 2), optional.
        rls: robot latent trajectory (T, 2), optional.
        fingers: finger closure in rad, (T,) or (T, 3); open fingers when None.
        objects: per object name (``cup_1``, ``cup_2``, ``bowl``) its (T, 7) pose track
            (position m, quaternion w x y z); objects without one stay where ``base_objects``
            or the model puts them.
        base_objects: per object a fixed (7,) pose (e.g. a cup moved by hand), optional.
        model: the MuJoCo model; default `build_jaco_model(scene=True)`.
        visualizer: a Meshcat Visualizer; default a new one of its own (its server stops with
            `close()` or when the kernel exits), so two viewers never move each other's arm.
        static_view: embed a static snapshot instead of the live viewer iframe (for pages
            rendered away from the kernel's machine).
        title: a line above the viewer.
        labels: float a label above each object (and the tray).
        show_plot: draw the latent (or joint) plot beside the view.
        view_size: the Meshcat view's (width, height) in px.
        clock: the monotonic clock playback keeps time by (tests pass their own).
        save_to: the file "save replay" writes (a self-contained HTML animation); default
            ``out/replay_<title>.html`` (notebooks/out/ when run from a notebook).
    """

    def __init__(self, *, times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"],
                 hls: Float[np.ndarray, "T 2"] | None = None,
                 rls: Float[np.ndarray, "T 2"] | None = None,
                 fingers: Float[np.ndarray, "T ..."] | None = None,
                 objects: Mapping[str, Float[np.ndarray, "T 7"]] | None = None,
                 base_objects: Mapping[str, Float[np.ndarray, "7"]] | None = None,
                 model: mujoco.MjModel | None = None, visualizer: Any = None,
                 static_view: bool = False, title: str = "", labels: bool = True,
                 show_plot: bool = True, view_size: tuple[int, int] = (VIEW_WIDTH, VIEW_HEIGHT),
                 clock: Callable[[], float] = time.monotonic,
                 save_to: str | os.PathLike[str] | None = None) -> None:
        from imfo_runtime.robot import build_jaco_model, jaco_indices

        self.model = model if model is not None else build_jaco_model(scene=True)
        self.indices = jaco_indices(self.model)
        self._owns_visualizer = visualizer is None
        self.scene = MeshcatScene(self.model,
                                  visualizer=new_visualizer() if visualizer is None else visualizer)
        if labels:
            self.scene.label_bodies({name: text for name, text in OBJECT_LABELS.items()
                                     if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                          name) >= 0})
        self.message = MessageArea()
        self._lock = threading.Lock()
        self._clock = clock
        self._live: Any = None
        self._last_live_draw = 0.0
        self.live_states = 0
        self.plot_renders = 0
        self.plotted_frame = -1
        self._last_plot = 0.0
        self._base_qpos = np.array(self.model.qpos0, dtype=np.float64)
        self.objects: dict[str, np.ndarray] = {}
        self.player: Player | None = None
        self._player_thread: threading.Thread | None = None
        self._show_plot = show_plot
        self._view_height = int(view_size[1])

        # Fixed minimum widths: in a narrow column the row wraps instead of squeezing the
        # button to "p..." and the sliders to nothing.
        self.play_button, self.frame, self.speed, self.time_label = playback_controls(frames=2)
        self.repeat = widgets.Checkbox(value=False, description="repeat", indent=False,
                                       layout=widgets.Layout(width="80px", flex="0 0 auto"))
        self.rate_label = widgets.HTML(value="")
        self.scene_note = widgets.HTML(value="")
        self.mode = widgets.ToggleButtons(options=["replay", "live"], value="replay",
                                          description="mode")
        stem = re.sub(r"[^A-Za-z0-9]+", "_", title).strip("_")[:60] or "replay"
        self.save_path, self.save_button, self.save_note = save_controls(
            save_to or Path("out") / f"replay_{stem}.html")
        self.plot_view = PlotView(width=PLOT_WIDTH, height=PLOT_HEIGHT,
                                  placeholder="the latent paths appear here",
                                  name="replay")
        self.view = widgets.HTML(value=self.scene.iframe_html(height=self._view_height,
                                                               static=False),
                                 layout=widgets.Layout(width=f"{int(view_size[0])}px",
                                                       height=f"{self._view_height}px",
                                                       flex="0 0 auto", overflow="hidden"))
        self._static_view = static_view
        self.header = widgets.HTML(value=f"<b>{title}</b>" if title else "")
        self.widget = widgets.VBox([
            self.header,
            widgets.HBox([self.view, self.plot_view.widget] if show_plot else [self.view],
                         layout=widgets.Layout(align_items="flex-start", overflow="visible",
                                               flex_flow="row wrap")),
            widgets.HBox([self.play_button, self.repeat, self.frame, self.speed, self.time_label],
                         layout=widgets.Layout(align_items="center", flex_flow="row wrap",
                                               max_width=f"{max(int(view_size[0]), 560)}px")),
            self.rate_label,
            self.scene_note,
            self.mode,
            widgets.HBox([self.save_path, self.save_button, self.save_note],
                         layout=widgets.Layout(flex_flow="row wrap", align_items="center")),
            self.message.widget,
        ])

        self.widget.add_class("imfo-replay")
        self._markers: list[Any] = []
        self.frame.observe(self._on_frame, names="value")
        self.speed.observe(self._on_speed, names="value")
        self.play_button.observe(self._on_play_button, names="value")
        self.mode.observe(self._on_mode, names="value")
        self.save_button.on_click(lambda _b: self.save_replay())
        self.load(times=times, joints=joints, hls=hls, rls=rls, fingers=fingers, objects=objects,
                  base_objects=base_objects)

    @classmethod
    def from_reproduction(cls, reproduction: Any, **kwargs: Any) -> ReplayViewer:
        """A viewer for a `Reproduction` (times, joints, hls, rls) from `reproduce`."""
        return cls(times=np.asarray(reproduction.times), joints=np.asarray(reproduction.joints),
                   hls=np.asarray(reproduction.hls), rls=np.asarray(reproduction.rls), **kwargs)

    @property
    def plot(self) -> Any:
        """The plot's image widget (its ``value`` is the PNG shown)."""
        return self.plot_view.image

    # -- trajectory -------------------------------------------------------------------------

    def load(self, *, times: Float[np.ndarray, " T"], joints: Float[np.ndarray, "T 6"],
             hls: Float[np.ndarray, "T 2"] | None = None,
             rls: Float[np.ndarray, "T 2"] | None = None,
             fingers: Float[np.ndarray, "T ..."] | None = None,
             objects: Mapping[str, Float[np.ndarray, "T 7"]] | None = None,
             base_objects: Mapping[str, Float[np.ndarray, "7"]] | None = None,
             note: str = "") -> None:
        """Replace the replayed trajectory (frame 0 is shown; a playback stops).

        Args:
            base_objects: fixed object poses to show; None keeps the ones shown now (an object
                moved by hand stays where it was moved).
            note: a line under the viewer about what the recording holds (e.g. that it has
                no object poses).
        """
        times = np.asarray(times, dtype=np.float64)
        joints = np.asarray(joints, dtype=np.float64)
        _check_trajectory(times, joints)
        for name, latent in (("hls", hls), ("rls", rls)):
            if latent is not None and np.shape(latent) != (len(times), 2):
                raise ValueError(f"{name}: shape {np.shape(latent)} is not ({len(times)}, 2)")
        tracks = check_object_tracks(objects, len(times), self.indices.object_qpos)
        fixed = check_object_tracks({k: np.asarray(v, dtype=float)[None, :]
                                     for k, v in (base_objects or {}).items()}, 1,
                                    self.indices.object_qpos)
        self._stop_playing()
        self.times, self.joints = times, joints
        self.hls = None if hls is None else np.asarray(hls, dtype=np.float64)
        self.rls = None if rls is None else np.asarray(rls, dtype=np.float64)
        self.fingers = self._finger_track(fingers, len(times))
        self.objects = tracks
        if base_objects is not None:
            self._base_qpos = np.array(self.model.qpos0, dtype=np.float64)
        for name, pose in fixed.items():
            adr = self.indices.object_qpos[name]
            self._base_qpos[adr:adr + 7] = pose[0]
        self.player = Player(times, show=self._player_show, on_end=self._player_end,
                             clock=self._clock)
        self.scene_note.value = f"<i>{note}</i>" if note else ""
        self.rate_label.value = ""
        self._build_plot()
        self.frame.max = len(times) - 1
        if self.frame.value != 0:
            self.frame.value = 0  # fires _on_frame
        else:
            self._show_frame(0, plot=True)
        if self._static_view:
            self.view.value = self.scene.iframe_html(height=self._view_height, static=True)

    def save_replay(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Write the replay as a self-contained HTML animation (Meshcat's export), atomically.

        One frame per tick of `SAVED_REPLAY_FPS` (the last frame always), each keyed at its own
        time; the objects where they are in the replay (tracked or placed).

        Returns:
            The file written, or None (the reason is in the message).
        """
        return save_replay_file(
            self.scene, self.save_path.value if path is None else path, times=self.times,
            qpos_at=lambda i: self.qpos_at(self.joints[i], self.fingers[i], i),
            message=self.message, note=self.save_note)

    def place_objects(self, poses: Mapping[str, Float[np.ndarray, "7"]]) -> None:
        """Put objects without a track at fixed poses (x, y, z, qw, qx, qy, qz) and redraw."""
        fixed = check_object_tracks({k: np.asarray(v, dtype=float)[None, :]
                                     for k, v in poses.items()}, 1, self.indices.object_qpos)
        for name, pose in fixed.items():
            adr = self.indices.object_qpos[name]
            self._base_qpos[adr:adr + 7] = pose[0]
        if self.mode.value == "replay":
            self._show_frame(int(self.frame.value), plot=False)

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

    def qpos_at(self, q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"],
                frame: int | None = None) -> np.ndarray:
        """The full model qpos with the arm at ``q``, the fingers at ``fingers`` and, for a
        recorded ``frame``, every tracked object where it was then."""
        qpos = self._base_qpos.copy()
        qpos[self.indices.arm_qpos] = q
        qpos[self.indices.finger_qpos] = fingers
        if frame is not None:
            for name, track in self.objects.items():
                adr = self.indices.object_qpos[name]
                qpos[adr:adr + 7] = track[frame]
        return qpos

    # -- playback ---------------------------------------------------------------------------

    def start_playing(self, *, background: bool = True) -> None:
        """Play from the frame shown (from the start when at the end)."""
        if self.player is None or self.mode.value != "replay":
            return
        start = int(self.frame.value)
        if start >= len(self.times) - 1:
            start = 0
            self.frame.value = 0
        self.player.start(frame=start, speed=float(self.speed.value), background=background)
        if not self.play_button.value:
            self.play_button.value = True

    def _stop_playing(self) -> None:
        if self.player is not None:
            self.player.stop()

    def _player_show(self, index: int) -> None:
        self._player_thread = threading.current_thread()
        self.frame.value = index  # _on_frame draws it
        stats = self.player.stats if self.player is not None else None
        if stats is not None:
            self.rate_label.value = describe_rate(stats, speed=float(self.speed.value))

    def _player_end(self) -> None:
        if self.repeat.value and self.mode.value == "replay":
            self.frame.value = 0
            threading.Thread(target=self.start_playing, daemon=True).start()
            return
        self.play_button.value = False

    def _on_play_button(self, change: dict[str, Any]) -> None:
        self.play_button.icon = "pause" if change["new"] else "play"
        self.play_button.description = "pause" if change["new"] else "play"
        if change["new"]:
            if self.player is not None and not self.player.playing:
                self.start_playing()
        else:
            if self.player is not None and self.player.playing:
                self._stop_playing()
            self._render_plot(int(self.frame.value))

    def _on_speed(self, change: dict[str, Any]) -> None:
        if self.player is not None and self.player.playing:
            self.player.set_speed(float(change["new"]))

    # -- widgets ----------------------------------------------------------------------------

    def _on_frame(self, change: dict[str, Any]) -> None:
        if self.mode.value != "replay":
            return
        index = int(change["new"])
        player = self.player
        playing = player is not None and player.playing
        if playing and threading.current_thread() is not getattr(self, "_player_thread", None):
            player.seek(index)  # the user dragged the slider while playing
        due = (not playing or index >= len(self.times) - 1
               or time.monotonic() - self._last_plot >= _PLOT_PERIOD_S)
        self._show_frame(index, plot=due)

    def _show_frame(self, index: int, *, plot: bool) -> None:
        with self._lock:
            self.scene.show(self.qpos_at(self.joints[index], self.fingers[index], index))
        self.time_label.value = (f"t = {self.times[index] - self.times[0]:.2f} s / "
                                 f"{self.times[-1] - self.times[0]:.2f} s")
        if plot:
            self._render_plot(index)

    def _build_plot(self) -> None:
        fig = self.plot_view.figure
        fig.clear()
        self._markers = []
        if self.hls is not None and self.rls is not None:
            for axis, (name, latent) in zip(fig.subplots(1, 2), (("HLS", self.hls),
                                                               ("RLS", self.rls)), strict=True):
                axis.plot(latent[:, 0], latent[:, 1], "-", color="#555555", lw=1.2,
                          label="path")
                axis.plot(latent[0, 0], latent[0, 1], "o", color="#999999", ms=4, label="start")
                (marker,) = axis.plot([latent[0, 0]], [latent[0, 1]], "o", color="#d62728",
                                      ms=8, label="now")
                axis.set_title(name)
                axis.set_xlabel("x1")
                axis.set_ylabel("x2")
                axis.tick_params(labelsize=LEGEND_FONT - 1)
                self._markers.append(("latent", marker, latent))
            fig.axes[0].legend(fontsize=LEGEND_FONT - 1, loc="best")
        else:
            axis = fig.subplots(1, 1)
            t = self.times - self.times[0]
            for j in range(6):
                axis.plot(t, self.joints[:, j], lw=1.0, label=f"joint {j + 1}")
            marker = axis.axvline(0.0, color="#d62728")
            axis.set_xlabel("t [s]")
            axis.set_ylabel("angle [rad]")
            axis.legend(fontsize=LEGEND_FONT - 1, ncol=3, loc="upper center",
                        bbox_to_anchor=(0.5, -0.18), frameon=False)
            self._markers.append(("time", marker, t))
        fig.tight_layout()
        self._last_plot = 0.0

    def _render_plot(self, index: int) -> None:
        if not self._show_plot:
            self.plotted_frame = index
            return
        with self._lock:
            for kind, marker, track in self._markers:
                if kind == "latent":
                    marker.set_data([track[index, 0]], [track[index, 1]])
                else:
                    marker.set_xdata([track[index], track[index]])
            playing = self.player is not None and self.player.playing
            self.plot_view.draw(links=not playing)  # several a second while playing
            self.plotted_frame = index
            self.plot_renders += 1
            self._last_plot = time.monotonic()

    # -- live mode --------------------------------------------------------------------------

    def show_state(self, q: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"] | None = None,
                   *, sim_time: float | None = None,
                   objects: Mapping[str, Any] | None = None) -> None:
        """Draw one live JACO state (joint angles in rad; fingers in rad; object poses when the
        state carries them)."""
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
        qpos = self.qpos_at(q, finger_q)
        try:
            for name, pose in check_object_tracks(
                    {k: np.asarray(v, dtype=float)[None, :] for k, v in (objects or {}).items()},
                    1, self.indices.object_qpos).items():
                adr = self.indices.object_qpos[name]
                qpos[adr:adr + 7] = pose[0]
        except ValueError as exc:
            self.message.show(f"live state: {exc}", level="warning")
        with self._lock:
            self.scene.show(qpos)
        stamp = f"sim t = {sim_time:.2f} s, " if sim_time is not None else ""
        self.time_label.value = f"live: {stamp}{self.live_states} states"

    def follow(self, subscribe: Callable[[Callable[[Any], None]], Any]) -> None:
        """Follow a live state stream.

        Args:
            subscribe: called with a callback taking one `JacoState`-like message (fields
                ``q``, ``fingers``, ``sim_time``, and ``objects`` when it has them); returns a
                handle with ``close()``.
        """
        self.stop_following()
        self._stop_playing()

        def on_state(state: Any) -> None:
            self.show_state(np.asarray(state.q), np.asarray(getattr(state, "fingers", ())),
                            sim_time=getattr(state, "sim_time", None),
                            objects=getattr(state, "objects", None))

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
            self._show_frame(int(self.frame.value), plot=True)
        else:
            self.play_button.value = False
            if self._live is None:
                self.message.show("live mode: no state stream; call follow(...) or "
                                  "follow_runtime(...) first", level="info")

    def close(self) -> None:
        """Stop playing and following, and stop this viewer's own Meshcat server (if any)."""
        self.stop_following()
        self._stop_playing()
        if self._owns_visualizer:
            stop_visualizer(self.scene.visualizer)

    def follow_runtime(self, **connect: Any) -> None:
        """Follow a running runtime's ``jaco/state`` over Zenoh (the runtime's client API)."""
        from workbench._runtime_link import subscribe_states

        with self.message.catching(ValueError, OSError, RuntimeError):
            self.follow(lambda callback: subscribe_states(callback, **connect))
            self.message.show("live: following jaco/state", level="info")
