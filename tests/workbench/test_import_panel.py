"""Notebook 06's Import button (issue 29): a changed calibration or threshold marks the import
table, the model and the replay stale; only Import recomputes them and the badge goes; the
table downloads as CSV and JSON; its thresholds are rounded."""

from __future__ import annotations

import csv
import io
import json
import re
from base64 import b64decode
from types import SimpleNamespace

import pytest

from imfo_runtime.errors import InputError
from workbench.calibration import CalibrationWidget
from workbench.import_panel import ImportPanel
from workbench.segmentation import SegmentationWidget


class Calls:
    """Stand-ins for the training, the reproduction and the replay (the import is real)."""

    def __init__(self):
        self.trained, self.imports = [], []

    def train(self, demos, *, seed):
        self.trained.append(len(demos))
        return SimpleNamespace(run=len(self.trained))

    def reproduce(self, model, demos):
        action = demos.actions[0]
        return action, SimpleNamespace(achieved_duration=float(action.duration), run=model.run)

    def viewer(self, reproduction, *, title):
        import ipywidgets as widgets

        return SimpleNamespace(widget=widgets.HTML(title), run=reproduction.run)


def _links(value):
    return dict(re.findall(r"download='([^']+)' href='data:[^;]+;base64,([^']+)'", value))


@pytest.fixture
def panel(session_recording, tmp_path):
    calibrator = CalibrationWidget(session_recording)
    segmentation = SegmentationWidget(session_recording, calibration=calibrator.calibration)
    calls = Calls()
    real = __import__("imfo_runtime.demos.import_recording", fromlist=["import_recording"])

    def import_fn(recording, **kwargs):
        calls.imports.append(kwargs)
        return real.import_recording(recording, **kwargs)

    made = ImportPanel(calibrator, segmentation, out_dir=tmp_path, import_fn=import_fn,
                       train_fn=calls.train, reproduce_fn=calls.reproduce,
                       viewer_fn=calls.viewer)
    return made, calls


def test_only_import_recomputes_and_the_badge_goes_when_it_has(panel, tmp_path):
    panel, calls = panel
    calibrator = panel.calibrator
    z = calibrator.boxes["z"].value
    calibrator.boxes["z"].value = z + 0.02  # before any import nothing can be stale
    assert not panel.stale and "press Import" in panel.table.value
    calibrator.boxes["z"].value = z
    assert panel.run() and panel.state == "done", panel.message.text
    assert not panel.stale and calls.trained == [len(panel.result.demos)]
    assert panel.saved == tmp_path / "imported_demos.npz" and panel.saved.is_file()
    assert panel.replay.run == 1 and panel.replay_box.children == (panel.replay.widget,)
    assert f"action {panel.action.action_id} (" in panel.model_line.value
    table = panel.table.value
    # raise the shoulder: all three are stale, and nothing is recomputed until Import
    calibrator.boxes["z"].value = z + 0.05
    assert panel.stale and panel.staleness.badge.reason == (
        "shoulder changed since the import: press Import to recompute them")
    assert panel.table.value == table and calls.trained == [len(panel.result.demos)]
    assert len(calls.imports) == 1
    panel.import_button.click()  # the button's way: in a thread
    assert panel.wait(60) == "done", panel.message.text
    assert not panel.stale and len(calls.trained) == 2 and panel.replay.run == 2
    assert calls.imports[-1]["calibration"].shoulder[2] == pytest.approx(z + 0.05)
    # the threshold likewise, and the import takes the threshold the slider holds
    panel.segmentation.threshold.value = 0.25
    assert panel.stale and panel.staleness.badge.reason.startswith("threshold changed")
    panel.run()
    assert not panel.stale and calls.imports[-1]["speed_threshold"] == 0.25


def test_the_table_downloads_and_its_thresholds_are_rounded(panel):
    panel, _calls = panel
    assert panel.table_downloads.value == ""  # nothing to take away before an import
    panel.run()
    assert not re.search(r"\d\.\d{4,}", panel.table.value + panel.status.value
                         + panel.model_line.value), panel.table.value
    caption = re.search(r"<caption[^>]*>(.*?)</caption>", panel.table.value).group(1)
    assert re.search(r"high below \d+\.\d\d s, low from \d+\.\d\d s$", caption), caption
    links = _links(panel.table_downloads.value)
    assert sorted(links) == ["import_table.csv", "import_table.json"]
    rows = list(csv.DictReader(io.StringIO(b64decode(links["import_table.csv"]).decode())))
    entries = json.loads(b64decode(links["import_table.json"]))
    segments = panel.result.report["segments"]
    assert len(rows) == len(entries) == len(segments) >= 1
    assert [r["status"] for r in rows] == [e["status"] for e in segments]
    assert entries[0]["start"] == pytest.approx(segments[0]["start"])


def test_a_refused_import_keeps_the_last_results_and_says_why(panel):
    panel, calls = panel
    panel.run()
    table, replay = panel.table.value, panel.replay
    panel.calibrator.boxes["z"].value = panel.calibrator.boxes["z"].value + 0.03

    def refuse(recording, **kwargs):
        raise InputError("segment 0: field 'wrist z' is below the table top by 0.2 m")

    panel._import_fn = refuse
    assert panel.run() and panel.state == "failed"
    assert panel.message.text == ("import: segment 0: field 'wrist z' is below the table top "
                                  "by 0.2 m")
    assert panel.table.value == table and panel.replay is replay and len(calls.trained) == 1
    assert panel.stale  # still the last import's results, for other inputs
    assert not panel.import_button.disabled and "failed" in panel.status.value


def test_the_movement_names_follow_each_import(panel):
    """Moving the person 0.2 m along x renames the session's movements (cup_2 -> cup_1): after
    the re-import the segmentation's rows say what the import named them, not what the
    calibration the segmentation was made with gave; a hand label stays."""
    panel, _calls = panel
    segmentation, calibrator = panel.segmentation, panel.calibrator

    def imported_names():
        return [(e["kind"], e["target"], e["grasp_id"]) for e in panel.result.report["segments"]]

    first = [row.label for row in segmentation.rows]
    assert first == [("reach", "cup_2", 0), ("grasp", "cup_2", 0), ("place", "cup_2", 0)]
    panel.run()
    assert [row.label for row in segmentation.rows] == imported_names() == first
    segmentation.rows[0].set(kind="reach", target="bowl")  # named by hand
    calibrator.boxes["x"].value = round(calibrator.boxes["x"].value + 0.2, 2)
    assert [row.auto.target for row in segmentation.rows] == ["cup_2"] * 3  # until Import
    assert panel.run() and panel.state == "done", panel.message.text
    renamed = imported_names()
    assert renamed[1:] == [("grasp", "cup_1", 1), ("place", "cup_1", 1)]
    assert [row.label for row in segmentation.rows][1:] == renamed[1:]
    assert all(not row.by_hand for row in segmentation.rows[1:])  # auto names, not stale ones
    assert segmentation.rows[0].label == ("reach", "bowl", 2) and segmentation.rows[0].by_hand
    assert renamed[0] == ("reach", "bowl", 2)  # the import took the hand label
    assert segmentation.calibration.shoulder[0] == pytest.approx(calibrator.boxes["x"].value)
    assert not panel.stale  # the names changed with the import, not after it
