"""Trapezoidal fuzzy numbers: the paper's worked example, intersection cases, algebraic properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from imfo_runtime.timing import (
    EMPTY,
    EmptyFuzzyError,
    FuzzyPolygon,
    TimingError,
    Trapezoid,
    approximately,
    crisp,
    fuzzy_sum,
    gmir,
    intersect,
    interval,
)

T_A = Trapezoid(3, 4, 7, 9)
T_B = Trapezoid(3, 6, 9, 10)
T_C = Trapezoid(5, 6, 9, 11)


# -- the paper's worked example (Sec. 3.2), exactly ------------------------------------------
def test_paper_example_total_available_intersection_and_gmir_are_exact():
    assert T_A + T_B + T_C == Trapezoid(11, 16, 25, 30)
    available = interval(0, 20 - 7)
    assert available == Trapezoid(0, 0, 13, 13)
    a_b = available - T_C
    assert a_b == Trapezoid(-11, -9, 7, 8)
    meet = intersect(a_b, T_B)
    assert meet == Trapezoid(3, 6, 7, 8)
    assert meet.height == 1.0
    assert gmir(meet) == 37 / 6
    assert round(gmir(meet), 1) == 6.2


def test_subtraction_is_the_lr_rule_not_elementwise():
    # Element-wise (0-5, 0-6, 13-9, 13-11) = (-5, -6, 4, 2) is not even a trapezoid.
    with pytest.raises(TimingError, match=r"trapezoid \(-5, -6, 4, 2\): need p <= m <= n <= q"):
        Trapezoid(0 - 5, 0 - 6, 13 - 9, 13 - 11)
    assert interval(0, 13) - T_C == Trapezoid(0 - 11, 0 - 9, 13 - 6, 13 - 5)


# -- construction and validation -------------------------------------------------------------
@pytest.mark.parametrize("values, match", [
    ((3, 2, 1, 0), r"trapezoid \(3, 2, 1, 0\): need p <= m <= n <= q"),
    ((0, 1, float("nan"), 3), r"trapezoid \(0, 1, nan, 3\): values must be finite"),
    ((0, 1, 2, math.inf), r"trapezoid \(0, 1, 2, inf\): values must be finite"),
    ((0, "1", 2, 3), r"values must be numbers"),
    ((0, True, 2, 3), r"values must be numbers"),
])
def test_invalid_trapezoids_are_refused_with_their_values(values, match):
    with pytest.raises(TimingError, match=match):
        Trapezoid(*values)


@pytest.mark.parametrize("height", [0.0, -0.5, 1.5, float("nan")])
def test_height_must_be_in_zero_one(height):
    with pytest.raises(TimingError, match="need 0 < height <= 1"):
        Trapezoid(0, 1, 2, 3, height)


def test_values_are_stored_as_floats_and_the_number_is_immutable():
    trap = Trapezoid(1, 2, 3, 4)
    assert all(type(v) is float for v in (trap.p, trap.m, trap.n, trap.q, trap.height))
    with pytest.raises(AttributeError):
        trap.p = 0.0  # type: ignore[misc]


def test_timing_error_is_a_value_error():
    assert issubclass(TimingError, ValueError)
    assert issubclass(EmptyFuzzyError, TimingError)


def test_crisp_interval_and_approximately():
    assert crisp(4) == Trapezoid(4, 4, 4, 4)
    assert crisp(4).membership(4) == 1.0 and crisp(4).membership(4.001) == 0.0
    assert interval(0, 13) == Trapezoid(0, 0, 13, 13)
    assert approximately(6, 9, spread=3) == Trapezoid(3, 6, 9, 12)
    with pytest.raises(TimingError, match=r"interval \(5, 2\): need lo <= hi"):
        interval(5, 2)
    with pytest.raises(TimingError, match="spread -1: need spread >= 0"):
        approximately(6, 9, spread=-1)


# -- membership, alpha-cuts, arithmetic ------------------------------------------------------
def test_membership_follows_the_trapezoid():
    assert [T_B.membership(t) for t in (2, 3, 4.5, 6, 8, 9, 9.5, 10, 11)] == \
        [0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0]
    low = Trapezoid(0, 2, 4, 6, 0.5)
    assert low.membership(1) == 0.25 and low.membership(3) == 0.5
    # A vertical edge belongs to the top (closed alpha-cuts).
    assert interval(0, 13).membership(13) == 1.0 and interval(0, 13).membership(13.0001) == 0.0


def test_alpha_cuts():
    assert T_B.alpha_cut(0.0) == (3.0, 10.0)
    assert T_B.alpha_cut(0.5) == (4.5, 9.5)
    assert T_B.alpha_cut(1.0) == (6.0, 9.0)
    sub = Trapezoid(0, 2, 4, 6, 0.5)
    assert sub.alpha_cut(0.25) == (1.0, 5.0)
    assert sub.alpha_cut(0.6) is None
    with pytest.raises(TimingError, match="alpha 1.5: need 0 <= alpha <= 1"):
        T_B.alpha_cut(1.5)


def test_shift_scale_negation_and_scalar_operators():
    assert T_B + 2 == T_B.shift(2) == Trapezoid(5, 8, 11, 12)
    assert 2 + T_B == T_B + 2
    assert T_B - 3 == Trapezoid(0, 3, 6, 7)
    assert 10 - T_B == Trapezoid(0, 1, 4, 7)
    assert T_B * 2 == 2 * T_B == Trapezoid(6, 12, 18, 20)
    assert T_B * -1 == -T_B == Trapezoid(-10, -9, -6, -3)
    assert T_B / 2 == Trapezoid(1.5, 3, 4.5, 5)
    with pytest.raises(TimingError, match="divisor 0"):
        T_B / 0
    with pytest.raises(TimingError, match="shift: value inf: need a finite number"):
        T_B.shift(math.inf)
    with pytest.raises(TypeError):
        T_B + "1"  # type: ignore[operator]


def test_sum_of_unequal_heights_is_exact_up_to_the_smaller_height():
    a = Trapezoid(0, 1, 2, 3, 0.5)
    b = Trapezoid(10, 12, 14, 16)
    total = a + b
    assert total.height == 0.5
    for alpha in (0.1, 0.25, 0.5):
        lo_a, hi_a = a.alpha_cut(alpha)
        lo_b, hi_b = b.alpha_cut(alpha)
        assert total.alpha_cut(alpha) == pytest.approx((lo_a + lo_b, hi_a + hi_b))


def test_fuzzy_sum():
    assert fuzzy_sum([T_A, T_B, T_C]) == Trapezoid(11, 16, 25, 30)
    assert fuzzy_sum([]) == crisp(0)
    assert sum([T_A, T_B, T_C]) == Trapezoid(11, 16, 25, 30)


def test_gmir_formula():
    assert gmir(T_B) == (3 + 12 + 18 + 10) / 6
    # The general integral form gives the same formula for any height.
    assert gmir(Trapezoid(0, 2, 4, 6, 0.3)) == pytest.approx(3.0)


# -- intersection: the three cases -----------------------------------------------------------
def test_sub_normal_intersection_when_the_cores_do_not_overlap():
    meet = intersect(T_A, Trapezoid(8, 9, 12, 13))
    assert isinstance(meet, Trapezoid)
    # A falls 9 -> 0 over [7, 9]; B rises over [8, 9]: they cross at t = 25/3, mu = 1/3.
    assert meet.as_tuple() == pytest.approx((8, 25 / 3, 25 / 3, 9))
    assert meet.height == pytest.approx(1 / 3)
    assert T_A.membership(25 / 3) == pytest.approx(1 / 3)


def test_sub_normal_intersection_has_a_flat_top_at_the_crossing_height():
    a = Trapezoid(0, 2, 8, 10, 0.5)
    b = Trapezoid(6, 9, 12, 14)
    meet = intersect(a, b)
    assert meet == Trapezoid(6, 7.5, 8, 10, 0.5)


def test_empty_intersection_is_explicit():
    assert intersect(T_A, Trapezoid(10, 11, 12, 13)) is EMPTY
    # Supports touching where both memberships are 0 is still empty.
    assert intersect(Trapezoid(0, 1, 2, 3), Trapezoid(3, 4, 5, 6)) is EMPTY
    assert intersect(EMPTY, T_A) is EMPTY and intersect(T_A, EMPTY) is EMPTY
    assert not EMPTY and EMPTY.height == 0.0 and EMPTY.membership(3.0) == 0.0
    assert EMPTY.alpha_cut(0.5) is None
    with pytest.raises(EmptyFuzzyError, match="intersection is empty"):
        gmir(EMPTY)


def test_touching_vertical_edges_meet_in_a_crisp_point():
    assert intersect(Trapezoid(0, 1, 3, 3), Trapezoid(3, 3, 5, 6)) == crisp(3)


def test_intersection_refuses_other_types():
    with pytest.raises(TimingError, match="need Trapezoid or EMPTY"):
        intersect(T_A, (3, 6, 9, 10))  # type: ignore[arg-type]


def _flat(pairs) -> list[float]:
    return [x for pair in pairs for x in pair]


def _numeric_gmir(membership, lo: float, hi: float, steps: int = 4000) -> float:
    """GMIR by brute force: alpha-cuts read off a dense sampling of the membership."""
    ts = [lo + (hi - lo) * i / steps for i in range(steps + 1)]
    mus = [membership(t) for t in ts]
    top = max(mus)
    num = den = 0.0
    levels = 400
    for j in range(levels):
        alpha = top * (j + 0.5) / levels
        inside = [t for t, mu in zip(ts, mus, strict=True) if mu >= alpha]
        num += alpha * (inside[0] + inside[-1]) / 2
        den += alpha
    return num / den


def test_kinked_intersection_is_a_polygon_with_exact_membership_and_gmir():
    a = Trapezoid(0, 10, 20, 30)
    b = Trapezoid(2, 4, 20, 30)
    meet = intersect(a, b)
    assert isinstance(meet, FuzzyPolygon)
    # B is lower on [2, 2.5], A above that: the left boundary switches line at alpha 0.25.
    assert _flat(meet.left) == pytest.approx([0.0, 2.0, 0.25, 2.5, 1.0, 10.0])
    assert meet.corners() == pytest.approx((2, 10, 20, 30))
    for t in (1.0, 2.2, 2.5, 5.0, 10.0, 15.0, 25.0, 31.0):
        assert meet.membership(t) == pytest.approx(min(a.membership(t), b.membership(t)))
    assert gmir(meet) == pytest.approx(_numeric_gmir(meet.membership, 0, 31), abs=2e-2)
    assert meet.alpha_cut(0.25) == pytest.approx((2.5, 27.5))
    assert meet.alpha_cut(1.0) == pytest.approx((10.0, 20.0))


def test_vertical_edge_into_a_slope_gives_a_jump_then_a_slope():
    meet = intersect(Trapezoid(0, 10, 10, 20), Trapezoid(5, 5, 30, 30))
    assert isinstance(meet, FuzzyPolygon)
    assert _flat(meet.vertices()) == pytest.approx([5, 0, 5, 0.5, 10, 1, 20, 0])
    assert meet.membership(5.0) == 0.5 and meet.membership(4.999) == 0.0
    assert meet.membership(7.5) == pytest.approx(0.75)
    assert gmir(meet) == pytest.approx(_numeric_gmir(meet.membership, 4, 21), abs=2e-2)


# -- properties (hypothesis) -----------------------------------------------------------------
coordinate = st.floats(min_value=-100, max_value=100, allow_nan=False, allow_infinity=False)
# Shared values make coinciding corners and vertical edges (the rounding-prone cases) common.
corner = st.one_of(coordinate, st.sampled_from([-3.0, 0.0, 0.1, 1.0, 2.5, 7.0]))


@st.composite
def trapezoids(draw, *, normal: bool = True):
    p, m, n, q = sorted(draw(st.lists(corner, min_size=4, max_size=4)))
    height = 1.0 if normal else draw(st.floats(min_value=0.05, max_value=1.0))
    return Trapezoid(p, m, n, q, height)


def _close(a: Trapezoid, b: Trapezoid, tol: float = 1e-9) -> bool:
    return all(math.isclose(x, y, rel_tol=tol, abs_tol=tol)
               for x, y in zip((*a.as_tuple(), a.height), (*b.as_tuple(), b.height),
                               strict=True))


@given(trapezoids(normal=False), trapezoids(normal=False))
def test_addition_is_commutative(a, b):
    assert a + b == b + a


@given(trapezoids(normal=False), trapezoids(normal=False), trapezoids(normal=False))
def test_addition_is_associative(a, b, c):
    assert _close((a + b) + c, a + (b + c), tol=1e-7)


@given(trapezoids(), trapezoids(), st.floats(min_value=-5, max_value=5))
def test_gmir_is_linear(a, b, k):
    assert gmir(a + b) == pytest.approx(gmir(a) + gmir(b), abs=1e-9)
    assert gmir(a - b) == pytest.approx(gmir(a) - gmir(b), abs=1e-9)
    assert gmir(a * k) == pytest.approx(k * gmir(a), abs=1e-9)


@given(trapezoids(normal=False), trapezoids(normal=False))
def test_subtraction_rule(a, b):
    diff = a - b
    assert diff == a + (-b)
    if a.height == b.height:
        assert diff.as_tuple() == (a.p - b.q, a.m - b.n, a.n - b.m, a.q - b.p)
    # (A - B) + B contains A: every alpha-cut of A lies inside the corresponding cut.
    back = diff + b
    for alpha in (0.0, 0.5 * back.height, back.height):
        lo, hi = back.alpha_cut(alpha)
        cut = a.alpha_cut(alpha)
        assert lo <= cut[0] + 1e-7 and cut[1] <= hi + 1e-7


def _probe_points(*shapes) -> list[float]:
    points = []
    for shape in shapes:
        ts = [t for t, _ in shape.vertices()]
        points += ts
        points += [(x + y) / 2 for x, y in zip(ts, ts[1:], strict=False)]
    return points


@settings(max_examples=300)
@given(trapezoids(normal=False), trapezoids(normal=False), st.lists(coordinate, max_size=10))
def test_intersection_is_the_minimum_of_both_memberships(a, b, extra):
    meet = intersect(a, b)
    for t in _probe_points(a, b) + extra:
        lower = min(a.membership(t), b.membership(t))
        assert meet.membership(t) <= lower + 1e-9
        if meet is not EMPTY:
            # Exact away from the vertical edges, where a rounding of t flips a jump.
            near_edge = any(abs(t - x) < 1e-6 for x, _ in meet.vertices())
            if not near_edge:
                assert meet.membership(t) == pytest.approx(lower, abs=1e-6)
        else:
            assert lower <= 1e-9


@settings(max_examples=300)
@given(trapezoids(normal=False), trapezoids(normal=False))
def test_gmir_of_a_non_empty_intersection_lies_in_its_support(a, b):
    meet = intersect(a, b)
    assume(meet is not EMPTY)
    lo, hi = meet.support
    assert lo - 1e-9 <= gmir(meet) <= hi + 1e-9
    assert max(a.p, b.p) - 1e-9 <= lo and hi <= min(a.q, b.q) + 1e-9
    assert meet.height <= min(a.height, b.height) + 1e-12


@given(trapezoids(normal=False))
def test_gmir_lies_in_the_support(a):
    assert a.p - 1e-9 <= gmir(a) <= a.q + 1e-9


@settings(max_examples=200)
@given(trapezoids(normal=False), trapezoids(normal=False),
       st.floats(min_value=0, max_value=1), st.floats(min_value=0, max_value=1))
def test_alpha_cuts_are_nested(a, b, u, v):
    for shape in (a, intersect(a, b)):
        assume(shape is not EMPTY)
        lo_level, hi_level = sorted((u * shape.height, v * shape.height))
        outer = shape.alpha_cut(lo_level)
        inner = shape.alpha_cut(hi_level)
        assert outer[0] <= inner[0] + 1e-9 and inner[1] <= outer[1] + 1e-9
        assert inner[0] <= inner[1] + 1e-9


def test_unequal_height_sum_with_tiny_spreads_stays_ordered():
    # Found by hypothesis: rounding inverted the core of an unequal-height sum.
    a = Trapezoid(0.0, 0.0, 0.0, 0.0, 1.0)
    b = Trapezoid(0.0, 1.725770814978093e-65, 1.175494351e-38, 1.0, 0.5)
    total = a + b
    assert total.p <= total.m <= total.n <= total.q
    assert total == b + a
