"""Held-out sets: unseen placements and durations, with the JACO's own ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation.heldout import build_heldout_sets, horizontal_offsets

_PAIRS = (("reach", "cup_1"), ("place", "bowl"))


@pytest.fixture(scope="module")
def heldout():
    return build_heldout_sets(seed=3, pairs=_PAIRS, displacements=(0.1,), durations=(4.0, 20.0),
                              directions=4)


def test_sets_hold_the_grid(heldout):
    by_set = {}
    for case in heldout.cases:
        by_set.setdefault(case.set, []).append(case)
    assert len(by_set["same"]) == 6  # 2 pairs x 3 speeds
    assert len(by_set["durations"]) == 4
    assert len(by_set["displaced"]) + sum(d["set"] == "displaced" for d in heldout.dropped) == 8
    assert len(by_set["combined"]) + sum(d["set"] == "combined" for d in heldout.dropped) == 16
    assert [c.set for c in heldout.cases] == sorted(
        (c.set for c in heldout.cases), key=("same", "displaced", "durations", "combined").index)


def test_seeds_never_overlap_training(heldout, learning_demos):
    assert all(case.seed >= 2**31 for case in heldout.cases)
    train_paths = [a.hand_path for a in learning_demos]
    for case in heldout.cases:
        if case.set == "same":
            assert min(np.abs(case.human.hand_path - p).max() for p in train_paths) > 1e-3


def test_displaced_human_and_truth_end_at_the_moved_target(heldout):
    from imfo_runtime.robot.human import hand_to_grip
    from imfo_runtime.robot.kinematics import grip_path

    same = {(c.kind, c.target): c for c in heldout.cases if c.set == "durations"}
    for case in (c for c in heldout.cases if c.set == "displaced"):
        assert case.displacement_m == pytest.approx(0.1)
        assert case.offset[2] == 0.0 and case.duration_s is None
        base = same[(case.kind, case.target)].human
        moved = grip_path(case.truth.joints)[-1] - grip_path(base.joints)[-1]
        np.testing.assert_allclose(moved, case.offset, atol=1e-3)
        np.testing.assert_allclose(hand_to_grip(case.human.has[:, 6:9])[-1],
                                   grip_path(case.truth.joints)[-1], atol=1e-3)


def test_duration_cases_have_the_truth_at_the_requested_duration(heldout):
    for case in (c for c in heldout.cases if c.set in ("durations", "combined")):
        assert case.truth.duration == pytest.approx(case.duration_s)
        assert case.human.speed == "normal" and case.human.duration != case.duration_s
        assert case.requested_duration == case.duration_s
    fast = [c for c in heldout.cases if c.set == "durations" and c.duration_s == 4.0]
    slow = [c for c in heldout.cases if c.set == "durations" and c.duration_s == 20.0]
    assert all(f.truth_peak_speed_ratio > s.truth_peak_speed_ratio for f, s in zip(fast, slow, strict=True))


def test_unreachable_placements_are_dropped_with_the_reason():
    sets = build_heldout_sets(seed=3, pairs=(("reach", "bowl"),), sets=("displaced",),
                              displacements=(0.2,), directions=8)
    assert len(sets.cases) + len(sets.dropped) == 8
    assert sets.dropped, "a 20 cm move of the bowl in some direction is out of the JACO's reach"
    assert all("out of the JACO's reach" in d["reason"] for d in sets.dropped)


def test_offsets_are_horizontal_and_evenly_spaced():
    offsets = horizontal_offsets(0.05, 8)
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 0.05)
    assert np.all(offsets[:, 2] == 0.0)
    np.testing.assert_allclose(offsets[2], [0.0, 0.05, 0.0], atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"sets": ("moved",)}, "sets: value 'moved'"),
    ({"displacements": (0.9,)}, r"displacements: value 0.9 is not in \[0.001, 0.5\] m"),
    ({"durations": (0.5,)}, r"durations: value 0.5 is not in \[1, 60\] s"),
    ({"directions": 0}, "directions: value 0"),
])
def test_bad_grids_are_refused(kwargs, match):
    with pytest.raises(InputError, match=match):
        build_heldout_sets(seed=1, **kwargs)
