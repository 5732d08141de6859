"""Tray scenario view: runs in a thread, collects trays and states, shows and replays them."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from imfo_runtime.robot import HOME_Q
from workbench.scenario import TrayScenarioView


def _state(t, offset):
    return SimpleNamespace(kind="jaco_state", t=t, q=list(HOME_Q + offset), fingers=[0.3] * 3)


def _tray(rep, kept, commanded, actual):
    return SimpleNamespace(kind="tray_done", rep=rep, kept=kept, commanded_time=commanded,
                           actual_time=actual)


class FakeScenario:
    """Emits states and tray results like run_tray_scenario; one dropped attempt in tray 1."""

    def __init__(self, *, hold_after_tray=None, fail=None):
        self.hold_after_tray, self.fail = hold_after_tray, fail
        self.held, self.release = threading.Event(), threading.Event()
        self.calls = []

    def __call__(self, *, reps, seed, emit):
        self.calls.append((reps, seed))
        if self.fail:
            raise self.fail
        trays, t = [], 0.0
        for rep in range(reps):
            if rep == 1:  # a failed grasp: its states are dropped
                for _ in range(5):
                    emit(_state(t, 0.5))
                    t += 0.1
                emit(_tray(rep, False, 0.0, 0.0))
            for k in range(1000):
                emit(_state(t, 0.1 * rep + 0.0001 * k))
                t += 0.1
            emit(_tray(rep, True, 120.0, 118.0 + rep))
            trays.append(SimpleNamespace(rep=rep, commanded=120.0, actual=118.0 + rep,
                                         relative_difference=(118.0 + rep - 120) / 120,
                                         speeds=["normal", "high"], grasp_retries=int(rep == 1),
                                         disturbances=["reach cup_1: delay 1.50"] if rep else []))
            if self.hold_after_tray == rep:
                self.held.set()
                self.release.wait(10)
        return SimpleNamespace(trays=tuple(trays), reps=reps, within_10pct=reps, within_5pct=reps,
                               grasp_retries=1 if reps > 1 else 0, runtime_s=0.1)


def test_a_run_fills_the_table_plot_and_replays_the_last_tray(recording_visualizer):
    fake = FakeScenario()
    view = TrayScenarioView(run_fn=fake, reps=3, seed=4, visualizer=recording_visualizer)
    view.run_button.click()
    assert view.wait(20) == "done", view.message.text
    assert fake.calls == [(3, 4)]
    assert view.progress.value == 3 and view.progress.bar_style == "success"
    assert sorted(view.tray_states) == [0, 1, 2]
    times, joints, fingers = view.tray_states[1]
    # The dropped attempt's states are gone; the kept ones are thinned for the scrubber.
    assert len(times) == 400 and times[0] == 0.0 and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(joints[0], HOME_Q + 0.1)
    assert view.table.value.count("<tr>") == 4 and "-0.8 %" in view.table.value
    assert "3</b> of 3 trays within 10 %" in view.summary.value
    assert view.plot.value[:4] == b"\x89PNG"
    assert view.tray_pick.value == 2 and view.replay is not None
    np.testing.assert_allclose(view.replay.joints[0], HOME_Q + 0.2)
    view.tray_pick.value = 0
    np.testing.assert_allclose(view.replay.joints[0], HOME_Q)


def test_stop_ends_the_run_early(recording_visualizer):
    fake = FakeScenario(hold_after_tray=0)
    view = TrayScenarioView(run_fn=fake, reps=3, visualizer=recording_visualizer)
    view.run()
    assert fake.held.wait(10)
    assert view.state == "running" and view.progress.value == 1
    assert not view.run() and "already running" in view.message.text
    view.stop_button.click()
    fake.release.set()
    assert view.wait(10) == "stopped"
    assert view.message.level == "warning" and list(view.tray_states) == [0]
    assert not view.run_button.disabled


def test_a_failing_scenario_is_a_message(recording_visualizer):
    view = TrayScenarioView(run_fn=FakeScenario(fail=ValueError("tray 0: grasp failed 6 times")),
                            visualizer=recording_visualizer)
    view.run(background=False)
    assert view.state == "failed"
    assert view.message.text == "scenario failed: ValueError: tray 0: grasp failed 6 times"


def test_model_and_demos_are_needed_without_a_runner():
    with pytest.raises(ValueError, match="model/demos: both are needed"):
        TrayScenarioView()
