"""Cutting a recording into actions in the notebook, and naming each one by hand where needed.

:class:`SegmentationWidget` shows the wrist speed with the threshold line and the cut movements
shaded; the threshold slider re-segments (``segment_actions``). Each movement gets a row with
its automatic name (``label_segment``: the nearest object's action end point, or ``unknown``
with no grasp) and three dropdowns (kind, target, grasp) to name it by hand; the hand labels are
what :meth:`SegmentationWidget.labels_for_import` hands to ``import_recording(labels=...)``.
"""

from __future__ import annotations

from typing import Any

import ipywidgets as widgets
import numpy as np

from imfo_runtime.demos.import_recording import check_label
from imfo_runtime.demos.placement import Calibration, place_in_robot_frame
from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.schema import KINDS, NO_GRASP, TARGETS, UNKNOWN_TARGET
from imfo_runtime.demos.segment import (
    Segment,
    SegmentLabel,
    label_segment,
    segment_actions,
    wrist_speed,
)
from imfo_runtime.errors import InputError
from workbench._messages import MessageArea
from workbench._plots import new_figure, png_bytes
from workbench.downloads import figure_links

__all__ = ["SegmentLabelRow", "SegmentationWidget"]

_GRASP_CHOICES = (("0", 0), ("1", 1), ("2", 2))
_NO_GRASP_CHOICES = (("none", NO_GRASP),)


class SegmentLabelRow:
    """One movement's name: its automatic label and the dropdowns that override it.

    Args:
        index: the segment's index.
        segment: the segment (for its times).
        auto: its automatic :class:`~imfo_runtime.demos.segment.SegmentLabel`.
        on_change: called with no argument after every accepted change.
    """

    def __init__(self, index: int, segment: Segment, auto: SegmentLabel, *,
                 on_change: Any = None) -> None:
        self.index, self.segment, self.auto = index, segment, auto
        self._on_change = on_change
        self._quiet = False
        self.kind = widgets.Dropdown(options=KINDS, value=auto.kind, description="kind",
                                     layout=widgets.Layout(width="170px"),
                                     style={"description_width": "40px"})
        self.target = widgets.Dropdown(options=TARGETS, value=auto.target, description="target",
                                       layout=widgets.Layout(width="190px"),
                                       style={"description_width": "50px"})
        self.grasp = widgets.Dropdown(options=self._grasp_options(auto.target),
                                      value=auto.grasp_id, description="grasp",
                                      layout=widgets.Layout(width="150px"),
                                      style={"description_width": "45px"})
        self.source = widgets.HTML()
        heading = widgets.HTML(f"<b>{index}</b> {segment.start:.2f}-{segment.stop:.2f} s "
                               f"(auto: {auto.kind} {auto.target}"
                               + (f", {auto.distance * 1000:.0f} mm off" if auto.distance else "")
                               + ")", layout=widgets.Layout(width="300px"))
        self.widget = widgets.HBox([heading, self.kind, self.target, self.grasp, self.source])
        self.kind.observe(lambda _c: self._changed(), names="value")
        self.target.observe(self._target_changed, names="value")
        self.grasp.observe(lambda _c: self._changed(), names="value")
        self._show_source()

    @staticmethod
    def _grasp_options(target: str) -> tuple[tuple[str, int], ...]:
        return _NO_GRASP_CHOICES if target == UNKNOWN_TARGET else _GRASP_CHOICES

    def _target_changed(self, change: dict[str, Any]) -> None:
        # an unknown target has no grasp; an object gets its usual grasp back
        from imfo_runtime.demos.targets import GRASP_OF_OBJECT

        new = change["new"]
        options = self._grasp_options(new)
        if tuple(self.grasp.options) != options:
            value = NO_GRASP if new == UNKNOWN_TARGET else GRASP_OF_OBJECT.get(new, 0)
            self._quiet = True  # one redraw for the whole change, not one per trait
            try:
                self.grasp.options = options
                self.grasp.value = value
            finally:
                self._quiet = False
        self._changed()

    def _changed(self) -> None:
        if self._quiet:
            return
        self._show_source()
        if self._on_change is not None:
            self._on_change()

    @property
    def label(self) -> tuple[str, str, int]:
        """``(kind, target, grasp_id)`` as the dropdowns say."""
        return (str(self.kind.value), str(self.target.value), int(self.grasp.value))

    @property
    def by_hand(self) -> bool:
        """True when the dropdowns differ from the automatic label."""
        return self.label != (self.auto.kind, self.auto.target, self.auto.grasp_id)

    def set(self, *, kind: str | None = None, target: str | None = None,
            grasp_id: int | None = None) -> None:
        """Name the movement as if chosen in the dropdowns (checked: one-line InputError)."""
        from imfo_runtime.demos.targets import GRASP_OF_OBJECT

        kind = kind or str(self.kind.value)
        target = target or str(self.target.value)
        if grasp_id is None:  # the object's usual grasp; none for an unknown target
            grasp_id = NO_GRASP if target == UNKNOWN_TARGET else GRASP_OF_OBJECT.get(target, 0)
        wanted = (kind, target, grasp_id)
        checked = check_label(f"segment {self.index} label", wanted)
        self.kind.value = checked.kind
        self.target.value = checked.target
        self.grasp.value = checked.grasp_id

    def _show_source(self) -> None:
        self.source.value = ("<span style='color:#0b4f6c'>by hand</span>" if self.by_hand
                             else "<span style='color:#777'>auto</span>")


class SegmentationWidget:
    """Wrist speed with the threshold line and the cut movements shaded; hand labels per movement.

    Args:
        recording: the recording (any frame: speeds do not depend on it).
        calibration: used to place it for naming each movement (default :class:`Calibration`;
            `place` changes it, as each import does).
        speed_threshold: the start fraction of the peak wrist speed (``segment_actions``).
    """

    def __init__(self, recording: ArmRecording, *, calibration: Calibration | None = None,
                 speed_threshold: float = 0.15) -> None:
        self.recording = recording
        self.calibration = Calibration() if calibration is None else calibration
        self.placed = place_in_robot_frame(recording, calibration=self.calibration)
        self.speed = wrist_speed(self.placed)
        self.message = MessageArea()
        self.threshold = widgets.FloatSlider(
            value=speed_threshold, min=0.05, max=0.6, step=0.01, readout_format=".2f",
            description="threshold (x peak)", continuous_update=False,
            style={"description_width": "initial"}, layout=widgets.Layout(width="420px"))
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="640px"))
        self.downloads = widgets.HTML(value="")  # the speed plot as PNG and SVG
        self.downloads.add_class("imfo-downloads")
        self.rows_box = widgets.VBox()
        self.widget = widgets.VBox([self.threshold, self.plot, self.downloads, self.rows_box,
                                    self.message.widget])
        self.segments: tuple[Segment, ...] = ()
        self.labels: list[SegmentLabel] = []
        self.rows: list[SegmentLabelRow] = []
        self._figure = new_figure(width=8.0, height=2.8)
        self.threshold.observe(lambda _change: self.update(), names="value")
        self.update()

    @property
    def speed_threshold(self) -> float:
        """The fraction of the peak speed the slider sets (``import_recording``'s argument)."""
        return float(self.threshold.value)

    def update(self) -> None:
        """Re-segment at the slider's threshold, rebuild the label rows and redraw.

        Hand labels are kept for segments that start and stop at the same frames as before
        (a threshold change that moves a cut drops that segment's hand label: it is a new cut).
        """
        kept = {(r.segment.start_frame, r.segment.stop_frame): r.label
                for r in self.rows if r.by_hand}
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
        self.rows = [SegmentLabelRow(i, s, auto, on_change=self._draw)
                     for i, (s, auto) in enumerate(zip(self.segments, self.labels, strict=True))]
        for row in self.rows:
            label = kept.get((row.segment.start_frame, row.segment.stop_frame))
            if label is not None:
                row.set(kind=label[0], target=label[1], grasp_id=label[2])
        self.rows_box.children = [row.widget for row in self.rows]
        self._draw()

    def place(self, calibration: Calibration) -> None:
        """Name the movements anew from where their hands end with ``calibration`` (an
        import's, its fitted height included: the rows then say what the import named them).

        The cuts stay (the wrist speed does not depend on where the person sits); hand labels
        are kept.

        Args:
            calibration: where the person sits.
        """
        self.calibration = calibration
        self.placed = place_in_robot_frame(self.recording, calibration=calibration)
        self.update()

    def labels_for_import(self) -> dict[int, tuple[str, str, int]]:
        """The hand labels, ``{segment index: (kind, target, grasp_id)}`` (``import_recording``'s
        ``labels``; segments left on auto are not listed)."""
        return {row.index: row.label for row in self.rows if row.by_hand}

    def _draw(self) -> None:
        fig = self._figure
        fig.clear()
        axis = fig.subplots(1, 1)
        times = np.asarray(self.placed.times)
        axis.plot(times, self.speed, color="#333333", lw=1.0)
        level = self.speed_threshold * float(self.speed.max())
        axis.axhline(level, color="#d62728", ls="--", lw=1.0)
        for row in self.rows:
            axis.axvspan(row.segment.start, row.segment.stop,
                         color="#ff7f0e" if row.by_hand else "#1f77b4", alpha=0.18)
            # the number only, on two alternating heights: a dozen "reach unknown" names side
            # by side overlapped into garble; each number's name is in its row below
            height = (1.1 if row.index % 2 == 0 else 1.0) * float(self.speed.max())
            axis.annotate(f"{row.index}", ((row.segment.start + row.segment.stop) / 2, height),
                          ha="center", va="top", fontsize=9)
        axis.set_xlabel("t [s]")
        axis.set_ylabel("wrist speed [m/s]")
        axis.set_ylim(0.0, 1.12 * float(self.speed.max()))
        axis.set_title(f"threshold (dashed) {level:.3f} m/s = {self.speed_threshold:.2f} x peak; "
                       f"{len(self.segments)} movements (shaded; orange: named by hand)", fontsize=9)
        fig.tight_layout()
        png = png_bytes(fig)
        self.plot.value = png
        self.downloads.value = figure_links(fig, name="segmentation", png=png)
