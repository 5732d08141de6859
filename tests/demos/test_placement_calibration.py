"""Placement: a generated HAS, walked and turned in a mocap world frame, comes back to the robot frame."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.placement import (
    Calibration,
    body_frame,
    default_calibration,
    place_in_robot_frame,
)
from imfo_runtime.demos.recording import ArmRecording
from imfo_runtime.demos.synth import synthesize_action
from imfo_runtime.errors import InputError
from imfo_runtime.robot.human import anthropometric_arm

SHOULDER_WIDTH = 0.36
PELVIS_BELOW = np.array([-0.18, -0.05, -0.50])  # pelvis from the right shoulder (robot frame)


def yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def robot_frame_recording(has: np.ndarray, *, source: str = "synthetic.bvh") -> ArmRecording:
    """An ArmRecording in the robot frame from HAS columns (the generator's seated demonstrator,
    facing +y: right = +x); pelvis fixed below the mean shoulder, left shoulder 36 cm to -x."""
    shoulder = has[:, 0:3]
    pelvis = np.tile(shoulder.mean(axis=0) + PELVIS_BELOW, (len(has), 1))
    left = shoulder - np.array([SHOULDER_WIDTH, 0.0, 0.0])
    return ArmRecording(times=has[:, 10] - has[0, 10], shoulder=shoulder.copy(),
                        elbow=has[:, 3:6].copy(), wrist=has[:, 6:9].copy(), pelvis=pelvis,
                        left_shoulder=left, source=source, units="m", up_axis="z",
                        frame_rate=float((len(has) - 1) / (has[-1, 10] - has[0, 10])),
                        joint_names={"shoulder": "RightArm", "elbow": "RightForeArm",
                                     "wrist": "RightHand", "pelvis": "Hips",
                                     "left_shoulder": "LeftArm"})


def walk_and_turn(recording: ArmRecording, *, seed: int = 0) -> ArmRecording:
    """The same motion with the person walking (a drifting translation) and turning (yaw) in the
    mocap world: every frame moved rigidly by its own yaw and translation."""
    rng = np.random.default_rng(seed)
    times = recording.times
    span = float(times[-1])
    angles = 0.4 + 1.2 * np.sin(2 * np.pi * times / span) + 0.3 * times / span
    walk = np.stack([1.5 + 0.8 * times / span, -2.0 + 0.5 * np.sin(np.pi * times / span),
                     0.02 * np.sin(4 * np.pi * times / span)], axis=1) + rng.normal(0, 1e-3, 3)
    centre = recording.pelvis[0]

    def move(track: np.ndarray) -> np.ndarray:
        return np.stack([yaw(a) @ (p - centre) + w for a, p, w in zip(angles, track, walk, strict=True)])

    return recording._replace(**{role: move(getattr(recording, role))
                                 for role in ("shoulder", "elbow", "wrist", "pelvis",
                                              "left_shoulder")})


@pytest.fixture(scope="module")
def generated_has() -> np.ndarray:
    return np.asarray(synthesize_action(kind="reach", target="cup_1", duration=6.0, seed=4).has)


def test_default_calibration_is_the_generators_demonstrator():
    arm = anthropometric_arm()
    calibration = default_calibration()
    np.testing.assert_allclose(calibration.shoulder, arm.shoulder)
    np.testing.assert_allclose(calibration.forward, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(np.cross(calibration.forward, [0, 0, 1]), arm.right)
    assert calibration.height_offset == 0.0


def test_body_frame_axes(generated_has):
    moved = walk_and_turn(robot_frame_recording(generated_has))
    origins, rotations = body_frame(moved)
    np.testing.assert_allclose(origins, moved.pelvis)
    np.testing.assert_allclose(np.einsum("tji,tjk->tik", rotations, rotations),
                               np.broadcast_to(np.eye(3), rotations.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0)
    np.testing.assert_allclose(rotations[:, :, 2], np.broadcast_to([0, 0, 1.0], (len(origins), 3)))
    line = moved.shoulder - moved.left_shoulder
    np.testing.assert_allclose(np.einsum("ti,ti->t", rotations[:, :, 0], line), SHOULDER_WIDTH)


def test_walking_and_turning_round_trip_within_a_millimetre(generated_has):
    original = robot_frame_recording(generated_has)
    moved = walk_and_turn(original)
    assert np.abs(moved.wrist - original.wrist).max() > 0.5  # really moved
    calibration = Calibration(shoulder=generated_has[:, 0:3].mean(axis=0))
    placed = place_in_robot_frame(moved, calibration=calibration)
    for role, columns in (("shoulder", slice(0, 3)), ("elbow", slice(3, 6)), ("wrist", slice(6, 9))):
        assert np.abs(getattr(placed, role) - generated_has[:, columns]).max() < 1e-3, role
    np.testing.assert_allclose(placed.times, original.times)
    assert (placed.source, placed.units, placed.up_axis, placed.joint_names) == \
        (moved.source, moved.units, moved.up_axis, moved.joint_names)


def test_default_placement_puts_the_mean_shoulder_on_the_generators(generated_has):
    moved = walk_and_turn(robot_frame_recording(generated_has))
    placed = place_in_robot_frame(moved)
    np.testing.assert_allclose(placed.shoulder.mean(axis=0), anthropometric_arm().shoulder,
                               atol=1e-12)
    shift = anthropometric_arm().shoulder - generated_has[:, 0:3].mean(axis=0)
    assert np.abs(placed.wrist - (generated_has[:, 6:9] + shift)).max() < 1e-3
    raised = place_in_robot_frame(moved, calibration=Calibration(height_offset=0.1))
    np.testing.assert_allclose(raised.wrist - placed.wrist, np.tile([0, 0, 0.1], (len(placed.times), 1)),
                               atol=1e-12)


def test_facing_another_way_turns_the_placement(generated_has):
    moved = walk_and_turn(robot_frame_recording(generated_has))
    placed = place_in_robot_frame(moved, calibration=Calibration(forward=np.array([1.0, 0, 0])))
    reach = placed.wrist - placed.shoulder
    base = place_in_robot_frame(moved)
    base_reach = base.wrist - base.shoulder
    # Facing +x instead of +y: robot vectors turned by -90 deg about z.
    np.testing.assert_allclose(reach, base_reach @ yaw(-np.pi / 2).T, atol=1e-9)


def test_bad_calibration_and_degenerate_shoulders(generated_has):
    recording = robot_frame_recording(generated_has)
    with pytest.raises(InputError, match="forward"):
        place_in_robot_frame(recording, calibration=Calibration(forward=np.array([0, 0, 1.0])))
    with pytest.raises(InputError, match="shoulder"):
        place_in_robot_frame(recording, calibration=Calibration(shoulder=np.array([np.nan, 0, 0])))
    flat = recording._replace(left_shoulder=recording.shoulder + np.array([0, 0, 0.3]))
    with pytest.raises(InputError, match="synthetic.bvh: field 'left_shoulder' frame 0"):
        body_frame(flat)
