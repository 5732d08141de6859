"""The learned correspondence (reproduce's default "correspond") and the baselines that learn from pairs."""

from __future__ import annotations

import numpy as np
import pytest
from _fixtures_learning import SMALL_MODEL_KWARGS

from imfo_runtime.learning.reproduction.correspondence import (
    DEPARTURE_NONE_MM,
    FADE_END,
    FADE_START,
    fade_weight,
    grip_velocity,
    lag_coefficient,
    pair_departures,
    predict_departure,
)

TAUGHT_TEACHER = "grip_offset"


@pytest.fixture(scope="module")
def taught_demos():
    """The shipped set's 30 actions with robot rows taught by a teacher that is not retargeting."""
    from imfo_runtime.demos.synth import generate_demos

    return generate_demos(seed=0, teacher=TAUGHT_TEACHER)


@pytest.fixture(scope="module")
def taught_model(taught_demos):
    from imfo_runtime.learning.model import train_imfo

    return train_imfo(taught_demos, **SMALL_MODEL_KWARGS)


def _path_rms_mm(joints_a: np.ndarray, joints_b: np.ndarray) -> float:
    from imfo_runtime.robot.kinematics import grip_path

    return 1000.0 * float(np.sqrt(np.mean(np.sum((grip_path(joints_a) - grip_path(joints_b)) ** 2,
                                                 axis=1))))


def test_fade_weight_is_full_inside_zero_outside_and_half_between():
    assert fade_weight(0.0) == 1.0
    assert fade_weight(FADE_START) == 1.0
    assert fade_weight(FADE_START + 1e-6) < 1.0
    assert fade_weight(0.5 * (FADE_START + FADE_END)) == pytest.approx(0.5)
    assert fade_weight(FADE_END) == 0.0
    assert fade_weight(FADE_END - 1e-6) > 0.0
    weights = [fade_weight(d) for d in np.linspace(0.0, 1.0, 101)]
    assert all(a >= b for a, b in zip(weights, weights[1:], strict=False))


def test_retargeted_pairs_teach_no_departure(small_imfo_model, learning_demos):
    # the shipped set's robot rows are the IK of the human's retargeted path (1 mm tolerance)
    pairs = pair_departures(small_imfo_model, frames=100)
    assert 1000.0 * np.max(np.linalg.norm(pairs.departure, axis=-1)) < DEPARTURE_NONE_MM
    from imfo_runtime.learning.reproduction import reproduce

    action = learning_demos.by_id(12)
    # at the human's own duration neither changes the shape: the same path, the same IK
    ours = reproduce(small_imfo_model, action, check_speed=False)
    warp = reproduce(small_imfo_model, action, check_speed=False, shaping="warp")
    assert ours.shaping == "correspond" and ours.correspondence == "none"
    assert ours.departure_mm < DEPARTURE_NONE_MM
    assert _path_rms_mm(ours.joints, warp.joints) < 1.0
    slower = reproduce(small_imfo_model, action, duration=action.duration * 1.3, check_speed=False)
    assert slower.correspondence == "none" and slower.departure_mm < DEPARTURE_NONE_MM


def test_taught_pairs_depart_and_correspond_reproduces_the_teacher(taught_model, taught_demos):
    from imfo_runtime.learning.reproduction import reproduce

    pairs = pair_departures(taught_model, frames=100)
    assert 1000.0 * np.sqrt(pairs.prior_variance) > 10.0  # the teacher's departure is there
    errors = {"correspond": [], "warp": []}
    for action in list(taught_demos)[::5]:
        for shaping in errors:
            result = reproduce(taught_model, action, check_speed=False, shaping=shaping)
            errors[shaping].append(_path_rms_mm(result.joints, action.joints))
    # warp copies the human's path at its own duration, so it errs by the whole departure
    assert np.mean(errors["warp"]) > 10.0
    assert np.mean(errors["correspond"]) < 0.3 * np.mean(errors["warp"])
    result = reproduce(taught_model, taught_demos.by_id(3), check_speed=False)
    assert result.correspondence == "learned" and result.departure_mm > 5.0
    assert result.departure_variance is not None and result.departure_variance.shape == (100,)


def test_departure_fades_to_plain_retargeting_far_from_every_demonstration(taught_model):
    pairs = pair_departures(taught_model, frames=100)
    human = pairs.human_grip[0]
    rows = np.array([0])
    near = predict_departure(taught_model, rows, human_grip=human, duration=float(pairs.durations[0]))
    assert near.weight == 1.0 and near.learned
    np.testing.assert_allclose(near.shift, pairs.departure[0], atol=1e-9)  # its own departure
    far = predict_departure(taught_model, rows, human_grip=human + [FADE_END + 0.01, 0.0, 0.0],
                            duration=float(pairs.durations[0]))
    assert far.weight == 0.0 and not far.learned
    assert np.all(far.shift == 0.0)
    np.testing.assert_allclose(far.variance, pairs.prior_variance)
    half = predict_departure(taught_model, rows,
                             human_grip=human + [0.5 * (FADE_START + FADE_END), 0.0, 0.0],
                             duration=float(pairs.durations[0]))
    np.testing.assert_allclose(half.shift, 0.5 * pairs.departure[0], atol=1e-9)


def test_an_action_without_a_grasp_gets_no_learned_departure(taught_model):
    pairs = pair_departures(taught_model, frames=100)
    none = predict_departure(taught_model, np.array([0, 1]), human_grip=pairs.human_grip[0],
                             duration=10.0, has_grasp=False)
    assert not none.learned and np.all(none.shift == 0.0)


def test_residual_linear_learns_the_departure_and_direct_gp_keeps_limits(taught_demos):
    from imfo_runtime.learning.evaluation.methods import MethodRequest, make_method
    from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER

    action = taught_demos.by_id(7)
    request = MethodRequest(np.asarray(action.has), action.kind, action.target, action.grasp,
                            action.duration)
    learned = make_method("residual_linear", model=None, train_demos=taught_demos)(request)
    plain = make_method("retarget", model=None, train_demos=taught_demos)(request)
    assert _path_rms_mm(plain.joints, action.joints) > 10.0
    assert _path_rms_mm(learned.joints, action.joints) < 0.5 * _path_rms_mm(plain.joints,
                                                                            action.joints)
    direct = make_method("direct_gp", model=None, train_demos=taught_demos)(request)
    assert direct.joints.shape == (100, 6)
    assert np.all(direct.joints >= ARM_LOWER - 1e-12) and np.all(direct.joints <= ARM_UPPER + 1e-12)
    assert direct.times[-1] == pytest.approx(action.duration)
    assert _path_rms_mm(direct.joints, action.joints) < 20.0  # a training action: interpolated


def test_grip_velocity_of_a_straight_path_at_constant_speed():
    grip = np.linspace([0.0, 0.0, 0.0], [0.3, 0.0, 0.4], 51)  # 0.5 m in 2 s
    np.testing.assert_allclose(grip_velocity(grip, 2.0), np.tile([0.15, 0.0, 0.2], (51, 1)))


def test_lag_coefficient_recovers_a_lag_and_is_zero_without_one():
    rng = np.random.default_rng(0)
    static = rng.normal(size=(1, 20, 3)) * 0.01
    velocities = rng.normal(size=(3, 20, 3)) * 0.1
    # the same habit at every speed: nothing goes with speed
    assert lag_coefficient(np.repeat(static, 3, axis=0), velocities) == 0.0
    # a robot 0.08 s behind the hand: r = static - 0.08 v
    assert lag_coefficient(static - 0.08 * velocities, velocities) == pytest.approx(-0.08)
    # one speed only (no spread of velocities): no lag can be read
    assert lag_coefficient(static - 0.08 * velocities[:1], velocities[:1]) == 0.0


@pytest.fixture(scope="module")
def trailing_model():
    from imfo_runtime.demos.synth import generate_demos
    from imfo_runtime.learning.model import train_imfo

    demos = generate_demos(seed=0, teacher="trailing")
    return train_imfo(demos, **SMALL_MODEL_KWARGS), demos


def test_a_lag_that_grows_with_speed_follows_the_new_paths_velocity(trailing_model):
    """Faster than any demonstration (4 s; they span 5-18 s), the trailing teacher's departure is
    read off the new path's own velocity: closer to the teacher's than the ln-D trend alone."""
    from imfo_runtime.demos.synth import synthesize_action
    from imfo_runtime.demos.teachers import measured_departure
    from imfo_runtime.learning.reproduction.speed_warp import warp_human_path
    from imfo_runtime.robot.human import hand_to_grip

    model, demos = trailing_model
    errors = {"lag": [], "trend only": []}
    for action in list(demos)[::6]:
        truth = synthesize_action(kind=action.kind, target=action.target, duration=4.0,
                                  seed=action.action_id + 100,
                                  grasp_id=action.grasp, check_speed=False, teacher="trailing")
        warp = warp_human_path(model, truth.has, duration=4.0, shape_source="human",
                               shape_model="kind")
        grip = hand_to_grip(np.asarray(truth.has)[:, 6:9])
        teacher = measured_departure(truth)
        for name, path in (("lag", grip), ("trend only", None)):
            predicted = predict_departure(model, warp.rows, human_grip=grip, duration=4.0,
                                          path_grip=path)
            assert (predicted.lag_s < -0.01) == (path is not None)  # the teacher trails
            errors[name].append(1000.0 * np.sqrt(np.mean(np.sum((predicted.shift - teacher) ** 2,
                                                                axis=1))))
    # measured: 0.03 mm with the lag, 8.6 mm from the trend alone (small model)
    assert np.mean(errors["lag"]) < 0.25 * np.mean(errors["trend only"]), errors



def test_the_kind_shape_fades_past_its_validated_reach_and_reports_its_variance(taught_model,
                                                                             taught_demos):
    """correspond's speed shape (issue 23): inside the demonstrated durations no variance; beyond,
    one that grows with the distance; past twice the validated reach the shape is frozen."""
    from imfo_runtime.learning.reproduction.speed_blend import demonstration_bank
    from imfo_runtime.learning.reproduction.speed_warp import warp_human_path

    action = next(a for a in taught_demos if a.speed == "normal")
    frames = len(action.has)

    def warp(duration: float):
        return warp_human_path(taught_model, action.has, duration=duration, shape_source="human",
                               shape_model="kind", query_kind=action.kind)

    bank = demonstration_bank(taught_model, frames=frames)
    longest = float(bank.durations[bank.kinds == action.kind].max())
    inside, near, far = warp(0.9 * longest), warp(1.2 * longest), warp(1.6 * longest)
    assert inside.shape_variance is not None and not inside.shape_variance.any()
    assert near.shape_variance is not None and far.shape_variance is not None
    assert near.shape_variance.max() > 0.0
    assert np.all(far.shape_variance >= near.shape_variance) and \
        far.shape_variance.max() > 1.5 * near.shape_variance.max()
    # ln(3) beyond is past twice any reach validated on 5-18 s demonstrations
    np.testing.assert_allclose(warp(3.0 * longest).grip, warp(3.5 * longest).grip, atol=1e-12)
    assert not np.allclose(warp(3.0 * longest).grip, near.grip, atol=1e-4)


def test_departure_trust_holds_out_each_action_and_objects_slowest_pair(taught_model,
                                                                        taught_demos):
    """The departure's trend is validated per (kind, object), as the recognised pairs are: each
    group's slowest pair held out (a third of three), over the ln-D distance to the next."""
    from imfo_runtime.learning.reproduction.correspondence import departure_trust

    groups: dict[tuple[str, str], list[float]] = {}
    for action in taught_demos:
        groups.setdefault((action.kind, action.target), []).append(action.duration)
    gaps = [np.log(sorted(d)[-1] / sorted(d)[-2]) for d in groups.values() if len(d) >= 3]
    trust = departure_trust(taught_model, frames=len(taught_demos[0].has), side=1)
    assert trust.held_out == len(gaps)
    assert trust.reach == pytest.approx(np.mean(gaps), rel=1e-6)
    assert 0.0 <= trust.gain <= 1.0 and np.all(np.isfinite(trust.error))


def test_the_departures_variance_grows_beyond_the_recognised_durations(taught_model,
                                                                      taught_demos):
    from imfo_runtime.learning.reproduction.speed_warp import warp_human_path
    from imfo_runtime.robot.human import hand_to_grip

    action = next(a for a in taught_demos if a.speed == "normal")
    warp = warp_human_path(taught_model, action.has, duration=action.duration,
                           shape_source="human", shape_model="kind", query_kind=action.kind)
    grip = hand_to_grip(np.asarray(action.has)[:, 6:9])
    longest = float(max(a.duration for a in taught_demos))
    variance = [predict_departure(taught_model, warp.rows, human_grip=grip,
                                  duration=d).variance for d in (10.0, 1.3 * longest, 2 * longest)]
    assert np.all(variance[1] > variance[0]) and np.all(variance[2] > variance[1])


def test_the_own_deviation_is_applied_only_when_asked(taught_model, taught_demos):
    """``own_deviation`` (off by default, by measurement) scales the action's own deviation from
    its kind at a new duration; at the human's own duration there is nothing to scale."""
    from imfo_runtime.learning.reproduction.speed_warp import warp_human_path

    action = next(a for a in taught_demos if a.speed == "normal")

    def grip(duration: float, **extra):
        return warp_human_path(taught_model, action.has, duration=duration, shape_source="human",
                               shape_model="kind", query_kind=action.kind, **extra).grip

    slow = 1.6 * action.duration
    np.testing.assert_array_equal(grip(slow), grip(slow, own_deviation=False))
    assert np.abs(grip(slow, own_deviation=True) - grip(slow)).max() > 1e-4
    np.testing.assert_allclose(grip(action.duration, own_deviation=True), grip(action.duration),
                               atol=1e-9)


def test_correspond_continues_the_end_line_beyond_the_demonstrated_durations_only(taught_model,
                                                                                 taught_demos):
    """The default's speed shape beyond the demonstrations is the end line's (the estimator its
    trust is validated for; measured lower at 4 s and 24 s, issue 23); inside them the end line
    changes nothing, so the default is today's there."""
    from imfo_runtime.learning.reproduction import reproduce
    from imfo_runtime.learning.reproduction.speed_blend import demonstration_bank
    from imfo_runtime.learning.reproduction.speed_warp import warp_human_path

    action = next(a for a in taught_demos if a.speed == "normal")
    bank = demonstration_bank(taught_model, frames=len(action.has))
    longest = float(bank.durations[bank.kinds == action.kind].max())

    def shift_mm(duration: float, end_line: bool) -> float:
        warp = warp_human_path(taught_model, action.has, duration=duration, shape_source="human",
                               shape_model="kind", query_kind=action.kind, end_line=end_line)
        departure = predict_departure(taught_model, warp.rows, human_grip=warp.human_grip,
                                      duration=duration, path_grip=warp.grip)
        return 1000.0 * float(np.linalg.norm(warp.shift + departure.shift, axis=1).max())

    beyond, inside = 1.3 * longest, 0.95 * longest
    assert abs(shift_mm(beyond, True) - shift_mm(beyond, False)) > 0.1
    assert shift_mm(inside, True) == pytest.approx(shift_mm(inside, False), abs=1e-9)
    for duration in (beyond, inside):
        shown = reproduce(taught_model, action, duration=duration, shaping="correspond")
        assert shown.path_shift_mm == pytest.approx(shift_mm(duration, True), abs=1e-6)
