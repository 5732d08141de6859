"""Notebook 06: the import's results are marked stale when the calibration, the threshold or a
hand label changes after the import, and the mark goes when the inputs are the import's again
(issue 29)."""

from __future__ import annotations

from workbench.calibration import CalibrationWidget
from workbench.import_staleness import ImportStaleness, import_inputs
from workbench.segmentation import SegmentationWidget


def test_each_input_marks_the_import_stale_and_changing_it_back_clears(session_recording):
    calibrator = CalibrationWidget(session_recording)
    segmentation = SegmentationWidget(session_recording, calibration=calibrator.calibration)
    watch = ImportStaleness(calibrator, segmentation)
    assert not watch.stale and watch.used == import_inputs(calibrator, segmentation)
    z = calibrator.boxes["z"].value
    calibrator.boxes["z"].value = z + 0.05  # raise the shoulder
    assert watch.stale and watch.badge.reason.startswith("shoulder changed since the import")
    calibrator.boxes["z"].value = z
    assert not watch.stale
    calibrator.boxes["z"].value = 5.0  # refused: the calibration in use did not change
    assert not watch.stale
    threshold = segmentation.threshold.value
    segmentation.threshold.value = 0.3
    assert watch.stale and "threshold" in watch.badge.reason
    segmentation.threshold.value = threshold
    assert not watch.stale
    segmentation.rows[-1].set(kind="place", target="tray", grasp_id=0)  # a row built anew
    assert watch.stale and "hand labels" in watch.badge.reason
    assert "stale" in watch.widget.value
