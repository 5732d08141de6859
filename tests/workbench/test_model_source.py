"""Where notebooks 04, 05 and 07 get their model: a given or current file, or a fit right here,
on screen."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from workbench.model_source import ModelSource
from workbench.trainer import TrainSettings


def test_a_saved_model_is_loaded_and_the_widget_says_whose(tmp_path, small_demos):
    path = tmp_path / "model.npz"
    path.write_bytes(b"saved")
    loaded = []
    source = ModelSource(tmp_path, small_demos, path=path,
                         load_fn=lambda p: loaded.append(p) or "model",
                         train_fn=lambda *a, **k: pytest.fail("trained although a file exists"))
    assert source.load() == "model" and loaded == [path]
    assert source.origin == "loaded" and f"loaded from {path}" in source.status.value
    assert source.panel.bar.value == source.panel.bar.max


def test_without_a_file_a_model_is_trained_with_its_stages_shown_and_saved(tmp_path,
                                                                          small_demos):
    path = tmp_path / "model.npz"
    seen, saved = [], []
    source = ModelSource(tmp_path, small_demos, path=path, settings=TrainSettings(num_steps=20),
                         save_fn=lambda model, p: saved.append((model, p)))

    def train(demos, *, callback, num_steps, **kwargs):
        for steps in (10, 20):
            callback("joint", steps, num_steps, 1.0 / steps)
            seen.append((source.panel.status_of("joint").done, source.panel.bar.value))
        seen.append(source.panel.status_of("inverse").status)
        return SimpleNamespace(name="trained")

    source._train_fn = train
    model = source.load()
    assert model.name == "trained" and saved == [(model, path)]
    # the fit's count, then INV_Tr running once the last step was reported
    assert seen == [(10, 500), (20, 1000), "running"]
    assert source.origin == "trained" and "trained here and saved" in source.status.value
    assert source.panel.bar.value == source.panel.bar.max == 3000
    assert "3. saving model.npz" in source.panel.lines.value


def test_a_failing_training_is_shown_and_raised(tmp_path, small_demos):
    def broken(demos, **kwargs):
        raise RuntimeError("out of memory")

    source = ModelSource(tmp_path, small_demos, train_fn=broken,
                         save_fn=lambda *a: None)
    with pytest.raises(RuntimeError, match="out of memory"):
        source.load()
    assert source.panel.bar.bar_style == "danger"
