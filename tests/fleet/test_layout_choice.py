"""The default fleet layout: the planner's fastest, said with the floor of its split."""

from __future__ import annotations

import pytest

from imfo_runtime.fleet.layout_choice import LayoutChoice


def _choice(fastest, one=72.3, assignment=None):
    return LayoutChoice(min(fastest, key=fastest.get), fastest, one,
                        assignment or {"r0": ("bowl", "cup_1"), "r1": ("cup_2",)}, {})


def test_the_fastest_layout_is_named_with_its_ratio_and_its_busier_robot():
    choice = _choice({"ring": 72.3, "sides": 48.6})
    assert choice.layout == "sides" and choice.ratio == pytest.approx(48.6 / 72.3)
    assert choice.describe() == (
        "layout sides (the planner's fastest tray 48.6 s, 0.67 x one robot's 72.3 s; ring "
        "72.3 s): it cannot be faster than its busier robot, r0 with 2 of 3 objects "
        "(bowl, cup_1)")


def test_a_layout_no_faster_than_one_robot_says_so():
    choice = _choice({"ring": 72.3}, assignment={"r0": ("bowl", "cup_1", "cup_2"), "r1": ()})
    assert choice.ratio == pytest.approx(1.0)
    assert choice.describe().endswith("no split of the tray is faster than one robot here")


def test_a_tray_run_again_over_objects_left_on_the_tray_refuses_in_one_line(scaled_reproducer,
                                                                           duration_table):
    """A notebook's run cell run twice (no reset in between) would place nothing: it refuses."""
    import numpy as np

    from imfo_runtime.errors import InputError
    from imfo_runtime.fleet import TrayRun
    from imfo_runtime.fleet.plan import fleet_setup

    cell, options = fleet_setup(2, "sides", reproducer=scaled_reproducer,
                                objects=("bowl", "cup_1", "cup_2"))
    slot = cell.slots["cup_1"]
    cell.place_object("cup_1", (float(slot[0]), float(slot[1])))  # left there by a first run
    with pytest.raises(InputError, match=r"^fleet: cup_1 already on the tray from an earlier "
                                         r"run: reset the cell's objects"):
        TrayRun(cell, ("bowl", "cup_1", "cup_2"), deadline=80.0, reproducer=scaled_reproducer,
                durations=duration_table, reset=False, **options).run()
    assert np.linalg.norm(cell.object_position("cup_1")[:2] - slot[:2]) < 1e-9  # nothing ran
