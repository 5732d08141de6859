"""Notebook 06's **Import** button: the recording imported with the widgets' calibration,
threshold and hand labels, its table, a small model trained on it and one action replayed.

Changing the calibration, the threshold or a hand label after an import marks all three stale
(`ImportStaleness`); only **Import** recomputes them, and the badge goes when it has. The
table can be taken away (CSV, JSON). The import, training and reproduction are the functions
of `workbench.recording` (`import_recording`, `train_on_import`, `reproduce_imported`); a click
runs them in a thread so the widgets keep answering while the model trains (about a minute).
"""

from __future__ import annotations

import html
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ipywidgets as widgets
import numpy as np

from imfo_runtime.errors import InputError
from workbench._messages import MessageArea
from workbench.downloads import table_links
from workbench.import_staleness import ImportStaleness, import_inputs
from workbench.recording import import_rows, import_table_html

__all__ = ["ImportPanel"]

_PLACEHOLDER = ("<i class='imfo-import-placeholder'>press Import: the movements are imported "
                "with the calibration, threshold and hand labels above</i>")


class ImportPanel:
    """The Import button over a calibration and a segmentation, and what an import gives.

    Args:
        calibrator: the `CalibrationWidget` (where the person sits).
        segmentation: the `SegmentationWidget` (threshold and hand labels).
        out_dir: where the imported set is saved (``imported_demos.npz``).
        seed: the small model's training seed.
        import_fn: ``import_recording`` (default `imfo_runtime.demos.import_recording`).
        train_fn: trains on the imported set (default `workbench.recording.train_on_import`).
        reproduce_fn: reproduces one action (default `workbench.recording.reproduce_imported`).
        viewer_fn: makes the replay from a reproduction and a title (default
            `ReplayViewer.from_reproduction`).
    """

    def __init__(self, calibrator: Any, segmentation: Any, *,
                 out_dir: str | os.PathLike[str], seed: int = 0,
                 import_fn: Callable[..., Any] | None = None,
                 train_fn: Callable[..., Any] | None = None,
                 reproduce_fn: Callable[..., Any] | None = None,
                 viewer_fn: Callable[..., Any] | None = None) -> None:
        self.calibrator, self.segmentation = calibrator, segmentation
        self.out_dir = Path(out_dir)
        self.seed = int(seed)
        self._import_fn, self._train_fn = import_fn, train_fn
        self._reproduce_fn, self._viewer_fn = reproduce_fn, viewer_fn
        self.state = "idle"  # idle | running | done | failed
        self.runs = 0
        self.result: Any = None
        self.saved: Path | None = None
        self.model: Any = None
        self.action: Any = None
        self.reproduction: Any = None
        self.replay: Any = None
        self._thread: threading.Thread | None = None
        self.import_button = widgets.Button(
            description="Import", icon="download", button_style="primary",
            tooltip="import with the calibration, threshold and hand labels above; train the "
                    "small model and replay one action",
            layout=widgets.Layout(width="auto", min_width="110px"))
        self.status = widgets.HTML(value="not imported yet")
        self.message = MessageArea()
        self.staleness = ImportStaleness(calibrator, segmentation, imported=False,
                                         remedy="press Import to recompute them")
        self.table = widgets.HTML(value=_PLACEHOLDER, layout=widgets.Layout(overflow="auto"))
        self.table_downloads = widgets.HTML(value="")
        self.table_downloads.add_class("imfo-downloads")
        self.model_line = widgets.HTML(value="")
        self.replay_box = widgets.VBox([])
        self.widget = widgets.VBox([
            widgets.HBox([self.import_button, self.status],
                         layout=widgets.Layout(flex_flow="row wrap", align_items="center")),
            self.staleness.widget, self.message.widget, self.table, self.table_downloads,
            self.model_line, self.replay_box])
        self.widget.add_class("imfo-import-panel")
        self.import_button.on_click(lambda _b: self.run(background=True))

    @property
    def stale(self) -> bool:
        """True while the results shown were computed from other inputs than the widgets'."""
        return self.staleness.stale

    def run(self, *, background: bool = False) -> bool:
        """What Import does: import, save, tabulate, train, reproduce, replay.

        Args:
            background: run in a thread (the button's way) instead of waiting here.

        Returns:
            True if it started; False while an import is still running.
        """
        if self.state == "running":
            self.message.show("still importing: wait for it to end", level="warning")
            return False
        self.state = "running"
        self.runs += 1
        self.import_button.disabled = True
        self.message.clear()
        inputs = import_inputs(self.calibrator, self.segmentation)
        if background:
            self._thread = threading.Thread(target=self._run, args=(inputs,),
                                            name="imfo-import", daemon=True)
            self._thread.start()
        else:
            self._run(inputs)
        return True

    def wait(self, timeout: float | None = None) -> str:
        """Block until a background import ends (for scripts and tests); returns the state."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.state

    def _run(self, inputs: dict[str, Any]) -> None:
        started = time.perf_counter()
        try:
            self._step("importing the movements")
            result = self._import(inputs)
            from imfo_runtime.demos.io import save_demos

            saved = Path(save_demos(result.demos, self.out_dir / "imported_demos.npz"))
            self.result, self.saved = result, saved
            self._show_table(result.report)
            # the rows' names follow this import (its calibration, the fitted height included),
            # not the calibration the segmentation was made with
            self.segmentation.place(_used_calibration(result.report, self.calibrator.calibration))
            self._step(f"training the small model on {len(result.demos)} imported movements")
            self.model_line.value = ""
            self.replay_box.children = ()
            model = self._train(result.demos)
            self._step("reproducing one imported action")
            action, reproduction = self._reproduce(model, result.demos)
            self.model, self.action, self.reproduction = model, action, reproduction
            self.replay = self._viewer(reproduction, action)
            self.replay_box.children = (self.replay.widget,)
            self.model_line.value = (
                f"model trained on the {len(result.demos)} imported movements only; action "
                f"{action.action_id} ({html.escape(str(action.kind))} "
                f"{html.escape(str(action.target))}, {html.escape(str(action.speed))}) "
                f"reproduced in {reproduction.achieved_duration:.2f} s")
        except (InputError, ValueError) as exc:
            self._end("failed", started)
            self.message.show(f"import: {exc}")
            self.staleness.check()  # the results on screen are still the last import's
            return
        self._end("done", started)
        self.staleness.accept(inputs)

    def _step(self, what: str) -> None:
        self.status.value = f"run {self.runs}: {html.escape(what)}..."

    def _end(self, state: str, started: float) -> None:
        self.state = state
        self.import_button.disabled = False
        seconds = time.perf_counter() - started
        self.status.value = (f"run {self.runs}: imported, trained and replayed in {seconds:.1f} s"
                             if state == "done" else f"run {self.runs}: failed after "
                             f"{seconds:.1f} s (the results below are the last import's)")

    def _import(self, inputs: dict[str, Any]) -> Any:
        import_fn = self._import_fn
        if import_fn is None:
            from imfo_runtime.demos.import_recording import import_recording as import_fn
        # place="height": the seat and facing the user set in the widget, the height fitted so
        # that the movements' lowest grip point is at the objects' grasp height (below the table
        # top is refused); "auto" would also move the seat sideways, overriding the widget
        return import_fn(self.segmentation.recording, calibration=self.calibrator.calibration,
                         place="height", speed_threshold=float(inputs["threshold"]),
                         labels=dict(inputs["hand labels"]))

    def _train(self, demos: Any) -> Any:
        train_fn = self._train_fn
        if train_fn is None:
            from workbench.recording import train_on_import as train_fn
        return train_fn(demos, seed=self.seed)

    def _reproduce(self, model: Any, demos: Any) -> tuple[Any, Any]:
        reproduce_fn = self._reproduce_fn
        if reproduce_fn is None:
            from workbench.recording import reproduce_imported as reproduce_fn
        action, reproduction = reproduce_fn(model, demos)
        return action, reproduction

    def _viewer(self, reproduction: Any, action: Any) -> Any:
        title = (f"imported action {action.action_id} ({action.kind} {action.target}, "
                 f"{action.speed}) reproduced in {reproduction.achieved_duration:.2f} s")
        viewer_fn = self._viewer_fn
        if viewer_fn is None:
            from workbench.replay import ReplayViewer

            return ReplayViewer.from_reproduction(reproduction, title=title)
        return viewer_fn(reproduction, title=title)

    def _show_table(self, report: dict[str, Any]) -> None:
        self.table.value = import_table_html(report)
        self.table_downloads.value = table_links(import_rows(report), name="import_table")


def _used_calibration(report: dict[str, Any], fallback: Any) -> Any:
    """The calibration an import placed the person with (``report["calibration"]``), else
    ``fallback``."""
    from imfo_runtime.demos.placement import Calibration

    used = report.get("calibration")
    if not isinstance(used, dict):
        return fallback
    return Calibration(shoulder=np.asarray(used["shoulder"], dtype=np.float64),
                       forward=np.asarray(used["forward"], dtype=np.float64),
                       height_offset=float(used["height_offset"]))
