"""Notebook 07 (two JACOs, one tray) runs headless with nbclient, as tests/test_notebooks.py runs
the others: the fast path plans and draws (both arms in Meshcat, the planner's timeline); the
slow one fills the tray live."""

from __future__ import annotations

import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[2]
NAME = "07_fleet.ipynb"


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
    client = NotebookClient(book, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        pytest.fail(f"{NAME}: {str(exc)[-3000:]}")
    last = [c for c in book.cells if c.cell_type == "code"][-1]
    return "".join(o.get("text", "") for o in last.outputs if o.get("output_type") == "stream")


def test_saved_without_outputs_and_ends_with_checks():
    book = nbformat.read(ROOT / "notebooks" / NAME, as_version=4)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    assert "assert " in code[-1].source
    assert not any("def " in c.source or "class " in c.source for c in code)  # no logic here


def test_notebook_plans_and_shows_both_arms(tmp_path, monkeypatch, small_imfo_model_path):
    printed = _run(tmp_path, monkeypatch, small_imfo_model_path, run=False)
    assert printed.startswith("ok:") and "planned only" in printed


def test_an_unknown_layout_is_refused_with_one_line():
    from imfo_runtime.errors import InputError
    from workbench.fleet import run_fleet_tray

    with pytest.raises(InputError, match=r"^fleet: layout 'line' is not one of ring, sides$"):
        run_fleet_tray(None, None, layout="line", live=False)


@pytest.mark.slow
def test_notebook_fills_the_tray_live(tmp_path, monkeypatch, small_imfo_model_path):
    printed = _run(tmp_path, monkeypatch, small_imfo_model_path, run=True)
    assert printed.startswith("ok:") and "| ran" in printed
