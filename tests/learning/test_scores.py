"""The generalisation rows: one method's scored cases aggregated by hand-built cases (no model)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from imfo_runtime.learning.evaluation.generalisation import (
    FIGURES,
    _at_phase,
    joint_ranges,
    rows_of,
    score_trajectory,
)
from imfo_runtime.learning.evaluation.heldout import HeldOutCase
from imfo_runtime.learning.evaluation.method_types import MethodResult


def _case(set_name: str, displacement: float, duration: float | None,
          truth_ratio: float = 0.5) -> HeldOutCase:
    return HeldOutCase(set=set_name, kind="reach", target="cup_1", grasp_id=0, seed=0,
                       speed="normal", direction=0, offset=np.zeros(3),
                       displacement_m=displacement, duration_s=duration, human=None,
                       truth=None, truth_peak_speed_ratio=truth_ratio)


def _figures(end: float, path: float, follow: float | None) -> dict[str, float | None]:
    return {"end_error_mm": end, "path_rms_mm": path, "joint_rms_pct": 2 * path,
            "follow": follow, "duration_error_pct": 0.0, "peak_speed_ratio": path / 10}


ANSWERED = MethodResult(None, False, None, 0.4)


def test_rows_group_by_set_displacement_and_duration_and_average_exactly():
    scored = [
        (_case("displaced", 0.1000000001, None), ANSWERED, _figures(2.0, 4.0, 0.9)),
        (_case("displaced", 0.1, None, truth_ratio=1.2), ANSWERED, _figures(6.0, 8.0, 0.5)),
        (_case("displaced", 0.1, None), MethodResult(None, True, 7.25, 1.3), None),
        (_case("displaced", 0.1, None), MethodResult(None, True, 8.75, 1.5), None),
        (_case("displaced", 0.1, None), MethodResult(None, True, None, 2.0), None),
        (_case("durations", 0.0, 6.0), ANSWERED, _figures(1.0, 3.0, None)),
    ]
    first, second = rows_of("warp", scored)
    assert first == {
        "method": "warp", "default": False, "set": "displaced", "displacement_m": 0.1,
        "duration_s": None, "n": 5, "answered": 2, "refused": 0.6, "refused_n": 3,
        "fastest_feasible_s": 8.0, "truth_over_limit": 1,
        "end_error_mm": 4.0, "end_error_mm_max": 6.0,
        "path_rms_mm": 6.0, "path_rms_mm_max": 8.0,
        "joint_rms_pct": 12.0, "joint_rms_pct_max": 16.0,
        "follow": pytest.approx(0.7), "follow_min": 0.5,
        "duration_error_pct": 0.0, "duration_error_pct_max": 0.0,
        "peak_speed_ratio": pytest.approx(0.6), "peak_speed_ratio_max": 0.8,
    }
    assert second["set"] == "durations" and second["duration_s"] == 6.0 and second["n"] == 1
    assert second["follow"] is None and second["follow_min"] is None
    assert second["fastest_feasible_s"] is None and second["refused"] == 0.0
    assert rows_of("correspond", scored[-1:])[0]["default"] is True


def test_a_row_with_every_case_refused_has_no_figures():
    refused = [(_case("same", 0.0, None), MethodResult(None, True, None, 3.0), None)]
    (row,) = rows_of("dmp", refused)
    assert row["answered"] == 0 and row["refused"] == 1.0 and row["fastest_feasible_s"] is None
    assert all(row[name] is None for name in FIGURES)


def test_resampling_at_equal_phase_is_exact_on_a_ramp():
    times = np.array([2.0, 3.0, 6.0])  # uneven steps, starting late
    joints = np.outer(np.array([0.0, 0.25, 1.0]), np.arange(1, 7))
    out = _at_phase(times, joints, 5)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(out[:, 5], 6 * out[:, 0])


def test_joint_ranges_span_every_frame_and_never_vanish(learning_demos):
    ranges = joint_ranges(learning_demos)
    joints = np.concatenate([a.joints for a in learning_demos])
    np.testing.assert_allclose(ranges, joints.max(axis=0) - joints.min(axis=0))
    still = [SimpleNamespace(joints=np.tile(joints[:1], (4, 1)))]  # a set that never moves
    assert np.all(joint_ranges(still) == 1e-6)


def _ramp(frames: int = 11, start: float = 0.0, duration: float = 4.0):
    times = start + np.linspace(0.0, duration, frames)
    joints = np.outer(np.linspace(0.0, 1.0, frames), [0.4, 0.3, 0.2, 0.5, 0.1, 0.6]) + 1.0
    return times, joints


def test_duration_error_and_peak_speed_are_of_the_trajectory_as_given():
    from imfo_runtime.learning.reproduction import peak_speed_ratio

    times, joints = _ramp(start=2.0)  # a trajectory that starts at 2 s and lasts 4 s
    figures = score_trajectory(times, joints, truth_joints=joints, requested=5.0,
                               displacement_m=0.0, ranges=np.ones(6))
    assert set(figures) == set(FIGURES)
    assert figures["duration_error_pct"] == pytest.approx(20.0)  # |4 - 5| / 5
    ratio, joint = peak_speed_ratio(times, joints)
    assert figures["peak_speed_ratio"] == ratio and ratio != joint  # the ratio, not its joint


def test_only_the_continuous_joints_are_wrapped():
    """A joint that cannot turn round (joint_2) 4 rad off counts 4 rad, not 4 - 2 pi."""
    times, joints = _ramp()
    off = joints.copy()
    off[:, 1] += 4.0
    figures = score_trajectory(times, off, truth_joints=joints, requested=4.0,
                               displacement_m=0.0, ranges=np.ones(6))
    assert figures["joint_rms_pct"] == pytest.approx(100.0 * 4.0 / np.sqrt(6))


def test_rows_key_displacements_to_the_micrometre_and_count_truths_over_the_limit():
    scored = [(_case("displaced", 0.1, None, truth_ratio=1.0), ANSWERED, _figures(1, 1, 1.0)),
              (_case("displaced", 0.1000004, None, truth_ratio=1.0000001), ANSWERED,
               _figures(1, 1, 1.0))]
    rows = rows_of("warp", scored)
    assert len(rows) == 1 and rows[0]["displacement_m"] == 0.1 and rows[0]["n"] == 2
    assert rows[0]["truth_over_limit"] == 1  # exactly at the limit is within it
    apart = rows_of("warp", scored[:1] + [(_case("displaced", 0.100001, None), ANSWERED,
                                            _figures(1, 1, 1.0))])
    assert [r["displacement_m"] for r in apart] == [0.1, 0.100001]


def test_single_precision_input_scores_as_double():
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.05, 0.15, 12)).astype(np.float32)
    joints = (1.0 + rng.normal(scale=0.2, size=(12, 6))).astype(np.float32)
    truth = (1.0 + rng.normal(scale=0.2, size=(9, 6))).astype(np.float32)
    kwargs = {"requested": 1.3, "displacement_m": 0.1, "ranges": np.full(6, 0.7)}
    narrow = score_trajectory(times, joints, truth_joints=truth, **kwargs)
    wide = score_trajectory(times.astype(np.float64), joints.astype(np.float64),
                            truth_joints=truth.astype(np.float64), **kwargs)
    assert narrow == wide
