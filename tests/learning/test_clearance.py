"""The clearance step's path change: a raise at least the shortfall, smooth, ends kept, limits."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.learning.reproduction.clearance import (
    Clearance,
    allowed_distance,
    clearance_raise,
    raise_envelope,
)


def test_no_shortfall_no_raise():
    assert np.all(raise_envelope(np.full(50, -0.01), spread=5) == 0.0)


def test_the_envelope_covers_the_need_and_falls_to_zero_beyond_its_spread():
    need = np.zeros(60)
    need[30] = 0.04
    up = raise_envelope(need, spread=5, ends=3)
    assert up[30] == pytest.approx(0.04)
    assert up[25] > 0.0 and up[35] > 0.0  # inside the spread
    assert up[24] == 0.0 and up[36] == 0.0  # just beyond it
    assert np.all(np.abs(np.diff(up)) < 0.04 / 3)  # no jump: the arm's speed stays smooth


def test_the_ends_are_kept_even_where_the_need_reaches_them():
    need = np.full(40, 0.03)
    up = raise_envelope(need, spread=4, ends=3)
    assert up[0] == 0.0 and up[-1] == 0.0
    assert np.all(up[3:-3] >= 0.03 - 1e-12)


def _wall(x0: float, x1: float, top: float):
    """Distances from a hand path to a block spanning x in [x0, x1] up to ``top``."""

    def distances(path: np.ndarray) -> np.ndarray:
        over = (path[:, 0] >= x0) & (path[:, 0] <= x1)
        return np.where(over, path[:, 2] - top, 1.0)

    return distances


def _line(z: float = 0.05) -> np.ndarray:
    x = np.linspace(0.0, 1.0, 101)
    return np.stack([x, np.zeros_like(x), np.full_like(x, z)], axis=1)


def test_a_path_through_a_block_is_raised_over_it_with_the_margin():
    path = _line()
    config = Clearance(margin=0.02, spread=8)
    done, raised = clearance_raise(_wall(0.4, 0.6, 0.10), path, config=config)
    over = (path[:, 0] >= 0.4) & (path[:, 0] <= 0.6)
    assert done.rounds >= 1 and done.shortfall == pytest.approx(0.0, abs=1e-9)
    assert np.all(raised[over, 2] >= 0.12 - 1e-9)
    assert np.array_equal(raised[[0, -1]], path[[0, -1]])  # start and goal unchanged
    assert np.array_equal(raised[:, :2], path[:, :2])  # only raised, never moved sideways
    assert np.allclose(raised[:20], path[:20])  # far from the block: untouched


def test_a_clear_path_is_left_as_it_is():
    path = _line(0.2)
    done, out = clearance_raise(_wall(0.4, 0.6, 0.10), path)
    assert done.rounds == 0 and done.shortfall == 0.0
    assert np.array_equal(out, path)


def test_a_block_higher_than_the_largest_raise_is_not_raised_over_and_the_shortfall_said():
    path = _line()
    done, out = clearance_raise(_wall(0.4, 0.6, 0.30), path, config=Clearance(max_raise=0.15))
    assert done.rounds == 0
    assert done.shortfall == pytest.approx(0.02 + 0.30 - 0.05)
    assert np.array_equal(out, path)


def test_a_raise_the_arm_cannot_follow_is_not_taken():
    path = _line()
    calls = []

    def distances(p: np.ndarray):
        calls.append(p)
        return _wall(0.4, 0.6, 0.10)(p) if len(calls) == 1 else None  # IK fails on any change

    done, out = clearance_raise(distances, path)
    assert done.rounds == 0 and done.shortfall > 0.0
    assert np.array_equal(out, path)


def test_near_an_end_that_is_itself_close_the_wanted_distance_grows_with_the_travel():
    path = _line()
    distances = np.full(101, 0.5)
    distances[-1] = 0.004  # the goal stands 4 mm from another object
    wanted = allowed_distance(path, distances, config=Clearance(margin=0.02, approach=0.5))
    assert wanted[-1] == pytest.approx(0.004)
    assert wanted[-2] == pytest.approx(0.004 + 0.5 * 0.01)
    assert wanted[-5] == pytest.approx(0.02)  # 4 cm from the goal: the full margin
    assert wanted[0] == pytest.approx(0.02)
