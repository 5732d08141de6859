"""Recording import widgets: the synthetic BVH round trip, calibration sliders, segmentation plot."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.bvh import read_bvh
from imfo_runtime.demos.placement import Calibration, place_in_robot_frame
from imfo_runtime.errors import InputError
from workbench.recording import (
    CalibrationWidget,
    SegmentationWidget,
    calibration_fields,
    facing_angle,
    facing_direction,
    import_table,
    recording_facts,
    synthetic_recording_file,
    synthetic_tracks,
    train_on_import,
)


@pytest.fixture(scope="module")
def bvh_path(tmp_path_factory):
    return synthetic_recording_file(tmp_path_factory.mktemp("recording") / "sub" / "session.bvh",
                                    seed=0)


@pytest.fixture(scope="module")
def recording(bvh_path):
    return read_bvh(bvh_path)


def test_synthetic_file_round_trips_through_read_bvh(bvh_path, recording):
    assert bvh_path.exists() and bvh_path.read_text().startswith("HIERARCHY")
    tracks, frame_time, truth = synthetic_tracks(seed=0)
    facts = recording_facts(recording)
    assert (facts["units"], facts["up_axis"]) == ("cm", "y")
    assert facts["frame_rate"] == pytest.approx(1.0 / frame_time)
    assert facts["frames"] == len(tracks["wrist"])
    assert facts["joint_names"]["wrist"] == "RightHand"
    for role, track in tracks.items():  # metres, z up, within the file's 6 decimals of a cm
        np.testing.assert_allclose(getattr(recording, role), track, atol=1e-6)
    # A person's pace: the three actions last about 2 s each, joined by pauses.
    assert len(truth) == 3 and all(1.5 < stop - start < 3.0 for start, stop in truth)
    assert np.ptp(recording.pelvis[:, 0]) > 0.5  # the person walks in the mocap world


def test_without_walking_the_pelvis_stays(tmp_path):
    still = read_bvh(synthetic_recording_file(tmp_path / "still.bvh", walk=False, units="m",
                                              up_axis="z"))
    assert (still.units, still.up_axis) == ("m", "z")
    assert np.ptp(still.pelvis, axis=0).max() < 1e-5


def test_facing_angle_and_direction_agree():
    assert facing_angle((0.0, 1.0, 0.0)) == pytest.approx(0.0)
    np.testing.assert_allclose(facing_direction(90.0), [-1.0, 0.0, 0.0], atol=1e-12)
    for angle in (-150.0, -30.0, 0.0, 45.0, 170.0):
        assert facing_angle(facing_direction(angle)) == pytest.approx(angle)


def test_default_widget_is_the_default_calibration(recording):
    widget = CalibrationWidget(recording)
    default = Calibration()
    np.testing.assert_allclose(widget.calibration.shoulder, default.shoulder)
    np.testing.assert_allclose(widget.calibration.forward, default.forward, atol=1e-12)
    assert widget.calibration.height_offset == 0.0
    assert widget.plot.value[:4] == b"\x89PNG" and widget.redraws == 1
    assert widget.message.text == ""
    for field in calibration_fields():
        slider = widget.sliders[field.name]
        assert (slider.min, slider.max, slider.step) == (field.low, field.high, field.step)
        assert field.low < slider.value < field.high
    assert widget.sliders["x"].step == 0.01


def test_slider_change_moves_the_placed_recording(recording):
    widget = CalibrationWidget(recording)
    before = widget.placed
    widget.sliders["x"].value = -0.05
    assert widget.boxes["x"].value == -0.05
    np.testing.assert_allclose(widget.calibration.shoulder, [-0.05, -0.75, 0.40])
    np.testing.assert_allclose(widget.placed.shoulder.mean(axis=0), [-0.05, -0.75, 0.40],
                               atol=1e-12)
    np.testing.assert_allclose(widget.placed.wrist - before.wrist,
                               np.broadcast_to([0.10, 0.0, 0.0], before.wrist.shape), atol=1e-12)
    assert widget.redraws == 2
    widget.sliders["height"].value = 0.1
    assert widget.placed.shoulder.mean(axis=0)[2] == pytest.approx(0.5)
    widget.sliders["facing"].value = 90.0  # facing -x: the person's right is then +y
    np.testing.assert_allclose(widget.calibration.forward, [-1.0, 0.0, 0.0], atol=1e-12)
    expected = place_in_robot_frame(recording, calibration=widget.calibration)
    np.testing.assert_allclose(widget.placed.wrist, expected.wrist)
    assert widget.placed.left_shoulder[0, 1] < widget.placed.shoulder[0, 1]


def test_typed_value_applies_and_bad_value_is_a_message(recording):
    widget = CalibrationWidget(recording)
    widget.boxes["z"].value = 0.45
    assert widget.sliders["z"].value == 0.45 and widget.calibration.shoulder[2] == 0.45
    placed, redraws = widget.placed, widget.redraws
    widget.boxes["z"].value = 1.5
    assert widget.message.text == ("shoulder z [m]: value 1.5 is not in the allowed range "
                                   "[0, 0.9]; kept 0.45")
    assert widget.message.level == "error"
    assert widget.calibration.shoulder[2] == 0.45 and widget.placed is placed
    assert widget.redraws == redraws
    widget.boxes["z"].value = 0.40  # a good value clears the message
    assert widget.message.text == "" and widget.calibration.shoulder[2] == 0.40
    assert widget.set(facing=200) is False
    assert widget.message.text.startswith("facing [deg]: value 200.0 is not in the allowed "
                                          "range [-180, 180]")
    assert widget.set(height=0.05) is True and widget.calibration.height_offset == 0.05
    assert widget.set(width=1.0) is False and "no field 'width'" in widget.message.text


def test_start_outside_the_ranges_is_clipped_with_a_warning(recording):
    widget = CalibrationWidget(recording, calibration=Calibration(shoulder=np.array([0.0, -0.75,
                                                                                   1.2])))
    assert widget.calibration.shoulder[2] == 0.9
    assert widget.message.level == "warning" and "shoulder z [m] 1.2 -> 0.9" in widget.message.text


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


def test_import_table_lists_every_movement(recording):
    from imfo_runtime.demos.import_recording import import_recording

    result = import_recording(recording)
    table = import_table(result.report)
    assert table.value.count("<tr>") == 1 + len(result.report["segments"])
    assert "3 imported, 0 skipped" in table.value and "cup_2" in table.value


def test_training_needs_every_speed_class(recording):
    from imfo_runtime.demos.import_recording import import_recording

    demos = import_recording(recording).demos
    one = demos.replace_actions(demos.actions[:1])
    with pytest.raises(InputError, match="training needs every speed class"):
        train_on_import(one)
