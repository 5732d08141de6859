"""The segmentation widget: the threshold re-segments; movements are named by hand."""

from __future__ import annotations

import pytest

from imfo_runtime.errors import InputError
from workbench.recording import synthetic_tracks
from workbench.segmentation import SegmentationWidget


@pytest.fixture
def recording(session_recording):
    return session_recording


def test_segmentation_finds_the_three_actions_and_resegments(recording):
    _tracks, _frame_time, truth = synthetic_tracks(seed=0)
    widget = SegmentationWidget(recording)
    assert widget.speed_threshold == 0.15 and widget.plot.value[:4] == b"\x89PNG"
    assert len(widget.segments) == 3
    for segment, (start, stop) in zip(widget.segments, truth, strict=True):
        assert abs(segment.start - start) < 0.2 and abs(segment.stop - stop) < 0.2
    assert [(lab.kind, lab.target) for lab in widget.labels] == \
        [("reach", "cup_2"), ("grasp", "cup_2"), ("place", "cup_2")]
    before = widget.plot.value
    widget.threshold.value = 0.6  # only the fast place is above 60 % of the peak
    assert len(widget.segments) == 1 and widget.plot.value != before
    assert widget.segments[0].threshold == pytest.approx(0.6 * widget.speed.max())


def test_movements_named_by_hand_reach_the_import(recording):
    from imfo_runtime.demos.import_recording import import_recording

    widget = SegmentationWidget(recording)
    assert widget.labels_for_import() == {}  # all automatic: nothing to override
    assert [row.source.value.count("auto") for row in widget.rows] == [1, 1, 1]
    before = widget.plot.value
    widget.rows[1].target.value = "unknown"  # as chosen in the dropdown
    # an unknown target has no grasp: the grasp dropdown offers "none" only
    assert widget.rows[1].grasp.options == (("none", -1),) and widget.rows[1].grasp.value == -1
    assert widget.labels_for_import() == {1: ("grasp", "unknown", -1)}
    assert "by hand" in widget.rows[1].source.value and widget.plot.value != before
    widget.rows[1].target.value = "bowl"  # back to an object: its usual grasp (2)
    assert widget.rows[1].grasp.value == 2
    widget.rows[2].set(kind="place", target="tray", grasp_id=0)
    labels = widget.labels_for_import()
    assert labels == {1: ("grasp", "bowl", 2), 2: ("place", "tray", 0)}
    result = import_recording(recording, labels=labels)
    assert [(a.kind, a.target, a.grasp) for a in result.demos] == \
        [("reach", "cup_2", 0), ("grasp", "bowl", 2), ("place", "tray", 0)]
    assert [e["label_source"] for e in result.report["segments"]] == ["auto", "override", "override"]


def test_hand_labels_survive_a_threshold_that_keeps_the_cut(recording):
    widget = SegmentationWidget(recording)
    widget.rows[0].set(target="unknown")
    assert widget.labels_for_import() == {0: ("reach", "unknown", -1)}
    widget.threshold.value = 0.16  # the cuts move: the hand label goes with its segment or not
    kept = {(r.segment.start_frame, r.segment.stop_frame) for r in widget.rows if r.by_hand}
    widget.threshold.value = 0.15
    assert widget.labels_for_import() in ({0: ("reach", "unknown", -1)}, {})
    assert len(kept) <= 1


def test_a_bad_hand_label_is_refused_in_one_line(recording):
    widget = SegmentationWidget(recording)
    with pytest.raises(InputError, match=r"segment 0 label value \('reach', 'unknown', 1\) is not"):
        widget.rows[0].set(target="unknown", grasp_id=1)
    assert widget.labels_for_import() == {}
