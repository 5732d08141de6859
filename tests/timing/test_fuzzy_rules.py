"""Fuzzy-number rules at their boundaries (issue 31: mutation survivors of fuzzy.py).

Heights below 1 through the scalar operations, the closed bounds of ``interval`` and
``approximately``, the rounding guard of the unequal-height sum, and whole error messages.
Mutants that cannot change behaviour are listed in docs/testing.md ("Equivalent mutants").
"""

from __future__ import annotations

import math
import re

import pytest

from imfo_runtime.timing import (
    EMPTY,
    EmptyFuzzyError,
    FuzzyPolygon,
    TimingError,
    Trapezoid,
    approximately,
    crisp,
    gmir,
    intersect,
    interval,
)

SUB = Trapezoid(1, 2, 3, 4, 0.5)
# The kinked intersection of the planner's example (B's flank crosses the available time's).
KINKED = intersect(interval(0, 13) - Trapezoid(5, 6, 9, 11), Trapezoid(3, 6, 6.5, 9))


def _full(message: str) -> str:
    """A ``match`` pattern for exactly this message."""
    return "^" + re.escape(message) + "$"


def test_shift_and_scale_keep_the_height():
    assert SUB.shift(1) == SUB + 1 == Trapezoid(2, 3, 4, 5, 0.5)
    assert SUB.scale(2) == SUB * 2 == Trapezoid(2, 4, 6, 8, 0.5)
    assert SUB.scale(-2) == -2 * SUB == Trapezoid(-8, -6, -4, -2, 0.5)
    assert SUB / 2 == Trapezoid(0.5, 1, 1.5, 2, 0.5)
    assert SUB.scale(0) == Trapezoid(0, 0, 0, 0, 0.5)
    assert 10 - SUB == Trapezoid(6, 7, 8, 9, 0.5)


def test_scalar_operations_refuse_non_finite_operands_by_name():
    with pytest.raises(TimingError, match=_full("scale: value inf: need a finite number")):
        SUB.scale(math.inf)
    with pytest.raises(TimingError, match=_full("shift: value nan: need a finite number")):
        SUB.shift(math.nan)
    with pytest.raises(TimingError, match=_full("trapezoid division: divisor 0: need a "
                                                "non-zero number")):
        SUB / 0


def test_interval_and_approximately_accept_their_closed_bounds():
    assert interval(3, 3) == crisp(3) == Trapezoid(3, 3, 3, 3)
    assert approximately(2, 3, spread=0) == interval(2, 3) == Trapezoid(2, 2, 3, 3)
    assert approximately(2, 3, spread=0.5) == Trapezoid(1.5, 2, 3, 3.5)
    assert approximately(4, 4, spread=1) == Trapezoid(3, 4, 4, 5)
    with pytest.raises(TimingError, match=_full("approximately: spread -0.5: need spread >= 0")):
        approximately(2, 3, spread=-0.5)
    with pytest.raises(TimingError, match=_full("interval (3, 2.5): need lo <= hi")):
        interval(3, 2.5)


def test_unequal_height_sum_whose_core_rounds_inverted_meets_in_the_middle():
    # Found by search: the exact cut at height 0.1 is the point 0.7 + s, but m and n come out
    # one ulp inverted; both become their midpoint (not 1.5x their sum, not half their gap).
    s = 0.11791870367106105
    total = crisp(0.7) + Trapezoid(0, s, s, 1, 0.1)
    assert (total.p, total.q, total.height) == (0.7, 1.7, 0.1)
    assert total.m == total.n == pytest.approx(0.7 + s, abs=1e-15)
    # An exact one-point core is kept as it is, also where m + n would overflow.
    big = crisp(1e308) + Trapezoid(0, 0, 0, 0, 0.5)
    assert big == Trapezoid(1e308, 1e308, 1e308, 1e308, 0.5)


def test_empty_has_a_name_and_no_gmir():
    assert repr(EMPTY) == "EMPTY"
    with pytest.raises(EmptyFuzzyError, match=_full("gmir: the intersection is empty: no "
                                                    "representative time")):
        gmir(EMPTY)


@pytest.mark.parametrize("alpha, text", [(1.5, "1.5"), (-0.5, "-0.5"), (float("nan"), "nan")])
def test_polygon_alpha_cut_refuses_levels_outside_zero_one(alpha, text):
    assert isinstance(KINKED, FuzzyPolygon)
    with pytest.raises(TimingError, match=_full(f"alpha_cut: alpha {text}: need 0 <= alpha "
                                                "<= 1")):
        KINKED.alpha_cut(alpha)


def test_polygon_alpha_cuts_at_the_bottom_the_kink_and_the_top():
    # left 3 -> 6 on B's flank; right: A's 8 -> 7 up to the kink at alpha 2/3, then B's to 6.5
    assert KINKED.left == ((0.0, 3.0), (1.0, 6.0))
    (k, t_kink), = KINKED.right[1:-1]
    assert k == pytest.approx(2 / 3)
    assert KINKED.alpha_cut(0.0) == (3.0, 8.0)
    assert KINKED.alpha_cut(k) == pytest.approx((3 + 3 * k, t_kink), abs=1e-12)
    assert KINKED.alpha_cut(1.0) == pytest.approx((6.0, 6.5), abs=1e-12)
    assert KINKED.alpha_cut(0.5) == pytest.approx((4.5, 7.5), abs=1e-12)


def test_polygon_alpha_cut_at_a_shelf_is_closed():
    # A hand-built polygon whose membership has a shelf at 0.5 (two breakpoints at that level):
    # the closed cut mu >= 0.5 holds the whole shelf, so it runs from the shelf's outer ends.
    shelf = FuzzyPolygon(left=((0.0, 1.0), (0.5, 2.0), (0.5, 3.0), (1.0, 4.0)),
                         right=((0.0, 10.0), (0.5, 8.0), (0.5, 7.0), (1.0, 6.0)))
    assert shelf.alpha_cut(0.5) == (2.0, 8.0)
    assert shelf.alpha_cut(0.25) == (1.5, 9.0)
    assert shelf.alpha_cut(0.75) == (3.5, 6.5)
    assert shelf.alpha_cut(1.0) == (4.0, 6.0)
