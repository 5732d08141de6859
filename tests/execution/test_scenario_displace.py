"""The tray scenario with objects off their demonstrated spots (``ScenarioConfig.displace``).

Fast: a stand-in reproducer (the given human action's own JACO rows, time-scaled), a two-cup
tray, one repetition.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.execution import (
    DisturbanceConfig,
    ScenarioConfig,
    check_displace,
    draw_placements,
    format_report,
    run_tray_scenario,
)

CUPS = ("cup_1", "cup_2")
QUIET = DisturbanceConfig.none()


class SwappableReproducer:
    """Replays the RAS of the human action it holds for a step; records what it was given."""

    def __init__(self, demos, sim=None) -> None:
        self.actions = {}
        for action in demos.actions:
            key = (action.kind, action.target)
            if key not in self.actions or action.speed == "normal":
                self.actions[key] = action
        self.sim = sim
        self.seen: list[tuple[str, str, object, np.ndarray | None]] = []

    def with_human_actions(self, human_actions):
        other = SwappableReproducer.__new__(SwappableReproducer)
        other.actions = {**self.actions, **human_actions}
        other.sim, other.seen = self.sim, self.seen
        return other

    def reference_action(self, step):
        return self.actions[(step.kind, step.target)]

    def reference_joints(self, step):
        return self.actions[(step.kind, step.target)].ras[:, :6].copy()

    def __call__(self, step, duration: float):
        action = self.actions[(step.kind, step.target)]
        where = None if self.sim is None else self.sim.object_position(step.target)
        self.seen.append((step.kind, step.target, action, where))
        times = action.ras[:, 7] - action.ras[0, 7]
        times = times * (float(duration) / times[-1])
        return SimpleNamespace(times=times, joints=action.ras[:, :6].copy(),
                               grasp=action.ras[:, 6].copy(), requested_duration=float(duration),
                               achieved_duration=float(duration))


def test_placements_are_seeded_and_r_long():
    one = draw_placements(0.1, objects=CUPS, seed=4)
    two = draw_placements(0.1, objects=CUPS, seed=4)
    other = draw_placements(0.1, objects=CUPS, seed=5)
    assert one.to_dict() == two.to_dict()
    assert one.offsets != other.offsets
    for dx, dy in one.offsets.values():
        assert np.hypot(dx, dy) == pytest.approx(0.1)
    assert set(one.human_actions) == {(k, o) for k in ("reach", "grasp", "place") for o in CUPS}
    for key, action in one.human_actions.items():
        assert np.array_equal(action.has, two.human_actions[key].has)
    assert draw_placements(0.0, objects=CUPS, seed=4).offsets == {}


@pytest.mark.parametrize("value", [-1.0, 0.6, float("nan"), True, "0.1"])
def test_bad_displace_is_refused(value):
    with pytest.raises(InputError, match="field 'displace' value"):
        check_displace(value)


def test_no_direction_that_works_is_an_error(monkeypatch):
    import imfo_runtime.execution.placement as placement

    def out_of_reach(**kwargs):
        raise InputError("target out of the JACO's reach")

    monkeypatch.setattr(placement, "synthesize_action", out_of_reach)
    with pytest.raises(InputError, match=r"no direction of 3 drawn \(seed 0\) puts cup_1 .*reach"):
        draw_placements(0.1, objects=CUPS, seed=0, tries=3)


def test_a_reproducer_that_cannot_take_demonstrations_is_refused(scaled_reproducer,
                                                                 duration_table):
    config = ScenarioConfig(period=75.0, objects=CUPS, early_customer=False, disturbances=QUIET,
                            displace=0.1)
    with pytest.raises(InputError, match="has no with_human_actions"):
        run_tray_scenario(reps=1, seed=0, reproducer=scaled_reproducer,
                          durations=duration_table, config=config)


def test_displaced_tray_uses_the_displaced_spots_and_demonstrations(generated_demos,
                                                                    duration_table, tray_sim):
    from imfo_runtime.demos.targets import GRASP_OF_OBJECT, action_endpoints
    from imfo_runtime.robot import SCENE_OBJECTS
    from imfo_runtime.robot.human import hand_to_grip

    seed = 2
    config = ScenarioConfig(period=75.0, objects=CUPS, early_customer=False, disturbances=QUIET,
                            displace=0.1)
    reproducer = SwappableReproducer(generated_demos, sim=tray_sim)
    report = run_tray_scenario(reps=1, seed=seed, reproducer=reproducer,
                               durations=duration_table, config=config, sim=tray_sim)
    offsets = draw_placements(0.1, objects=CUPS, seed=seed).offsets
    assert report.placements is not None and report.placements.offsets == offsets
    assert report.reps == 1 and report.trays[0].grasp_retries == 0
    # the cups went onto the tray from their displaced spots
    assert set(report.trays[0].placement_errors) == set(CUPS)

    demonstrated = SwappableReproducer(generated_demos).actions
    steps = {(kind, target): (action, where) for kind, target, action, where in reproducer.seen}
    assert set(steps) == {(k, o) for k in ("reach", "grasp", "place") for o in CUPS}
    for name in CUPS:
        offset = np.array([*offsets[name], 0.0])
        # the scene had the object at its displaced spot when the JACO reached for it
        _, where = steps[("reach", name)]
        assert where[:2] == pytest.approx(SCENE_OBJECTS[name].position[:2] + offset[:2], abs=2e-3)
        # reach and grasp were reproduced from the human's demonstration toward that spot
        for kind in ("reach", "grasp"):
            action, _ = steps[(kind, name)]
            assert action is not demonstrated[(kind, name)]
            end = hand_to_grip(action.has[-1:, 6:9])[0]
            goal = action_endpoints(kind, name, GRASP_OF_OBJECT[name], target_offset=offset)[1]
            undisplaced = action_endpoints(kind, name, GRASP_OF_OBJECT[name])[1]
            assert np.linalg.norm(end - goal) < 0.01
            assert np.linalg.norm(end - undisplaced) > 0.09
        # the tray did not move: the place starts at the displaced grasp and ends on the slot
        place, _ = steps[("place", name)]
        assert place is not demonstrated[("place", name)]
        grip = hand_to_grip(place.has[:, 6:9])
        start, slot = action_endpoints("place", name, GRASP_OF_OBJECT[name], pick_offset=offset)
        assert np.linalg.norm(grip[0] - start) < 0.02
        assert np.linalg.norm(grip[-1] - slot) < 0.01

    data = report.to_dict()
    assert data["displacement"]["displace"] == 0.1
    assert data["displacement"]["object_offsets"] == {k: list(v) for k, v in offsets.items()}
    json.dumps(data)
    assert "objects displaced 0.100 m" in format_report(report)


def test_no_displacement_keeps_the_plain_report(generated_demos, duration_table):
    base = ScenarioConfig(period=75.0, objects=("cup_1",), early_customer=False)
    plain = run_tray_scenario(reps=1, seed=1, reproducer=SwappableReproducer(generated_demos),
                              durations=duration_table, config=base)
    assert ScenarioConfig(displace=0.0) == ScenarioConfig()
    assert plain.placements is None and "displacement" not in plain.to_dict()
    assert "displaced" not in format_report(plain)
