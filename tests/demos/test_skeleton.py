"""Joint-name mappings, units, axes and arm plausibility shared by the mocap readers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from imfo_runtime.demos.skeleton import (
    BVH_JOINT_NAMES,
    C3D_MARKER_NAMES,
    check_arm_lengths,
    detect_units,
    detect_up_axis,
    from_z_up,
    parse_mapping_text,
    read_mapping_file,
    resolve_mapping,
    to_metres,
    to_z_up,
)
from imfo_runtime.errors import InputError

CMU = ["Hips", "Spine", "RightShoulder", "RightArm", "RightForeArm", "RightHand", "LeftShoulder",
       "LeftArm"]


def test_cmu_mapping_uses_the_upper_arm_joint_not_the_clavicle():
    assert resolve_mapping(CMU, source="a.bvh") == {
        "shoulder": "RightArm", "elbow": "RightForeArm", "wrist": "RightHand", "pelvis": "Hips",
        "left_shoulder": "LeftArm"}


def test_mixamo_and_xsens_names_map_by_default():
    mixamo = [f"mixamorig:{name}" for name in CMU]
    assert resolve_mapping(mixamo)["shoulder"] == "mixamorig:RightArm"
    xsens = ["Pelvis", "RightUpperArm", "RightForeArm", "RightHand", "LeftUpperArm"]
    assert resolve_mapping(xsens) == {"shoulder": "RightUpperArm", "elbow": "RightForeArm",
                                      "wrist": "RightHand", "pelvis": "Pelvis",
                                      "left_shoulder": "LeftUpperArm"}


def test_matching_is_case_blind_and_overrides_win():
    names = ["hips", "rightarm", "rightforearm", "righthand", "leftarm", "RightShoulder"]
    resolved = resolve_mapping(names, mapping={"shoulder": "RightShoulder"})
    assert resolved["shoulder"] == "RightShoulder" and resolved["elbow"] == "rightforearm"


def test_plug_in_gait_markers_average_and_fall_back():
    full = ["LASI", "RASI", "LPSI", "RPSI", "RSHO", "LSHO", "RELB", "RWRA", "RWRB"]
    resolved = resolve_mapping(full, defaults=C3D_MARKER_NAMES)
    assert resolved["wrist"] == ("RWRA", "RWRB")
    assert resolved["pelvis"] == ("LASI", "RASI", "LPSI", "RPSI")
    fewer = resolve_mapping(["Sub:LASI", "Sub:RASI", "Sub:RSHO", "Sub:LSHO", "Sub:RELB",
                             "Sub:RWRB"], defaults=C3D_MARKER_NAMES)
    assert fewer["wrist"] == "Sub:RWRB" and fewer["pelvis"] == ("Sub:LASI", "Sub:RASI")


def test_missing_role_names_the_file_the_role_and_some_names():
    with pytest.raises(InputError, match=r"take\.bvh: no joint for role 'wrist' .*RightArm"):
        resolve_mapping([n for n in CMU if n != "RightHand"], source="take.bvh")
    with pytest.raises(InputError, match=r"--map role 'elbow' names 'Nope', not in the file"):
        resolve_mapping(CMU, mapping={"elbow": "Nope"}, source="take.bvh")
    with pytest.raises(InputError, match=r"role 'hand' is not one of"):
        resolve_mapping(CMU, mapping={"hand": "RightHand"})
    with pytest.raises(InputError, match=r"matches several names"):
        resolve_mapping(["A:RightArm", "B:RightArm"], mapping={"shoulder": "RightArm"})


def test_parse_mapping_text_and_file(tmp_path):
    assert parse_mapping_text("shoulder=RightArm, pelvis=LASI+RASI") == {
        "shoulder": "RightArm", "pelvis": ("LASI", "RASI")}
    with pytest.raises(InputError, match=r"--map: mapping entry 'shoulder' is not role=NAME"):
        parse_mapping_text("shoulder")
    with pytest.raises(InputError, match=r"role 'knee' is not one of"):
        parse_mapping_text("knee=RKNE")
    good = tmp_path / "map.json"
    good.write_text(json.dumps({"wrist": ["RWRA", "RWRB"], "elbow": "RELB"}))
    assert read_mapping_file(good) == {"wrist": ("RWRA", "RWRB"), "elbow": "RELB"}
    bad = tmp_path / "bad.json"
    bad.write_text('{"wrist":\n  }')
    with pytest.raises(InputError, match=r"bad\.json: line 2: not a JSON mapping"):
        read_mapping_file(bad)
    with pytest.raises(InputError, match=r"mapping file not found"):
        read_mapping_file(tmp_path / "none.json")


@pytest.mark.parametrize(("length", "units"), [(0.31, "m"), (31.0, "cm"), (310.0, "mm")])
def test_detect_units_from_the_upper_arm(length, units):
    assert detect_units(np.full(10, length)) == units
    assert to_metres(np.array([length]), units)[0] == pytest.approx(0.31)


def test_detect_units_refuses_an_implausible_arm():
    with pytest.raises(InputError, match=r"x\.bvh: median shoulder-elbow distance 3 \(file units\)"):
        detect_units(np.full(5, 3.0), source="x.bvh")


def test_y_up_goes_to_z_up_and_back():
    assert np.allclose(to_z_up(np.array([1.0, 2.0, 3.0]), "y"), [1.0, -3.0, 2.0])
    assert np.allclose(to_z_up(np.array([[0.0, 1.0, 0.0]]), "y"), [[0.0, 0.0, 1.0]])
    points = np.arange(12.0).reshape(4, 3)
    assert np.allclose(to_z_up(from_z_up(points, "y"), "y"), points)
    assert np.array_equal(to_z_up(points, "z"), points)
    with pytest.raises(InputError, match=r"'up_axis' value 'x' is not y or z"):
        to_z_up(points, "x")


@given(arrays(np.float64, (5, 3), elements=st.floats(-10, 10)))
def test_to_z_up_is_a_proper_rotation(points):
    turned = to_z_up(points, "y")
    assert np.allclose(np.linalg.norm(turned, axis=1), np.linalg.norm(points, axis=1))
    basis = to_z_up(np.eye(3), "y").T
    assert np.linalg.det(basis) == pytest.approx(1.0)


def test_detect_up_axis():
    pelvis = np.zeros((4, 3))
    assert detect_up_axis(pelvis, pelvis + [0.0, 0.0, 0.5], default="y") == "z"
    assert detect_up_axis(pelvis, pelvis + [0.05, 0.5, 0.0], default="z") == "y"
    assert detect_up_axis(pelvis, pelvis + [0.5, 0.0, 0.0], default="y") == "y"


def _arm(upper: float, fore: float, frames: int = 20):
    shoulder = np.zeros((frames, 3))
    elbow = shoulder + [0.0, 0.0, -upper]
    wrist = elbow + [fore, 0.0, 0.0]
    return shoulder, elbow, wrist


def test_check_arm_lengths():
    check_arm_lengths(*_arm(0.3, 0.25), source="ok.c3d")
    with pytest.raises(InputError, match=r"w\.c3d: upper arm .* 300 m .*probably wrong units"):
        check_arm_lengths(*_arm(300.0, 250.0), source="w.c3d")
    shoulder, elbow, wrist = _arm(0.3, 0.25)
    wrist[7] += [0.1, 0.0, 0.0]
    with pytest.raises(InputError, match=r"forearm .* at frame 7 is 40 % off .*wrong joint mapping"):
        check_arm_lengths(shoulder, elbow, wrist, source="j.bvh")


def test_default_tables_cover_every_role():
    assert set(BVH_JOINT_NAMES) == set(C3D_MARKER_NAMES) == {
        "shoulder", "elbow", "wrist", "pelvis", "left_shoulder"}
