"""Every workbench notebook runs top to bottom, headless, on the shipped sample data.

The notebooks hold no checks (a user is not shown `assert` cells): the checks on what each one
produced live here (`CHECKS`), run as one more cell in the notebook's own kernel after its last
cell, where they inspect the widgets' state; a failing assertion fails here, and the cell
prints a line starting ``ok:`` when all pass. The notebooks run on a copy of notebooks/ (without
its out/ folder) and data/ so nothing in the tree is written. They run in order in one sandbox,
so 04 and 05 load the model 02 saved. `PARAMETERS` keeps `make test` short: lines appended to a
notebook's first code cell (its parameters), e.g. one tray instead of two; the real-browser
test (tests/test_browser.py) runs them as shipped, with the same checks.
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
# What each notebook's outputs and widgets must show (07's are tests/fleet/test_fleet_notebook.py's
# CHECKS, run there).
CHECKS = {
    '01_label_speeds.ipynb': """\
from imfo_runtime.demos.io import load_demos

reloaded = load_demos(saved)
assert {a.action_id: a.speed for a in reloaded} == labeller.labels
assert reloaded.meta["thresholds"] == {"high_below": 7.0, "low_from": 13.0}
assert reloaded.by_id(first_id).speed == "low"
assert sum(labeller.counts_per_speed().values()) == len(reloaded) == len(load_demos(DEMOS))
# the refused 20.0 was put back to the last accepted 7.0, the reason beside it
assert labeller.valid and labeller.high_below.value == 7.0
assert "is not below" in labeller.message.text and "(put back: high below [s] 7.0" in \
    labeller.message.text
last = len(segmentation.rows) - 1
assert segmentation.labels_for_import() == {last: ("place", "tray", 0)}
assert calibrator.plot.value[:4] == b"\\x89PNG" and calibrator.message.text == ""
if RECORDING is None:
    assert len(segmentation.segments) == 3
# issue 29: the header, downloads, labels that cannot collide
from workbench.model_files import current_model

current = current_model(OUT_DIR)  # none before 02 has run; the browser test runs 01 after it
assert header.header_line().startswith(f"model: {current.name}, trained " if current
                                       else "model: none yet in out")
assert "download='speed_labels.csv'" in labeller.table_downloads.value
assert "download='histogram.svg'" in labeller.histogram_view.downloads.value
print("ok:", labeller.counts_per_speed(), len(segmentation.segments), "movements")
""",
    '02_train_gplvm.ipynb': """\
from pathlib import Path

from imfo_runtime.learning.model import load_model

assert trainer.state == "done", (trainer.state, trainer.message.text)
assert trainer.progress.value == trainer.progress.max  # every stage done
panel = trainer.progress_panel
assert [s.status for s in panel.progress.states] == ["done", "done", "done"], panel.lines.value
assert trainer.steps_done == trainer.stage_totals  # the fit ran the steps its bar announced
assert trainer.loss_view.drawn and trainer.latent_view.drawn
assert trainer.latent_plot.value[:4] == b"\\x89PNG" and trainer.loss_plot.value[:4] == b"\\x89PNG"
assert trainer.metrics is not None and "Table I" in trainer.table.value, trainer.message.text
assert "by construction" in trainer.table.value  # the joint layout's HLS = RLS is explained
reloaded = load_model(saved)
assert reloaded.hls.shape == trainer.model.hls.shape == (sum(a.frames for a in demos), 2)
# issue 29: Train saved into notebooks/out/ at once, said where beside the button, made it current
from workbench.model_files import current_model
assert saved.name == "model_sparse_300steps_seed0.npz" and saved.parent == Path(OUT_DIR)
assert str(saved) in trainer.save_note.text and current_model(OUT_DIR) == saved
assert trainer.picker.header_line().startswith(f"model: {saved.name}, trained ")
assert "on demos.npz (30 actions) sha256 " in trainer.picker.header_line()
assert "sparse, 300 steps, teacher retarget" in trainer.picker.header_line()
assert "download='table_I_run1.csv'" in trainer.table_downloads.value
assert "download='latent.png'" in trainer.latent_view.downloads.value
# issue 30: Fig. 5's claims measured under the latent plot, with their verdicts and downloads
figures = trainer.latent_figures
assert figures.record is not None and len(figures.rows) == 12 and not figures.stale.stale
assert "data rows" in figures.rows[5]["figure"]  # the no-learning baseline beside the latents
assert figures.rows[0]["HLS"] == round(figures.record["silhouette"]["hls"]["speed"], 3)
assert "claims fail on this model" in figures.status.value or \
    figures.status.value == "every claim holds"
assert "download='latent_space_figures.csv'" in figures.downloads.value
trainer.num_steps.value = 600  # a changed setting marks the results stale
assert trainer.stale.stale and "steps 300 -> 600" in trainer.stale.reason
trainer.num_steps.value = 300
assert not trainer.stale.stale
print("ok:", trainer.status.value, "| speed accuracy", trainer.metrics["speed_accuracy"])
""",
    '03_fuzzy_deadlines.ipynb': """\
# the refused p = 8.0 was put back to 3.0, the reason beside it; the plan is that of 3.0
assert paper.valid and paper.corner_sliders["p"].value == 3.0
assert "need p <= m <= n <= q" in paper.message.text and "put back to 3.0 s" in paper.message.text
assert abs(paper.decision.requested_time - 37 / 6) < 1e-9
paper.corner_sliders["p"].value = 3.5  # an accepted value clears the reason
assert paper.valid and paper.message.text == ""
paper.corner_sliders["p"].value = 3.0
order = ("high", "normal", "low")
assert order.index(tight) <= order.index(slack), (tight, slack)
assert task.decision.feasible and task.plot.value[:4] == b"\\x89PNG"
# the deadline slider spans the task's feasible range, not 0 to a multiple of the largest corner
fastest = sum(min(t.p for t in table.speeds(k).values()) for k in ("reach", "grasp", "place"))
assert task.deadline.min >= 0.4 * fastest and task.deadline.step == 0.1
# issue 29
assert "model:" in header.header_line()
assert "download='planner.png'" in task.plot_view.downloads.value
print("ok:", tight, slack)
""",
    '04_replay.ipynb': """\
import numpy as np

assert viewer.plotted_frame == len(demo.times) // 2
assert viewer.scene.frames_sent >= 2 and len(viewer.scene.bodies) >= 15
assert viewer.view.value.startswith('<div class="imfo-meshcat"')
assert set(viewer.scene.labels) == {"cup_1", "cup_2", "bowl", "tray"}
assert source.origin in ("loaded", "trained") and source.model is model
assert abs(reproduction.achieved_duration - 12.3) < 0.05 * 12.3
assert replay.plotted_frame == len(reproduction.times) - 1 and replay._markers[0][0] == "latent"
assert mover.state == "done", mover.message.text
ours, baseline = mover.outcomes
assert ours.name == "correspond" and not ours.result.refused and ours.figures["follow"] > 0.8
assert baseline.figures is None or baseline.figures["end_error_mm"] > ours.figures["end_error_mm"]
assert "end error [mm]" in mover.figures.value
# issue 29: the model is 02's (named in the header), the moved cup stays moved in the scene
from workbench.model_files import current_model
from workbench.move_object import moved_pose

assert source.path == current_model(OUT_DIR)  # 02's last model (or one loaded in a header)
assert source.picker.header_line().startswith(f"model: {source.path.name}, trained ")
for shown in mover.viewers:
    adr = shown.indices.object_qpos["cup_1"]
    np.testing.assert_allclose(shown.scene.data.qpos[adr:adr + 3],
                               moved_pose("cup_1", 0.08, 0.04)[:3], atol=1e-9)
    shown.frame.value = len(shown.times) // 2  # and during the replay
    np.testing.assert_allclose(shown.scene.data.qpos[adr:adr + 3],
                               moved_pose("cup_1", 0.08, 0.04)[:3], atol=1e-9)
assert not mover.stale.stale and "download='move_grasp_cup_1_+0.08_+0.04.csv'" in \\
    mover.figures_downloads.value
mover.dx.value = 0.0
assert mover.stale.stale
mover.dx.value = 0.08
assert not mover.stale.stale
print("ok: t =", replay.time_label.value, "| correspond end error",
      round(ours.figures["end_error_mm"], 1), "mm")
""",
    '05_tray_scenario.ipynb': """\
import numpy as np

from imfo_runtime.robot import TRAY_SLOTS

assert view.state == "done", view.message.text
assert view.report.reps == REPS == len(view.report.trays)
assert all(t.commanded > 0 and t.actual > 0 for t in view.report.trays)
assert view.table.value.count("<tr>") == REPS + 1 and view.plot.value[:4] == b"\\x89PNG"
assert view.progress.value == view.progress.max and view.actions_done == 9 * REPS
assert view.replay is not None and len(view.replay.times) >= 10
# the replay carries the objects: each starts on the table and ends on its tray slot
for name, track in view.replay.objects.items():
    slot = np.asarray(TRAY_SLOTS[name])[:2]
    assert np.linalg.norm(track[0, :2] - slot) > 0.2 and np.linalg.norm(track[-1, :2] - slot) < 0.03, name
assert sorted(view.replay.objects) == ["bowl", "cup_1", "cup_2"]
# issue 29
from workbench.model_files import current_model

assert source.path == current_model(OUT_DIR)
assert source.picker.header_line().startswith(f"model: {source.path.name}, trained ")
assert "download='trays.csv'" in view.table_downloads.value
assert "object_handed_late" not in view.table.value  # disturbances in words
print("ok:", view.report.within_10pct, "of", REPS, "trays within 10 %,",
      view.report.within_5pct, "within 5 %")
""",
    '06_import_recording.ipynb': """\
import numpy as np

from imfo_runtime.demos.io import load_demos
from imfo_runtime.demos.schema import validate_demoset
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER

report = result.report
assert report["imported"] == len(result.demos) >= 1 and calibrator.message.text == ""
validate_demoset(load_demos(saved))
assert all(e["status"] == "imported" for e in report["segments"]), report["segments"]
if RECORDING is None:  # the synthetic recording: reach, grasp and place of cup_2
    assert len(segmentation.segments) == 3 == report["imported"]
    assert [(a.kind, a.target) for a in result.demos] == [("reach", "cup_2"), ("grasp", "cup_2"),
                                                          ("place", "cup_2")]
elif RECORDING.endswith("bvhtools_test_0-80s.bvh"):  # the shipped real one: reaches toward no object
    assert report["imported"] >= 10 and abs(recording.frame_rate - 30) < 0.01
    assert {(a.kind, a.target, a.grasp) for a in result.demos} == {("reach", "unknown", -1)}
assert np.all(reproduction.joints >= ARM_LOWER) and np.all(reproduction.joints <= ARM_UPPER)
assert reproduction.peak_speed_ratio <= 1.0 and reproduction.peak_accel_ratio <= 1.0
assert abs(reproduction.achieved_duration - action.duration) < 0.05 * action.duration
assert replay.plotted_frame == len(reproduction.times) - 1 and replay.scene.frames_sent >= 2
# issue 29: a refused value is put back, the reason beside it (and gone after a good one)
assert calibrator.boxes["z"].value == 0.40 and calibrator.message.text == ""
from workbench.model_files import current_model

current = current_model(OUT_DIR)  # 02's when the notebooks ran in order, else none yet
assert header.header_line().startswith(f"model: {current.name}, trained " if current
                                       else "model: none yet")
# the Import button: a changed input marks the table, the model and the replay stale, and
# only Import recomputes them (the badge goes)
assert importer.state == "done" and not importer.stale and importer.runs == 1
table, first_replay = importer.table.value, importer.replay
calibrator.boxes["z"].value = 0.45  # raise the shoulder
assert importer.stale and "shoulder" in importer.staleness.badge.reason
assert importer.table.value == table and importer.replay is first_replay  # not recomputed
calibrator.boxes["z"].value = 0.40
assert not importer.stale
threshold = segmentation.threshold.value
segmentation.threshold.value = round(threshold + 0.05, 2)
assert importer.stale and "threshold" in importer.staleness.badge.reason
segmentation.threshold.value = threshold
assert not importer.stale
calibrator.boxes["z"].value = 0.45
importer.run()  # Import: recomputed from the raised shoulder, the badge gone
assert importer.state == "done", importer.message.text
assert not importer.stale and importer.replay is not first_replay and importer.runs == 2
assert "download='import_table.csv'" in importer.table_downloads.value
# numbers rounded to what they mean: no long decimals in 06's widgets and labels
import re

shown = " ".join([importer.table.value, importer.status.value, importer.model_line.value,
                  calibrator.summary.value, segmentation.threshold.description,
                  *(str(r.widget.children[0].value) for r in segmentation.rows)])
assert not re.search(r"\\d\\.\\d{5,}", shown), re.search(r"\\d\\.\\d{5,}", shown)
assert "download='calibration.svg'" in calibrator.downloads.value
assert "download='segmentation.png'" in segmentation.downloads.value
print("ok:", len(segmentation.segments), "movements,", report["imported"], "imported;",
      replay.time_label.value)
""",
}


def add_checks(book: nbformat.NotebookNode, name: str) -> None:
    """Append ``CHECKS[name]`` to ``book`` as its last code cell."""
    cell = nbformat.v4.new_code_cell(CHECKS[name])
    cell.id = f"checks-{name[:2]}"
    book.cells.append(cell)


def copy_workbench(root: Path) -> None:
    """notebooks/ (without its outputs folder) and data/ copied under ``root``."""
    shutil.copytree(ROOT / "notebooks", root / "notebooks",
                    ignore=shutil.ignore_patterns("out", ".ipynb_checkpoints"))
    shutil.copytree(ROOT / "data", root / "data")


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory) -> Path:
    """A copy of notebooks/ and data/ with its own Jupyter/IPython state directories."""
    root = tmp_path_factory.mktemp("workbench")
    copy_workbench(root)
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


def test_all_notebooks_exist_and_are_saved_without_outputs_or_assert_cells():
    assert NOTEBOOKS == EXPECTED and sorted(CHECKS) == sorted(set(EXPECTED) - set(OWN_TESTS))
    for name in NOTEBOOKS:
        book = nbformat.read(ROOT / "notebooks" / name, as_version=4)
        for cell in book.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, name
                assert "assert " not in cell.source, f"{name}: checks belong in CHECKS"
                assert "ok:" not in cell.source, name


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
    add_checks(book, name)
    client = NotebookClient(book, timeout=240, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        pytest.fail(f"{name}: {str(exc)[-3000:]}")
    last = [c for c in book.cells if c.cell_type == "code"][-1]
    printed = "".join(o.get("text", "") for o in last.outputs if o.get("output_type") == "stream")
    assert printed.startswith("ok:"), f"{name}: last cell printed {printed!r}"
