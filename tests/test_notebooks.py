"""Every workbench notebook runs top to bottom, headless, on the shipped sample data.

Each notebook ends with a cell of assertions on what it produced; a failing assertion fails
here. The notebooks run on a copy of notebooks/ and data/ so nothing in the tree is written.
They run in order in one sandbox, so 04 and 05 load the model 02 saved. `PARAMETERS` keeps
`make test` short: lines appended to a notebook's first code cell (its parameters), e.g. one
tray instead of two; the real-browser test (tests/test_browser.py) runs them as shipped.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("0*.ipynb"))
EXPECTED = ["01_label_speeds.ipynb", "02_train_gplvm.ipynb", "03_fuzzy_deadlines.ipynb",
            "04_replay.ipynb", "05_tray_scenario.ipynb", "06_import_recording.ipynb",
            "07_fleet.ipynb"]
# notebooks run by a test file of their own (with a trained model handed in)
OWN_TESTS = {"07_fleet.ipynb": "tests/fleet/test_fleet_notebook.py"}
PARAMETERS = {"05_tray_scenario.ipynb": "REPS = 1  # make test: one tray (the notebook has two)"}


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory) -> Path:
    """A copy of notebooks/ and data/ with its own Jupyter/IPython state directories."""
    root = tmp_path_factory.mktemp("workbench")
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    shutil.copytree(ROOT / "data", root / "data")
    for name in ("ipython", "jupyter_config", "jupyter_data", "jupyter_runtime"):
        (root / "state" / name).mkdir(parents=True)
    return root


def _kernel_env(sandbox: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update({
        "IPYTHONDIR": str(sandbox / "state" / "ipython"),
        "JUPYTER_CONFIG_DIR": str(sandbox / "state" / "jupyter_config"),
        "JUPYTER_RUNTIME_DIR": str(sandbox / "state" / "jupyter_runtime"),
        "MUJOCO_GL": env.get("MUJOCO_GL", "egl"),
        "JAX_PLATFORMS": env.get("JAX_PLATFORMS", "cpu"),
        "MPLBACKEND": "Agg",
    })
    return env


def test_all_notebooks_exist_and_are_saved_without_outputs():
    assert NOTEBOOKS == EXPECTED
    for name in NOTEBOOKS:
        book = nbformat.read(ROOT / "notebooks" / name, as_version=4)
        for cell in book.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, name
        last = [c for c in book.cells if c.cell_type == "code"][-1]
        assert "assert " in last.source, f"{name}: the last code cell must check its results"


@pytest.mark.parametrize("name", [n for n in EXPECTED if n not in OWN_TESTS])
def test_notebook_runs_headless(sandbox, name, monkeypatch):
    path = sandbox / "notebooks" / name
    if not path.exists():
        pytest.fail(f"{name} is missing")
    for key, value in _kernel_env(sandbox).items():
        monkeypatch.setenv(key, value)
    book = nbformat.read(path, as_version=4)
    if name in PARAMETERS:
        first = next(c for c in book.cells if c.cell_type == "code")
        first.source += "\n" + PARAMETERS[name]
    client = NotebookClient(book, timeout=240, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        pytest.fail(f"{name}: {str(exc)[-3000:]}")
    last = [c for c in book.cells if c.cell_type == "code"][-1]
    printed = "".join(o.get("text", "") for o in last.outputs if o.get("output_type") == "stream")
    assert printed.startswith("ok:"), f"{name}: last cell printed {printed!r}"
