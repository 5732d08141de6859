"""The HAS/RAS data model and every bad-input case of validate_action / DemoSet."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.schema import (
    HAS_COLUMNS,
    RAS_COLUMNS,
    SCHEMA_VERSION,
    Action,
    DemoSet,
    check_schema_version,
    validate_action,
)
from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER


def _with(action: Action, *, has=None, ras=None, **labels) -> Action:
    return Action(
        action.has if has is None else has, action.ras if ras is None else ras,
        labels.get("kind", action.kind), labels.get("target", action.target),
        labels.get("speed", action.speed), labels.get("action_id", action.action_id),
    )


def _one_line(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    return message


def test_valid_action_properties(action_factory):
    action = validate_action(action_factory(frames=7, duration=12.5, grasp=2, action_id=4))
    assert action.frames == 7
    assert action.duration == pytest.approx(12.5)
    assert action.grasp == 2
    assert action.joints.shape == (7, 6)
    assert action.hand_path.shape == (7, 3)
    np.testing.assert_array_equal(action.times, action.has[:, 10])
    assert len(HAS_COLUMNS) == 11 and len(RAS_COLUMNS) == 8


def test_action_arrays_are_read_only_copies(action_factory):
    source = action_factory()
    has = source.has.copy()
    action = Action(has, source.ras, "reach", "cup_1", "normal", 0)
    has[0, 0] = 99.0
    assert action.has[0, 0] != 99.0
    with pytest.raises(ValueError):
        action.has[0, 0] = 1.0


def test_nan_in_has_names_action_field_column_and_frame(action_factory):
    action = action_factory(action_id=3)
    has = action.has.copy()
    has[2, 4] = np.nan
    with pytest.raises(InputError, match=r"action 3: field 'has' column 4 \(elbow_y\): value nan "
                                         r"at frame 2 is not finite") as excinfo:
        validate_action(_with(action, has=has))
    _one_line(excinfo)


def test_inf_in_ras(action_factory):
    action = action_factory(action_id=5)
    ras = action.ras.copy()
    ras[1, 0] = np.inf
    with pytest.raises(InputError, match=r"action 5: field 'ras' column 0 \(j1\): value inf"):
        validate_action(_with(action, ras=ras))


@pytest.mark.parametrize(("name", "columns"), [("has", 10), ("has", 12), ("ras", 7), ("ras", 9)])
def test_wrong_column_count(action_factory, name, columns):
    action = action_factory(action_id=1)
    bad = np.zeros((action.frames, columns))
    with pytest.raises(InputError, match=rf"action 1: field '{name}' shape \(6, {columns}\) is not"):
        validate_action(_with(action, **{name: bad}))


def test_non_increasing_time(action_factory):
    action = action_factory(action_id=2)
    has, ras = action.has.copy(), action.ras.copy()
    has[3, 10] = has[2, 10]
    ras[3, 7] = ras[2, 7]
    with pytest.raises(InputError, match=r"action 2: field 'has' column 10 \(t\): value .* at "
                                         r"frame 3 is not > .* at frame 2"):
        validate_action(_with(action, has=has, ras=ras))


def test_time_not_starting_at_zero(action_factory):
    action = action_factory(action_id=8)
    has, ras = action.has.copy(), action.ras.copy()
    has[:, 10] += 1.5
    ras[:, 7] += 1.5
    with pytest.raises(InputError, match=r"action 8: field 'has' column 10 \(t\): value 1.5 at "
                                         r"frame 0 is not 0"):
        validate_action(_with(action, has=has, ras=ras))


def test_ras_time_must_equal_has_time(action_factory):
    action = action_factory()
    ras = action.ras.copy()
    ras[2, 7] += 0.01
    with pytest.raises(InputError, match=r"field 'ras' column 7 \(t\): value .* at frame 2 differs "
                                         "from the HAS timestamp"):
        validate_action(_with(action, ras=ras))


@pytest.mark.parametrize("value", [3.0, -1.0, 0.5])
def test_grasp_id_outside_set(action_factory, value):
    action = action_factory(action_id=6)
    has, ras = action.has.copy(), action.ras.copy()
    has[4, 9] = value
    ras[4, 6] = value
    with pytest.raises(InputError, match=r"action 6: field 'has' column 9 \(grasp\): value .* at "
                                         r"frame 4 is not a grasp id in \{0, 1, 2\}"):
        validate_action(_with(action, has=has, ras=ras))


def test_unknown_target_has_no_grasp(action_factory):
    action = action_factory(action_id=3)
    has, ras = action.has.copy(), action.ras.copy()
    has[:, 9] = ras[:, 6] = -1.0
    unknown = validate_action(_with(action, has=has, ras=ras, target="unknown"))
    assert (unknown.target, unknown.grasp) == ("unknown", -1)
    # a real grasp id on an unknown target, and -1 on a known one, are both refused
    with pytest.raises(InputError, match=r"action 3: field 'has' column 9 \(grasp\): value [0-2] at "
                                         r"frame 0 is not -1 \(target 'unknown' has no grasp\)"):
        validate_action(_with(action, target="unknown"))
    with pytest.raises(InputError, match=r"value -1 at frame 0 is not a grasp id in \{0, 1, 2\}"):
        validate_action(_with(action, has=has, ras=ras, target="cup_1"))


def test_grasp_mismatch_between_has_and_ras(action_factory):
    action = action_factory(grasp=1)
    ras = action.ras.copy()
    ras[:, 6] = 2.0
    with pytest.raises(InputError, match=r"field 'ras' column 6 \(grasp\): value 2 at frame 0 "
                                         "differs from the HAS grasp id 1"):
        validate_action(_with(action, ras=ras))


@pytest.mark.parametrize("frames", [0, 1])
def test_fewer_than_two_frames(action_factory, frames):
    action = action_factory()
    with pytest.raises(InputError, match=rf"field 'has' has {frames} frame\(s\); at least 2"):
        validate_action(_with(action, has=action.has[:frames], ras=action.ras[:frames]))


def test_has_ras_length_mismatch(action_factory):
    action = action_factory(frames=6, action_id=9)
    with pytest.raises(InputError, match=r"action 9: field 'ras' has 5 frames but 'has' has 6"):
        validate_action(_with(action, ras=action.ras[:5]))


@pytest.mark.parametrize(("joint", "value"), [(1, ARM_LOWER[1] - 0.01), (2, ARM_UPPER[2] + 0.01),
                                              (0, ARM_UPPER[0] + 1.0)])
def test_joint_angle_outside_jaco_limits(action_factory, joint, value):
    action = action_factory(action_id=11)
    ras = action.ras.copy()
    ras[3, joint] = value
    with pytest.raises(InputError, match=rf"action 11: field 'ras' column {joint} \(j{joint + 1}\): "
                                         rf"value .* rad at frame 3 is outside the JACO limits"):
        validate_action(_with(action, ras=ras))


@pytest.mark.parametrize(("field", "value"), [("kind", "move"), ("target", "plate"),
                                              ("speed", "fast")])
def test_unknown_labels(action_factory, field, value):
    action = action_factory(action_id=4)
    with pytest.raises(InputError, match=rf"action 4: field '{field}' value '{value}' is not one of"):
        validate_action(_with(action, **{field: value}))


def test_action_id_must_be_a_non_negative_integer(action_factory):
    action = action_factory()
    with pytest.raises(InputError, match=r"field 'action_id' value -1 is not an integer >= 0"):
        validate_action(_with(action, action_id=-1))
    with pytest.raises(InputError, match=r"field 'action_id' value 1.5 is not an integer"):
        _with(action, action_id=1.5)


def test_demoset_stacks_and_selects(action_factory):
    actions = (action_factory(action_id=0, speed="low", frames=4),
               action_factory(action_id=1, speed="high", kind="grasp", frames=5),
               action_factory(action_id=2, speed="low", target="bowl", frames=6))
    demos = DemoSet(actions, {"seed": 3})
    assert demos.has_matrix().shape == (15, 11)
    assert demos.ras_matrix().shape == (15, 8)
    assert list(demos.speeds_per_frame()) == ["low"] * 4 + ["high"] * 5 + ["low"] * 6
    assert list(demos.action_ids_per_frame()[:5]) == [0, 0, 0, 0, 1]
    assert demos.select(speed="low").action_ids == (0, 2)
    assert demos.select(kind="grasp").action_ids == (1,)
    assert demos.select(speed={"low", "high"}, target="bowl").action_ids == (2,)
    assert demos.select(action_ids=[1, 2]).action_ids == (1, 2)
    assert demos.by_id(2).target == "bowl"
    assert demos.meta["schema_version"] == SCHEMA_VERSION
    assert demos.meta["thresholds"] == {"high_below": 7.0, "low_from": 14.0}
    with pytest.raises(InputError, match=r"select: field 'speed' value 'fast'"):
        demos.select(speed="fast")
    with pytest.raises(InputError, match=r"field 'action_id' value 7 is not in this set"):
        demos.by_id(7)


def test_demoset_meta_is_immutable_and_json(action_factory):
    demos = DemoSet((action_factory(),), {"seed": 1})
    with pytest.raises(TypeError):
        demos.meta["seed"] = 2  # type: ignore[index]
    with pytest.raises(InputError, match=r"field 'meta' is not JSON-serialisable"):
        DemoSet((action_factory(),), {"bad": object()})


def test_demoset_validates_actions_and_unique_ids(action_factory):
    with pytest.raises(InputError, match=r"action 0: field 'action_id' value 0 is used twice"):
        DemoSet((action_factory(action_id=0), action_factory(action_id=0)))
    action = action_factory(action_id=2)
    has = action.has.copy()
    has[0, 0] = np.nan
    with pytest.raises(InputError, match=r"action 2: field 'has'"):
        DemoSet((_with(action, has=has),))


@pytest.mark.parametrize("version", [0, 2, "1", None, True])
def test_unknown_schema_version(action_factory, version):
    with pytest.raises(InputError, match=r"field 'schema_version' value .* is not supported"):
        DemoSet((action_factory(),), {"schema_version": version})
    with pytest.raises(InputError, match=r"schema_version"):
        check_schema_version(version)
