"""Importing a motion-capture recording in the notebook: calibrate, segment, import, train, replay.

What is here only wires widgets and plots to :mod:`imfo_runtime.demos` (``read_bvh``,
``place_in_robot_frame``, ``segment_actions``, ``import_recording``) and
:mod:`imfo_runtime.learning`:

- :func:`synthetic_recording_file`: a continuous BVH written from the project's own human model
  (generated reach, grasp and place at a person's pace, joined by pauses, the person walking and
  turning in the mocap world). It is **synthetic**, not a real person: a stand-in until a real
  recording is given.
- :class:`CalibrationWidget`: sliders for where the person sits relative to the JACO (right
  shoulder x / y / z in the JACO base frame, facing angle, height offset); every change
  re-places the recording and redraws the hand paths over the table in 3-D (matplotlib: a
  still picture of the whole path, not an animated scene).
- :class:`SegmentationWidget`: the wrist speed with the threshold line and the cut movements
  shaded; the threshold slider re-segments.
- :func:`import_table`, :func:`train_on_import`, :func:`reproduce_imported`: the import report
  as a table, a small model trained on the imported demonstrations, and one imported action
  reproduced with the default method (``reproduce``'s default shaping) for the Meshcat replay
  (:class:`workbench.replay.ReplayViewer`).
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np

from imfo_runtime.demos.placement import Calibration, place_in_robot_frame
from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.segment import Segment, segment_actions, wrist_speed
from imfo_runtime.errors import InputError
from workbench._messages import MessageArea
from workbench._plots import new_figure, png_bytes

__all__ = [
    "IMPORT_TRAIN_SETTINGS",
    "SYNTHETIC_SEQUENCE",
    "CalibrationField",
    "CalibrationWidget",
    "SegmentationWidget",
    "calibration_fields",
    "facing_angle",
    "facing_direction",
    "import_table",
    "recording_facts",
    "reproduce_imported",
    "synthetic_recording_file",
    "synthetic_tracks",
    "train_on_import",
]

SYNTHETIC_SEQUENCE = (("reach", 5.5), ("grasp", 5.2), ("place", 6.0))
"""(kind, generator duration s) of the actions :func:`synthetic_recording_file` joins."""
_FRAME_RATE = 100.0
_SHOULDER_WIDTH = 0.36
_PELVIS_FROM_SHOULDER = np.array([-0.18, -0.05, -0.50])  # robot frame, from the right shoulder
_ROLES = ("shoulder", "elbow", "wrist", "pelvis", "left_shoulder")


# -- a synthetic continuous recording ------------------------------------------------------------


def synthetic_tracks(*, target: str = "cup_2", seed: int = 0, speedup: float = 2.5,
                     pause: float = 1.0, lead: float = 0.8, noise: float = 2e-4,
                     walk: bool = True,
                     sequence: Sequence[tuple[str, float]] = SYNTHETIC_SEQUENCE,
                     ) -> tuple[dict[str, np.ndarray], float, list[tuple[float, float]]]:
    """Joint-centre tracks of generated actions played one after another (metres, z up).

    Each generated action (:func:`~imfo_runtime.demos.synth.synthesize_action`) is played
    ``speedup`` times faster than the generator's duration (a person's pace), pauses blend the
    joint centres from one action's end to the next one's start (minimum jerk), Gaussian noise of
    ``noise`` m is added, and with ``walk`` every frame is moved rigidly by a drifting yaw and
    translation (the person walking and turning in the mocap world; placement takes it out).

    Returns:
        ``(tracks, frame_time, truth)``: role -> (T, 3), seconds per frame, and the true
        (start, stop) time of every action.
    """
    from scipy.interpolate import CubicSpline

    from imfo_runtime.demos.synth import synthesize_action
    from imfo_runtime.robot.human import minimum_jerk_phase

    if isinstance(speedup, bool) or not isinstance(speedup, int | float) or not 0.5 <= speedup <= 5:
        raise InputError(f"synthetic recording: field 'speedup' value {speedup!r} is not in [0.5, 5]")
    actions = [synthesize_action(kind=kind, target=target, duration=duration, seed=seed + i)
               for i, (kind, duration) in enumerate(sequence)]
    pieces: list[np.ndarray] = []
    truth: list[tuple[float, float]] = []
    clock = 0.0

    def hold(start: np.ndarray, end: np.ndarray, seconds: float) -> None:
        nonlocal clock
        n = int(round(seconds * _FRAME_RATE))
        phase = minimum_jerk_phase(np.arange(n) / n)[:, None]
        pieces.append(start + phase * (end - start))
        clock += n / _FRAME_RATE

    previous = np.asarray(actions[0].has)[0, :9]
    for action in actions:
        has = np.asarray(action.has)
        hold(previous, has[0, :9], lead if not truth else pause)
        span = action.duration / speedup
        n = int(round(span * _FRAME_RATE))
        spline = CubicSpline(has[:, 10] / speedup, has[:, :9], axis=0)
        pieces.append(spline(np.linspace(0.0, span, n + 1)[:-1]))
        truth.append((clock, clock + span))
        clock += n / _FRAME_RATE
        previous = has[-1, :9]
    hold(previous, previous, lead)
    pieces.append(previous[None])
    arm = np.vstack(pieces)
    arm = arm + np.random.default_rng(seed).normal(0.0, noise, arm.shape)
    shoulder = arm[:, 0:3]
    tracks = {"shoulder": shoulder, "elbow": arm[:, 3:6], "wrist": arm[:, 6:9],
              "pelvis": np.tile(shoulder.mean(axis=0) + _PELVIS_FROM_SHOULDER, (len(arm), 1)),
              "left_shoulder": shoulder - np.array([_SHOULDER_WIDTH, 0.0, 0.0])}
    if walk:
        tracks = _walk_and_turn(tracks, seed=seed)
    return tracks, 1.0 / _FRAME_RATE, truth


def _walk_and_turn(tracks: dict[str, np.ndarray], *, seed: int) -> dict[str, np.ndarray]:
    """Every frame moved rigidly by its own yaw and translation (a walking, turning person)."""
    rng = np.random.default_rng(seed + 1)
    frames = len(tracks["pelvis"])
    times = np.arange(frames) / _FRAME_RATE
    span = float(times[-1])
    angles = 0.4 + 1.2 * np.sin(2 * np.pi * times / span) + 0.3 * times / span
    walk = np.stack([1.5 + 0.8 * times / span, -2.0 + 0.5 * np.sin(np.pi * times / span),
                     0.02 * np.sin(4 * np.pi * times / span)], axis=1) + rng.normal(0, 1e-3, 3)
    cos, sin = np.cos(angles), np.sin(angles)
    rotations = np.zeros((frames, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1] = cos, -sin
    rotations[:, 1, 0], rotations[:, 1, 1] = sin, cos
    rotations[:, 2, 2] = 1.0
    centre = tracks["pelvis"][0]
    return {role: np.einsum("tij,tj->ti", rotations, track - centre) + walk
            for role, track in tracks.items()}


def synthetic_recording_file(path: str | os.PathLike[str], *, seed: int = 0, walk: bool = True,
                             target: str = "cup_2", speedup: float = 2.5, units: str = "cm",
                             up_axis: str = "y") -> Path:
    """Write a continuous BVH from the project's human model (synthetic, not a real person).

    Reach, grasp and place of ``target`` (:data:`SYNTHETIC_SEQUENCE`) at ``speedup`` times the
    generator's pace, joined by pauses, the person walking and turning when ``walk``
    (:func:`synthetic_tracks`), written by :func:`~imfo_runtime.demos.bvh.write_bvh` at 100 Hz
    in ``units`` with ``up_axis`` up (BVH's usual cm, y up).

    Returns:
        The path written (its folder is created).
    """
    from imfo_runtime.demos.bvh import write_bvh

    tracks, frame_time, _truth = synthetic_tracks(target=target, seed=seed, speedup=speedup,
                                                  walk=walk)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_bvh(path, **tracks, frame_time=frame_time, units=units, up_axis=up_axis)


def recording_facts(recording: ArmRecording) -> dict[str, Any]:
    """What the reader found: file, units, up axis, frame rate, frames, duration, joints used."""
    return {"source": recording.source, "units": recording.units, "up_axis": recording.up_axis,
            "frame_rate": float(recording.frame_rate), "frames": recording.frames,
            "duration_s": float(recording.times[-1] - recording.times[0]),
            "joint_names": dict(recording.joint_names)}


# -- calibration ---------------------------------------------------------------------------------


class CalibrationField(NamedTuple):
    """One calibration value: its label, allowed range and step."""

    name: str
    label: str
    low: float
    high: float
    step: float


def calibration_fields(default: Calibration | None = None) -> tuple[CalibrationField, ...]:
    """The sliders' fields and ranges: the shoulder +/- 0.5 m (z 0-0.9 m) around ``default``."""
    shoulder = np.asarray((default or Calibration()).shoulder, dtype=np.float64)

    def around(value: float, half: float) -> tuple[float, float]:
        return round(value - half, 2), round(value + half, 2)

    return (CalibrationField("x", "shoulder x [m]", *around(shoulder[0], 0.5), 0.01),
            CalibrationField("y", "shoulder y [m]", *around(shoulder[1], 0.5), 0.01),
            CalibrationField("z", "shoulder z [m]", 0.0, 0.9, 0.01),
            CalibrationField("facing", "facing [deg]", -180.0, 180.0, 1.0),
            CalibrationField("height", "height offset [m]", -0.3, 0.3, 0.01))


def facing_angle(forward: Sequence[float]) -> float:
    """Facing angle (deg, counter-clockwise seen from above) from +y (0: facing the JACO)."""
    return math.degrees(math.atan2(-float(forward[0]), float(forward[1])))


def facing_direction(angle_deg: float) -> np.ndarray:
    """The horizontal unit facing direction of :func:`facing_angle` ``angle_deg``."""
    angle = math.radians(angle_deg)
    return np.array([-math.sin(angle), math.cos(angle), 0.0])


class CalibrationWidget:
    """Where the person sits relative to the JACO, with the placed hand path over the table.

    Each field has a slider and a box to type in; a value outside the field's range (or not a
    number) is refused with a one-line message naming the field, the value and the range, and
    the calibration keeps its last good value. Every accepted change re-places the recording
    (:func:`~imfo_runtime.demos.placement.place_in_robot_frame`) and redraws the 3-D plot.

    Args:
        recording: the recording as read (the file's world frame).
        calibration: the start (default :class:`Calibration` (): the generator's demonstrator).
    """

    def __init__(self, recording: ArmRecording, *, calibration: Calibration | None = None) -> None:
        start = calibration or Calibration()
        self.recording = recording
        self.message = MessageArea()
        self.fields = {f.name: f for f in calibration_fields()}
        values = {"x": float(start.shoulder[0]), "y": float(start.shoulder[1]),
                  "z": float(start.shoulder[2]), "facing": facing_angle(start.forward),
                  "height": float(start.height_offset)}
        self._values = dict(values)
        self.sliders: dict[str, widgets.FloatSlider] = {}
        self.boxes: dict[str, widgets.FloatText] = {}
        rows = []
        clipped = []
        for name, field in self.fields.items():
            value = float(np.clip(values[name], field.low, field.high))
            if value != values[name]:
                clipped.append(f"{field.label} {values[name]:g} -> {value:g}")
            self._values[name] = value
            self.sliders[name] = widgets.FloatSlider(
                value=value, min=field.low, max=field.high, step=field.step,
                description=field.label, readout=False, continuous_update=False,
                style={"description_width": "130px"}, layout=widgets.Layout(width="360px"))
            self.boxes[name] = widgets.FloatText(value=value, step=field.step,
                                                 layout=widgets.Layout(width="90px"))
            rows.append(widgets.HBox([self.sliders[name], self.boxes[name]]))
            self.sliders[name].observe(self._slider_changed(name), names="value")
            self.boxes[name].observe(self._box_changed(name), names="value")
        self.summary = widgets.HTML()
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="560px"))
        self.widget = widgets.VBox([widgets.HBox([widgets.VBox([*rows, self.summary]), self.plot]),
                                    self.message.widget])
        self.redraws = 0
        self._figure = new_figure(width=7.0, height=5.0)
        self.placed = place_in_robot_frame(recording, calibration=self.calibration)
        self._draw()
        if clipped:
            self.message.show("calibration: start outside the sliders' ranges, clipped: "
                              + "; ".join(clipped), level="warning")

    @property
    def calibration(self) -> Calibration:
        """The current :class:`Calibration` (the last accepted values)."""
        v = self._values
        return Calibration(shoulder=np.array([v["x"], v["y"], v["z"]]),
                           forward=facing_direction(v["facing"]), height_offset=float(v["height"]))

    def set(self, **values: float) -> bool:
        """Set fields by name (x, y, z, facing, height) as if typed; False if one was refused."""
        for name, value in values.items():
            if name not in self.fields:
                self.message.show(f"calibration: no field {name!r} (one of "
                                  f"{', '.join(self.fields)})")
                return False
            self.boxes[name].value = value
            if self.message.level == "error":
                return False
        return True

    def _slider_changed(self, name: str) -> Any:
        def changed(change: dict[str, Any]) -> None:
            if self.boxes[name].value != change["new"]:
                self.boxes[name].value = change["new"]  # accepts and applies it
            else:
                self._accept(name, float(change["new"]))
        return changed

    def _box_changed(self, name: str) -> Any:
        def changed(change: dict[str, Any]) -> None:
            field = self.fields[name]
            value = change["new"]
            if not isinstance(value, int | float) or not math.isfinite(value) or \
                    not field.low <= value <= field.high:
                self.message.show(f"{field.label}: value {value!r} is not in the allowed range "
                                  f"[{field.low:g}, {field.high:g}]; kept {self._values[name]:g}")
                return
            if self.sliders[name].value != value:
                self.sliders[name].value = value
            self._accept(name, float(value))
        return changed

    def _accept(self, name: str, value: float) -> None:
        if self._values[name] == value and self.message.level != "error":
            return
        self._values[name] = value
        try:
            self.placed = place_in_robot_frame(self.recording, calibration=self.calibration)
        except InputError as exc:
            self.message.show(str(exc))
            return
        self.message.clear()
        self._draw()

    def _draw(self) -> None:
        from imfo_runtime.robot.scene import SCENE_OBJECTS, TRAY_HALF, TRAY_SLOTS

        placed = self.placed
        fig = self._figure
        fig.clear()
        axis = fig.add_subplot(1, 1, 1, projection="3d")
        table = SCENE_OBJECTS["table"].position
        _rectangle(axis, table[0], table[1], SCENE_OBJECTS["table"].radius, 0.55, "#8c6d46")
        tray = SCENE_OBJECTS["tray"].position
        _rectangle(axis, tray[0], tray[1], TRAY_HALF[0], TRAY_HALF[1], "#777777")
        for name in ("cup_1", "cup_2", "bowl"):
            position = SCENE_OBJECTS[name].position
            axis.scatter(*position, color="#1f77b4", s=30)
            axis.text(position[0], position[1], position[2] + 0.03, name, fontsize=7)
            axis.scatter(*TRAY_SLOTS[name], color="#aaaaaa", s=12, marker="x")
        axis.scatter(0.0, 0.0, 0.0, color="#000000", s=60, marker="^")
        axis.text(0.0, 0.03, 0.05, "JACO base", fontsize=7)
        wrist, elbow, shoulder = placed.wrist, placed.elbow, placed.shoulder
        axis.plot(wrist[:, 0], wrist[:, 1], wrist[:, 2], color="#d62728", lw=1.2, label="wrist")
        axis.plot(elbow[:, 0], elbow[:, 1], elbow[:, 2], color="#ff9896", lw=0.6, label="elbow")
        axis.plot(shoulder[:, 0], shoulder[:, 1], shoulder[:, 2], color="#2ca02c", lw=0.8,
                  label="right shoulder")
        axis.plot(*np.stack([placed.left_shoulder[0], placed.shoulder[0]]).T, color="#555555",
                  lw=2.0, label="shoulders (frame 0)")
        axis.set_xlim(-0.8, 0.8)
        axis.set_ylim(-1.3, 0.3)
        axis.set_zlim(-0.2, 0.9)
        axis.set_box_aspect((1.6, 1.6, 1.1))
        axis.set_xlabel("x [m]")
        axis.set_ylabel("y [m]")
        axis.set_zlabel("z [m]")
        axis.view_init(elev=28, azim=-60)
        axis.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        self.plot.value = png_bytes(fig)
        self.redraws += 1
        lowest = float(wrist[:, 2].min())
        mean = shoulder.mean(axis=0)
        note = (" <b style='color:#a40000'>below the table top: raise the shoulder</b>"
                if lowest < -0.02 else "")
        self.summary.value = (f"mean shoulder ({mean[0]:.2f}, {mean[1]:.2f}, {mean[2]:.2f}) m; "
                              f"wrist lowest z = {lowest:.3f} m{note}")


def _rectangle(axis: Any, cx: float, cy: float, hx: float, hy: float, colour: str) -> None:
    xs = [cx - hx, cx + hx, cx + hx, cx - hx, cx - hx]
    ys = [cy - hy, cy - hy, cy + hy, cy + hy, cy - hy]
    axis.plot(xs, ys, [0.0] * 5, color=colour, lw=1.0)


# -- segmentation --------------------------------------------------------------------------------


class SegmentationWidget:
    """Wrist speed with the threshold line and the cut movements shaded; a slider re-segments.

    Args:
        recording: the recording (any frame: speeds do not depend on it).
        calibration: used to place it for naming each movement (default :class:`Calibration`).
        speed_threshold: the start fraction of the peak wrist speed (``segment_actions``).
    """

    def __init__(self, recording: ArmRecording, *, calibration: Calibration | None = None,
                 speed_threshold: float = 0.15) -> None:
        self.recording = recording
        self.placed = place_in_robot_frame(recording, calibration=calibration)
        self.speed = wrist_speed(self.placed)
        self.message = MessageArea()
        self.threshold = widgets.FloatSlider(
            value=speed_threshold, min=0.05, max=0.6, step=0.01, readout_format=".2f",
            description="threshold (x peak)", continuous_update=False,
            style={"description_width": "initial"}, layout=widgets.Layout(width="420px"))
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="640px"))
        self.widget = widgets.VBox([self.threshold, self.plot, self.message.widget])
        self.segments: tuple[Segment, ...] = ()
        self.labels: list[Any] = []
        self._figure = new_figure(width=8.0, height=2.8)
        self.threshold.observe(lambda _change: self.update(), names="value")
        self.update()

    @property
    def speed_threshold(self) -> float:
        """The fraction of the peak speed the slider sets (``import_recording``'s argument)."""
        return float(self.threshold.value)

    def update(self) -> None:
        """Re-segment at the slider's threshold and redraw."""
        from imfo_runtime.demos.segment import label_segment

        try:
            self.segments = segment_actions(self.placed, speed_threshold=self.speed_threshold)
        except InputError as exc:
            self.segments = ()
            self.message.show(str(exc))
        else:
            if self.segments:
                self.message.clear()
            else:
                self.message.show("no movement found at this threshold", level="warning")
        self.labels = [label_segment(self.placed, s) for s in self.segments]
        self._draw()

    def _draw(self) -> None:
        fig = self._figure
        fig.clear()
        axis = fig.subplots(1, 1)
        times = np.asarray(self.placed.times)
        axis.plot(times, self.speed, color="#333333", lw=1.0)
        level = self.speed_threshold * float(self.speed.max())
        axis.axhline(level, color="#d62728", ls="--", lw=1.0)
        for index, (segment, label) in enumerate(zip(self.segments, self.labels, strict=True)):
            axis.axvspan(segment.start, segment.stop, color="#1f77b4", alpha=0.18)
            axis.annotate(f"{index}: {label.kind} {label.target}",
                          ((segment.start + segment.stop) / 2, 1.1 * float(self.speed.max())),
                          ha="center", va="top", fontsize=7)
        axis.set_xlabel("t [s]")
        axis.set_ylabel("wrist speed [m/s]")
        axis.set_ylim(0.0, 1.12 * float(self.speed.max()))
        axis.set_title(f"threshold (dashed) {level:.3f} m/s = {self.speed_threshold:.2f} x peak; "
                       f"{len(self.segments)} movements (shaded)", fontsize=9)
        fig.tight_layout()
        self.plot.value = png_bytes(fig)


# -- import, train, reproduce --------------------------------------------------------------------

_COLUMNS = (("index", "#", "{}"), ("start", "start [s]", "{:.2f}"), ("stop", "stop [s]", "{:.2f}"),
            ("duration", "duration [s]", "{:.2f}"), ("kind", "kind", "{}"),
            ("target", "target", "{}"), ("grasp_id", "grasp", "{}"),
            ("label_source", "label", "{}"), ("status", "status", "{}"),
            ("action_id", "action id", "{}"), ("speed", "speed", "{}"),
            ("scaled_duration", "scaled [s]", "{:.2f}"),
            ("max_ik_error_mm", "max IK error [mm]", "{:.2f}"), ("reason", "reason", "{}"))


def import_table(report: dict[str, Any]) -> widgets.HTML:
    """The import report's movements as an HTML table (one row a movement, skipped ones too)."""
    head = "".join(f"<th style='padding:2px 6px'>{html.escape(title)}</th>"
                   for _key, title, _fmt in _COLUMNS)
    rows = []
    for entry in report["segments"]:
        cells = []
        for key, _title, fmt in _COLUMNS:
            value = entry.get(key)
            text = "" if value is None else fmt.format(value)
            cells.append(f"<td style='padding:2px 6px'>{html.escape(text)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    caption = (f"{report['imported']} imported, {report['skipped']} skipped; one time scale "
               f"x{report['time_scale']:.2f} for all (JACO limits); speed labels by "
               f"{report['threshold_method']} {report['thresholds']}")
    return widgets.HTML(f"<table class='imfo-import'><caption style='text-align:left'>"
                        f"{html.escape(caption)}</caption><tr>{head}</tr>{''.join(rows)}</table>")


IMPORT_TRAIN_SETTINGS = {"trainer": "sparse", "num_steps": 100, "num_inducing": 50,
                         "inverse_samples": 500, "inverse_heldout": 100}
"""Small settings for :func:`train_on_import` (a notebook run of under a minute)."""


def train_on_import(demos: Any, *, seed: int = 0, **settings: Any) -> Any:
    """A small IMFO model trained on the imported demonstrations only.

    Only the imported set (its speed labels are relative to the set: tertiles) is used, so the
    model knows just this recording's movements; train on a larger set for real use.

    Args:
        demos: the imported ``DemoSet`` (every speed class must be present).
        seed: the training seed.
        settings: overrides of :data:`IMPORT_TRAIN_SETTINGS` (``train_imfo`` arguments).
    """
    from imfo_runtime.learning.model import train_imfo

    speeds = {a.speed for a in demos.actions}
    missing = [s for s in ("low", "normal", "high") if s not in speeds]
    if missing:
        raise InputError(f"imported set: field 'speed' has no {', '.join(missing)} action "
                         "(training needs every speed class; import more movements)")
    return train_imfo(demos, seed=seed, **{**IMPORT_TRAIN_SETTINGS, **settings})


def reproduce_imported(model: Any, demos: Any, *, action_id: int | None = None,
                       duration: float | None = None) -> tuple[Any, Any]:
    """Reproduce one imported action with ``reproduce``'s default method.

    Args:
        model: the trained model.
        demos: the imported set.
        action_id: which action (default the first).
        duration: the requested duration (default the action's own, after the time scale).

    Returns:
        ``(action, reproduction)``.
    """
    from imfo_runtime.learning.reproduction import reproduce

    action = demos.actions[0] if action_id is None else demos.by_id(action_id)
    return action, reproduce(model, action, duration=duration)
