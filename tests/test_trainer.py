"""GPLVM trainer widget: settings, Train/Stop in a thread, live progress, Fig. 5, Table I."""

from __future__ import annotations

import threading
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
    return {**{m: entry for m in ("E_HLS", "E_RLS", "E_EF", "E_t")}, "speed_accuracy": 1.0}


class FakeTraining:
    """Stands in for train_imfo: reports chunks through the callback; can be held mid-way."""

    def __init__(self, *, chunk=10, honour_stop=True, hold_at=None, fail=None):
        self.chunk, self.honour_stop, self.hold_at, self.fail = chunk, honour_stop, hold_at, fail
        self.held = threading.Event()
        self.release = threading.Event()
        self.kwargs = None

    def __call__(self, demos, *, callback, num_steps, **kwargs):
        self.kwargs = {"num_steps": num_steps, **kwargs}
        if self.fail:
            raise self.fail
        done = {"hls": num_steps, "rls": num_steps}
        for stage in ("hls", "rls"):
            for steps in range(self.chunk, num_steps + 1, self.chunk):
                if self.hold_at == (stage, steps):
                    self.held.set()
                    self.release.wait(10)
                if callback(stage, steps, num_steps, 100.0 / steps) and self.honour_stop:
                    done[stage] = steps
                    break
        self.done = done
        return _fake_model(done["hls"])


def _trainer(small_demos, fake, **kwargs):
    settings = TrainSettings(num_steps=40, num_inducing=10, eval_perturbations=2)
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
                           "num_inducing": 25, "inverse_samples": 2000, "inverse_heldout": 500}


def test_training_in_a_thread_updates_progress_and_loss_while_running(small_demos):
    fake = FakeTraining(hold_at=("rls", 20))
    trainer = _trainer(small_demos, fake)
    trainer.train_button.click()
    assert fake.held.wait(10)
    # Mid-way: the cell has returned, widgets show live progress.
    assert trainer.state == "training" and trainer.train_button.disabled
    assert not trainer.stop_button.disabled
    assert trainer.progress.max == 80 and trainer.progress.value == 40 + 10
    assert [s for s, _ in trainer.losses["hls"]] == [10, 20, 30, 40]
    assert trainer.loss_plot.value[:4] == b"\x89PNG"
    assert "RLS GPLVM: step 10/40" in trainer.status.value
    fake.release.set()
    assert trainer.wait(10) == "done"
    assert trainer.progress.value == 80 and trainer.progress.bar_style == "success"
    assert trainer.latent_plot.value[:4] == b"\x89PNG"
    assert "Table I" in trainer.table.value and "1.50 &plusmn; 0.20" in trainer.table.value
    assert "100.0 %" in trainer.table.value
    assert not trainer.save_button.disabled and not trainer.train_button.disabled


def test_stop_button_ends_training_early_with_a_partial_model(small_demos):
    fake = FakeTraining(hold_at=("hls", 20))
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop_button.click()
    fake.release.set()
    assert trainer.wait(10) == "stopped"
    assert trainer.model is not None and len(trainer.model.hls_loss_history) == 20
    assert fake.done == {"hls": 20, "rls": 10}  # each fit stopped at its next chunk
    assert trainer.metrics is None  # no Table I for a stopped fit
    assert trainer.message.level == "warning" and "stopped early" in trainer.message.text


def test_a_stop_the_fit_ignores_aborts_at_the_next_chunk(small_demos):
    fake = FakeTraining(honour_stop=False, hold_at=("hls", 10))
    trainer = _trainer(small_demos, fake)
    trainer.train()
    assert fake.held.wait(10)
    trainer.stop()
    fake.release.set()
    assert trainer.wait(10) == "stopped" and trainer.model is None
    assert trainer.save_button.disabled


def test_a_second_train_while_training_is_refused(small_demos):
    fake = FakeTraining(hold_at=("hls", 10))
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


def test_bad_settings_are_messages(small_demos):
    trainer = _trainer(small_demos, FakeTraining())
    trainer.eval_perturbations.value = 1
    assert not trainer.train() and "eval_perturbations" in trainer.message.text
    with pytest.raises(ValueError, match="trainer: 'newton' is not one of"):
        TrainSettings(trainer="newton")


def test_a_failing_fit_is_shown_in_the_widget(small_demos):
    trainer = _trainer(small_demos, FakeTraining(fail=ValueError("demos: no actions\nmore")))
    trainer.train(background=False)
    assert trainer.state == "failed" and trainer.progress.bar_style == "danger"
    assert trainer.message.text == "training failed: ValueError: demos: no actions"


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
    assert trainer.progress.value == trainer.progress.max == 20
    written = trainer.save()
    loaded = load_model(written)
    np.testing.assert_allclose(loaded.hls, trainer.model.hls)
