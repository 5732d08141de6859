"""bench/fastest_feasible.py's baseline: the upward walk it compares against, on exact scaling."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[2] / "bench" / "fastest_feasible.py"
_SPEC = importlib.util.spec_from_file_location("bench_fastest_feasible", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
bench = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench)


def test_the_upward_walk_overshoots_where_the_shape_changes_with_speed() -> None:
    """A motion whose shape changes class at 3.4 s (limit factor 3.8 / T below, 3.3 / T from
    there): the walk rescales 1 s by 3.8 to 3.8 s, which is within the limits, and stops there;
    the search answers 3.40 s, and 3.39 s is refused."""
    from imfo_runtime.duration_search import fastest_feasible

    def factor(duration: float) -> tuple[bool, float]:
        ratio = (2.0 if duration < 3.4 else 1.0) * (1.9 if duration < 3.4 else 3.3) / duration
        return ratio <= 1.0, ratio

    walked = bench.upward_walk(factor, 1.0)
    assert walked == pytest.approx(3.8)
    found = fastest_feasible(lambda d: factor(d)[0], guess=2.0, lower=1.0, upper=60.0)
    assert found == pytest.approx(3.40)
    assert not factor(3.39)[0]
