"""The time-informed planner (paper Secs. 3.2-3.3 d) and latency carried across a queue (Sec. 4.2)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.timing import (
    CUSTOMER_PERIOD,
    FuzzyPolygon,
    PlannerDecision,
    TimingError,
    Trapezoid,
    carry_latency,
    gmir,
    init_queue,
    intersect,
    interval,
    plan_next_action,
    task_deadline,
    update_queue,
)

T_B = Trapezoid(3, 6, 9, 10)
T_C = Trapezoid(5, 6, 9, 11)

LOW = Trapezoid(12, 14, 16, 18)
NORMAL = Trapezoid(8, 9, 11, 12)
HIGH = Trapezoid(4, 5, 6, 7)
ACTION = {"low": LOW, "normal": NORMAL, "high": HIGH}
RANK = {"low": 0, "normal": 1, "high": 2}


def test_paper_example_decision():
    decision = plan_next_action(remaining=[T_B, T_C], deadline=20, elapsed=7, action_index=1)
    assert decision.requested_time == 37 / 6
    assert decision.duration == 37 / 6
    assert decision.available == (-11, -9, 7, 8)
    assert decision.intersection == (3, 6, 7, 8)
    assert decision.intersection_height == 1.0
    assert decision.feasible
    assert decision.speed == decision.plan_speed == "normal"
    assert decision.time_left == 13 and decision.action_index == 1
    assert decision.remaining_actions == 2
    # Completion if C then takes its typical 46/6 s: 7 + 37/6 + 46/6.
    assert decision.predicted_completion == pytest.approx(7 + 83 / 6)
    assert decision.expected_lateness == pytest.approx(7 + 83 / 6 - 20)
    assert decision.total == pytest.approx((7 + 37 / 6 + 5, 7 + 37 / 6 + 6, 7 + 37 / 6 + 9,
                                            7 + 37 / 6 + 11))


def test_generous_deadline_slows_down():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=100, elapsed=0)
    assert decision.speed == decision.plan_speed == "low"
    assert decision.duration == gmir(LOW) == 15
    assert decision.feasible and decision.expected_lateness == 0


def test_moderate_deadline_keeps_normal_speed():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=30, elapsed=0)
    assert decision.speed == "normal" and decision.duration == 10
    assert decision.expected_lateness == 0


def test_tight_deadline_speeds_up():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=20, elapsed=0)
    assert decision.speed == "high" and decision.duration == pytest.approx(5.5)
    assert decision.feasible and decision.expected_lateness == 0


def test_squeezed_deadline_truncates_the_fast_class():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=14, elapsed=0)
    assert decision.speed == "high" and decision.feasible
    # Later actions take 8..14 s at high: only (0, 0, 14, 14) - (8, 10, 12, 14) is left.
    assert decision.available == (-14, -12, 4, 6)
    assert decision.intersection == pytest.approx((4, 14 / 3, 14 / 3, 6))
    assert decision.intersection_height == pytest.approx(2 / 3)
    assert decision.duration < gmir(HIGH)
    assert decision.expected_lateness > 0


def test_impossible_deadline_is_a_decision_not_an_exception():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=10, elapsed=0)
    assert decision.feasible is False
    assert decision.speed == "high" and decision.plan_speed == "high"
    assert decision.duration == decision.requested_time == HIGH.p
    assert decision.intersection is None and decision.intersection_vertices is None
    assert decision.intersection_height == 0.0
    assert decision.expected_lateness == pytest.approx(4 + 2 * 5.5 - 10)


def test_elapsed_past_the_deadline_is_infeasible():
    decision = plan_next_action(remaining=[ACTION], deadline=10, elapsed=12)
    assert not decision.feasible and decision.time_left == -2
    assert decision.expected_lateness == pytest.approx(2 + HIGH.p)


def test_min_duration_bounds_the_fastest_request():
    decision = plan_next_action(remaining=[ACTION] * 3, deadline=10, elapsed=0, min_duration=4.5)
    assert not decision.feasible and decision.duration == 4.5
    # Only 4..4.8 s would fit the last action; a robot that needs 5 s cannot make it.
    assert plan_next_action(remaining=[ACTION], deadline=4.8, elapsed=0).feasible
    slow_robot = plan_next_action(remaining=[ACTION], deadline=4.8, elapsed=0, min_duration=5)
    assert not slow_robot.feasible and slow_robot.duration == 5
    assert slow_robot.expected_lateness == pytest.approx(0.2)


def test_more_slack_never_asks_for_more_speed():
    previous = None
    for deadline in [d / 2 for d in range(0, 120)]:
        decision = plan_next_action(remaining=[ACTION] * 3, deadline=deadline, elapsed=0)
        if previous is not None:
            assert decision.duration >= previous.duration - 1e-12, deadline
            assert RANK[decision.speed] <= RANK[previous.speed], deadline
            assert decision.feasible >= previous.feasible
        previous = decision


def test_speed_is_the_class_that_best_matches_the_request():
    # Requested 13.67 s lies in LOW's support only.
    decision = plan_next_action(remaining=[ACTION], deadline=14, elapsed=0)
    assert decision.plan_speed == "low" and decision.speed == "low"
    assert decision.intersection == pytest.approx((12, 14, 14, 14))
    assert decision.duration == pytest.approx((12 + 28 + 28 + 14) / 6)
    # Overlapping classes: the plan class is low, but the request sits in normal's core.
    wide_low = Trapezoid(9, 15, 16, 30)
    decision = plan_next_action(remaining=[{"low": wide_low, "normal": NORMAL}], deadline=11,
                                elapsed=0)
    assert decision.plan_speed == "low"
    assert decision.requested_time == pytest.approx(gmir(intersect(interval(0, 11), wide_low)))
    assert NORMAL.membership(decision.requested_time) > wide_low.membership(
        decision.requested_time)
    assert decision.speed == "normal"


def test_kinked_intersection_uses_the_exact_gmir():
    # C's available right flank (7 -> 8) crosses B's (6.5 -> 9): a kink at alpha 2/3.
    next_action = Trapezoid(3, 6, 6.5, 9)
    decision = plan_next_action(remaining=[next_action, T_C], deadline=20, elapsed=7)
    exact = intersect(interval(0, 13) - T_C, next_action)
    assert isinstance(exact, FuzzyPolygon)
    assert decision.requested_time == pytest.approx(gmir(exact))
    assert len(decision.intersection_vertices) == 5
    assert decision.intersection == pytest.approx(exact.corners())


def test_decision_is_plain_data_and_round_trips():
    for deadline in (20, 10):
        decision = plan_next_action(remaining=[ACTION] * 3, deadline=deadline, elapsed=0)
        data = json.loads(json.dumps(decision.to_dict()))
        assert {"requested_time", "speed", "duration", "feasible", "expected_lateness",
                "intersection", "available", "total", "deadline", "elapsed",
                "action_index"} <= set(data)
        assert PlannerDecision.from_dict(data) == decision
    with pytest.raises(TimingError, match="missing field"):
        PlannerDecision.from_dict({"speed": "low"})


@pytest.mark.parametrize("kwargs, match", [
    ({"remaining": []}, "remaining: need a non-empty sequence"),
    ({"remaining": ACTION}, "remaining: need a non-empty sequence"),
    ({"remaining": [ACTION, {"low": LOW}]},
     r"remaining\[1\] speeds \['low'\]: need the same speed classes"),
    ({"remaining": [(3, 6, 9, 10)]}, r"remaining\[0\]: tuple"),
    ({"remaining": [{"low": (1, 2, 3, 4)}]}, r"remaining\[0\]\['low'\]: tuple"),
    ({"deadline": -1}, "deadline -1: need a finite number >= 0"),
    ({"deadline": math.inf}, "deadline inf"),
    ({"elapsed": float("nan")}, "elapsed nan"),
    ({"min_duration": -2}, "min_duration -2"),
    ({"action_index": -1}, "action_index -1: need an integer >= 0"),
    ({"action_index": 1.5}, "action_index 1.5"),
])
def test_bad_input_is_refused(kwargs, match):
    args = {"remaining": [ACTION], "deadline": 20.0, "elapsed": 0.0, **kwargs}
    with pytest.raises(TimingError, match=match):
        plan_next_action(**args)


@given(st.floats(min_value=0, max_value=80), st.floats(min_value=0, max_value=40),
       st.integers(min_value=1, max_value=4))
def test_any_deadline_gives_a_consistent_decision(deadline, elapsed, count):
    decision = plan_next_action(remaining=[ACTION] * count, deadline=deadline, elapsed=elapsed)
    assert HIGH.p <= decision.duration <= LOW.q
    assert decision.expected_lateness >= 0
    assert decision.predicted_completion == pytest.approx(gmir(Trapezoid(*decision.total)))
    if decision.feasible:
        lo, _, _, hi = decision.intersection
        assert lo - 1e-9 <= decision.requested_time <= hi + 1e-9
    else:
        assert decision.expected_lateness > 0 or decision.time_left == pytest.approx(
            HIGH.p * count)


# -- the queue of tasks ----------------------------------------------------------------------
def test_late_task_shortens_the_next_deadline_and_early_one_gives_bounded_slack():
    state = init_queue()
    assert task_deadline(state) == CUSTOMER_PERIOD
    state = update_queue(state, requested=120, actual=135)
    assert state.carried_latency == 15 and state.late_tasks == 1
    assert state.worst_lateness == 15
    assert task_deadline(state, requested=120) == 105
    state = update_queue(state, requested=120, actual=100)  # deadline 105: 5 s early on it
    assert state.carried_latency == -5 and state.late_tasks == 1
    assert task_deadline(state, requested=120) == 125
    state = update_queue(state, requested=120, actual=60, max_credit=30)
    assert state.carried_latency == -30  # earliness banked at most max_credit
    assert task_deadline(state, requested=120) == 150
    assert state.tasks_done == 3


def test_deadline_is_floored():
    state = update_queue(init_queue(), requested=120, actual=400)
    assert task_deadline(state, requested=120, min_deadline=40) == 40


def test_carry_latency_scans_a_queue():
    deadlines, state = carry_latency([120, 120, 120, 110], [130, 125, 100, 100])
    assert deadlines == (120, 110, 105, 115)
    assert state.carried_latency == pytest.approx(130 + 125 + 100 + 100 - 470)
    with pytest.raises(TimingError, match="requested has 2 tasks, actual 1"):
        carry_latency([120, 120], [100])
    with pytest.raises(TimingError, match="actual -1: need a finite number >= 0"):
        update_queue(init_queue(), requested=120, actual=-1)


def test_queue_latency_makes_the_planner_faster_or_slower():
    nine = [ACTION] * 9  # three objects, reach-grasp-place each: typical 135 / 90 / 49.5 s
    on_time = plan_next_action(remaining=nine, deadline=task_deadline(init_queue()), elapsed=0)
    assert on_time.speed == "normal"
    late = update_queue(init_queue(), requested=120, actual=160)
    behind = plan_next_action(remaining=nine, deadline=task_deadline(late), elapsed=0)
    assert behind.speed == "high" and behind.duration < on_time.duration
    early = update_queue(init_queue(), requested=120, actual=90, max_credit=30)
    ahead = plan_next_action(remaining=nine, deadline=task_deadline(early), elapsed=0)
    assert ahead.speed == "low" and ahead.duration > on_time.duration


# -- the time-shift rule: only the time left counts ----------------------------------------------
_QUARTERS = st.integers(min_value=0, max_value=48).map(lambda k: k / 4)


@st.composite
def _trapezoids(draw):
    p = draw(st.integers(min_value=1, max_value=80).map(lambda k: k / 4))
    m = p + draw(_QUARTERS)
    n = m + draw(_QUARTERS)
    return Trapezoid(p, m, n, n + draw(_QUARTERS))


@st.composite
def _tasks(draw):
    count = draw(st.integers(min_value=1, max_value=4))
    classes = draw(st.sampled_from([None, ("normal", "high"), ("low", "normal", "high")]))
    if classes is None:  # single-class actions
        return [draw(_trapezoids()) for _ in range(count)]
    return [{name: draw(_trapezoids()) for name in classes} for _ in range(count)]


_SHIFTED = {"deadline", "elapsed", "total", "predicted_completion", "expected_lateness"}


@settings(max_examples=150, deadline=None)
@given(remaining=_tasks(), time_left=st.integers(min_value=0, max_value=400).map(lambda k: k / 4),
       elapsed=st.integers(min_value=0, max_value=400).map(lambda k: k / 4),
       min_duration=st.one_of(st.none(), st.integers(min_value=0, max_value=60).map(
           lambda k: k / 4)))
def test_planning_at_elapsed_e_is_planning_the_time_left_from_zero(remaining, time_left, elapsed,
                                                                    min_duration):
    deadline = time_left + elapsed
    late = plan_next_action(remaining=remaining, deadline=deadline, elapsed=elapsed,
                            min_duration=min_duration, action_index=2)
    fresh = plan_next_action(remaining=remaining, deadline=deadline - elapsed, elapsed=0.0,
                             min_duration=min_duration, action_index=2)
    assert set(PlannerDecision.__dataclass_fields__) - _SHIFTED == {
        "action_index", "requested_time", "speed", "duration", "feasible", "time_left",
        "plan_speed", "available", "intersection", "intersection_height",
        "intersection_vertices", "remaining_actions"}
    for name in set(PlannerDecision.__dataclass_fields__) - _SHIFTED:
        assert getattr(late, name) == getattr(fresh, name), name
    assert (late.deadline, late.elapsed) == (deadline, elapsed)
    assert (fresh.deadline, fresh.elapsed) == (deadline - elapsed, 0.0)
    # the predicted completion moves with the start; the lateness does not
    assert late.total == pytest.approx(tuple(t + elapsed for t in fresh.total), abs=1e-9)
    assert late.predicted_completion == pytest.approx(fresh.predicted_completion + elapsed,
                                                      abs=1e-9)
    assert late.expected_lateness == pytest.approx(fresh.expected_lateness, abs=1e-9)


TWO = [ACTION, ACTION]  # the later action at the plan's class: low 15 s, normal 10 s, high 5.5 s


def test_the_on_time_check_counts_the_elapsed_time():
    # Time left 30 s: low fits exactly (15 s now, then the later LOW's 15 s): 7 + 15 + 15 = 37.
    on_time = plan_next_action(remaining=TWO, deadline=37, elapsed=7)
    assert on_time.plan_speed == on_time.speed == "low" and on_time.feasible
    assert on_time.requested_time == on_time.duration == 15.0
    assert on_time.available == (-18.0, -16.0, 16.0, 18.0)  # (0, 0, 30, 30) - (12, 14, 16, 18)
    assert on_time.intersection == (12.0, 14.0, 16.0, 18.0)
    assert on_time.predicted_completion == 37.0 and on_time.expected_lateness == 0.0
    # One second less: low's answer shrinks to (12, 14, 15, 17), GMIR 87/6 = 14.5 s, and
    # 7 + 14.5 + 15 = 36.5 > 36: not on time, so normal (7 + 10 + 10 = 27 <= 36).
    tighter = plan_next_action(remaining=TWO, deadline=36, elapsed=7)
    assert tighter.plan_speed == tighter.speed == "normal" and tighter.feasible
    assert tighter.requested_time == tighter.duration == 10.0
    assert tighter.predicted_completion == 27.0 and tighter.expected_lateness == 0.0
    # The same deadline with no time spent leaves 36 s: low again (0 + 15 + 15 <= 36).
    fresh = plan_next_action(remaining=TWO, deadline=36, elapsed=0)
    assert fresh.plan_speed == "low" and fresh.duration == 15.0
    assert fresh.predicted_completion == 30.0


def test_a_deadline_feasible_from_the_start_is_not_after_time_has_passed():
    # HIGH (4, 5, 6, 7) twice: the next action fits only if the time left exceeds 4 + 4 = 8 s.
    start = plan_next_action(remaining=TWO, deadline=10, elapsed=0)
    assert start.feasible and start.plan_speed == "high"
    assert start.available == (-7.0, -6.0, 5.0, 6.0)  # (0, 0, 10, 10) - (4, 5, 6, 7)
    # 3 s in, 7 s are left: (0, 0, 7, 7) - HIGH = (-7, -6, 2, 3) misses HIGH's support (4..7)
    late = plan_next_action(remaining=TWO, deadline=10, elapsed=3)
    assert not late.feasible and late.time_left == 7.0
    assert late.plan_speed == late.speed == "high"
    assert late.available == (-7.0, -6.0, 2.0, 3.0) and late.intersection is None
    assert late.duration == late.requested_time == 4.0  # the fastest, HIGH's support start
    assert late.predicted_completion == 3 + 4 + 5.5
    assert late.expected_lateness == pytest.approx(2.5)
    # the boundary: 8 s left is still infeasible (a single point of zero membership), 8.25 s not
    assert not plan_next_action(remaining=TWO, deadline=11, elapsed=3).feasible
    assert plan_next_action(remaining=TWO, deadline=11.25, elapsed=3).feasible
