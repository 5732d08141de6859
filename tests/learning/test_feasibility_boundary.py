"""The JACO's speed and acceleration limits at their boundary, for every caller of the one rule.

``reproduce()`` (every shaping), the evaluation harness (every method it runs, through
``run_method``) and the executor's reproducer accept exactly what is within the limits
(``within_limits``: ratios <= 1) and refuse exactly what is above them; the fastest feasible
duration each reports is feasible and 0.01 s faster is not. The sweeps sit where the motion is
just over or just under the limit, not 4x over it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from imfo_runtime.errors import TooFastError
from imfo_runtime.formulas import minimum_jerk_phase
from imfo_runtime.learning.evaluation.method_types import MethodRequest, Trajectory
from imfo_runtime.learning.evaluation.methods import make_method, run_method
from imfo_runtime.learning.reproduction import (
    SHAPINGS,
    peak_accel_ratio,
    peak_speed_ratio,
    reproduce,
    within_limits,
)
from imfo_runtime.robot import ARM_ACCEL_LIMIT, ARM_SPEED_LIMIT

ACTION = 2  # a reach of the shipped set that is 1.5-4x too fast at 1 s for every shaping


def _refusal(model, action, shaping: str) -> TooFastError:
    with pytest.raises(TooFastError) as info:
        reproduce(model, action, duration=1.0, shaping=shaping)
    return info.value


@pytest.mark.parametrize("shaping", SHAPINGS)
def test_reproduce_accepts_exactly_what_keeps_the_limits(small_imfo_model, learning_demos,
                                                         shaping):
    action = learning_demos.actions[ACTION]
    fastest = _refusal(small_imfo_model, action, shaping).fastest_s
    assert fastest is not None and fastest > 1.0
    at = reproduce(small_imfo_model, action, duration=fastest, shaping=shaping)
    assert within_limits(at.times, at.joints)
    assert max(at.peak_speed_ratio, at.peak_accel_ratio) <= 1.0
    for faster in (0.01, 0.05):
        with pytest.raises(TooFastError, match=f"fastest feasible duration is {fastest:.2f} s"):
            reproduce(small_imfo_model, action, duration=round(fastest - faster, 2),
                      shaping=shaping)
    # around the boundary, reproduce() refuses exactly where the unchecked motion is over
    for duration in np.round(fastest + np.arange(-0.3, 0.31, 0.05), 2):
        loose = reproduce(small_imfo_model, action, duration=float(duration), check_speed=False,
                          shaping=shaping)
        over = max(loose.peak_speed_ratio, loose.peak_accel_ratio)
        if over <= 1.0:
            reproduce(small_imfo_model, action, duration=float(duration), shaping=shaping)
        else:
            with pytest.raises(TooFastError, match=r"x its (speed|acceleration) limit"):
                reproduce(small_imfo_model, action, duration=float(duration), shaping=shaping)


def test_the_limit_itself_is_allowed_and_the_smallest_excess_is_not() -> None:
    times = np.linspace(0.0, 4.0, 101)
    joints = np.outer(minimum_jerk_phase(times / 4.0), np.ones(6))
    ratio = peak_speed_ratio(times, joints)[0]
    at_limit = joints / ratio  # the peak joint speed exactly at its limit
    assert peak_speed_ratio(times, at_limit)[0] == pytest.approx(1.0, abs=1e-12)
    scale = 1.0 / max(peak_speed_ratio(times, at_limit)[0], peak_accel_ratio(times, at_limit)[0])
    assert within_limits(times, at_limit * scale)
    assert not within_limits(times, at_limit * scale * (1.0 + 1e-6))


def _scaled_method(shape: np.ndarray):
    """A method whose trajectory is ``shape`` played over the requested duration: its speed
    ratio goes exactly as 1 / T, its acceleration ratio as 1 / T^2."""

    def method(request: MethodRequest) -> Trajectory:
        return Trajectory(np.linspace(0.0, request.duration, len(shape)), shape)

    return method


def _exact_fastest(shape: np.ndarray) -> float:
    """The fastest 0.01 s grid duration within both limits, by the scaling laws."""
    times = np.linspace(0.0, 1.0, len(shape))
    speed, accel = peak_speed_ratio(times, shape)[0], peak_accel_ratio(times, shape)[0]
    bound = max(speed, math.sqrt(accel))
    return math.ceil(bound / 0.01 - 1e-9) * 0.01


@pytest.mark.parametrize("binding", ["speed", "acceleration"])
def test_the_harness_refuses_above_either_limit_and_names_the_fastest(binding) -> None:
    phase = np.linspace(0.0, 1.0, 101)
    if binding == "speed":  # a large, slow sweep: speed binds first
        shape = np.outer(minimum_jerk_phase(phase), 4.0 * ARM_SPEED_LIMIT)
    else:  # a small fast wiggle: acceleration binds first
        shape = np.outer(0.02 * np.sin(6 * np.pi * phase), ARM_ACCEL_LIMIT / ARM_ACCEL_LIMIT)
    times = np.linspace(0.0, 1.0, len(shape))
    speed, accel = peak_speed_ratio(times, shape)[0], peak_accel_ratio(times, shape)[0]
    assert (speed > math.sqrt(accel)) == (binding == "speed")
    method = _scaled_method(shape)
    fastest = _exact_fastest(shape)
    assert fastest > 1.1
    has = np.zeros((101, 11))

    def ask(duration: float):
        return run_method(method, MethodRequest(has, "reach", "cup_1", 0, float(duration)))

    result = ask(1.0)
    assert result.refused and result.fastest_feasible_s == pytest.approx(fastest)
    assert not ask(fastest).refused
    just_over = ask(round(fastest - 0.01, 2))
    assert just_over.refused and just_over.fastest_feasible_s == pytest.approx(fastest)
    assert ask(round(fastest - 0.05, 2)).refused


@pytest.mark.parametrize("name", ["correspond", "warp", "retarget", "replay"])
def test_every_method_through_the_harness_at_its_boundary(small_imfo_model, learning_demos,
                                                          name):
    action = learning_demos.actions[ACTION]
    method = make_method(name, model=small_imfo_model, train_demos=learning_demos)

    def ask(duration: float):
        return run_method(method, MethodRequest(np.asarray(action.has), action.kind,
                                                action.target, action.grasp, float(duration)))

    first = ask(1.0)
    assert first.refused, f"{name} at 1 s should break the JACO's limits"
    fastest = first.fastest_feasible_s
    assert fastest is not None
    at = ask(fastest)
    assert not at.refused
    assert within_limits(np.asarray(at.trajectory.times), np.asarray(at.trajectory.joints))
    assert ask(round(fastest - 0.01, 2)).refused
    if name in ("correspond", "warp"):  # ours: the harness and reproduce() agree to 0.01 s
        assert _refusal(small_imfo_model, action, name).fastest_s == pytest.approx(fastest)


def test_the_executors_reproducer_runs_a_too_fast_step_at_the_fastest(small_imfo_model,
                                                                      learning_demos):
    from imfo_runtime.execution import ActionStep, LatentReproducer

    reproducer = LatentReproducer(small_imfo_model, learning_demos)
    step = ActionStep("reach", "cup_1")
    action = reproducer.reference_action(step)
    fastest = _refusal(small_imfo_model, action, "correspond").fastest_s
    assert fastest is not None
    slowed = reproducer(step, 1.0)  # too fast: run at the fastest the model names, no slower
    assert slowed.requested_duration == pytest.approx(fastest)
    assert within_limits(slowed.times, slowed.joints)
    floor = reproducer.fastest_duration(step)  # the planner's min_duration for this step
    reproduce(small_imfo_model, action, duration=floor)
    with pytest.raises(TooFastError):
        reproduce(small_imfo_model, action, duration=round(floor - 0.01, 2))
