"""Notebook 07's run cell run twice: the second run starts from the planned start, not from
where the first left the arms and the objects (issue 29)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from workbench.fleet import REPLAY_TAIL_S, FleetTrayRun


class _Cell:
    """A fleet cell reduced to what a run touches: its state, its reset and its watchers."""

    def __init__(self) -> None:
        self.data = SimpleNamespace(qpos=np.zeros(3))
        self.time = 0.0
        self.resets = 0
        self.watchers: list = []

    def reset(self) -> None:
        self.resets += 1
        self.data.qpos[:] = 0.0  # objects back on their spots
        self.time = 0.0


def test_a_second_run_resets_the_cell_and_the_view_first(monkeypatch):
    import imfo_runtime.fleet as fleet_module

    cell = _Cell()
    starts = []

    class TrayRun:
        def __init__(self, cell, objects, **kwargs):
            self.cell = cell

        def run(self):
            starts.append((self.cell.data.qpos.copy(), self.cell.time))
            self.cell.data.qpos[:] = 1.0  # the run leaves the objects on the tray
            self.cell.time = 45.0  # the arms park at home after the tray is full
            return SimpleNamespace(placed={"r0": ["cup_1"]}, actual=30.0, deadline=40.0)

    shown = []
    replays = []
    view = SimpleNamespace(restart=lambda: shown.append(cell.data.qpos.copy()),
                           attach=lambda: None, detach=lambda: None,
                           replay=lambda title, until: replays.append((title, until))
                           or SimpleNamespace(close=lambda: replays.append("closed")))
    monkeypatch.setattr(fleet_module, "TrayRun", TrayRun)
    monkeypatch.setattr("workbench.fleet.timeline_figure", lambda plan, result: "figure")
    run = FleetTrayRun(cell=cell, plan=SimpleNamespace(deadline=40.0), view=view, figure=None,
                       reproducer=None, durations=None, objects=("cup_1",))
    run.run()
    assert cell.resets == 0 and shown == []  # the first run starts from the plan's set-up
    run.run()
    assert cell.resets == 1
    np.testing.assert_array_equal(shown[0], np.zeros(3))  # the view shows the reset scene
    np.testing.assert_array_equal(starts[1][0], np.zeros(3))
    assert starts[1][1] == 0.0
    # each run ends with its replay; the second closes the first's before it starts
    assert replays[0][0].startswith("the run again, to the tray full at 30.0 s (deadline 40.0 s")
    assert replays[1] == "closed" and len(replays) == 3
    # the replay ends when the tray is full (+ the tail), not when the cell stopped (45 s)
    assert replays[0][1] == replays[2][1] == pytest.approx(30.0 + REPLAY_TAIL_S)
