"""The calibration widget: sliders and boxes place the recording; bad values are messages."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.placement import Calibration, place_in_robot_frame
from workbench.calibration import (
    CalibrationWidget,
    calibration_fields,
    facing_angle,
    facing_direction,
)


@pytest.fixture
def recording(session_recording):
    return session_recording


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
    assert widget.boxes["z"].value == 0.45  # the refused 1.5 does not stay typed in the box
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
