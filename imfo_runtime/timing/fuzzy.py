"""Trapezoidal fuzzy numbers for time: L-R arithmetic, exact intersection, GMIR (paper Sec. 3.2).

A time interval "approximately m-n" is the trapezoid ``(p, m, n, q)``: membership rises linearly
from 0 at ``p`` to ``height`` at ``m``, stays there until ``n`` and falls to 0 at ``q``. Normal
numbers have ``height == 1``; an intersection whose cores do not overlap is *sub-normal*.

Representation of intersections (``min(mu_A, mu_B)``, exact). The alpha-cut of the minimum is the
intersection of the two alpha-cuts, ``[max(L_A, L_B)(alpha), min(R_A, R_B)(alpha)]``, so the
result is always a (possibly sub-normal) fuzzy number whose left boundary is the larger of two
lines and whose right boundary is the smaller of two lines. Three outcomes:

* each boundary is a single line on ``[0, height]``: a :class:`Trapezoid` (height 1 when the
  cores overlap, e.g. the paper's ``(3, 6, 7, 8)``; the crossing height otherwise);
* a boundary switches line inside ``(0, height)`` (the flanks cross, leaving a kink): a
  :class:`FuzzyPolygon` holding the exact piecewise-linear boundaries; its membership, alpha-cuts and
  GMIR are exact, and :meth:`FuzzyPolygon.corners` gives the enclosing ``(p, m, n, q)``;
* the supports do not overlap (or touch at a point where both memberships are 0): :data:`EMPTY`.

GMIR (graded mean integration representation) of any of these is
``integral_0^h alpha * (L(alpha) + R(alpha)) / 2 d alpha / integral_0^h alpha d alpha``, which
reduces to ``(p + 2m + 2n + q) / 6`` for a trapezoid of any height.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from imfo_runtime.timing.errors import EmptyFuzzyError, TimingError, format_number

__all__ = [
    "EMPTY",
    "Empty",
    "FuzzyPolygon",
    "Trapezoid",
    "approximately",
    "crisp",
    "cuts_gmir",
    "fuzzy_sum",
    "gmir",
    "trapezoid_gmir",
    "trapezoid_membership",
    "intersect",
    "intersection_cuts",
    "interval",
]

# Kinks closer than this (in alpha) to the bottom or the top are not kinks but rounding.
_ALPHA_EPS = 1e-12


def _text(values: tuple[object, ...]) -> str:
    return "(" + ", ".join(format_number(v) for v in values) + ")"


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True, slots=True)
class Trapezoid:
    """An immutable trapezoidal fuzzy number ``(p, m, n, q)`` of the given height.

    Args:
        p, m, n, q: support ``[p, q]`` and core ``[m, n]``, with ``p <= m <= n <= q``, finite.
        height: the membership on the core, ``0 < height <= 1`` (1 for normal numbers).

    Raises:
        TimingError: order violated, a value not finite or not a number, height out of range.
    """

    p: float
    m: float
    n: float
    q: float
    height: float = 1.0

    def __post_init__(self) -> None:
        p, m, n, q, height = self.p, self.m, self.n, self.q, self.height
        # Fast path (arithmetic results): floats in order, finite ends, valid height.
        if (type(p) is float and type(m) is float and type(n) is float and type(q) is float
                and type(height) is float and p <= m <= n <= q and 0.0 < height <= 1.0
                and -math.inf < p and q < math.inf):
            return
        values = (p, m, n, q)
        if not all(_is_number(v) for v in values) or not _is_number(height):
            raise TimingError(f"trapezoid {_text(values + (height,))}: values must be numbers")
        p, m, n, q, height = (float(v) for v in (*values, height))
        if not all(math.isfinite(v) for v in (p, m, n, q)):
            raise TimingError(f"trapezoid {_text(values)}: values must be finite")
        if not p <= m <= n <= q:
            raise TimingError(f"trapezoid {_text(values)}: need p <= m <= n <= q")
        if not 0.0 < height <= 1.0:
            raise TimingError(f"trapezoid {_text(values)} height {format_number(self.height)}: "
                              "need 0 < height <= 1")
        for name, value in zip(("p", "m", "n", "q", "height"), (p, m, n, q, height), strict=True):
            object.__setattr__(self, name, value)

    # -- views -------------------------------------------------------------------------------
    @property
    def support(self) -> tuple[float, float]:
        """The closed support ``(p, q)``."""
        return (self.p, self.q)

    @property
    def core(self) -> tuple[float, float]:
        """Where the membership reaches its height: ``(m, n)``."""
        return (self.m, self.n)

    @property
    def is_normal(self) -> bool:
        """True when the height is 1."""
        return self.height == 1.0

    def as_tuple(self) -> tuple[float, float, float, float]:
        """The quadruple ``(p, m, n, q)`` (the height is separate)."""
        return (self.p, self.m, self.n, self.q)

    def vertices(self) -> tuple[tuple[float, float], ...]:
        """The membership polygon ``((p, 0), (m, h), (n, h), (q, 0))`` as ``(t, mu)`` pairs."""
        h = self.height
        return ((self.p, 0.0), (self.m, h), (self.n, h), (self.q, 0.0))

    def membership(self, t: float) -> float:
        """The membership ``mu(t)``; a vertical edge (``p == m``) belongs to the top."""
        return trapezoid_membership(self.p, self.m, self.n, self.q, self.height, t)

    def alpha_cut(self, alpha: float) -> tuple[float, float] | None:
        """The closed interval where ``mu >= alpha`` (the support for ``alpha == 0``).

        Returns ``None`` when ``alpha`` is above the height (the cut is empty).

        Raises:
            TimingError: ``alpha`` not a number in ``[0, 1]``.
        """
        if not _is_number(alpha) or not 0.0 <= alpha <= 1.0:
            raise TimingError(f"alpha_cut: alpha {format_number(alpha)}: need 0 <= alpha <= 1")
        h = self.height
        if alpha > h:
            return None
        return (self.p + (self.m - self.p) * alpha / h, self.q - (self.q - self.n) * alpha / h)

    def gmir(self) -> float:
        """Graded mean integration representation ``(p + 2m + 2n + q) / 6`` (any height)."""
        return trapezoid_gmir(self.p, self.m, self.n, self.q)

    # -- L-R arithmetic ----------------------------------------------------------------------
    def shift(self, offset: float) -> Trapezoid:
        """The same shape moved by ``offset`` seconds."""
        _check_scalar("shift", offset)
        return Trapezoid(self.p + offset, self.m + offset, self.n + offset, self.q + offset,
                         self.height)

    def scale(self, factor: float) -> Trapezoid:
        """Every point multiplied by ``factor`` (a negative factor mirrors the shape)."""
        _check_scalar("scale", factor)
        if factor >= 0:
            return Trapezoid(self.p * factor, self.m * factor, self.n * factor, self.q * factor,
                             self.height)
        return Trapezoid(self.q * factor, self.n * factor, self.m * factor, self.p * factor,
                         self.height)

    def __neg__(self) -> Trapezoid:
        return Trapezoid(-self.q, -self.n, -self.m, -self.p, self.height)

    def __add__(self, other: object) -> Trapezoid:
        if isinstance(other, Trapezoid):
            return _add(self, other)
        if _is_number(other):
            return self.shift(other)  # type: ignore[arg-type]
        return NotImplemented

    __radd__ = __add__

    def __sub__(self, other: object) -> Trapezoid:
        """``A - B = (p1 - q2, m1 - n2, n1 - m2, q1 - p2)``: the L-R rule (not element-wise)."""
        if isinstance(other, Trapezoid):
            return _add(self, -other)
        if _is_number(other):
            return self.shift(-other)  # type: ignore[operator]
        return NotImplemented

    def __rsub__(self, other: object) -> Trapezoid:
        if _is_number(other):
            return (-self).shift(other)  # type: ignore[arg-type]
        return NotImplemented

    def __mul__(self, other: object) -> Trapezoid:
        if _is_number(other):
            return self.scale(other)  # type: ignore[arg-type]
        return NotImplemented

    __rmul__ = __mul__

    def __truediv__(self, other: object) -> Trapezoid:
        if _is_number(other):
            if other == 0:
                raise TimingError("trapezoid division: divisor 0: need a non-zero number")
            return self.scale(1.0 / other)  # type: ignore[operator]
        return NotImplemented


def _check_scalar(name: str, value: object) -> None:
    if not _is_number(value) or not math.isfinite(value):  # type: ignore[arg-type]
        raise TimingError(f"{name}: value {format_number(value)}: need a finite number")


def _add(a: Trapezoid, b: Trapezoid) -> Trapezoid:
    """Sum by alpha-cuts; for unequal heights the sum exists up to the smaller height."""
    if a.height == b.height:
        return Trapezoid(a.p + b.p, a.m + b.m, a.n + b.n, a.q + b.q, a.height)
    h = min(a.height, b.height)
    left = (a.m - a.p) / a.height + (b.m - b.p) / b.height
    right = (a.q - a.n) / a.height + (b.q - b.n) / b.height
    p, q = a.p + b.p, a.q + b.q
    m, n = p + h * left, q - h * right
    # The exact cut at h is never inverted; rounding on tiny spreads can invert it by an ulp.
    m, n = min(max(m, p), q), max(min(n, q), p)
    if m > n:
        m = n = 0.5 * (m + n)
    return Trapezoid(p, m, n, q, h)


def crisp(x: float) -> Trapezoid:
    """The crisp number ``x`` as the trapezoid ``(x, x, x, x)``."""
    return Trapezoid(x, x, x, x)


def interval(lo: float, hi: float) -> Trapezoid:
    """The crisp interval ``[lo, hi]`` as ``(lo, lo, hi, hi)``, e.g. available time ``(0, 0, 13, 13)``."""
    if _is_number(lo) and _is_number(hi) and lo > hi:
        raise TimingError(f"interval ({format_number(lo)}, {format_number(hi)}): need lo <= hi")
    return Trapezoid(lo, lo, hi, hi)


def approximately(lo: float, hi: float, *, spread: float) -> Trapezoid:
    """"Approximately ``lo``-``hi``": the core ``[lo, hi]`` widened by ``spread`` on each side.

    Example: ``approximately(6, 9, spread=3)`` is ``(3, 6, 9, 12)``.
    """
    if not _is_number(spread) or not spread >= 0:
        raise TimingError(f"approximately: spread {format_number(spread)}: need spread >= 0")
    core = interval(lo, hi)
    return Trapezoid(core.p - spread, core.m, core.n, core.q + spread)


def fuzzy_sum(items: object) -> Trapezoid:
    """The L-R sum of an iterable of trapezoids (``crisp(0)`` for none)."""
    total = crisp(0.0)
    for item in items:  # type: ignore[attr-defined]
        total = total + item
    return total


class Empty:
    """The empty fuzzy set (an intersection of disjoint supports). Use the singleton :data:`EMPTY`.

    Its membership is 0 everywhere, it is falsy, and it has no GMIR, support or cut.
    """

    __slots__ = ()
    height = 0.0

    def __repr__(self) -> str:
        return "EMPTY"

    def __bool__(self) -> bool:
        return False

    def membership(self, t: float) -> float:
        """Always 0."""
        return 0.0

    def alpha_cut(self, alpha: float) -> None:
        """Always ``None`` (empty)."""
        return None

    def gmir(self) -> float:
        """Raises :class:`EmptyFuzzyError`: the empty set has no representative value."""
        raise EmptyFuzzyError("gmir: the intersection is empty: no representative time")


EMPTY = Empty()


@dataclass(frozen=True, slots=True)
class FuzzyPolygon:
    """An exact intersection whose boundary has a kink: piecewise-linear alpha-cut boundaries.

    ``left`` and ``right`` list ``(alpha, t)`` breakpoints of the cut boundaries ``L(alpha)`` and
    ``R(alpha)``, alpha ascending from 0 to ``height``. Built by :func:`intersect`; not an operand
    of the arithmetic (sum trapezoids, then intersect).
    """

    left: tuple[tuple[float, float], ...]
    right: tuple[tuple[float, float], ...]

    @property
    def height(self) -> float:
        """The largest membership."""
        return self.left[-1][0]

    @property
    def support(self) -> tuple[float, float]:
        """The closed support ``(L(0), R(0))``."""
        return (self.left[0][1], self.right[0][1])

    @property
    def core(self) -> tuple[float, float]:
        """Where the membership reaches its height."""
        return (self.left[-1][1], self.right[-1][1])

    def corners(self) -> tuple[float, float, float, float]:
        """The enclosing quadruple ``(p, m, n, q)``: support and core ends."""
        return (self.left[0][1], self.left[-1][1], self.right[-1][1], self.right[0][1])

    def vertices(self) -> tuple[tuple[float, float], ...]:
        """The membership polygon as ``(t, mu)`` pairs, left to right."""
        path = [(t, a) for a, t in self.left] + [(t, a) for a, t in reversed(self.right)]
        return tuple(v for i, v in enumerate(path) if i == 0 or v != path[i - 1])

    def alpha_cut(self, alpha: float) -> tuple[float, float] | None:
        """The closed interval where ``mu >= alpha``; ``None`` above the height."""
        if not _is_number(alpha) or not 0.0 <= alpha <= 1.0:
            raise TimingError(f"alpha_cut: alpha {format_number(alpha)}: need 0 <= alpha <= 1")
        if alpha > self.height:
            return None
        return (_chain_at(self.left, alpha), _chain_at(self.right, alpha))

    def membership(self, t: float) -> float:
        """The membership ``mu(t) = sup{alpha : L(alpha) <= t <= R(alpha)}``."""
        lo, hi = self.support
        if t < lo or t > hi:
            return 0.0
        core_lo, core_hi = self.core
        if core_lo <= t <= core_hi:
            return self.height
        chain = self.left if t < core_lo else self.right
        best = 0.0
        for (a0, t0), (a1, t1) in zip(chain, chain[1:], strict=False):
            if min(t0, t1) <= t <= max(t0, t1):
                alpha = a1 if t0 == t1 else a0 + (a1 - a0) * (t - t0) / (t1 - t0)
                best = max(best, alpha)
        return best

    def gmir(self) -> float:
        """GMIR by the general integral form (exact for piecewise-linear boundaries)."""
        return cuts_gmir(self.left, self.right)


def _chain_at(chain: tuple[tuple[float, float], ...], alpha: float) -> float:
    for (a0, t0), (a1, t1) in zip(chain, chain[1:], strict=False):
        if alpha <= a1:
            return t0 + (t1 - t0) * (alpha - a0) / (a1 - a0)
    return chain[-1][1]


def trapezoid_membership(p: float, m: float, n: float, q: float, h: float, t: float) -> float:
    """The membership ``mu(t)`` of the trapezoid ``(p, m, n, q)`` of height ``h``.

    A vertical edge (``p == m`` or ``n == q``) belongs to the top. The one home of the formula:
    :meth:`Trapezoid.membership` and the planner's tuple arithmetic both call it.

    Args:
        p, m, n, q: support start, core start, core end, support end (s).
        h: the height (the membership on the core).
        t: the time (s).

    Returns:
        mu(t) in [0, h].
    """
    if t < p or t > q:
        return 0.0
    if t < m:
        return h * (t - p) / (m - p)
    if t <= n:
        return h
    return h * (q - t) / (q - n)


def trapezoid_gmir(p: float, m: float, n: float, q: float) -> float:
    """The GMIR of a trapezoid ``(p, m, n, q)``: ``(p + 2m + 2n + q) / 6``, for any height.

    The one home of the closed form (paper Sec. 3.2); every trapezoid GMIR in the project calls it.

    Args:
        p, m, n, q: support start, core start, core end, support end (s).

    Returns:
        The representative time (s).
    """
    return (p + 2.0 * m + 2.0 * n + q) / 6.0


def cuts_gmir(left: tuple[tuple[float, float], ...],
              right: tuple[tuple[float, float], ...]) -> float:
    """General GMIR of piecewise-linear cut boundaries given as ``(alpha, t)`` breakpoints.

    ``int_0^h a (L(a) + R(a)) / 2 da / (h^2 / 2)``; Simpson's rule is exact on each linear
    piece. Two-point boundaries (a trapezoid) use the closed form ``(p + 2m + 2n + q) / 6``.
    """
    if len(left) == 2 and len(right) == 2:
        return trapezoid_gmir(left[0][1], left[1][1], right[1][1], right[0][1])
    total = 0.0
    for chain in (left, right):
        for (a0, t0), (a1, t1) in zip(chain, chain[1:], strict=False):
            total += (a1 - a0) / 6.0 * (a0 * t0 + (a0 + a1) * (t0 + t1) + a1 * t1)
    h = left[-1][0]
    return total / (h * h)


_Cuts = tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]


def intersection_cuts(a: tuple[float, float, float, float, float],
                      b: tuple[float, float, float, float, float]) -> _Cuts | None:
    """The alpha-cut boundaries of ``min(mu_a, mu_b)`` for two ``(p, m, n, q, height)`` tuples.

    Returns ``None`` when the minimum is 0 everywhere, else ``(left, right)``: ``(alpha, t)``
    breakpoint tuples from alpha 0 to the result's height, with an interior breakpoint only where
    a boundary really switches line (a kink). Plain floats, no validation: the planner's fast path.
    """
    pa, ma, na, qa, ha = a
    pb, mb, nb, qb, hb = b
    bottom_left = pa if pa > pb else pb
    bottom_right = qa if qa < qb else qb
    if bottom_right < bottom_left:
        return None
    top = ha if ha < hb else hb
    sa, sb = (ma - pa) / ha, (mb - pb) / hb  # left boundaries: p + s * alpha
    ra, rb = (qa - na) / ha, (qb - nb) / hb  # right boundaries: q - r * alpha
    # The cut [max(left lines), min(right lines)] is non-empty while every left line is below
    # every right line. A number's own two lines meet at or above its height, so only the cross
    # pairs can end it early: each at one division, with no accumulated rounding.
    height, binding = top, None
    for p, s, q, r in ((pa, sa, qb, rb), (pb, sb, qa, ra)):
        slope = s + r
        if slope > 0.0:
            reach = (q - p) / slope  # q >= p: the supports overlap
            if reach <= height:  # a tie at the top is a one-point core: a crossing too
                height, binding = reach, (p, s, q, r)
    if height <= 0.0:  # the supports only touch where both memberships are 0
        return None

    def left_at(alpha: float) -> float:
        la = ma if alpha == ha else pa + sa * alpha  # exactly m at its own height
        lb = mb if alpha == hb else pb + sb * alpha
        return la if la > lb else lb

    def right_at(alpha: float) -> float:
        ua = na if alpha == ha else qa - ra * alpha
        ub = nb if alpha == hb else qb - rb * alpha
        return ua if ua < ub else ub

    left_top, right_top = left_at(height), right_at(height)
    if binding is not None or left_top > right_top:
        # The boundaries cross at the top: one point. Read it off the active line that is
        # flatter in t per alpha (the steeper membership): the rounding of `height` moves it
        # least. (left_top > right_top without a binding pair is that crossing, rounded.)
        la = ma if height == ha else pa + sa * height
        lb = mb if height == hb else pb + sb * height
        ua = na if height == ha else qa - ra * height
        ub = nb if height == hb else qb - rb * height
        left_slope = sa if la > lb else sb if lb > la else min(sa, sb)
        right_slope = ra if ua < ub else rb if ub < ua else min(ra, rb)
        left_top = right_top = left_top if left_slope <= right_slope else right_top
    left = [(0.0, bottom_left)]
    right = [(0.0, bottom_right)]
    if sa != sb:  # the left boundary switches line where the two left lines meet
        k = (pb - pa) / (sa - sb)
        if _ALPHA_EPS < k < height - _ALPHA_EPS:
            left.append((k, left_at(k)))
    if ra != rb:
        k = (qb - qa) / (rb - ra)
        if _ALPHA_EPS < k < height - _ALPHA_EPS:
            right.append((k, right_at(k)))
    # Keep the boundaries monotone and ordered despite rounding.
    left_top = min(max(left_top, left[-1][1]), right[-1][1])
    right_top = max(min(right_top, right[-1][1]), left_top)
    left.append((height, left_top))
    right.append((height, right_top))
    return tuple(left), tuple(right)


def intersect(a: Trapezoid | Empty, b: Trapezoid | Empty) -> Trapezoid | FuzzyPolygon | Empty:
    """The exact intersection ``min(mu_a, mu_b)`` (paper Fig. 3).

    Returns:
        A :class:`Trapezoid` (height 1 if the cores overlap, else the crossing height), a
        :class:`FuzzyPolygon` if the flanks cross inside (a kink), or :data:`EMPTY` if the
        supports do not overlap.
    """
    if isinstance(a, Empty) or isinstance(b, Empty):
        return EMPTY
    if not isinstance(a, Trapezoid) or not isinstance(b, Trapezoid):
        raise TimingError(f"intersect: operands {type(a).__name__}, {type(b).__name__}: "
                          "need Trapezoid or EMPTY")
    cuts = intersection_cuts((a.p, a.m, a.n, a.q, a.height), (b.p, b.m, b.n, b.q, b.height))
    if cuts is None:
        return EMPTY
    left, right = cuts
    if len(left) == 2 and len(right) == 2:
        return Trapezoid(left[0][1], left[1][1], right[1][1], right[0][1], left[1][0])
    return FuzzyPolygon(left, right)


def gmir(x: Trapezoid | FuzzyPolygon | Empty) -> float:
    """Defuzzify by the graded mean integration representation.

    ``(p + 2m + 2n + q) / 6`` for a trapezoid (any height), the general integral form
    ``int_0^h a (L(a) + R(a)) / 2 da / int_0^h a da`` for a polygon.

    Raises:
        EmptyFuzzyError: ``x`` is :data:`EMPTY`.
    """
    return x.gmir()
