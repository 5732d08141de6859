"""The IMFO model bundle: training report, determinism, one-file save/load, bad files refused."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.model import (
    MODEL_FORMAT,
    MODEL_SCHEMA_VERSION,
    ProjectionConfig,
    human_features,
    load_model,
    save_model,
    train_imfo,
)
from imfo_runtime.learning.reproduction import reproduce
from imfo_runtime.learning.serialization import HEADER_KEY, read_archive, write_archive


def test_training_report_and_default_layout(small_imfo_model):
    model = small_imfo_model
    report = model.report
    # the default, "auto", trains the sector layout on a set of three speed classes (issue 30)
    assert report["rls_latent"] == "sector" and report["frames"] == 3000
    assert report["rls_latent_auto"] == "3 speed classes, 3000 frames"
    assert model.sector_layout is not None and model.projection.method == "sector"
    # One shared latent: G_T is the identity, not a reflection.
    np.testing.assert_allclose(model.association.rotation, np.eye(2), atol=1e-9)
    assert report["association_residual_rms"] < 1e-9 and not report["association_reflected"]
    assert report["inverse_method"] in ("rbf", "decoder")
    chosen = min(("rbf", report["inverse_heldout_rbf_percent"]),
                 ("decoder", report["inverse_heldout_decoder_percent"]), key=lambda x: x[1])[0]
    assert report["inverse_method"] == chosen
    assert set(model.durations) == {"low", "normal", "high"}
    assert model.durations["high"][0] < model.durations["normal"][0] < model.durations["low"][0]
    assert model.hand_spread > 0 and len(model.train_speeds) == 3000


def test_same_seed_gives_the_same_file_bytes(small_imfo_model, small_imfo_model_path,
                                             learning_demos, tmp_path):
    from _fixtures_learning import SMALL_MODEL_KWARGS

    again = train_imfo(learning_demos, **SMALL_MODEL_KWARGS)
    path = save_model(again, tmp_path / "again.npz")
    assert path.read_bytes() == small_imfo_model_path.read_bytes()


def test_save_load_round_trip(small_imfo_model, small_imfo_model_path, learning_demos):
    loaded = load_model(small_imfo_model_path)
    for name in ("latent", "data_mean", "data_std", "decode_weights", "inducing"):
        np.testing.assert_array_equal(np.asarray(getattr(loaded.hls_model, name)),
                                      np.asarray(getattr(small_imfo_model.hls_model, name)))
        np.testing.assert_array_equal(np.asarray(getattr(loaded.rls_model, name)),
                                      np.asarray(getattr(small_imfo_model.rls_model, name)))
    np.testing.assert_array_equal(loaded.train_speeds, small_imfo_model.train_speeds)
    np.testing.assert_array_equal(loaded.train_kinds, small_imfo_model.train_kinds)
    assert loaded.projection == small_imfo_model.projection
    assert loaded.report == small_imfo_model.report
    action = learning_demos.actions[4]
    a = reproduce(small_imfo_model, action, duration=8.0)
    b = reproduce(loaded, action, duration=8.0)
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.times, b.times)


def _write_raw(target, header: dict, arrays: dict) -> None:
    """A model-like npz with exactly this header (no checksum recomputed)."""
    with zipfile.ZipFile(target, "w") as archive:
        items = [(HEADER_KEY, np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)),
                 *arrays.items()]
        for name, array in items:
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, np.asarray(array))


def _contents(path):
    return read_archive(path, file_format=MODEL_FORMAT, schema_version=MODEL_SCHEMA_VERSION)


def test_wrong_schema_version_is_refused(small_imfo_model_path, tmp_path):
    target = tmp_path / "v99.npz"
    arrays, header = _contents(small_imfo_model_path)
    _write_raw(target, {**header, "schema_version": 99}, arrays)
    with pytest.raises(InputError, match="schema_version 99 is not supported"):
        load_model(target)


def test_flipped_byte_is_a_checksum_error(small_imfo_model_path, tmp_path):
    data = bytearray(small_imfo_model_path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target = tmp_path / "flipped.npz"
    target.write_bytes(bytes(data))
    with pytest.raises(InputError, match="checksum mismatch"):
        load_model(target)


def test_edited_array_with_old_checksum_is_refused(small_imfo_model_path, tmp_path):
    target = tmp_path / "edited.npz"
    arrays, header = _contents(small_imfo_model_path)
    arrays["assoc.translation"] = arrays["assoc.translation"] + 1.0
    _write_raw(target, header, arrays)
    with pytest.raises(InputError, match=r"checksum mismatch \(sha256"):
        load_model(target)


def test_truncated_and_foreign_files_are_refused(small_imfo_model_path, tmp_path):
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(small_imfo_model_path.read_bytes()[:5000])
    with pytest.raises(InputError, match="truncated or damaged"):
        load_model(truncated)
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(InputError, match="not an npz archive"):
        load_model(text)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(InputError, match="no __header__"):
        load_model(other)
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_model(tmp_path / "missing.npz")
    with pytest.raises(InputError) as info:
        load_model(truncated)
    assert "\n" not in str(info.value)


def test_wrong_format_is_refused(tmp_path):
    path = tmp_path / "demo-like.npz"
    write_archive(path, {"x": np.zeros(2)}, file_format="imfo-demos", schema_version=1, meta={})
    with pytest.raises(InputError, match="format 'imfo-demos' is not 'imfo-model'"):
        load_model(path)


def test_bad_training_arguments(learning_demos):
    with pytest.raises(InputError, match="rls_latent"):
        train_imfo(learning_demos, rls_latent="mirror")
    with pytest.raises(InputError, match="trainer"):
        train_imfo(learning_demos, trainer="newton")


    with pytest.raises(InputError, match="duration_columns: value -1 is not an integer in"):
        train_imfo(learning_demos, duration_columns=-1)


def test_projection_config_noise_in_standardised_units():
    config = ProjectionConfig(joint_noise=0.02, time_noise=0.1, duration_noise=1.0)
    std = np.array([0.01] * 9 + [1.0, 2.0, 4.0])
    noise = config.column_noise(std)
    np.testing.assert_allclose(noise[:9], 4.0)
    assert noise[9] == 0.0 and noise[10] == pytest.approx(0.0025)
    assert noise[11] == pytest.approx(1.0 / 16.0)


def test_human_features_append_the_action_duration(learning_demos):
    action = learning_demos.actions[0]
    rows = human_features(action.has, duration_columns=2)
    assert rows.shape == (action.frames, 13)
    np.testing.assert_array_equal(rows[:, :11], action.has)
    np.testing.assert_allclose(rows[:, 11:], action.duration)
    assert human_features(action.has, duration_columns=0).shape == (action.frames, 11)


def test_the_human_gplvm_carries_the_duration_column(small_imfo_model, learning_demos):
    model = small_imfo_model
    assert model.duration_columns == 1 and model.report["duration_columns"] == 1
    assert np.shape(model.hls_model.data_mean) == (12,)
    # its training column is each frame's action duration
    durations = np.concatenate([np.full(a.frames, a.duration) for a in learning_demos.actions])
    column = np.asarray(model.hls_model.data)[:, 11] * model.hls_model.data_std[11] \
        + model.hls_model.data_mean[11]
    np.testing.assert_allclose(column, durations, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["hls", "pca"])
def test_separate_latent_layouts_train_and_report_g_t(learning_demos, layout):
    from imfo_runtime.demos.schema import DemoSet

    subset = DemoSet(learning_demos.actions[::3], dict(learning_demos.meta))
    model = train_imfo(subset, seed=1, num_steps=30, num_inducing=30, rls_latent=layout,
                       inverse_samples=100, inverse_heldout=30)
    assert model.report["rls_latent"] == layout
    assert model.association.reflected == model.report["association_reflected"]
    assert np.linalg.det(model.association.rotation) == pytest.approx(
        -1.0 if model.association.reflected else 1.0)
    # two separately fitted latent spaces only agree up to a residual
    assert model.report["association_residual_rms"] > 1e-6
    assert not np.array_equal(model.hls, model.rls)


def test_importing_the_model_does_not_load_reproduction():
    # one direction only: reproduction imports the model (for types), never the other way round
    code = ("import sys, imfo_runtime.learning.model; "
            "loaded = sorted(m for m in sys.modules "
            "if m.startswith('imfo_runtime.learning.reproduction')); "
            "assert not loaded, loaded")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("name", ["blas", "evaluate", "fit", "kernel", "lbfgs", "model",
                                  "objectives", "project", "toydata", "trainers"])
def test_gplvm_modules_live_only_in_the_gplvm_package(name):
    assert importlib.util.find_spec(f"imfo_runtime.learning.gplvm_{name}") is None
    assert importlib.util.find_spec(f"imfo_runtime.learning.gplvm.{name}") is not None


@pytest.mark.parametrize("name", ["reproduce", "speed_blend"])
def test_reproduction_modules_live_only_in_the_reproduction_package(name):
    assert importlib.util.find_spec(f"imfo_runtime.learning.{name}") is None
    assert importlib.util.find_spec(f"imfo_runtime.learning.reproduction.{name}") is not None


def test_project_human_keeps_recent_projections(small_imfo_model, learning_demos, monkeypatch):
    """A repeated human action is projected once; results equal, copies independent, LRU bound."""
    import dataclasses

    import imfo_runtime.learning.model as model_module

    model = dataclasses.replace(small_imfo_model)  # a fresh memo, not the shared fixture's
    calls = []
    real = model_module.project_trajectory

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(model_module, "project_trajectory", counted)
    real_sector = model_module.sector_latent

    def counted_sector(*args, **kwargs):  # the default (sector) model's one-step projection
        calls.append(1)
        return real_sector(*args, **kwargs)

    monkeypatch.setattr(model_module, "sector_latent", counted_sector)
    first_has, second_has = learning_demos[0].has, learning_demos[1].has
    first = model.project_human(first_has)
    again = model.project_human(first_has.copy())
    assert len(calls) == 1
    np.testing.assert_array_equal(first, again)
    again[:] = 0.0  # the caller's copy: the memo keeps its own
    np.testing.assert_array_equal(model.project_human(first_has), first)
    assert len(calls) == 1
    nudged = first_has.copy()
    nudged[0, 0] += 1e-9  # any change of the input is a new projection
    model.project_human(nudged)
    assert len(calls) == 2
    monkeypatch.setattr(model_module, "PROJECTION_MEMO", 1)
    model.project_human(second_has)
    model.project_human(first_has)
    assert len(calls) == 4  # the bound of one entry dropped first_has
    fresh = dataclasses.replace(model, projection=model.projection._replace(iterations=0))
    fresh.project_human(first_has)
    assert len(calls) == 5  # another projection config: another memo


def test_auto_layout_is_sector_where_the_set_can_be_laid_out_else_joint(learning_demos):
    """The default layout ("auto"): sector on >= 2 speed classes and enough frames, else joint
    (what an explicit "sector" refuses); the report says which and why."""
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import DEFAULT_LATENT, choose_latent

    assert DEFAULT_LATENT == "auto"
    assert choose_latent(learning_demos) == ("sector", "3 speed classes, 3000 frames")
    meta = dict(learning_demos.meta)
    one_speed = DemoSet(tuple(a for a in learning_demos.actions if a.speed == "low"), meta)
    assert choose_latent(one_speed) == ("joint", "speed classes ['low']: sector needs at least 2")
    two = DemoSet((next(a for a in learning_demos.actions if a.speed == "normal"),
                   next(a for a in learning_demos.actions if a.speed == "high")), meta)
    assert {a.speed for a in two.actions} == {"normal", "high"}
    assert choose_latent(two) == ("joint", "200 frames: sector needs at least 300")
    assert choose_latent(learning_demos, trainer="algorithm1")[0] == "joint"
    assert choose_latent(learning_demos, latent_dim=3)[0] == "joint"
    assert choose_latent(learning_demos, duration_columns=0)[0] == "joint"
    model = train_imfo(one_speed, seed=0, num_steps=20, num_inducing=20, inverse_samples=100,
                       inverse_heldout=20)
    assert model.report["rls_latent"] == "joint" and model.sector_layout is None
    assert model.report["rls_latent_auto"] == "speed classes ['low']: sector needs at least 2"
    explicit = train_imfo(one_speed, seed=0, num_steps=20, num_inducing=20, inverse_samples=100,
                          inverse_heldout=20, rls_latent="joint")
    assert "rls_latent_auto" not in explicit.report
