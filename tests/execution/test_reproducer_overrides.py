"""LatentReproducer: per-(kind, object) human actions and the reproduction's shaping."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.execution import ActionStep, LatentReproducer


@pytest.fixture
def recorded(monkeypatch):
    import imfo_runtime.learning.reproduction as reproduction

    calls = []

    def fake_reproduce(model, action, *, duration, **kwargs):
        calls.append((action, duration, kwargs))
        return SimpleNamespace(times=[0.0, duration], joints=[[0.0] * 6] * 2)

    monkeypatch.setattr(reproduction, "reproduce", fake_reproduce)
    return calls


def test_human_actions_override_the_demonstrated_pick(generated_demos, recorded):
    step = ActionStep("grasp", "cup_1")
    plain = LatentReproducer("model", generated_demos)
    demonstrated = plain.reference_action(step)
    other = next(a for a in generated_demos.actions
                 if (a.kind, a.target) == ("grasp", "cup_1") and a is not demonstrated)
    given = LatentReproducer("model", generated_demos, human_actions={("grasp", "cup_1"): other},
                             shaping="blend")
    given(step, 8.0)
    assert recorded[-1] == (other, 8.0, {"shaping": "blend"})
    swapped = plain.with_human_actions({("grasp", "cup_1"): other})
    assert swapped.reference_action(step) is other
    assert plain.reference_action(step) is demonstrated  # the original is untouched
    plain(step, 9.0)
    assert recorded[-1] == (demonstrated, 9.0, {})  # no shaping given: reproduce's default
    reach = ActionStep("reach", "cup_1")
    assert swapped.reference_action(reach) is plain.reference_action(reach)


def test_an_action_under_the_wrong_key_is_refused(generated_demos):
    place = next(a for a in generated_demos.actions if a.kind == "place")
    with pytest.raises(InputError, match="human_actions: the action for grasp/cup_1 is a place"):
        LatentReproducer("model", generated_demos, human_actions={("grasp", "cup_1"): place})
