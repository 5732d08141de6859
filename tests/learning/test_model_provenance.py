"""The model knows its data (issue 28, point 5): the training set kept in the model file, the
commands that take it from there, the fingerprint check of a file given instead, old (schema 2)
files, and training that gives one model from files equal to round-off.

Everything trains a tiny model (3 actions of 30 frames, 5 optimiser steps): what is tested is
bookkeeping and determinism, not accuracy.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from imfo_runtime.cli import main
from imfo_runtime.demos import Action, DemoSet, demos_fingerprint, generate_demos, save_demos
from imfo_runtime.errors import InputError
from imfo_runtime.learning import load_model, save_model, train_imfo
from imfo_runtime.learning.model import MODEL_FORMAT, MODEL_SCHEMA_VERSION
from imfo_runtime.learning.serialization import read_archive, write_archive
from imfo_runtime.learning.training_set import TrainingSet

TINY = {"seed": 0, "num_steps": 5, "num_inducing": 10, "inverse_samples": 40,
        "inverse_heldout": 20}
TINY_CLI = ["--steps", "5", "--inducing", "10", "--inverse-samples", "40", "--no-progress"]


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _jiggled(demos: DemoSet, *, seed: int, size: float = 1e-15) -> DemoSet:
    """``demos`` with every position and joint value moved by up to ``size`` (round-off)."""
    rng = np.random.default_rng(seed)

    def jiggle(values: np.ndarray, columns: int) -> np.ndarray:
        moved = np.array(values)
        moved[:, :columns] += rng.uniform(-size, size, (moved.shape[0], columns))
        return moved

    return demos.replace_actions(Action(jiggle(a.has, 9), jiggle(a.ras, 6), a.kind, a.target,
                                        a.speed, a.action_id) for a in demos)


def _differing_values(a: DemoSet, b: DemoSet) -> int:
    return sum(int(np.sum(x.has != y.has) + np.sum(x.ras != y.ras)) for x, y in zip(a, b, strict=True))


@pytest.fixture(scope="module")
def tiny_files(tmp_path_factory):
    """A tiny training set, a held-out action, and ``imfo train --seed 0`` run twice on it."""
    folder = tmp_path_factory.mktemp("provenance")
    train = save_demos(generate_demos(seed=0, per_speed=1, frames=30), folder / "train.npz")
    held = generate_demos(seed=7, per_speed=1, frames=30)
    held_out = save_demos(held.replace_actions(list(held)[:1]), folder / "held.npz")
    models = []
    for name in ("model.npz", "again.npz"):
        out = folder / name
        assert main(["train", "--demos", str(train), "--out", str(out), *TINY_CLI]) == 0
        models.append(out)
    return {"folder": folder, "train": train, "held": held_out, "model": models[0],
            "again": models[1]}


def _evaluate(capsys, *args) -> tuple[int, str, str]:
    status = main(["evaluate", "--seed", "1", "--no-table", "--methods", "replay", "retarget",
                   "--json", *map(str, args)])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_train_twice_gives_the_same_bytes_and_records_the_set(tiny_files):
    from imfo_runtime.demos import load_demos

    assert _sha(tiny_files["model"]) == _sha(tiny_files["again"])
    model = load_model(tiny_files["model"])
    demos = load_demos(tiny_files["train"])
    assert model.training is not None
    assert model.training.path == str(tiny_files["train"])
    assert model.training.fingerprint == demos_fingerprint(demos)
    kept = model.training.demos
    assert kept.action_ids == demos.action_ids
    for mine, theirs in zip(kept, demos, strict=True):
        np.testing.assert_array_equal(mine.has, theirs.has)  # the generator's values: on the grid
        np.testing.assert_array_equal(mine.ras, theirs.ras)
        assert (mine.kind, mine.target, mine.speed) == (theirs.kind, theirs.target, theirs.speed)
    assert dict(kept.meta) == dict(demos.meta)


def test_evaluate_with_only_the_model_equals_the_explicit_path(tiny_files, capsys):
    status, alone, err = _evaluate(capsys, "--model", tiny_files["model"],
                                   "--demos", tiny_files["held"])
    assert status == 0, err
    status, given, err = _evaluate(capsys, "--model", tiny_files["model"],
                                   "--demos", tiny_files["held"],
                                   "--train-demos", tiny_files["train"])
    assert status == 0, err
    alone_report, given_report = json.loads(alone), json.loads(given)
    for report in (alone_report, given_report):
        report.pop("seconds")
    assert alone_report == given_report
    methods = {row["method"] for row in alone_report["generalisation"]}
    assert methods == {"replay", "retarget"}


def test_evaluate_accepts_a_file_equal_to_round_off(tiny_files, capsys):
    from imfo_runtime.demos import load_demos

    noisy = _jiggled(load_demos(tiny_files["train"]), seed=3)
    path = save_demos(noisy, tiny_files["folder"] / "noisy.npz")
    status, _, err = _evaluate(capsys, "--model", tiny_files["model"], "--demos",
                               tiny_files["held"], "--train-demos", path)
    assert status == 0, err


def test_evaluate_refuses_another_set_naming_both_checksums(tiny_files, capsys):
    from imfo_runtime.demos import load_demos

    trained = load_demos(tiny_files["train"])
    # one value moved by 1e-8, above the 1e-9 grid: another training set
    first = trained.actions[0]
    has = np.array(first.has)
    has[10, 6] += 1e-8
    other = trained.replace_actions([Action(has, first.ras, first.kind, first.target, first.speed,
                                            first.action_id), *trained.actions[1:]])
    path = save_demos(other, tiny_files["folder"] / "other.npz")
    status, _, err = _evaluate(capsys, "--model", tiny_files["model"], "--demos",
                               tiny_files["held"], "--train-demos", path)
    assert status == 2 and err.count("\n") == 1
    assert f"--train-demos: {path} is not the model's training set" in err
    assert demos_fingerprint(other) in err and demos_fingerprint(trained) in err
    assert demos_fingerprint(other) != demos_fingerprint(trained)


def _as_schema_2(source: Path, target: Path) -> Path:
    """The model file as a schema-2 writer left it: no ``demos.*`` arrays, no training record."""
    arrays, header = read_archive(source, file_format=MODEL_FORMAT,
                                  schema_version=MODEL_SCHEMA_VERSION)
    meta = {k: v for k, v in header["meta"].items() if k != "training"}
    kept = {k: v for k, v in arrays.items() if not k.startswith("demos.")}
    return write_archive(target, kept, file_format=MODEL_FORMAT, schema_version=2, meta=meta)


def test_an_old_model_file_says_how_to_proceed_and_works_with_the_path(tiny_files, capsys):
    old = _as_schema_2(tiny_files["model"], tiny_files["folder"] / "old.npz")
    assert load_model(old).training is None
    status, _, err = _evaluate(capsys, "--model", old, "--demos", tiny_files["held"])
    assert status == 2 and err.count("\n") == 1
    assert "keeps no training set" in err and "--train-demos FILE" in err
    status, out, err = _evaluate(capsys, "--model", old, "--demos", tiny_files["held"],
                                 "--train-demos", tiny_files["train"])
    assert status == 0, err
    assert {row["method"] for row in json.loads(out)["generalisation"]} == {"replay", "retarget"}


def test_a_record_that_does_not_match_its_arrays_is_refused(tiny_files):
    arrays, header = read_archive(tiny_files["model"], file_format=MODEL_FORMAT,
                                  schema_version=MODEL_SCHEMA_VERSION)
    meta = dict(header["meta"])
    meta["training"] = {**meta["training"], "fingerprint": "0" * 64}
    bad = write_archive(tiny_files["folder"] / "bad.npz", arrays, file_format=MODEL_FORMAT,
                        schema_version=MODEL_SCHEMA_VERSION, meta=meta)
    with pytest.raises(InputError, match="training set's sha256 .* is not the recorded 0{64}"):
        load_model(bad)


def test_reproduce_baseline_takes_the_training_set_from_the_model(tiny_files, capsys):
    from imfo_runtime.demos import load_demos

    action = load_demos(tiny_files["held"]).actions[0]
    common = ["reproduce", "--model", str(tiny_files["model"]), "--demos",
              str(tiny_files["held"]), "--action", str(action.action_id), "--duration", "20",
              "--method", "replay", "--json"]
    # the held-out file is not the training set: before, the baseline took it as one and refused
    assert main(common) == 0
    alone = json.loads(capsys.readouterr().out)
    assert main([*common, "--train-demos", str(tiny_files["train"])]) == 0
    assert json.loads(capsys.readouterr().out) == alone
    assert main([*common, "--train-demos", str(tiny_files["held"])]) == 2
    err = capsys.readouterr().err
    assert "is not the model's training set" in err and err.count("\n") == 1


def test_runtime_wiring_takes_the_demonstrations_from_the_model(tiny_files):
    from imfo_runtime.runtime.wiring import runner_from_model

    runner, info = runner_from_model(model_path=tiny_files["model"], demos_path=None,
                                     executor="builtin")
    assert runner is not None and info["demos"] is None
    old = _as_schema_2(tiny_files["model"], tiny_files["folder"] / "old_wiring.npz")
    with pytest.raises(InputError, match="also give --demos .*keeps none"):
        runner_from_model(model_path=old, demos_path=None, executor="builtin")


def test_sets_equal_to_round_off_train_to_identical_model_bytes(tiny_files, monkeypatch):
    from imfo_runtime.demos import load_demos

    demos = load_demos(tiny_files["train"])
    noisy = _jiggled(demos, seed=11)
    assert _differing_values(demos, noisy) > 1000  # the noise is really there
    folder = tiny_files["folder"]
    first = save_model(train_imfo(demos, **TINY), folder / "plain.npz")
    second = save_model(train_imfo(noisy, **TINY), folder / "noisy_model.npz")
    assert _sha(first) == _sha(second)

    # Without the grid the same round-off moves the fit: the rounding is what makes them one.
    import imfo_runtime.learning.model as model_module

    def unrounded(demos: DemoSet, *, path: str | None = None) -> TrainingSet:
        return TrainingSet(demos_fingerprint(demos), path, demos)

    monkeypatch.setattr(model_module, "training_set_of", unrounded)
    a = train_imfo(demos, **TINY)
    b = train_imfo(noisy, **TINY)
    assert not np.array_equal(np.asarray(a.hls_model.latent), np.asarray(b.hls_model.latent))


class _Handed(Exception):
    """Stops ``imfo scenario`` once it has handed the model and the demonstrations on."""


def test_scenario_takes_the_demonstrations_from_the_model(tiny_files, monkeypatch, tmp_path):
    import imfo_runtime.execution as execution

    handed = {}

    def capture(model, demos):
        handed["demos"] = demos
        raise _Handed

    monkeypatch.setattr(execution, "latent_setup", capture)
    monkeypatch.chdir(tmp_path)  # no data/demos.npz here: only the model's own set can serve
    with pytest.raises(_Handed):
        main(["scenario", "tray", "--reps", "1", "--model", str(tiny_files["model"])])
    kept = load_model(tiny_files["model"]).training
    assert kept is not None
    assert demos_fingerprint(handed["demos"]) == kept.fingerprint
    assert len(handed["demos"]) == 3


def test_workbench_model_source_says_when_the_model_learnt_other_demonstrations(tiny_files):
    from imfo_runtime.demos import load_demos
    from workbench.model_source import ModelSource

    folder = tiny_files["model"].parent
    own = ModelSource(folder, load_demos(tiny_files["train"]), path=tiny_files["model"])
    own.load()
    assert own.origin == "loaded" and "other demonstrations" not in own.status.value
    other = ModelSource(folder, load_demos(tiny_files["held"]), path=tiny_files["model"])
    other.load()
    kept = load_model(tiny_files["model"]).training
    assert kept is not None
    assert "trained on other demonstrations" in other.status.value
    assert kept.fingerprint[:12] in other.status.value


def test_workbench_move_view_takes_the_models_demonstrations(tiny_files):
    from _fixtures_workbench import RecordingVisualizer

    from workbench.move_object import MoveObjectView

    model = load_model(tiny_files["model"])
    view = MoveObjectView(model, visualizers=(RecordingVisualizer(), RecordingVisualizer()))
    assert model.training is not None and view.demos is model.training.demos
    old = load_model(_as_schema_2(tiny_files["model"], tiny_files["folder"] / "old_view.npz"))
    with pytest.raises(ValueError, match="keeps no training set"):
        MoveObjectView(old, visualizers=(RecordingVisualizer(), RecordingVisualizer()))


def test_train_prints_the_kept_set(tiny_files, capsys):
    from imfo_runtime.demos import load_demos

    out = tiny_files["folder"] / "printed.npz"
    assert main(["train", "--demos", str(tiny_files["train"]), "--out", str(out), *TINY_CLI,
                 "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)["training_demos"]
    assert printed == {"path": str(tiny_files["train"]),
                       "sha256": demos_fingerprint(load_demos(tiny_files["train"]))}
    assert _sha(out) == _sha(tiny_files["model"])  # same set, same seed: same bytes again
