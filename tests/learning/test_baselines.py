"""The classic baselines of the generalisation protocol: replay, retarget, DMP, ProMP."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.demos.synth import generate_demos, synthesize_action
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import baselines
from imfo_runtime.learning.evaluation.methods import MethodRequest, make_method, run_method
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER
from imfo_runtime.robot.kinematics import grip_path

HELD_OUT_SEED = 2**31 + 5
OFFSET = np.array([0.1, 0.0, 0.0])


@pytest.fixture(scope="module")
def train_demos() -> DemoSet:
    return generate_demos(seed=0)


@pytest.fixture(scope="module")
def human():
    return synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=HELD_OUT_SEED)


@pytest.fixture(scope="module")
def displaced():
    return synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=HELD_OUT_SEED,
                             target_offset=OFFSET)


def _request(action, duration: float | None = None) -> MethodRequest:
    return MethodRequest(action.has, action.kind, action.target, action.grasp,
                         action.duration if duration is None else duration)


def _mm(a: np.ndarray, b: np.ndarray) -> float:
    return 1e3 * float(np.linalg.norm(a - b))


def _check_shape(trajectory, frames: int, duration: float) -> None:
    assert trajectory.joints.shape == (frames, 6) and trajectory.times.shape == (frames,)
    np.testing.assert_allclose(trajectory.times, np.linspace(0.0, duration, frames), atol=1e-12)
    assert np.all(trajectory.joints >= ARM_LOWER) and np.all(trajectory.joints <= ARM_UPPER)


@pytest.mark.parametrize("duration", [10.0, 16.0, 5.2])
def test_replay_is_the_training_demonstration_nearest_in_log_duration(train_demos, human,
                                                                      duration):
    pool = [a for a in train_demos if a.kind == "reach" and a.target == "cup_1"]
    assert len(pool) >= 3
    nearest = min(pool, key=lambda a: abs(np.log(a.duration / duration)))
    out = make_method("replay", model=None, train_demos=train_demos)(_request(human, duration))
    _check_shape(out, human.frames, duration)
    np.testing.assert_array_equal(out.joints, nearest.joints)  # same frame count: no resampling


def test_replay_resamples_at_equal_phase(train_demos, human):
    short = MethodRequest(human.has[::3], "reach", "cup_1", human.grasp, 10.0)
    out = baselines.replay_method(train_demos)(short)
    nearest = min((a for a in train_demos if a.kind == "reach" and a.target == "cup_1"),
                  key=lambda a: abs(np.log(a.duration / 10.0)))
    _check_shape(out, len(short.has), 10.0)
    np.testing.assert_allclose(out.joints[[0, -1]], nearest.joints[[0, -1]], atol=1e-12)


def test_replay_breaks_a_duration_tie_by_the_nearest_grip_path(human):
    other = synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=1, action_id=0)
    same = synthesize_action(kind="reach", target="cup_1", duration=10.0, seed=HELD_OUT_SEED,
                             action_id=1)
    for order in ((other, same), (same, other)):
        out = baselines.replay_method(DemoSet(order))(_request(human))
        np.testing.assert_array_equal(out.joints, same.joints)


def test_replay_does_not_follow_a_displaced_target(train_demos, displaced):
    out = baselines.replay_method(train_demos)(_request(displaced))
    assert _mm(grip_path(out.joints)[-1], grip_path(displaced.joints)[-1]) >= 80.0


@pytest.mark.parametrize("which", ["human", "displaced"])
def test_retarget_at_the_humans_duration_is_the_ground_truth(train_demos, which, request):
    truth = request.getfixturevalue(which)
    method = make_method("retarget", model=None, train_demos=train_demos)
    out = method(_request(truth))
    _check_shape(out, truth.frames, truth.duration)
    assert float(np.abs(out.joints - truth.joints).max()) < 1e-3
    assert _mm(grip_path(out.joints)[-1], grip_path(truth.joints)[-1]) < 1.0
    slower = method(_request(truth, 16.0))
    np.testing.assert_allclose(slower.joints, out.joints, atol=1e-12)
    _check_shape(slower, truth.frames, 16.0)


@pytest.mark.parametrize("name", ["dmp", "promp"])
def test_dmp_and_promp_start_and_end_at_the_humans_points(train_demos, displaced, name):
    method = make_method(name, model=None, train_demos=train_demos)
    grip = hand_to_grip(displaced.hand_path)
    out = method(_request(displaced, 12.0))
    _check_shape(out, displaced.frames, 12.0)
    path = grip_path(out.joints)
    assert _mm(path[0], grip[0]) < 2.0
    assert _mm(path[-1], grip[-1]) < 2.0
    # the continuous joints stay on the demonstrations' turn (no goal the long way round)
    demo = min((a for a in train_demos if a.kind == "reach" and a.target == "cup_1"),
               key=lambda a: abs(np.log(a.duration / 12.0)))
    assert float(np.abs(out.joints - demo.joints).max()) < np.pi
    np.testing.assert_array_equal(method(_request(displaced, 12.0)).joints, out.joints)


def test_dmp_shape_changes_with_the_requested_duration_only_through_the_weights(train_demos,
                                                                                human):
    method = baselines.dmp_method(train_demos)
    fast, slow = method(_request(human, 6.0)), method(_request(human, 16.0))
    assert float(np.abs(fast.joints - slow.joints).max()) > 0.02
    one = train_demos.select(kind="reach", target="cup_1")
    single = baselines.dmp_method(DemoSet(one.actions[:1], one.meta))
    fast, slow = single(_request(human, 6.0)), single(_request(human, 16.0))
    assert float(np.abs(fast.joints - slow.joints).max()) < 1e-3  # one demo: time-scaled only


@pytest.mark.parametrize("name", ["replay", "dmp", "promp"])
def test_a_kind_and_object_absent_from_training_is_refused(train_demos, human, name):
    without = train_demos.select(kind=("grasp", "place"))
    method = make_method(name, model=None, train_demos=without)
    with pytest.raises(InputError, match="field 'kind' value 'reach' with target 'cup_1'"):
        method(_request(human))
    result = run_method(method, _request(human))
    assert result.refused and result.trajectory is None and "field 'kind'" in result.reason


def test_an_unreachable_human_end_point_is_refused(train_demos, human):
    has = np.array(human.has)
    has[:, 0:9:3] += 1.5  # every joint centre 1.5 m further along x: beyond the JACO's reach
    far = MethodRequest(has, "reach", "cup_1", human.grasp, 10.0)
    with pytest.raises(InputError, match="field 'has' start point"):
        baselines.dmp_method(train_demos)(far)


@pytest.mark.parametrize("name", ["replay", "retarget", "dmp", "promp"])
def test_a_too_short_duration_is_refused_with_the_fastest_feasible_one(train_demos, human, name):
    method = make_method(name, model=None, train_demos=train_demos)
    result = run_method(method, _request(human, 1.5))
    assert result.refused and result.peak_speed_ratio > 1.0
    assert result.fastest_feasible_s is not None and result.fastest_feasible_s > 1.5
    at_fastest = run_method(method, _request(human, result.fastest_feasible_s))
    assert not at_fastest.refused
