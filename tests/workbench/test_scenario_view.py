"""Tray scenario view: runs in a thread, counts actions, clears the last run at once, records
the objects' poses with the arm, replays a tray with the cups and the bowl moving."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from imfo_runtime.robot import HOME_Q
from workbench.scenario import (
    NO_POSES_NOTE,
    StateRecord,
    TrayScenarioView,
    object_poses,
    tray_recording,
)

ACTIONS = 3  # actions per tray in the fake


def _state(t, offset, *, objects=None):
    state = SimpleNamespace(kind="jaco_state", t=t, q=list(HOME_Q + offset), fingers=[0.3] * 3)
    if objects is not None:
        state.objects = objects
    return state


def _cup_pose(share):
    return [0.28 - 0.58 * share, -0.58, 0.0, 1.0, 0.0, 0.0, 0.0]


def _tray(rep, kept, commanded, actual):
    return SimpleNamespace(kind="tray_done", rep=rep, kept=kept, commanded_time=commanded,
                           actual_time=actual)


def _action(kind, step, *, started):
    common = {"step": step, "action": "reach", "target": "cup_1"}
    if started:
        return SimpleNamespace(kind="action_start", speed="normal", commanded_duration=8.25,
                               **common)
    return SimpleNamespace(kind="action_end", **common)


class FakeScenario:
    """Emits actions, states and tray results like run_tray_scenario; tray 2 (rep 1) has one
    dropped attempt. With ``poses`` each state carries the cup's pose (the record format)."""

    def __init__(self, *, hold_at_action=None, fail=None, poses=True):
        self.hold_at_action, self.fail, self.poses = hold_at_action, fail, poses
        self.held, self.release = threading.Event(), threading.Event()
        self.calls = []

    def _emit_action(self, emit, step, t, rep, count, frames):
        emit(_action("reach", step, started=True))
        if self.hold_at_action == count:
            self.held.set()
            self.release.wait(10)
        for k in range(frames):
            share = (step * frames + k) / (ACTIONS * frames)
            emit(_state(t, 0.1 * rep + 0.0001 * k,
                        objects={"cup_1": _cup_pose(share)} if self.poses else None))
            t += 0.1
        emit(_action("reach", step, started=False))
        return t

    def __call__(self, *, reps, seed, emit):
        self.calls.append((reps, seed))
        if self.fail:
            raise self.fail
        trays, t, count = [], 0.0, 0
        for rep in range(reps):
            if rep == 1:  # a failed grasp after one action: its states and action are dropped
                t = self._emit_action(emit, 0, t, 9, count, 5)
                emit(_tray(rep, False, 0.0, 0.0))
            for step in range(ACTIONS):
                t = self._emit_action(emit, step, t, rep, count, 400)
                count += 1
            emit(_tray(rep, True, 120.0, 118.0 + rep))
            trays.append(SimpleNamespace(rep=rep, commanded=120.0, actual=118.0 + rep,
                                         relative_difference=(118.0 + rep - 120) / 120,
                                         speeds=["normal", "high"], grasp_retries=int(rep == 1),
                                         disturbances=["reach cup_1: delay 1.50"] if rep else []))
        return SimpleNamespace(trays=tuple(trays), reps=reps, within_10pct=reps, within_5pct=reps,
                               grasp_retries=1 if reps > 1 else 0, runtime_s=0.1)


def _view(fake, visualizer, **kwargs):
    return TrayScenarioView(run_fn=fake, actions_per_tray=ACTIONS, visualizer=visualizer,
                            **kwargs)


def test_a_run_fills_the_table_plot_and_replays_the_last_tray_with_its_objects(
        recording_visualizer):
    fake = FakeScenario()
    view = _view(fake, recording_visualizer, reps=3, seed=4)
    view.run_button.click()
    assert view.wait(20) == "done", view.message.text
    assert fake.calls == [(3, 4)]
    assert view.actions_done == 3 * ACTIONS  # the dropped attempt's action no longer counts
    assert view.progress.value == view.progress.max and view.progress.bar_style == "success"
    assert sorted(view.tray_states) == [0, 1, 2]
    recording = view.tray_states[1]
    # The dropped attempt's states are gone; the kept 1200 are all kept (under the cap).
    assert len(recording.times) == 3 * 400 and recording.times[0] == 0.0
    assert np.all(np.diff(recording.times) > 0)
    np.testing.assert_allclose(recording.joints[0], HOME_Q + 0.1)
    np.testing.assert_allclose(recording.objects["cup_1"][[0, -1], 0], [0.28, 0.28 - 0.58 * 1199 / 1200])
    assert view.table.value.count("<tr>") == 4 and "-0.8 %" in view.table.value
    assert "3</b> of 3 trays within 10 %" in view.summary.value and "seed 4" in view.summary.value
    assert view.plot.value[:4] == b"\x89PNG"
    assert view.tray_pick.value == 2 and view.replay is not None
    np.testing.assert_allclose(view.replay.joints[0], HOME_Q + 0.2)
    assert "cup_1" in view.replay.objects and view.replay.scene_note.value == ""
    assert "tray 3 as recorded (seed 4" in view.replay.header.value
    view.tray_pick.value = 0
    np.testing.assert_allclose(view.replay.joints[0], HOME_Q)


def test_progress_counts_actions_and_names_the_one_running(recording_visualizer):
    fake = FakeScenario(hold_at_action=4)
    view = _view(fake, recording_visualizer, reps=2)
    view.run()
    assert fake.held.wait(10)
    # tray 1's three actions, tray 2's first attempt (one action, dropped), then its first
    # action; its second has started: 4 actions count
    assert view.actions_done == 4
    assert view.progress.value == round(1000 + 1000 * 4 / 6)  # set-up done, 4 of 6 actions
    assert "tray 2 of 2, action 2 of 3: reach cup_1 (normal, 8.2 s)" in view.status.value
    assert "repeated after a failed grasp (1 action dropped)" in view.progress_panel.lines.value
    assert "4/6 actions" in view.progress_panel.lines.value
    fake.release.set()
    assert view.wait(10) == "done"


def test_a_second_run_clears_the_first_runs_chart_table_and_replay_at_once(
        recording_visualizer):
    view = _view(FakeScenario(), recording_visualizer, reps=1, seed=3)
    view.run(background=False)
    assert view.table.value and view.plot_view.drawn and view.replay_box.children
    fake = FakeScenario(hold_at_action=0)
    view._run_fn = fake
    view.seed.value = 5
    view.run()
    assert fake.held.wait(10)
    assert view.table.value == "" and view.summary.value == ""
    assert not view.plot_view.drawn and "seed 5" in view.plot_view.placeholder
    assert view.replay_box.children == () and list(view.tray_pick.options) == []
    fake.release.set()
    assert view.wait(10) == "done"


def test_states_without_poses_replay_the_arm_alone_and_say_so(recording_visualizer):
    view = _view(FakeScenario(poses=False), recording_visualizer, reps=1)
    view.run(background=False)
    assert view.tray_states[0].objects == {}
    assert view.replay.objects == {} and NO_POSES_NOTE in view.replay.scene_note.value


def test_poses_come_from_the_runners_work_cell_when_the_states_have_none(recording_visualizer):
    from imfo_runtime.execution.sim import TraySim

    sim = TraySim()
    fake = FakeScenario(poses=False)
    fake.sim = sim
    sim.displace_object("bowl", np.array([0.05, 0.0, 0.0]))
    view = _view(fake, recording_visualizer, reps=1)
    view.run(background=False)
    track = view.tray_states[0].objects["bowl"]
    np.testing.assert_allclose(track[0], object_poses(sim)["bowl"])


def test_tray_recording_thins_evenly_and_keeps_objects_every_state_has():
    states = [StateRecord(0.1 * k, tuple(HOME_Q), (0.2, 0.2, 0.2),
                          {"cup_1": tuple(_cup_pose(k / 99)), **({"bowl": (0, 0, 0, 1, 0, 0, 0)}
                                                                   if k else {})})
              for k in range(100)]
    recording = tray_recording(states, max_frames=10)
    assert len(recording.times) == 10 and recording.times[-1] == pytest.approx(9.9)
    assert list(recording.objects) == ["cup_1"]  # the bowl's pose is missing in one state
    assert recording.objects["cup_1"].shape == (10, 7)


def test_stop_ends_the_run_early_and_says_how_far_it_got(recording_visualizer):
    fake = FakeScenario(hold_at_action=3)
    view = _view(fake, recording_visualizer, reps=3)
    view.run()
    assert fake.held.wait(10)
    assert view.state == "running" and sorted(view.tray_states) == [0]
    assert not view.run() and "already running" in view.message.text
    view.stop_button.click()
    fake.release.set()
    assert view.wait(10) == "stopped"
    assert view.message.level == "warning"
    assert view.message.text == "stopped in tray 2: 1 of 3 trays filled"
    assert not view.run_button.disabled and "no chart" in view.plot_view.placeholder


def test_a_failing_scenario_is_a_message(recording_visualizer):
    view = _view(FakeScenario(fail=ValueError("tray 0: grasp failed 6 times")),
                 recording_visualizer)
    view.run(background=False)
    assert view.state == "failed"
    assert view.message.text == "scenario failed: ValueError: tray 0: grasp failed 6 times"


def test_model_and_demos_are_needed_without_a_runner():
    with pytest.raises(ValueError, match="model/demos: both are needed"):
        TrayScenarioView()
