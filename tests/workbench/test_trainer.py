"""GPLVM trainer widget: settings, Train/Stop in a thread, staged progress, live loss curve,
Fig. 5, Table I; a new run clears the last one; Stop says what the model is."""

from __future__ import annotations

import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from workbench.trainer import GPLVMTrainer, TrainSettings


def _fake_model(steps):
    speeds = np.repeat(["low", "normal", "high"], 10)
    ids = np.repeat(np.arange(3), 10)
    latent = np.column_stack([np.arange(30.0), np.sin(np.arange(30.0))])
    return SimpleNamespace(train_speeds=speeds, train_action_ids=ids, hls=latent, rls=-latent,
                           hls_loss_history=np.linspace(10, 1, steps),
                           rls_loss_history=np.linspace(5, -1, steps),
                           report={"total_seconds": 0.5})


def _table_record():
    entry = {"L": {"mean": 1.0, "std": 0.1}, "N": {"mean": 1.5, "std": 0.2},
             "H": {"mean": 2.0, "std": 0.3}}
    tiny = {"L": {"mean": 0.00104, "std": 0.00058}, "N": {"mean": 0.0013, "std": 0.0012},
            "H": {"mean": 0.0016, "std": 0.0016}}
    return {"E_HLS": tiny, "E_RLS": tiny, "E_EF": entry, "E_t": entry, "speed_accuracy": 1.0}


class FakeTraining:
    """Stands in for train_imfo: reports chunks through the callback; can be held mid-way, or
    after its fits (the INV_Tr stage)."""

    def __init__(self, *, chunk=10, honour_stop=True, hold_at=None, hold_after_fit=False,
                 fail=None):
        self.chunk, self.honour_stop, self.hold_at, self.fail = chunk, honour_stop, hold_at, fail
        self.hold_after_fit = hold_after_fit
        self.held = threading.Event()
        self.release = threading.Event()
        self.kwargs = None

    def __call__(self, demos, *, callback, num_steps, rls_latent="joint", **kwargs):
        self.kwargs = {"num_steps": num_steps, "rls_latent": rls_latent, **kwargs}
        if self.fail:
            raise self.fail
        stages = ("joint",) if rls_latent == "joint" else ("hls", "rls")
        done = dict.fromkeys(stages, num_steps)
        for stage in stages:
            for steps in range(self.chunk, num_steps + 1, self.chunk):
                if self.hold_at == (stage, steps):
                    self.held.set()
                    self.release.wait(10)
                if callback(stage, steps, num_steps, 100.0 / steps) and self.honour_stop:
                    done[stage] = steps
                    break
        self.done = done
        if self.hold_after_fit:
            self.held.set()
            self.release.wait(10)
        model = _fake_model(done[stages[0]])
        model.report["rls_latent"] = rls_latent
        return model


def _trainer(small_demos, fake, *, rls_latent="joint", **kwargs):
    settings = TrainSettings(num_steps=40, num_inducing=10, eval_perturbations=2,
                             rls_latent=rls_latent)
    return GPLVMTrainer(small_demos, settings=settings, train_fn=fake,
                        evaluate_fn=lambda model, *, seed, M: _table_record(), **kwargs)


def test_settings_reach_the_training_function(small_demos):
    fake = FakeTraining()
    trainer = _trainer(small_demos, fake)
    trainer.trainer.value = "algorithm1"
    trainer.num_inducing.value = 25
    trainer.seed.value = 7
    assert trainer.train(background=False)
    assert fake.kwargs == {"num_steps": 40, "seed": 7, "trainer": "algorithm1",
                           "rls_latent": "joint", "num_inducing": 25, "inverse_samples": 2000,
                           "inverse_heldout": 500}


def _stage_lines(trainer):
    return trainer.progress_panel.lines.value


def test_training_in_a_thread_updates_staged_progress_and_loss_while_running(small_demos):
    fake = FakeTraining(hold_at=("joint", 30))
    trainer = _trainer(small_demos, fake)
    trainer.train_button.click()
    # The bar's total is every stage from the start (fit, INV_Tr, Table I: equal shares).
    assert trainer.progress.max == 3 * 1000
    assert fake.held.wait(10)
    # Mid-way: the cell has returned, widgets show live progress of the one joint fit.
    assert trainer.state == "training" and trainer.train_button.disabled
    assert not trainer.stop_button.disabled
    assert trainer.stage_totals == {"joint": 40}
    assert trainer.progress.value == round(1000 * 20 / 40)
    assert [s for s, _ in trainer.losses["joint"]] == [10, 20]
    # The loss curve is drawn before the fit ends (not an empty pair of hls/rls axes).
    assert trainer.loss_view.drawn and trainer.loss_plot.value[:4] == b"\x89PNG"
    assert trainer.loss_view.figure.axes[0].lines, "no curve on the live loss plot"
    assert "JOINT GPLVM: step 20/40" in trainer.status.value
    lines = _stage_lines(trainer)
    assert "1. joint GPLVM fit" in lines and "20/40 steps" in lines
    assert "2. INV_Tr, G_T" in lines and "3. Table I (M = 2)" in lines
    fake.release.set()
    assert trainer.wait(10) == "done"
    assert trainer.progress.value == trainer.progress.max and trainer.progress.bar_style == "success"
    assert trainer.latent_plot.value[:4] == b"\x89PNG"
    assert "Table I" in trainer.table.value and "1.50 &plusmn; 0.20" in trainer.table.value
    assert "100.0 %" in trainer.table.value
    assert not trainer.save_button.disabled and not trainer.train_button.disabled
    assert _stage_lines(trainer).count("imfo-stage-done") == 3


def test_the_evaluation_is_a_stage_of_its_own_while_inverse_runs(small_demos):
    fake = FakeTraining(hold_after_fit=True)
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    # The fit is done, INV_Tr runs: two of three stages are not full, the bar says so.
    assert trainer.progress_panel.status_of("joint").status == "done"
    assert trainer.progress_panel.status_of("inverse").status == "running"
    assert trainer.progress.value == 1000
    assert "running" in _stage_lines(trainer).split("2. INV_Tr")[1].split("</div>")[0]
    fake.release.set()
    assert trainer.wait(10) == "done"


def test_table_i_explains_tiny_latent_figures_and_the_shared_space(small_demos):
    trainer = _trainer(small_demos, FakeTraining())
    trainer.train(background=False)
    # two significant digits, not "0.00 +- 0.00"
    assert "0.001 &plusmn; 0.00058" in trainer.table.value
    assert "0.00 &plusmn; 0.00" not in trainer.table.value
    assert "E_RLS equals E_HLS by construction" in trainer.table.value
    separate = _trainer(small_demos, FakeTraining(), rls_latent="hls")
    separate.train(background=False)
    assert "by construction" not in separate.table.value
    assert separate.stage_totals == {"hls": 40, "rls": 40}


def test_a_new_run_clears_the_last_runs_results_at_once(small_demos):
    trainer = _trainer(small_demos, FakeTraining())
    trainer.train(background=False)
    assert "Table I" in trainer.table.value and trainer.latent_view.drawn
    fake = FakeTraining(hold_at=("joint", 10))
    trainer._train_fn = fake
    trainer.train()
    assert fake.held.wait(10)
    # While run 2 trains, nothing of run 1 is on screen as if it were current.
    assert trainer.table.value == "" and trainer.metrics is None and trainer.model is None
    assert not trainer.latent_view.drawn and "run 2" in trainer.latent_view.placeholder
    assert trainer.save_button.disabled
    fake.release.set()
    assert trainer.wait(10) == "done"
    assert "run 2" in trainer.table.value


def test_stop_mid_fit_says_the_model_is_from_the_steps_done(small_demos):
    fake = FakeTraining(hold_at=("joint", 20))
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop_button.click()
    fake.release.set()
    assert trainer.wait(10) == "stopped"
    assert trainer.model is not None and len(trainer.model.hls_loss_history) == 20
    assert fake.done == {"joint": 20}  # the fit stopped at its next chunk
    assert trainer.metrics is None and trainer.table.value == ""  # no Table I for a stopped fit
    assert trainer.message.level == "warning"
    assert "the model is from the steps done so far: 20 of 40 steps" in trainer.message.text
    assert "Table I skipped" in trainer.message.text
    assert trainer.progress_panel.status_of("evaluation").status == "skipped"


def test_stop_after_the_fit_ended_says_the_model_is_complete(small_demos):
    fake = FakeTraining(hold_after_fit=True)
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop()
    assert "the fit is complete" in trainer.status.value
    fake.release.set()
    assert trainer.wait(10) == "stopped"
    assert "the model is complete (40 of 40 steps)" in trainer.message.text
    assert "steps done so far" not in trainer.message.text
    assert trainer.metrics is None and not trainer.save_button.disabled


def test_stop_during_table_i_keeps_the_complete_model_and_its_table(small_demos):
    started, release = threading.Event(), threading.Event()

    def slow_table(model, *, seed, M):
        started.set()
        release.wait(10)
        return _table_record()

    trainer = GPLVMTrainer(small_demos, settings=TrainSettings(num_steps=10, eval_perturbations=2),
                           train_fn=FakeTraining(), evaluate_fn=slow_table)
    trainer.train()
    assert started.wait(10)
    trainer.stop()
    assert "Table I cannot be interrupted" in trainer.status.value
    release.set()
    assert trainer.wait(10) == "done"
    assert "the model is complete and Table I is shown" in trainer.message.text
    assert "Table I" in trainer.table.value


def test_a_stop_the_fit_ignores_aborts_at_the_next_chunk(small_demos):
    fake = FakeTraining(honour_stop=False, hold_at=("joint", 10))
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop()
    fake.release.set()
    assert trainer.wait(10) == "stopped" and trainer.model is None
    assert trainer.save_button.disabled


def test_a_second_train_while_training_is_refused(small_demos):
    fake = FakeTraining(hold_at=("joint", 10))
    trainer = _trainer(small_demos, fake)
    assert trainer.train()
    assert fake.held.wait(10)
    assert not trainer.train() and "already training" in trainer.message.text
    fake.release.set()
    trainer.wait(10)


def test_an_empty_label_class_or_set_is_a_message_not_a_traceback(small_demos):
    fake = FakeTraining()
    no_high = small_demos.select(speed=["low", "normal"])
    trainer = _trainer(no_high, fake)
    assert not trainer.train()
    assert trainer.message.level == "error" and "no demonstrations labelled high" in trainer.message.text
    assert fake.kwargs is None and trainer.state == "idle"
    empty = _trainer(small_demos.select(action_ids=[]), fake)
    assert not empty.train() and "the set is empty" in empty.message.text


def test_bad_settings_are_messages_naming_the_setting_as_on_screen(small_demos):
    trainer = _trainer(small_demos, FakeTraining())
    before = trainer.eval_perturbations.value
    trainer.eval_perturbations.value = 1  # refused as typed: put back, the reason beside it
    assert trainer.eval_perturbations.value == before
    assert trainer.message.text == (f"Table I: M: value 1 is not 0 (skip Table I) or >= 2 "
                                    f"(put back to {before})")
    trainer.eval_perturbations.value = 0  # the boundary: 0 (skip Table I) is accepted
    assert trainer.eval_perturbations.value == 0 and trainer.train(background=False)
    with pytest.raises(ValueError, match="trainer: 'newton' is not one of"):
        TrainSettings(trainer="newton")


def test_a_failing_fit_is_shown_in_the_widget(small_demos):
    trainer = _trainer(small_demos, FakeTraining(fail=ValueError("demos: no actions\nmore")))
    trainer.train(background=False)
    assert trainer.state == "failed" and trainer.progress.bar_style == "danger"
    assert trainer.message.text == "training failed: ValueError: demos: no actions"
    assert not trainer.latent_view.drawn and "no model" in trainer.latent_view.placeholder


def test_a_failing_table_keeps_the_model(small_demos):
    def broken(model, *, seed, M):
        raise RuntimeError("duration too fast")

    trainer = GPLVMTrainer(small_demos, settings=TrainSettings(num_steps=10, eval_perturbations=2),
                           train_fn=FakeTraining(), evaluate_fn=broken)
    trainer.train(background=False)
    assert trainer.state == "done" and trainer.model is not None
    assert "Table I failed: RuntimeError: duration too fast" in trainer.message.text


def test_save_without_model_or_path_is_a_message(small_demos, tmp_path):
    trainer = _trainer(small_demos, FakeTraining())
    assert trainer.save(tmp_path / "m.npz") is None and "no trained model" in trainer.message.text
    trainer.train(background=False)
    assert trainer.save() is None and "no file given" in trainer.message.text


@pytest.mark.slow
def test_real_training_saves_a_loadable_model(tmp_path):
    from imfo_runtime.demos.synth import generate_demos
    from imfo_runtime.learning.model import load_model

    demos = generate_demos(seed=0, per_speed=2, frames=30)
    settings = TrainSettings(num_steps=10, num_inducing=20, inverse_samples=100,
                             inverse_heldout=20, eval_perturbations=0)
    trainer = GPLVMTrainer(demos, settings=settings, save_path=tmp_path / "model.npz")
    trainer.train()
    assert trainer.wait(600) == "done", trainer.message.text
    assert trainer.progress.value == trainer.progress.max == 2000  # fit + INV_Tr
    assert trainer.steps_done == trainer.stage_totals
    written = trainer.save()
    loaded = load_model(written)
    np.testing.assert_allclose(loaded.hls, trainer.model.hls)


def test_a_chunk_inside_the_redraw_period_is_still_drawn_soon_after(small_demos):
    # Chunks 10 and 20 come back to back (the first includes compiling, the next is quick):
    # the throttle may skip drawing 20 at once, but a trailing redraw shows it.
    fake = FakeTraining(hold_at=("joint", 30))
    trainer = _trainer(small_demos, fake)
    trainer.train_button.click()
    assert fake.held.wait(10)
    deadline = threading.Event()

    def drawn_steps():
        with trainer._lock:  # not while a redraw is half-way
            axes = trainer.loss_view.figure.axes
            return list(axes[0].lines[0].get_xdata()) if axes and axes[0].lines else []

    for _ in range(40):
        if drawn_steps() == [10, 20]:
            break
        deadline.wait(0.05)
    assert drawn_steps() == [10, 20]
    fake.release.set()
    assert trainer.wait(10) == "done"
    # the finished curve (every step) is not covered by a late live redraw
    deadline.wait(0.4)
    with trainer._lock:
        labels = [line.get_label() for line in trainer.loss_view.figure.axes[0].lines]
    assert labels == ["every step", "reported while running"]


def test_train_saves_at_once_into_the_folder_says_where_and_makes_it_current(
        small_demos, tmp_path, monkeypatch):
    import imfo_runtime.learning.model as model_module
    from workbench.model_files import current_model

    written = []

    def save_model(model, path):
        written.append(Path(path))
        Path(path).write_bytes(b"model")
        return Path(path)

    monkeypatch.setattr(model_module, "save_model", save_model)
    fake = FakeTraining()
    trainer = _trainer(small_demos, fake, out_dir=tmp_path, demos_path="../data/demos.npz")
    assert trainer.picker is not None and "none yet" in trainer.picker.header_line()
    import time

    from workbench.model_files import training_time

    started = time.time()
    trainer.train(background=False)
    target = tmp_path / "model_sparse_40steps_seed0.npz"
    # when it was trained is kept beside the file (the file's bytes hold no clock time)
    assert trainer.trained_at is not None and training_time(target) == trainer.trained_at
    assert started <= trainer.trained_at <= time.time()
    assert fake.kwargs["source"] == "../data/demos.npz"  # the model records its demos' file
    assert written == [target] and trainer.saved_to == [target]
    assert trainer.save_note.text == f"run 1's model saved to {target}"
    # the note sits right under the Train row, not below the figures
    children = list(trainer.widget.children)
    assert children.index(trainer.save_note.widget) < children.index(trainer.loss_view.widget)
    assert trainer.picker.model is trainer.model and trainer.picker.path == target
    assert current_model(tmp_path) == target
    # the finished figures and Table I can be taken away
    assert "download='loss.png'" in trainer.loss_view.downloads.value
    assert "download='latent.svg'" in trainer.latent_view.downloads.value
    assert "download='table_I_run1.csv'" in trainer.table_downloads.value
    trainer.train(background=False)  # a new run clears them until its own are ready
    assert "table_I_run2.json" in trainer.table_downloads.value


def test_a_changed_setting_marks_the_results_stale_until_the_next_train(small_demos):
    trainer = _trainer(small_demos, FakeTraining())
    trainer.num_steps.value = 50  # before any run: nothing is stale
    assert not trainer.stale.stale
    trainer.train(background=False)
    assert not trainer.stale.stale
    trainer.num_steps.value = 60
    assert trainer.stale.stale and "steps 50 -> 60" in trainer.stale.reason
    trainer.seed.value = 3
    assert "steps 50 -> 60; seed 0 -> 3" in trainer.stale.reason
    trainer.num_steps.value, trainer.seed.value = 50, 0  # back to what the run used
    assert not trainer.stale.stale and trainer.stale.widget.value == ""
    trainer.num_steps.value = 70
    trainer.train(background=False)
    assert not trainer.stale.stale and trainer.state == "done"


@pytest.mark.slow  # ~20 s on two loaded cores: two real (small) trainings
def test_stop_ends_a_real_training_after_one_chunk_without_the_path_check(
        small_demos, monkeypatch):
    """Stop with the real `train_imfo`: the fit ends after the chunk it is in,
    and the model is finished without the reproduction-path check (which projects every
    action: about 30 s on the shipped set, what made Stop take 31-38 s)."""
    import imfo_runtime.learning.model as model_module

    projected = []
    real_path = model_module._reproduction_path
    monkeypatch.setattr(model_module, "_reproduction_path",
                        lambda *a, **k: projected.append(1) or real_path(*a, **k))
    settings = TrainSettings(trainer="sparse", num_steps=75, num_inducing=20,
                             inverse_samples=60, inverse_heldout=20, eval_perturbations=2)
    trainer = GPLVMTrainer(small_demos, settings=settings,
                           evaluate_fn=lambda *a, **k: pytest.fail("Table I after a Stop"))
    reports = []
    real_progress = trainer._progress

    def progress(stage, steps, total, loss):
        reports.append(steps)
        if len(reports) == 2:  # Stop pressed while the fit runs (its second chunk reported)
            trainer.stop()
        return real_progress(stage, steps, total, loss)

    trainer._progress = progress
    trainer.train(background=False)
    assert trainer.state == "stopped", trainer.message.text
    # one report after the Stop (the chunk it answered), none after: the fit stopped there
    assert len(reports) == 2 and trainer.steps_done["joint"] == reports[-1] < 75
    assert projected == []  # the 30 s check was skipped for the stopped fit
    report = trainer.model.report
    assert report["stopped_early"] is True and "stopped fit" in report["inverse_chosen_on"]
    assert report["hls_rmse_standardised"] is None
    assert "not a finished fit" in trainer.message.text
    # a finished training still runs the check and records neither key
    projected.clear()
    trainer._progress = real_progress
    finished = GPLVMTrainer(small_demos, settings=TrainSettings(  # the same fit, compiled once
        trainer="sparse", num_steps=75, num_inducing=20, inverse_samples=60,
        inverse_heldout=20, eval_perturbations=0))
    finished.train(background=False)
    assert finished.state == "done" and projected == [1]
    assert "stopped_early" not in finished.model.report


def test_the_latent_plot_draws_no_line_between_two_trajectories():
    """Every drawn line, cut at its NaN separators, steps only between adjacent frames of one
    trajectory: a straight jump from one action's end to another's start would be ~9 apart."""
    from workbench._plots import new_figure
    from workbench.trainer_views import draw_latents, trajectory_lines

    steps = np.linspace(0.0, 1.0, 11)  # frame to frame 0.1 along x
    runs = [(0, "low", 0.0), (1, "low", 10.0), (2, "normal", 20.0), (0, "low", 30.0)]
    # action 0 appears twice, apart (two sets merged with overlapping ids)
    latent = np.concatenate([np.column_stack([start + steps, np.zeros(11)])
                             for _id, _s, start in runs])
    ids = np.concatenate([np.full(11, i) for i, _s, _x in runs])
    speeds = np.concatenate([np.full(11, s) for _i, s, _x in runs])
    model = SimpleNamespace(train_speeds=speeds, train_action_ids=ids, hls=latent, rls=latent,
                            report={})
    fig = new_figure(width=8, height=3)
    draw_latents(fig, model)
    pieces = []
    for axis in fig.axes:
        for line in axis.lines:
            xy = np.asarray(line.get_xydata(), dtype=float)
            cuts = np.flatnonzero(np.isnan(xy[:, 0]))
            pieces += [p for p in np.split(xy, cuts) if len(p)]
    pieces = [p[~np.isnan(p[:, 0])] for p in pieces]
    assert len(pieces) == 2 * 4  # HLS and RLS: four trajectories each, each its own piece
    for piece in pieces:
        assert np.max(np.linalg.norm(np.diff(piece, axis=0), axis=1)) < 0.11, piece
    # the rule at its edges: an empty mask, a single frame, frames not adjacent in one action
    assert trajectory_lines(latent, ids, np.zeros(len(ids), bool)).shape == (0, 2)
    one = np.zeros(len(ids), bool)
    one[3] = True
    np.testing.assert_array_equal(trajectory_lines(latent, ids, one), latent[[3]])
    gapped = np.zeros(len(ids), bool)
    gapped[[0, 1, 5]] = True  # action 0's frames 0, 1 and 5: a hole between 1 and 5
    drawn = trajectory_lines(latent, ids, gapped)
    assert drawn.shape == (4, 2) and np.isnan(drawn[2]).all()


@pytest.mark.slow  # ~70 s: the exact trainer on the shipped 3000 frames
def test_stop_with_the_exact_trainer_on_the_shipped_set_takes_seconds_not_a_minute(capsys):
    """Stop pressed once the exact fit has run 304 steps (its warm-up done): the fit ends at
    once (the step in flight is dropped) and the seconds until the trainer is no longer
    training are printed (92-127 s before the path check was skipped for a stopped fit, 11-20 s
    while Stop waited for the exact step in flight, on two loaded cores)."""
    import time

    from imfo_runtime.demos.io import load_demos

    root = Path(__file__).resolve().parents[2]
    settings = TrainSettings(trainer="exact", num_steps=300, num_inducing=100,
                             inverse_samples=500, inverse_heldout=100, eval_perturbations=2)
    trainer = GPLVMTrainer(load_demos(root / "data" / "demos.npz"), settings=settings)
    trainer.train()
    while trainer.steps_done.get("joint", 0) < 304 and trainer.state == "training":
        time.sleep(0.05)
    pressed = time.perf_counter()
    reported = trainer.steps_done["joint"]
    trainer.stop()
    while trainer.progress_panel.status_of("joint").status == "running":
        time.sleep(0.01)
    fit_ended = time.perf_counter() - pressed
    assert trainer.wait(120) == "stopped", trainer.message.text
    seconds = time.perf_counter() - pressed
    with capsys.disabled():
        print(f"\nexact trainer, Stop at step {trainer.steps_done['joint']} of 600: fit ended "
              f"{fit_ended:.2f} s, {seconds:.1f} s until 'stopped'")
    # the exact step in flight (3-15 s here) is dropped, not waited for
    assert fit_ended < 2.0 and trainer.steps_done["joint"] == reported
    assert seconds < 45.0, seconds  # generous: a loaded CI core; a minute or more before
    assert "not a finished fit" in trainer.message.text


def test_stop_during_a_long_chunk_ends_the_fit_at_once_with_the_steps_reported(
        small_demos, monkeypatch):
    """The real `train_imfo`, its third chunk made endless (an exact step on ~3000 frames takes
    seconds and cannot be interrupted): Stop ends the fit without waiting for that chunk, and
    the model is the one of the two chunks reported. The old shell waited for the chunk: here
    it would never end."""
    import time

    import imfo_runtime.learning.gplvm.fit as fit_module

    release = threading.Event()
    in_flight = threading.Event()
    real_make = fit_module.make_trainer

    def slow_third_chunk(*args, **kwargs):
        trainer = real_make(*args, **kwargs)
        calls = []

        def run_chunk(state, targets):
            calls.append(1)
            if len(calls) == 3:
                in_flight.set()
                release.wait(60)  # the chunk in flight when Stop comes
            return trainer.run_chunk(state, targets)
        return trainer._replace(run_chunk=run_chunk)

    monkeypatch.setattr(fit_module, "make_trainer", slow_third_chunk)
    settings = TrainSettings(trainer="sparse", num_steps=100, num_inducing=20,
                             inverse_samples=60, inverse_heldout=20, eval_perturbations=2)
    trainer = GPLVMTrainer(small_demos, settings=settings,
                           evaluate_fn=lambda *a, **k: pytest.fail("Table I after a Stop"))
    try:
        trainer.train()
        assert in_flight.wait(60), trainer.message.text
        reported = trainer.steps_done["joint"]
        pressed = time.perf_counter()
        trainer.stop()
        while trainer.progress_panel.status_of("joint").status == "running":
            assert time.perf_counter() - pressed < 2.0, "the fit still runs 2 s after Stop"
            time.sleep(0.01)
        fit_ended = time.perf_counter() - pressed
        assert trainer.status.value.startswith(
            "stopped at step 50 of 100 (joint); finishing the model from it")
        assert trainer.wait(30) == "stopped", trainer.message.text
        ended = time.perf_counter() - pressed
    finally:
        release.set()
    print(f"\nStop -> fit ended {fit_ended * 1000:.0f} ms, run ended {ended:.1f} s")
    assert reported == 50  # two chunks of 25 were reported before the third began
    assert trainer.steps_done == {"joint": 50}
    joint = trainer.progress_panel.status_of("joint")
    assert joint.status == "stopped" and joint.done == 50 and "stopped at step 50" in joint.note
    assert len(trainer.model.hls_loss_history) == 50  # the model is the 50 steps reported
    assert trainer.model.report["stopped_early"] is True
    assert "50 of 100 steps (joint)" in trainer.message.text
    assert trainer.progress_panel.status_of("evaluation").status == "skipped"


def test_stop_in_the_first_of_two_fits_skips_the_second(small_demos, monkeypatch):
    """Two fits (hls, then rls warm-started from it): Stop while the first computes ends it at
    once and the second runs no step (shown skipped); the model is still finished."""
    import imfo_runtime.learning.gplvm.fit as fit_module

    release, in_flight = threading.Event(), threading.Event()
    real_make = fit_module.make_trainer
    calls = []

    def slow_second_chunk(*args, **kwargs):
        trainer = real_make(*args, **kwargs)

        def run_chunk(state, targets):
            calls.append(1)
            if len(calls) == 2:
                in_flight.set()
                release.wait(60)
            return trainer.run_chunk(state, targets)
        return trainer._replace(run_chunk=run_chunk)

    monkeypatch.setattr(fit_module, "make_trainer", slow_second_chunk)
    settings = TrainSettings(trainer="sparse", rls_latent="hls", num_steps=50, num_inducing=20,
                             inverse_samples=60, inverse_heldout=20, eval_perturbations=0)
    trainer = GPLVMTrainer(small_demos, settings=settings)
    try:
        trainer.train()
        assert in_flight.wait(60), trainer.message.text
        trainer.stop()
        assert trainer.wait(30) == "stopped", trainer.message.text
    finally:
        release.set()
    assert trainer.steps_done == {"hls": 25, "rls": 0}
    assert len(calls) == 2  # the hls chunk in flight (dropped); no rls chunk
    assert trainer.progress_panel.status_of("hls").note == "stopped at step 25"
    assert trainer.progress_panel.status_of("rls").status == "skipped"
    assert trainer.progress_panel.status_of("inverse").status == "done"
    assert len(trainer.model.rls_loss_history) == 0
    assert "25 of 50 steps (hls), 0 of 50 steps (rls)" in trainer.message.text


def test_a_stopped_model_never_replaces_the_finished_one_of_the_same_settings(
        small_demos, tmp_path, monkeypatch):
    """Run 1 ends; run 2, the same settings, is stopped at step 20: it is saved under a name of
    its own (what it is), the finished model's file keeps its bytes."""
    import imfo_runtime.learning.model as model_module

    def save_model(model, path):
        Path(path).write_bytes(f"{len(model.hls_loss_history)} steps".encode())
        return Path(path)

    monkeypatch.setattr(model_module, "save_model", save_model)
    trainer = _trainer(small_demos, FakeTraining(), out_dir=tmp_path)
    trainer.train(background=False)
    finished = tmp_path / "model_sparse_40steps_seed0.npz"
    assert trainer.saved_to == [finished] and finished.read_bytes() == b"40 steps"
    fake = FakeTraining(hold_at=("joint", 20))
    trainer._train_fn = fake
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop()
    fake.release.set()
    assert trainer.wait(10) == "stopped"
    stopped = tmp_path / "model_sparse_40steps_seed0_stopped20.npz"
    assert trainer.saved_to == [finished, stopped] and stopped.read_bytes() == b"20 steps"
    assert finished.read_bytes() == b"40 steps"  # untouched
    assert trainer.picker.path == stopped  # the model on screen is the current one
    # a Stop after the fit ended: the model is complete, its name is the finished one's
    fake = FakeTraining(hold_after_fit=True)
    trainer._train_fn = fake
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop()
    fake.release.set()
    assert trainer.wait(10) == "stopped" and trainer.saved_to[-1] == finished


def test_the_default_layout_is_auto_and_its_fit_stage_follows_the_demonstrations(learning_demos):
    """TrainSettings' default layout is "auto" (issue 30): one sector fit on a set it can lay
    out (num_steps, then the decoder's 100, reported chunk by chunk; an exact decoder is not
    fitted again), the joint fit's planned steps on one speed class."""
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.gplvm import planned_steps
    from workbench.train_settings import LAYOUTS, TrainSettings, fit_stages

    settings = TrainSettings(num_steps=40)
    assert settings.rls_latent == "auto" and settings.train_kwargs()["rls_latent"] == "auto"
    assert {"auto", "joint", "sector"} <= set(LAYOUTS)
    (stage,) = fit_stages(settings, 3000, learning_demos)
    assert stage.key == "joint" and stage.total == 40 + 100 and "sector" in stage.label
    (stage,) = fit_stages(TrainSettings(num_steps=40, trainer="exact"), 3000, learning_demos)
    assert stage.total == 40
    one = DemoSet(tuple(a for a in learning_demos.actions if a.speed == "low"),
                  dict(learning_demos.meta))
    (stage,) = fit_stages(settings, 1000, one)
    assert stage.key == "joint" and "sector" not in stage.label
    assert stage.total == planned_steps(1000, trainer="sparse", num_steps=40)
    assert "sector" in fit_stages(TrainSettings(rls_latent="sector", num_steps=40), 3000)[0].label
    with pytest.raises(TypeError, match="layout 'auto' needs the demonstrations"):
        fit_stages(settings, 3000)  # one rule for auto, choose_latent's, not a guess from frames
