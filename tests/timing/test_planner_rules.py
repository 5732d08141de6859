"""The planner's rules one by one, at their boundaries (issue 31: mutation survivors of planner.py).

Each test pins one rule of :func:`plan_next_action` (or of the helper that implements it) with
hand-computed values; they run in well under a second each, since a mutation run repeats them
per mutant. Mutants that cannot change behaviour are listed in docs/testing.md ("Equivalent
mutants").
"""

from __future__ import annotations

import json
import re
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from types import MappingProxyType

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.timing import (
    PlannerDecision,
    TimingError,
    Trapezoid,
    approximately,
    fuzzy_sum,
    gmir,
    intersect,
    interval,
    plan_next_action,
)
from imfo_runtime.timing.planner import _best_matching_class

LOW = Trapezoid(12, 14, 16, 18)
NORMAL = Trapezoid(8, 9, 11, 12)
HIGH = Trapezoid(4, 5, 6, 7)
ACTION = {"low": LOW, "normal": NORMAL, "high": HIGH}


def _full(message: str) -> str:
    """A ``match`` pattern for exactly this message."""
    return "^" + re.escape(message) + "$"


# -- sums of sub-normal durations (height < 1): the alpha-cut rule up to the smaller height ------
A = Trapezoid(1, 2, 4, 7)
B = Trapezoid(2, 3, 5, 9, 0.5)
C = Trapezoid(1, 4, 6, 8, 0.25)
D = Trapezoid(1, 2, 3, 5, 0.25)
N = Trapezoid(2, 4, 6, 10)


def test_later_actions_of_height_below_one_are_summed_by_alpha_cuts():
    # By hand: A + B has height 0.5, left spread 1/1 + 1/0.5 = 3 per unit height, right spread
    # 3/1 + 4/0.5 = 11: (3, 3 + 0.5 * 3, 16 - 0.5 * 11, 16) = (3, 4.5, 10.5, 16, 0.5).
    # + C: spreads 1.5/0.5 + 3/0.25 = 15 and 5.5/0.5 + 2/0.25 = 19 at height 0.25:
    # (4, 4 + 0.25 * 15, 24 - 0.25 * 19, 24) = (4, 7.75, 19.25, 24, 0.25).
    # + D, of the same height 0.25: corner-wise, (5, 9.75, 22.25, 29, 0.25).
    load = Trapezoid(5, 9.75, 22.25, 29, 0.25)
    assert fuzzy_sum([A, B, C, D]) == load  # the Trapezoid arithmetic agrees
    decision = plan_next_action(remaining=[N, A, B, C, D], deadline=40, elapsed=0)
    # A = (0, 0, 40, 40) - load keeps the load's height 0.25; its plateau covers N's support,
    # so the intersection is N cut at 0.25: (2, 2.5, 9, 10), GMIR (2 + 5 + 18 + 10) / 6.
    assert decision.available == (-29.0, -22.25, 30.25, 35.0)
    assert decision.intersection == (2.0, 2.5, 9.0, 10.0)
    assert decision.intersection_height == 0.25
    assert decision.intersection_vertices == ((2.0, 0.0), (2.5, 0.25), (9.0, 0.25), (10.0, 0.0))
    assert decision.requested_time == decision.duration == pytest.approx(35 / 6, abs=1e-12)
    assert decision.feasible and decision.speed == decision.plan_speed == "normal"
    assert decision.total == pytest.approx(tuple(35 / 6 + v for v in (5, 9.75, 22.25, 29)),
                                           abs=1e-12)
    assert decision.predicted_completion == pytest.approx((35 + 5 + 19.5 + 44.5 + 29) / 6,
                                                          abs=1e-12)


def test_a_sub_normal_first_later_action_keeps_its_height():
    # B + C: (2, 3, 5, 9, 0.5) then spreads 1/0.5 + 3/0.25 = 14 and 4/0.5 + 2/0.25 = 16 at
    # height 0.25: (3, 3 + 3.5, 17 - 4, 17) = (3, 6.5, 13, 17, 0.25) (not the corner sum
    # (3, 7, 11, 17) of height 1).
    assert fuzzy_sum([B, C]) == Trapezoid(3, 6.5, 13, 17, 0.25)
    decision = plan_next_action(remaining=[N, B, C], deadline=40, elapsed=0)
    assert decision.available == (-17.0, -13.0, 33.5, 37.0)
    assert decision.intersection == (2.0, 2.5, 9.0, 10.0)
    assert decision.intersection_height == 0.25
    assert decision.total == pytest.approx(tuple(35 / 6 + v for v in (3, 6.5, 13, 17)),
                                           abs=1e-12)


_HEIGHTS = st.sampled_from([1.0, 1.0, 0.5, 0.25, 0.75])


@st.composite
def _durations(draw):
    p = draw(st.integers(min_value=0, max_value=40)) / 4
    m = p + draw(st.integers(min_value=0, max_value=12)) / 4
    n = m + draw(st.integers(min_value=0, max_value=12)) / 4
    return Trapezoid(p, m, n, n + draw(st.integers(min_value=0, max_value=12)) / 4,
                     draw(_HEIGHTS))


@settings(max_examples=40, deadline=None)
@given(nxt=_durations(), later=st.lists(_durations(), min_size=0, max_size=4),
       deadline=st.integers(min_value=0, max_value=240).map(lambda k: k / 4))
def test_available_and_total_follow_the_trapezoid_arithmetic(nxt, later, deadline):
    decision = plan_next_action(remaining=[nxt, *later], deadline=deadline, elapsed=0)
    load = fuzzy_sum(later)
    available = interval(0, deadline) - load
    assert decision.available == pytest.approx(available.as_tuple(), abs=1e-9)
    assert decision.total == pytest.approx((load + decision.duration).as_tuple(), abs=1e-9)
    meet = intersect(available, nxt)
    if decision.intersection is None:
        assert not decision.feasible
    else:
        assert decision.intersection_height == pytest.approx(meet.height, abs=1e-9)
        assert decision.requested_time == pytest.approx(gmir(meet), abs=1e-9)


# -- the available time W - load, exactly (one rounding per corner) ------------------------------
LATER = Trapezoid(0.1, 0.2, 0.3, 0.7)


@pytest.mark.parametrize("deadline, elapsed", [(40.0, 0.0), (0.5, 0.0), (10.0, 12.0)])
def test_available_time_is_the_window_minus_the_later_load(deadline, elapsed):
    left = deadline - elapsed
    decision = plan_next_action(remaining=[Trapezoid(0.25, 0.5, 1, 2), LATER],
                                deadline=deadline, elapsed=elapsed)
    # W = (0, 0, T, T) while time is left (also for T < 1), the crisp (T, T, T, T) past the
    # deadline; A = W - LATER by the L-R rule, corner by corner.
    start = 0.0 if left >= 0 else left
    assert decision.available == (start - 0.7, start - 0.3, left - 0.2, left - 0.1)
    assert decision.feasible is (left >= 0)


# -- the intersection's corners, height and polygon ------------------------------------------
def test_a_kink_on_the_left_boundary_gives_the_top_corner_and_height():
    # "approximately 1-2 s, 3 s either way" reaches below 0: A's left flank -1.5 + alpha crosses
    # N's -2 + 3 alpha at alpha 0.25, so the left boundary has three breakpoints.
    nxt = approximately(1, 2, spread=3)
    later = approximately(0.5, 0.5, spread=1)
    decision = plan_next_action(remaining=[nxt, later], deadline=10, elapsed=0)
    exact = intersect(interval(0, 10) - later, nxt)
    assert exact.left == ((0.0, -1.5), (0.25, -1.25), (1.0, 1.0))
    assert decision.intersection == (-1.5, 1.0, 2.0, 5.0) == exact.corners()
    assert decision.intersection_height == 1.0
    assert decision.intersection_vertices == ((-1.5, 0.0), (-1.25, 0.25), (1.0, 1.0),
                                              (2.0, 1.0), (5.0, 0.0))
    assert decision.requested_time == pytest.approx(gmir(exact), abs=1e-12)


def test_a_one_point_core_is_one_vertex():
    decision = plan_next_action(remaining=[Trapezoid(0, 1, 1, 2)], deadline=10, elapsed=0)
    assert decision.intersection == (0.0, 1.0, 1.0, 2.0)
    assert decision.intersection_vertices == ((0.0, 0.0), (1.0, 1.0), (2.0, 0.0))


def test_a_crisp_duration_is_a_vertical_segment():
    decision = plan_next_action(remaining=[Trapezoid(5, 5, 5, 5)], deadline=10, elapsed=0)
    assert decision.intersection == (5.0, 5.0, 5.0, 5.0)
    assert decision.requested_time == decision.duration == 5.0
    assert decision.intersection_vertices == ((5.0, 0.0), (5.0, 1.0), (5.0, 0.0))


# -- slowest first: the order the classes are tried in ---------------------------------------
def test_classes_are_tried_slowest_first_whatever_the_mapping_order():
    decision = plan_next_action(remaining=[{"high": HIGH, "low": LOW}], deadline=100, elapsed=0)
    assert decision.plan_speed == decision.speed == "low"
    three = plan_next_action(remaining=[{"high": HIGH, "normal": NORMAL, "low": LOW}],
                             deadline=100, elapsed=0)
    assert three.plan_speed == "low"


def test_equal_typical_durations_are_ranked_by_the_speed_order_then_by_name():
    wide, narrow = Trapezoid(8, 10, 10, 12), Trapezoid(9, 10, 10, 11)  # both GMIR 10
    # "normal" before "high" (SPEED_ORDER), although "high" sorts first by name
    decision = plan_next_action(remaining=[{"high": wide, "normal": narrow}], deadline=100,
                                elapsed=0)
    assert decision.plan_speed == decision.speed == "normal"
    # a name outside SPEED_ORDER comes after the known ones
    decision = plan_next_action(remaining=[{"turbo": narrow, "high": wide}], deadline=100,
                                elapsed=0)
    assert decision.plan_speed == decision.speed == "high"
    # names outside SPEED_ORDER only: by name
    decision = plan_next_action(remaining=[{"slow": wide, "fast": narrow}], deadline=100,
                                elapsed=0)
    assert decision.plan_speed == decision.speed == "fast"


# -- the reported speed: membership, then nearest GMIR, then the plan class ----------------------
FAR = Trapezoid(20, 21, 22, 23)  # membership 0 at the times below


def _best(t, named, prefer="far"):
    table = {name: (tr.p, tr.m, tr.n, tr.q, tr.height) for name, tr in named.items()}
    return _best_matching_class(t, table, list(named), prefer)


def test_reported_speed_prefers_the_higher_membership_over_the_nearer_gmir():
    # at t = 5: x has membership 0.4 (GMIR 8.5), y only 0.2 but GMIR 5.63 is nearer
    x, y = Trapezoid(4, 6.5, 7, 20), Trapezoid(4.8, 5.8, 5.8, 5.8)
    assert x.membership(5) == pytest.approx(0.4) and y.membership(5) == pytest.approx(0.2)
    assert _best(5.0, {"x": x, "y": y, "far": FAR}) == "x"


def test_reported_speed_takes_memberships_equal_to_twelve_digits_as_a_tie():
    # x: 0.5 exactly, GMIR 5/3; y: 0.5 + 4e-13 (a rounding-level difference), GMIR 3
    eps = 1.6e-12
    x, y = Trapezoid(0, 2, 2, 2), Trapezoid(0, 2 - eps, 2 - eps, 10)
    assert 1e-13 < y.membership(1.0) - x.membership(1.0) < 5e-13
    assert _best(1.0, {"y": y, "x": x, "far": FAR}) == "x"  # tie: the nearer GMIR


def test_reported_speed_among_equal_memberships_is_the_nearest_gmir():
    # both cores hold t = 5; GMIRs 4.6 (0.4 below) and 5.2 (0.2 above)
    x, y = Trapezoid(2.6, 5, 5, 5), Trapezoid(5, 5, 5, 6.2)
    assert _best(5.0, {"x": x, "y": y, "far": FAR}) == "y"


def test_reported_speed_takes_distances_equal_to_twelve_digits_as_a_tie():
    # GMIRs 6 and 6 - 3e-13: a tie, so the plan class wins although y is nearer by 3e-13
    plan, y = Trapezoid(5, 5, 5, 11), Trapezoid(5, 5, 5, 11 - 1.8e-12)
    assert 1e-13 < gmir(plan) - gmir(y) < 5e-13
    assert _best(5.0, {"y": y, "plan": plan}, prefer="plan") == "plan"


def test_full_ties_go_to_the_plan_class_then_to_the_slower_class():
    same = Trapezoid(4, 5, 6, 7)
    assert _best(5.5, {"y": same, "plan": same}, prefer="plan") == "plan"
    assert _best(5.5, {"plan": same, "y": same}, prefer="plan") == "plan"
    # two non-plan classes tie: the first (the slower) is reported
    assert _best(5.5, {"x": same, "y": same, "far": FAR}) == "x"
    assert _best(5.5, {"y": same, "x": same, "far": FAR}) == "y"
    assert _best(5.5, {"only": same}, prefer="only") == "only"


# -- tolerance of the checks: 1e-9 * max(1, deadline) -------------------------------------------
NEXT = Trapezoid(1, 2, 3, 4)


def test_min_duration_may_reach_the_intersection_end_within_the_tolerance():
    exactly = plan_next_action(remaining=[NEXT], deadline=10, elapsed=0, min_duration=4)
    assert exactly.feasible and exactly.duration == 4.0 and exactly.intersection == (1, 2, 3, 4)
    # the tolerance scales with the deadline: 1e-8 at 10 s, exactly at the edge is fine
    edge = 4.0 + 1e-9 * 10.0
    at_edge = plan_next_action(remaining=[NEXT], deadline=10, elapsed=0, min_duration=edge)
    assert at_edge.feasible and at_edge.duration == edge
    # at 1.5 s it is 1.5e-9 (max(1, deadline), not max(2, deadline)): 1.75e-9 past is too far
    small = Trapezoid(0.25, 0.5, 0.75, 1.0)
    past = plan_next_action(remaining=[small], deadline=1.5, elapsed=0,
                            min_duration=1.0 + 1.75e-9)
    assert not past.feasible and past.intersection is None
    near = plan_next_action(remaining=[small], deadline=1.5, elapsed=0,
                            min_duration=1.0 + 0.75e-9)
    assert near.feasible


def test_a_plan_ending_at_the_deadline_plus_tolerance_is_on_time():
    # low alone: A = (0, 0, 5, 5) cuts low (2, 4, 6, 8) at 5; the robot needs 5 + 5e-9 s, which
    # ends exactly at 5 + tolerance (5e-9): on time, so low is kept (high would be tried next).
    fastest = 5.0 + 1e-9 * max(1.0, 5.0)
    action = {"low": Trapezoid(2, 4, 6, 8), "high": Trapezoid(1, 2, 3, 6)}
    decision = plan_next_action(remaining=[action], deadline=5, elapsed=0,
                                min_duration=fastest)
    assert decision.plan_speed == "low" and decision.feasible
    assert decision.duration == fastest


def test_a_class_too_tight_for_the_robot_is_skipped_for_a_faster_one():
    # low: 15 s of the later action leave (-15, -15, 5, 5); it meets low (4, 6, 8, 10) only on
    # [4, 5], below the robot's 5.5 s. normal leaves 19 s: (5, 6, 7, 8) fits, 6.5 s requested.
    nxt = {"low": Trapezoid(4, 6, 8, 10), "normal": Trapezoid(5, 6, 7, 8)}
    later = {"low": Trapezoid(15, 15, 15, 15), "normal": Trapezoid(1, 1, 1, 1)}
    decision = plan_next_action(remaining=[nxt, later], deadline=20, elapsed=0, min_duration=5.5)
    assert decision.feasible and decision.plan_speed == decision.speed == "normal"
    assert decision.requested_time == decision.duration == 6.5
    assert decision.predicted_completion == 7.5


# -- input checks ---------------------------------------------------------------------------
@pytest.mark.parametrize("value, text", [("20", "'20'"), (True, "True"), (None, "None")])
def test_a_time_that_is_not_a_number_is_refused(value, text):
    with pytest.raises(TimingError, match=_full(f"planner: deadline {text}: need a finite "
                                                "number >= 0")):
        plan_next_action(remaining=[ACTION], deadline=value, elapsed=0)


class _Index(int):
    """An int subclass (an enum-like index)."""


def test_action_index_defaults_to_zero_and_accepts_any_integral():
    assert plan_next_action(remaining=[ACTION], deadline=20, elapsed=0).action_index == 0
    decision = plan_next_action(remaining=[ACTION], deadline=20, elapsed=0,
                                action_index=_Index(3))
    assert decision.action_index == 3 and type(decision.action_index) is int
    with pytest.raises(TimingError, match=_full("planner: action_index True: need an integer "
                                                ">= 0")):
        plan_next_action(remaining=[ACTION], deadline=20, elapsed=0, action_index=True)


class _Measured(Trapezoid):
    """A Trapezoid subclass (e.g. one that carries where it was measured)."""

    __slots__ = ()


class _Actions(Sequence):
    """A read-only sequence that is neither a list nor a tuple."""

    def __init__(self, items):
        self._items = list(items)

    def __len__(self):
        return len(self._items)

    def __getitem__(self, index):
        return self._items[index]


def test_other_sequences_mappings_and_trapezoid_subclasses_are_accepted():
    reference = plan_next_action(remaining=[ACTION] * 3, deadline=20, elapsed=0)
    for remaining in (deque([ACTION] * 3), _Actions([ACTION] * 3), (ACTION,) * 3,
                      [MappingProxyType(ACTION)] * 3):
        assert plan_next_action(remaining=remaining, deadline=20, elapsed=0) == reference
    measured = {name: _Measured(t.p, t.m, t.n, t.q) for name, t in ACTION.items()}
    assert plan_next_action(remaining=[measured] * 3, deadline=20, elapsed=0) == reference
    single = plan_next_action(remaining=[_Measured(3, 6, 9, 10), _Measured(5, 6, 9, 11)],
                              deadline=20, elapsed=7)
    assert single.requested_time == 37 / 6 and single.speed == "normal"


def _generator() -> Iterator[Mapping[str, Trapezoid]]:
    yield ACTION


_NOT_A_SEQUENCE = ("planner: remaining: need a non-empty sequence of actions (each "
                   "{speed: Trapezoid} or a Trapezoid), next action first")


@pytest.mark.parametrize("remaining", [[], (), ACTION, LOW, "reach", _generator(), {ACTION["low"]}],
                         ids=["list", "tuple", "mapping", "trapezoid", "str", "generator", "set"])
def test_remaining_that_is_not_a_sequence_of_actions_is_refused(remaining):
    with pytest.raises(TimingError, match=_full(_NOT_A_SEQUENCE)):
        plan_next_action(remaining=remaining, deadline=20, elapsed=0)


@pytest.mark.parametrize("action, message", [
    ((3, 6, 9, 10), "planner: remaining[0]: tuple: need a non-empty {speed: Trapezoid} "
                    "mapping or a Trapezoid"),
    ({}, "planner: remaining[0]: dict: need a non-empty {speed: Trapezoid} mapping or a "
         "Trapezoid"),
    ({"low": (1, 2, 3, 4)}, "planner: remaining[0]['low']: tuple: need str -> Trapezoid"),
    ({1: LOW}, "planner: remaining[0][1]: Trapezoid: need str -> Trapezoid"),
])
def test_a_malformed_action_is_refused_with_the_whole_message(action, message):
    with pytest.raises(TimingError, match=_full(message)):
        plan_next_action(remaining=[action], deadline=20, elapsed=0)


# -- the decision as plain data ----------------------------------------------------------------
def test_to_dict_gives_lists_for_the_polygon_and_from_dict_names_every_missing_field():
    decision = plan_next_action(remaining=[Trapezoid(0, 1, 1, 2)], deadline=10, elapsed=0)
    data = decision.to_dict()
    assert data["intersection_vertices"] == [[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]
    assert all(type(v) is list for v in data["intersection_vertices"])
    assert data["intersection"] == [0.0, 1.0, 1.0, 2.0] and data["available"] == [0, 0, 10, 10]
    assert json.loads(json.dumps(data)) == data
    assert PlannerDecision.from_dict(data) == decision
    del data["speed"], data["total"]
    with pytest.raises(TimingError, match=_full("planner decision: missing field(s) speed, "
                                                "total")):
        PlannerDecision.from_dict(data)
