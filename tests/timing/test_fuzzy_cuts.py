"""Exact intersections and Trapezoid validation at their boundaries (issue 31, mutation survivors).

``intersection_cuts``: operands given back exactly by a covering interval (corners at their own
height are read exactly, not off the line), the one-point top of crossing flanks (read off the
flatter line, within 2 ulp of the exact crossing), kinks at ``_ALPHA_EPS`` from the bottom or
the top (rounding, not kinks). ``Trapezoid.__post_init__``: every refused input with its whole
message, the fast path refusing what the slow path refuses. Equivalent mutants are listed in
EQUIVALENT_FUZZY.md.
"""

from __future__ import annotations

import math
import re
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.timing import (
    FuzzyPolygon,
    TimingError,
    Trapezoid,
    crisp,
    intersect,
    interval,
)
from imfo_runtime.timing.fuzzy import intersection_cuts


def _full(message: str) -> str:
    """A ``match`` pattern for exactly this message."""
    return "^" + re.escape(message) + "$"


def _exact_top(a, b):
    """The exact height and crossing time of ``min(mu_a, mu_b)`` when its top is one point."""
    pa, ma, na, qa, ha = map(Fraction, a)
    pb, mb, nb, qb, hb = map(Fraction, b)
    sa, sb, ra, rb = (ma - pa) / ha, (mb - pb) / hb, (qa - na) / ha, (qb - nb) / hb
    height = min(ha, hb, (qb - pa) / (sa + rb), (qa - pb) / (sb + ra))
    return height, max(pa + sa * height, pb + sb * height)


# -- corners at their own height ------------------------------------------------------------

# p + ((m - p) / h) * h is not m (and q - ((q - n) / h) * h is not n) in floating point for these.
ROUNDING = [Trapezoid(0.1, 1.5, 5.0, 6.0, 0.3), Trapezoid(0.0, 3.1, 3.6, 16.0, 0.3),
            Trapezoid(0.1, 3.0, 9.0, 11.0), Trapezoid(0.9, 4.5, 6.0, 18.0, 0.7),
            Trapezoid(1.0, 1.0, 3.7, 6.0), Trapezoid(-1.4, 3.7, 7.7, 9.7)]


@pytest.mark.parametrize("a", ROUNDING, ids=str)
def test_a_covering_interval_gives_the_trapezoid_back_exactly(a):
    wide = interval(-100, 100)
    assert intersect(a, wide) == a
    assert intersect(wide, a) == a


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=4, max_size=4),
       st.floats(0.01, 1.0))
def test_any_trapezoid_within_an_interval_is_its_own_intersection(corners, height):
    a = Trapezoid(*sorted(corners), height)
    wide = interval(-100, 100)
    assert intersect(a, wide) == a
    assert intersect(wide, a) == a


# -- one-point tops of crossing flanks --------------------------------------------------------

CROSSINGS = [
    ((0.3, 0.3, 0.9, 5.0, 1.0),
     (-1.0, 0.8999999999999999, 1.0, 12.9, 1.0),
     (1.0, 0.8999999999999999)),
    ((0.0, 1.0, 5.0, 13.0, 0.3),
     (0.0, 9.0, 13.0, 17.0, 0.3),
     (0.22941176470588234, 6.882352941176471)),
    ((4.0, 9.0, 11.0, 12.0, 0.3),
     (1.0, 1.1, 1.1, 9.0, 0.7),
     (0.17887563884156726, 6.981260647359456)),
    ((0.7, 0.9, 0.9, 4.0, 0.1),
     (-5.1, 0.9000000000000004, 1.8000000000000007, 6.9, 0.1),
     (0.09999999999999999, 0.9)),
    ((0.25, 0.6, 0.7, 3.1, 1.0),
     (0.6, 3.2, 9.0, 13.0, 0.5),
     (0.3289473684210526, 2.310526315789474)),
    ((1.8, 7.1, 7.319, 7.872, 0.5),
     (5.5, 5.68, 5.85, 8.82, 0.5),
     (0.4244256348246675, 6.298911729141475)),
    ((0.9, 1.0, 1.1, 12.0, 0.7),
     (3.0, 8.0, 10.0, 11.0, 0.5),
     (0.3519553072625698, 6.519553072625698)),
    ((0.5, 3.828, 6.0, 9.8, 0.7),
     (0.25, 0.9, 1.0, 5.0, 1.0),
     (0.5140339425587467, 2.9438642297650133)),
    ((0.1, 6.0, 7.5, 8.3, 0.9),
     (0.3, 2.0, 3.25, 10.3, 0.7),
     (0.6134606205250598, 4.121575178997614)),
    ((0.7, 6.0, 6.0, 12.0, 1.0),
     (0.6, 1.1, 3.7, 9.0, 1.0),
     (0.7830188679245284, 4.8500000000000005)),
    ((-0.3695410451474386, 2.5000000000000004, 3.9956506009365986, 5.153423394956922, 0.7),
     (1.7, 2.5, 2.5, 4.75529519653941, 0.7),
     (0.7, 2.5)),
    ((-2.374058537450442, 1.3105748579404488, 3.2098980037093443, 3.4992080682512903, 0.7),
     (0.4614860373360785, 1.3105748579404484, 1.3105748579404484, 3.2105748579404483, 0.7),
     (0.6999999999999998, 1.3105748579404484)),
    ((1.9349813598309917, 3.618136296192519, 3.618136296192519, 6.5181362961925196, 0.7),
     (0.20997026874272562, 3.6181362961925196, 4.247724238475923, 7.6515228993049575, 0.7),
     (0.7, 3.618136296192519)),
    ((0.5456155180624545, 3.190804223422635, 3.190804223422635, 5.810246754388757, 0.3),
     (-9.310371376469423, -5.519899044602056, -5.0309699950457745, 6.7144217456233815, 1.0),
     (0.3, 3.190804223422635)),
    ((0.43, 1.91, 1.91, 3.942231845719073, 1.0),
     (-1.4913014660744794, 0.49419046988706095, 1.91, 2.4859560258625235, 1.0),
     (0.9999999999999998, 1.9100000000000001)),
    ((1.4564657030847323, 3.9964657030847324, 3.9964657030847324, 4.911068532168831, 0.3),
     (-1.1285123482746555, 2.3130817774038137, 3.996465703084732, 7.669422458944718, 0.3),
     (0.3, 3.9964657030847324)),
    ((1.2764644129199225, 3.6387312850004214, 3.6387312850004214, 4.128731285000422, 0.3),
     (-7.411490116834124, -4.721493015630255, -3.9885736499557414, 8.476608707638045, 0.772974257218638),
     (0.29999999999999993, 3.6387312850004214)),
    ((0.1, 0.6, 0.6, 1.7669987618694742, 0.7),
     (-1.2731740955138195, 0.6750807509693362, 1.947904990290586, 5.020593701481563, 0.7280574698339071),
     (0.6999999999999998, 0.5999999999999999)),
    ((-4.926971158413538, -1.4299195006478276, -0.6304285536564782, 5.564773565487025, 0.9288789774604574),
     (0.03, 2.23, 2.23, 4.34, 0.5),
     (0.49999999999999994, 2.2300000000000004)),
]


@pytest.mark.parametrize("a, b, top", CROSSINGS)
def test_crossing_flanks_meet_in_one_point_read_off_the_flatter_line(a, b, top):
    left, right = intersection_cuts(a, b)
    assert left[-1] == right[-1] == top
    height, t = _exact_top(a, b)
    assert abs(Fraction(top[0]) - height) <= 2 * Fraction(math.ulp(top[0]))
    assert abs(Fraction(top[1]) - t) <= 2 * Fraction(math.ulp(top[1]))
    for x, y in ((a, b), (b, a)):  # the order of the operands does not matter
        assert intersection_cuts(x, y)[0][-1] == top


def test_cores_touching_at_a_point_give_a_normal_one_point_top():
    # (0, 1, 2, 3) and (1, 2, 3, 4): the cores [1, 2] and [2, 3] share t = 2 at height 1.
    assert intersect(Trapezoid(0, 1, 2, 3), Trapezoid(1, 2, 3, 4)) == Trapezoid(1, 2, 2, 3)


# -- kinks at _ALPHA_EPS from the bottom and the top ------------------------------------------

C = 1.0 - 1e-12  # height - _ALPHA_EPS for height 1


@pytest.mark.parametrize("a, b, expected", [
    # the left lines meet at alpha 1e-12 (bottom) or 1 - 1e-12 (top): no kink
    (Trapezoid(0, 1, 2, 3), Trapezoid(1e-12, 1e-12, 5, 6), Trapezoid(1e-12, 1, 2, 3)),
    (Trapezoid(0, 1, 2, 3), Trapezoid(C, C, 5, 6), Trapezoid(C, 1, 2, 3)),
    # the right lines likewise
    (Trapezoid(-3, -2, -1, 0), Trapezoid(-5, -4, -1e-12, -1e-12), Trapezoid(-3, -2, -1, -1e-12)),
    (Trapezoid(-3, -2, -1, 0), Trapezoid(-5, -4, -C, -C), Trapezoid(-3, -2, -1, -C)),
    # the lines meet exactly at the top: a corner, not a kink
    (Trapezoid(0.1, 3, 3, 4), Trapezoid(0.7, 3, 6, 6), Trapezoid(0.7, 3, 3, 4)),
    (Trapezoid(0.0, 0.3, 6.0, 10.1), Trapezoid(0.3, 1.1, 6.0, 8.0), Trapezoid(0.3, 1.1, 6.0, 8.0)),
])
def test_lines_meeting_within_alpha_eps_of_the_bottom_or_top_are_no_kink(a, b, expected):
    assert intersect(a, b) == expected
    assert intersect(b, a) == expected


def test_intersect_refuses_other_operands_naming_their_types():
    with pytest.raises(TimingError, match=_full("intersect: operands int, Trapezoid: need "
                                                "Trapezoid or EMPTY")):
        intersect(1, crisp(0))
    with pytest.raises(TimingError, match=_full("intersect: operands Trapezoid, str: need "
                                                "Trapezoid or EMPTY")):
        intersect(crisp(0), "x")


# -- polygon membership and vertices ----------------------------------------------------------

def test_polygon_membership_on_a_vertical_support_end():
    # min with the available time [0, 10]: B = (2, 4, 6, 12) is cut at t = 10 at mu 1/3.
    cut = intersect(Trapezoid(0, 0, 10, 10), Trapezoid(2, 4, 6, 12))
    assert isinstance(cut, FuzzyPolygon)
    assert cut.right[0] == (0.0, 10.0) and cut.right[1][1] == 10.0
    assert cut.membership(10.0) == pytest.approx(1 / 3, abs=1e-15)
    assert cut.membership(10.0) == cut.right[1][0]
    assert cut.membership(9.0) == pytest.approx(0.5, abs=1e-15)
    assert cut.membership(10.5) == 0.0
    assert cut.membership(6.0) == cut.membership(4.0) == 1.0


def test_polygon_membership_is_the_height_on_the_closed_core():
    # 0.05 + (0.21 - 0.05) is not 0.21 in floating point: the core's ends are not read off a flank.
    kinked = FuzzyPolygon(left=((0.0, 0.0), (0.21, 2.0)),
                          right=((0.0, 10.0), (0.05, 8.0), (0.21, 4.0)))
    assert kinked.core == (2.0, 4.0)
    assert kinked.membership(2.0) == kinked.membership(4.0) == kinked.membership(3.0) == 0.21
    assert kinked.membership(8.0) == 0.05


def test_polygon_vertices_of_a_point_support():
    spike = FuzzyPolygon(left=((0.0, 5.0), (1.0, 5.0)), right=((0.0, 5.0), (1.0, 5.0)))
    assert spike.vertices() == ((5.0, 0.0), (5.0, 1.0), (5.0, 0.0))


def test_trapezoid_vertices_start_and_end_at_zero():
    assert Trapezoid(1, 2, 3, 4, 0.5).vertices() == ((1, 0), (2, 0.5), (3, 0.5), (4, 0))
    assert crisp(2).vertices() == ((2, 0), (2, 1), (2, 1), (2, 0))


# -- Trapezoid.__post_init__ ------------------------------------------------------------------

@pytest.mark.parametrize("position", range(5))
def test_a_bool_among_floats_is_refused(position):
    values = [0.0, 1.0, 2.0, 3.0, 1.0]
    values[position] = True
    text = ", ".join(f"{float(v):g}" for v in values)  # True reads as 1
    with pytest.raises(TimingError, match=_full(f"trapezoid ({text}): values must be numbers")):
        Trapezoid(*values)


@pytest.mark.parametrize("position", range(5))
def test_an_int_among_floats_is_stored_as_a_float(position):
    values = [0.0, 1.0, 2.0, 3.0, 1.0]
    values[position] = int(values[position])
    t = Trapezoid(*values)
    assert t == Trapezoid(0.0, 1.0, 2.0, 3.0, 1.0)
    assert all(type(v) is float for v in (t.p, t.m, t.n, t.q, t.height))
    assert repr(t) == "Trapezoid(p=0.0, m=1.0, n=2.0, q=3.0, height=1.0)"


@pytest.mark.parametrize("values, message", [
    ((0.0, 1.0, 2.0, 3.0, 0.0), "trapezoid (0, 1, 2, 3) height 0: need 0 < height <= 1"),
    ((0.0, 1.0, 2.0, 3.0, 1.5), "trapezoid (0, 1, 2, 3) height 1.5: need 0 < height <= 1"),
    ((0, 1, 2, 3, -0.25), "trapezoid (0, 1, 2, 3) height -0.25: need 0 < height <= 1"),
    ((-math.inf, 1.0, 2.0, 3.0), "trapezoid (-inf, 1, 2, 3): values must be finite"),
    ((0.0, 1.0, 2.0, math.inf), "trapezoid (0, 1, 2, inf): values must be finite"),
    ((0.0, math.nan, 2.0, 3.0), "trapezoid (0, nan, 2, 3): values must be finite"),
    ((0.0, 2.0, 1.0, 3.0), "trapezoid (0, 2, 1, 3): need p <= m <= n <= q"),
    ((0.0, 1.0, 2.0, 3.0, math.nan), "trapezoid (0, 1, 2, 3) height nan: need 0 < height <= 1"),
    (("x", 1.0, 2.0, 3.0), "trapezoid ('x', 1, 2, 3, 1): values must be numbers"),
])
def test_refused_trapezoids_with_their_whole_message(values, message):
    with pytest.raises(TimingError, match=_full(message)):
        Trapezoid(*values)


@pytest.mark.parametrize("values", [
    (2.0, 2.0, 2.0, 2.0), (2.0, 2.0, 2.0, 2.0, 1.0), (0.0, 1.0, 2.0, 3.0, 5e-324),
    (0.0, 0.0, 3.0, 3.0, 0.5), (-1e308, 0.0, 0.0, 1e308, 1.0), (2, 2, 2, 2, 1),
])
def test_accepted_boundary_trapezoids(values):
    t = Trapezoid(*values)
    assert t.as_tuple() == tuple(float(v) for v in values[:4])
    assert t.height == (values[4] if len(values) == 5 else 1.0)
