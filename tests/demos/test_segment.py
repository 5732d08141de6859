"""Segmentation and labelling: three generated actions, joined by pauses, are found and named."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.schema import NO_GRASP, UNKNOWN_TARGET
from imfo_runtime.demos.segment import (
    Segment,
    SegmentLabel,
    label_segment,
    segment_actions,
    wrist_speed,
)
from imfo_runtime.errors import InputError
from workbench.recording import synthetic_tracks

SEQUENCE = (("reach", 5.5), ("grasp", 5.2), ("place", 6.0))
FRAME_RATE = 100.0


def continuous_recording(
    *, target: str = "cup_2", seed: int = 3, speedup: float = 2.5, pause: float = 1.0,
    lead: float = 0.8, noise: float = 2e-4, sequence=SEQUENCE,
) -> tuple[ArmRecording, list[tuple[float, float]]]:
    """Generated actions played one after another at ``FRAME_RATE`` in the robot frame (the
    workbench's synthetic session without walking), with the true (start, stop) of each."""
    tracks, frame_time, truth = synthetic_tracks(target=target, seed=seed, speedup=speedup,
                                                 pause=pause, lead=lead, noise=noise,
                                                 walk=False, sequence=sequence)
    assert frame_time == pytest.approx(1.0 / FRAME_RATE)
    times = np.arange(len(tracks["wrist"])) / FRAME_RATE
    recording = ArmRecording(
        times=times, **tracks, source="session.bvh", units="m", up_axis="z",
        frame_rate=FRAME_RATE,
        joint_names={"shoulder": "RightArm", "elbow": "RightForeArm", "wrist": "RightHand",
                     "pelvis": "Hips", "left_shoulder": "LeftArm"})
    return recording, truth


@pytest.fixture(scope="module")
def joined() -> tuple[ArmRecording, list[tuple[float, float]]]:
    return continuous_recording()


@pytest.mark.parametrize(("target", "seed", "speedup", "noise"), [
    ("cup_2", 3, 2.5, 2e-4),  # a person's 2 s movements, 0.2 mm joint-centre noise
    ("bowl", 11, 2.5, 2e-4),
    ("cup_1", 5, 1.0, 5e-5),  # the generator's own 5-6 s: its flat minimum-jerk ends need less noise
])
def test_three_segments_within_a_fifth_of_a_second(target, seed, speedup, noise):
    recording, truth = continuous_recording(target=target, seed=seed, speedup=speedup, noise=noise)
    segments = segment_actions(recording)
    assert len(segments) == 3
    for segment, (start, stop) in zip(segments, truth, strict=True):
        assert abs(segment.start - start) < 0.2, (segment, start)
        assert abs(segment.stop - stop) < 0.2, (segment, stop)
        assert segment.threshold == pytest.approx(0.15 * wrist_speed(recording).max())
        assert segment.peak_speed > segment.threshold
        assert recording.times[segment.start_frame] == segment.start
        assert recording.times[segment.stop_frame] == segment.stop
        assert 0 < segment.rest_speed < segment.threshold


def test_labels_of_reach_grasp_place(joined):
    recording, _ = joined
    labels = [label_segment(recording, s) for s in segment_actions(recording)]
    assert [(lab.kind, lab.target, lab.grasp_id) for lab in labels] == \
        [("reach", "cup_2", 0), ("grasp", "cup_2", 0), ("place", "cup_2", 0)]
    assert all(lab.distance < 0.02 for lab in labels)


def test_labels_of_another_object():
    recording, _ = continuous_recording(target="bowl", seed=11)
    labels = [label_segment(recording, s) for s in segment_actions(recording)]
    assert [(lab.kind, lab.target, lab.grasp_id) for lab in labels] == \
        [("reach", "bowl", 2), ("grasp", "bowl", 2), ("place", "bowl", 2)]


def test_nothing_near_is_unknown(joined):
    recording, _ = joined
    away = recording._replace(wrist=recording.wrist + np.array([0.0, 0.3, 0.2]))
    label = label_segment(away, segment_actions(away)[0])
    assert label == SegmentLabel("reach", UNKNOWN_TARGET, NO_GRASP, label.distance)
    assert label.distance > 0.05


def test_thresholds_move_the_cut(joined):
    recording, _ = joined
    # A huge min_gap merges everything into one movement; a tiny recording-wide cut too.
    merged = segment_actions(recording, min_gap=5.0)
    assert len(merged) == 1
    lower = segment_actions(recording, speed_threshold=0.05)
    default = segment_actions(recording)
    assert lower[0].threshold < default[0].threshold
    assert isinstance(default[0], Segment) and default[0].duration > 0
    assert segment_actions(recording, min_duration=30.0) == ()


def test_still_recording_has_no_segment(joined):
    recording, _ = joined
    still = recording._replace(wrist=np.tile(recording.wrist[0], (recording.frames, 1)))
    assert segment_actions(still) == ()


@pytest.mark.parametrize("options", [{"speed_threshold": 1.5}, {"min_gap": 0.0},
                                     {"smoothing": -1.0}, {"min_duration": float("nan")}])
def test_bad_options(joined, options):
    recording, _ = joined
    with pytest.raises(InputError, match=f"field '{next(iter(options))}'"):
        segment_actions(recording, **options)
