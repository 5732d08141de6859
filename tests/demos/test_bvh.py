"""BVH reading: round trip of the project's own human model, default mappings, bad files."""

from __future__ import annotations

import bvhio
import numpy as np
import pytest

from imfo_runtime.demos.bvh import CMU_JOINT_NAMES, read_bvh, write_bvh
from imfo_runtime.demos.synth import synthesize_action
from imfo_runtime.errors import InputError

TOLERANCE = 1e-4  # 0.1 mm


@pytest.fixture(scope="module")
def arm():
    """Synthetic HAS (metres, z up) with a plausible pelvis and left shoulder."""
    has = synthesize_action(kind="reach", target="cup_1", duration=5.0, seed=1).has
    shoulder = has[:, 0:3]
    return {"shoulder": shoulder, "elbow": has[:, 3:6], "wrist": has[:, 6:9],
            "pelvis": shoulder + [0.18, 0.0, -0.45], "left_shoulder": shoulder + [0.35, 0.0, 0.0],
            "times": has[:, 10]}


def _write(path, arm, **options):
    tracks = {role: arm[role] for role in CMU_JOINT_NAMES}
    return write_bvh(path, **tracks, frame_time=float(arm["times"][1] - arm["times"][0]),
                     **options)


def _assert_same_arm(recording, arm):
    for role in CMU_JOINT_NAMES:
        assert np.abs(getattr(recording, role) - arm[role]).max() < TOLERANCE, role
    assert np.allclose(recording.times, arm["times"], atol=1e-9, rtol=0)


def test_round_trip_cm_y_up(tmp_path, arm):
    recording = read_bvh(_write(tmp_path / "take.bvh", arm))
    _assert_same_arm(recording, arm)
    assert (recording.units, recording.up_axis) == ("cm", "y")
    assert recording.joint_names == CMU_JOINT_NAMES
    assert recording.frame_rate == pytest.approx(19.8)
    assert recording.source.endswith("take.bvh")


@pytest.mark.parametrize(("units", "up_axis"), [("mm", "y"), ("m", "z"), ("cm", "z")])
def test_round_trip_other_units_and_axes_are_detected(tmp_path, arm, units, up_axis):
    recording = read_bvh(_write(tmp_path / "t.bvh", arm, units=units, up_axis=up_axis))
    _assert_same_arm(recording, arm)
    assert (recording.units, recording.up_axis) == (units, up_axis)


def test_bvhio_world_positions_agree_with_the_written_joints(tmp_path, arm):
    path = _write(tmp_path / "t.bvh", arm, units="m", up_axis="z")
    root = bvhio.readAsHierarchy(str(path))
    hand = root.filter("RightHand")[0]
    root.loadPose(42)
    assert np.allclose(tuple(hand.PositionWorld), arm["wrist"][42], atol=1e-6)


def test_mixamo_names_map_by_default(tmp_path, arm):
    names = {role: f"mixamorig:{name}" for role, name in CMU_JOINT_NAMES.items()}
    recording = read_bvh(_write(tmp_path / "mixamo.bvh", arm, joint_names=names))
    _assert_same_arm(recording, arm)
    assert recording.joint_names["shoulder"] == "mixamorig:RightArm"


def test_override_mapping(tmp_path, arm):
    names = {**CMU_JOINT_NAMES, "shoulder": "Arm_R", "elbow": "Elbow_R"}
    path = _write(tmp_path / "custom.bvh", arm, joint_names=names)
    with pytest.raises(InputError, match=r"custom\.bvh: no joint for role 'shoulder'"):
        read_bvh(path)
    recording = read_bvh(path, mapping={"shoulder": "Arm_R", "elbow": "elbow_r"})
    _assert_same_arm(recording, arm)
    assert recording.joint_names["elbow"] == "Elbow_R"


def test_wrong_units_are_refused(tmp_path, arm):
    path = _write(tmp_path / "mm.bvh", arm, units="mm")
    with pytest.raises(InputError, match=r"mm\.bvh: upper arm .* probably wrong units"):
        read_bvh(path, units="m")


def test_wrong_mapping_is_refused_by_the_arm_check(tmp_path, arm):
    path = _write(tmp_path / "t.bvh", arm)
    with pytest.raises(InputError, match=r"upper arm \(shoulder-elbow\) median length"):
        read_bvh(path, mapping={"elbow": "RightArm", "shoulder": "Hips"}, units="cm")


def test_missing_file_and_csv(tmp_path):
    with pytest.raises(InputError, match=r"nope\.bvh: BVH file not found"):
        read_bvh(tmp_path / "nope.bvh")
    csv = tmp_path / "take.csv"
    csv.write_text("t,shoulder_x\n0,1\n")
    with pytest.raises(InputError, match=r"take\.csv: line 1: expected 'HIERARCHY'"):
        read_bvh(csv)
    binary = tmp_path / "bin.bvh"
    binary.write_bytes(b"HIER\n\xff\xfe")
    with pytest.raises(InputError, match=r"bin\.bvh: line 2: not text"):
        read_bvh(binary)


def _lines(path):
    return path.read_text().splitlines()


def test_truncated_motion_names_the_line(tmp_path, arm):
    path = _write(tmp_path / "cut.bvh", arm)
    lines = _lines(path)
    path.write_text("\n".join(lines[:-10]) + "\n")
    with pytest.raises(InputError, match=rf"cut\.bvh: line {len(lines) - 9}: file ends where "
                                         r"frame 90 of 100 was expected \(truncated\?\)"):
        read_bvh(path)
    path.write_text("\n".join(lines[:12]) + "\n")
    with pytest.raises(InputError, match=r"cut\.bvh: line 13: file ends where"):
        read_bvh(path)


def test_wrong_value_count_names_the_line(tmp_path, arm):
    path = _write(tmp_path / "short.bvh", arm)
    lines = _lines(path)
    index = lines.index("MOTION") + 3 + 5
    lines[index] = " ".join(lines[index].split()[:-1])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=rf"short\.bvh: line {index + 1}: frame 5 has 35 values, "
                                         r"expected 36"):
        read_bvh(path)
    lines[index] = lines[index] + " x1"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=rf"line {index + 1}: expected frame 5: 36 numbers"):
        read_bvh(path)


def test_bad_header_lines(tmp_path, arm):
    path = _write(tmp_path / "bad.bvh", arm)
    lines = _lines(path)
    channels = [line.strip() for line in lines].index("JOINT RightForeArm") + 3
    broken = [*lines[:channels], lines[channels].replace("CHANNELS 6", "CHANNELS 5"),
              *lines[channels + 1:]]
    path.write_text("\n".join(broken) + "\n")
    with pytest.raises(InputError, match=rf"bad\.bvh: line {channels + 1}: expected CHANNELS n"):
        read_bvh(path)
    lines[lines.index("MOTION") + 2] = "Frame Time: 0"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"expected 'Frame Time:' and a positive number"):
        read_bvh(path)


def test_rotation_channels_follow_each_joints_channel_order(tmp_path):
    """A CMU-style file (rotations only below the root, mixed orders) gives the FK positions."""
    from scipy.spatial.transform import Rotation

    offsets = {"RightArm": [-18.0, 45.0, 0.0], "RightForeArm": [0.0, -30.0, 0.0],
               "RightHand": [0.0, -26.0, 0.0], "LeftArm": [18.0, 45.0, 0.0]}
    orders = {"Hips": "ZXY", "RightArm": "XYZ", "RightForeArm": "ZXY", "LeftArm": "ZXY"}
    angles = {"Hips": [10.0, -5.0, 30.0], "RightArm": [20.0, 35.0, -40.0],
              "RightForeArm": [0.0, 60.0, 15.0], "LeftArm": [5.0, 5.0, 5.0]}
    root_position = [3.0, 95.0, -2.0]

    def channels(name):
        return " ".join(f"{axis}rotation" for axis in orders[name])

    text = f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {channels("Hips")}
  JOINT RightArm
  {{
    OFFSET {" ".join(map(str, offsets["RightArm"]))}
    CHANNELS 3 {channels("RightArm")}
    JOINT RightForeArm
    {{
      OFFSET {" ".join(map(str, offsets["RightForeArm"]))}
      CHANNELS 3 {channels("RightForeArm")}
      JOINT RightHand
      {{
        OFFSET {" ".join(map(str, offsets["RightHand"]))}
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {{
          OFFSET 0 -8 0
        }}
      }}
    }}
  }}
  JOINT LeftArm
  {{
    OFFSET {" ".join(map(str, offsets["LeftArm"]))}
    CHANNELS 3 {channels("LeftArm")}
    End Site
    {{
      OFFSET 0 -30 0
    }}
  }}
}}
MOTION
Frames: 2
Frame Time: 0.01
"""
    row = [*root_position, *angles["Hips"], *angles["RightArm"], *angles["RightForeArm"],
           0.0, 0.0, 0.0, *angles["LeftArm"]]
    path = tmp_path / "cmu.bvh"
    path.write_text(text + (" ".join(map(str, row)) + "\n") * 2)
    recording = read_bvh(path, units="cm", up_axis="y")

    def rotation(name):
        return Rotation.from_euler(orders[name], angles[name], degrees=True)  # upper: intrinsic

    hips = rotation("Hips")
    shoulder = root_position + hips.apply(offsets["RightArm"])
    arm = hips * rotation("RightArm")
    elbow = shoulder + arm.apply(offsets["RightForeArm"])
    wrist = elbow + (arm * rotation("RightForeArm")).apply(offsets["RightHand"])
    left = root_position + hips.apply(offsets["LeftArm"])
    expected = {"pelvis": root_position, "shoulder": shoulder, "elbow": elbow, "wrist": wrist,
                "left_shoulder": left}
    turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y up -> z up
    for role, value in expected.items():
        assert np.allclose(getattr(recording, role)[1], turn @ np.asarray(value) / 100,
                           atol=TOLERANCE), role
