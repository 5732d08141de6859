"""The warning when a set's real movements are fewer than 3 per (kind, target) (issue 24 point 7),
and merge keeping which actions are real."""

from __future__ import annotations

from imfo_runtime.cli.demos import merge_demosets
from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.demos.summary import (
    MIN_REAL_PER_GROUP,
    format_thin_groups,
    summarize_demos,
    thin_real_groups,
)


def _set(action_factory, groups, *, real):
    actions = tuple(action_factory(action_id=i, kind=kind, target=target)
                    for i, (kind, target) in enumerate(groups))
    return DemoSet(actions, {"retargeted": list(real), "overrides": {}})


def test_groups_below_three_real_movements_are_named(action_factory):
    groups = [("reach", "cup_1")] * 3 + [("grasp", "cup_1")] * 2 + [("place", "bowl")]
    demos = _set(action_factory, groups, real=range(6))
    assert MIN_REAL_PER_GROUP == 3
    # three is enough (the boundary), two and one are not
    assert thin_real_groups(demos) == {"grasp cup_1": 2, "place bowl": 1}
    line = format_thin_groups(thin_real_groups(demos))
    assert line.startswith("warning: fewer than 3 real movements per (kind, target): "
                           "grasp cup_1 (2), place bowl (1)")
    assert summarize_demos(demos)["thin_real_groups"] == {"grasp cup_1": 2, "place bowl": 1}
    # generated (not retargeted) actions do not count as real, nor warn
    assert thin_real_groups(_set(action_factory, groups, real=[])) == {}
    assert thin_real_groups(_set(action_factory, groups, real=[0, 1, 2])) == {}
    assert format_thin_groups({}) == ""


def test_merge_keeps_which_actions_are_real_under_their_new_ids(action_factory):
    generated = _set(action_factory, [("reach", "cup_1")] * 2, real=[])
    recorded = _set(action_factory, [("reach", "bowl")] * 2, real=[0, 1])
    merged, maps = merge_demosets([generated, recorded], ["gen.npz", "rec.npz"])
    assert maps[1] == {0: 2, 1: 3} and merged.meta["retargeted"] == [2, 3]
    assert thin_real_groups(merged) == {"reach bowl": 2}
