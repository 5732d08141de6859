"""Notebook 07 (two JACOs, one tray) runs headless with nbclient, as tests/test_notebooks.py runs
the others: the fast path plans and draws (both arms in Meshcat, the planner's timeline); the
slow one fills the tray live and scrubs its replay. The notebook holds no checks: `CHECKS` runs
as one more cell in its kernel, inspecting the widgets' state, and prints ``ok:``."""

from __future__ import annotations

import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[2]
NAME = "07_fleet.ipynb"
# What notebook 07's outputs and widgets must show (issue 29: no assert cell in the notebook).
CHECKS = """\
import numpy as np

assert set(fleet.plan.assignment) == {"r0", "r1"}
assert sorted(o for objs in fleet.plan.assignment.values() for o in objs) == sorted(OBJECTS)
assert fleet.plan.makespan <= fleet.plan.deadline + 1e-6 and fleet.view.scene.frames_sent >= 1
links = fleet.timeline().children[1].value
assert "download='fleet_timeline.png'" in links and "download='fleet_timeline.svg'" in links
if RUN:
    assert result.success, result.failure
    assert abs(result.relative_difference) <= 0.05
    assert result.contact_steps == 0 and result.zone["overlap_steps"] == 0
    assert fleet.view.frames >= 10  # both arms were shown moving
    assert sorted(o for p in result.placed.values() for o in p) == sorted(OBJECTS)
    # the replay after the live run: the frames sent until the tray was full (+ the tail; the
    # arms' parking after it is not replayed), scrubbed back and forth in the scene
    from workbench.fleet import REPLAY_TAIL_S

    replay, recorded = fleet.replay, fleet.view.recorded
    assert replay is not None and replay.frame.max >= 10
    replayed = replay.times[-1] - recorded[0][0]
    assert result.actual <= replayed <= result.actual + REPLAY_TAIL_S + 0.2, replayed
    for index in (replay.frame.max, 0, replay.frame.max // 2):
        replay.frame.value = index
        assert replay.shown == index
        np.testing.assert_allclose(fleet.view.scene.data.qpos, recorded[index][1])
    assert np.abs(replay.states[-1] - replay.states[0]).max() > 0.05  # it moved
else:
    assert fleet.replay is None
print("ok:", dict(fleet.plan.assignment), "| ran" if RUN else "| planned only",
      f"| tray {result.actual:.1f} s, replay to {replayed:.1f} s of "
      f"{recorded[-1][0] - recorded[0][0]:.1f} s sent" if RUN else "")
"""


def add_checks(book: nbformat.NotebookNode) -> None:
    """Append `CHECKS` to ``book`` as its last code cell."""
    cell = nbformat.v4.new_code_cell(CHECKS)
    cell.id = "checks-07"
    book.cells.append(cell)


def _run(tmp_path: Path, monkeypatch, model_path: Path, *, run: bool) -> str:
    from test_notebooks import _kernel_env

    shutil.copytree(ROOT / "notebooks", tmp_path / "notebooks")
    shutil.copytree(ROOT / "data", tmp_path / "data")
    for name in ("ipython", "jupyter_config", "jupyter_data", "jupyter_runtime"):
        (tmp_path / "state" / name).mkdir(parents=True)
    for key, value in _kernel_env(tmp_path).items():
        monkeypatch.setenv(key, value)
    path = tmp_path / "notebooks" / NAME
    book = nbformat.read(path, as_version=4)
    first = next(c for c in book.cells if c.cell_type == "code")
    first.source += f"\nMODEL = {str(model_path)!r}\nRUN = {run!r}"
    add_checks(book)
    client = NotebookClient(book, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        pytest.fail(f"{NAME}: {str(exc)[-3000:]}")
    last = [c for c in book.cells if c.cell_type == "code"][-1]
    return "".join(o.get("text", "") for o in last.outputs if o.get("output_type") == "stream")


def test_saved_without_outputs_and_without_checks():
    book = nbformat.read(ROOT / "notebooks" / NAME, as_version=4)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    assert not any("assert " in c.source or "ok:" in c.source for c in code)  # checks: CHECKS
    assert not any("def " in c.source or "class " in c.source for c in code)  # no logic here
    assert "fleet.replay.widget" in code[-1].source  # it ends with the replay of the live run


def test_notebook_plans_and_shows_both_arms(tmp_path, monkeypatch, small_imfo_model_path):
    printed = _run(tmp_path, monkeypatch, small_imfo_model_path, run=False)
    assert printed.startswith("ok:") and "planned only" in printed


def test_an_unknown_layout_is_refused_with_one_line():
    from imfo_runtime.errors import InputError
    from workbench.fleet import run_fleet_tray

    with pytest.raises(InputError, match=r"^fleet: layout 'line' is not one of ring, sides, across$"):
        run_fleet_tray(None, None, layout="line", live=False)


@pytest.mark.slow
def test_notebook_fills_the_tray_live(tmp_path, monkeypatch, small_imfo_model_path):
    printed = _run(tmp_path, monkeypatch, small_imfo_model_path, run=True)
    print(printed)  # the tray's time, the replay's end and the frames sent (pytest -s)
    assert printed.startswith("ok:") and "| ran" in printed
