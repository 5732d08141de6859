"""The back-constrained GPLVM (issue 30): one-step projection, speed sectors, dynamics prior,
determinism, bad settings refused; and the "bc" layout of the IMFO model end to end."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import (
    BackConstraintConfig,
    back_constraint_latent,
    fit_back_constrained,
    silhouette,
)
from imfo_runtime.learning.gplvm.toydata import toy_has_matrix

TINY = {"centres": 40, "steps": 80, "learning_rate": 0.05}


@pytest.fixture(scope="module")
def toy():
    has = toy_has_matrix(actions_per_speed=3, frames=30, seed=0)  # stacked low, normal, high
    codes = np.repeat([0, 1, 2], 3 * 30)
    ids = np.repeat(np.arange(has.shape[0] // 30), 30)
    # the human features' duration column (as human_features): what tells speeds apart at t = 0
    duration = np.repeat(np.ptp(has[:, 10].reshape(-1, 30), axis=1), 30)
    return np.hstack([has, duration[:, None]]), codes, ids


def _fit(toy, **changes):
    has, codes, ids = toy
    config = BackConstraintConfig(**{**TINY, **changes})
    return fit_back_constrained(has, input_columns=has.shape[1], trajectory_ids=ids,
                                speed_codes=codes, config=config, num_inducing=20, seed=0)


@pytest.fixture(scope="module")
def sectors(toy):
    return _fit(toy)


def test_training_latents_are_the_back_constraint_output(toy, sectors):
    fit, constraint = sectors
    has = toy[0]
    np.testing.assert_allclose(back_constraint_latent(constraint, has),
                               np.asarray(fit.model.latent), atol=1e-10)
    # a new row gets a latent near the training rows it resembles (smooth map, one step)
    nudged = back_constraint_latent(constraint, has[:5] + 1e-4 * np.asarray(fit.model.data_std))
    np.testing.assert_allclose(nudged, np.asarray(fit.model.latent)[:5], atol=1e-2)
    with pytest.raises(InputError, match=r"inputs: shape \(5, 3\) is not \(T, 12\)"):
        back_constraint_latent(constraint, has[:5, :3])


def test_speed_classes_occupy_their_sectors(toy, sectors):
    fit, _ = sectors
    latent = np.asarray(fit.model.latent)
    codes = toy[1]
    for code in range(3):
        mean = latent[codes == code].mean(axis=0)
        angle = np.degrees(np.arctan2(mean[1], mean[0])) % 360
        # inside its own sector: nearer its own direction than the others (120 degrees apart)
        assert abs((angle - 120 * code + 180) % 360 - 180) < 60, (code, angle)
    with_prior = silhouette(latent, codes)
    without, _ = _fit(toy, sector_weight=0.0)
    assert with_prior > 0.5 > silhouette(np.asarray(without.model.latent), codes)


def test_dynamics_prior_smooths_the_trajectories(toy, sectors):
    ids = toy[2]

    def roughness(latent):
        inside = (ids[:-2] == ids[1:-1]) & (ids[2:] == ids[1:-1])
        second = latent[2:] - 2 * latent[1:-1] + latent[:-2]
        return float(np.sum(second[inside] ** 2))

    smooth, _ = _fit(toy, dynamics_weight=1e4)
    assert roughness(np.asarray(smooth.model.latent)) < 0.8 * roughness(
        np.asarray(sectors[0].model.latent))


def test_same_seed_same_numbers_other_seed_other_centres(toy, sectors):
    again, constraint = _fit(toy)
    np.testing.assert_array_equal(np.asarray(again.model.latent),
                                  np.asarray(sectors[0].model.latent))
    has, codes, ids = toy
    _, other = fit_back_constrained(has, input_columns=12, trajectory_ids=ids, speed_codes=codes,
                                    config=BackConstraintConfig(**{**TINY, "steps": 0}),
                                    num_inducing=20, seed=1)
    assert not np.array_equal(other.centres, constraint.centres)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("width", 0.0, "width: value 0.0 is not a number > 0"),
    ("width", -1.0, "width: value -1.0 is not a number > 0"),
    ("width", float("nan"), "width: value nan"),
    ("dynamics_weight", -1e-9, "dynamics_weight: value -1e-09 is not a number >= 0"),
    ("centres", 1, "centres: value 1 is not an integer >= 2"),
])
def test_bad_settings_name_the_field(field, value, message):
    with pytest.raises(InputError, match=message):
        BackConstraintConfig(**{field: value})


def test_bad_fit_inputs(toy):
    has, codes, ids = toy
    config = BackConstraintConfig(**TINY)
    with pytest.raises(InputError, match=r"input_columns: value 13 is not an integer in \[1, 12\]"):
        fit_back_constrained(has, input_columns=13, trajectory_ids=ids, config=config)
    with pytest.raises(InputError, match="trajectory_ids: shape"):
        fit_back_constrained(has, input_columns=12, trajectory_ids=ids[:-1], config=config)
    with pytest.raises(InputError, match="fewer rows than the 300"):
        fit_back_constrained(has[:100], input_columns=12, trajectory_ids=ids[:100])


@pytest.mark.parametrize("args", [["--latent", "bc", "--bc-width", "0"],
                                  ["--latent", "bc", "--dynamics", "-1"]])
def test_cli_refuses_bad_back_constraint_settings(args, tmp_path):
    from _fixtures_learning import refused_train

    line = refused_train(tmp_path, *args)
    assert "--bc-width" in line or "--dynamics" in line, line


def test_cli_refuses_an_unknown_latent(tmp_path):
    from _fixtures_learning import DEMOS_PATH

    result = subprocess.run([sys.executable, "-c", "import sys; from imfo_runtime.cli import main;"
                             " sys.exit(main())", "train", "--demos", str(DEMOS_PATH),
                             "--out", str(tmp_path / "m.npz"), "--latent", "bcx"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "--latent: invalid choice: 'bcx'" in result.stderr


@pytest.fixture(scope="module")
def bc_model(learning_demos):
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import train_imfo

    actions = list(learning_demos.actions)
    chosen = [a for speed in ("low", "normal", "high")
              for a in [b for b in actions if b.speed == speed][:3]]
    demos = DemoSet(tuple(chosen), dict(learning_demos.meta))
    config = BackConstraintConfig(centres=80, steps=30)
    return demos, config, train_imfo(demos, seed=0, rls_latent="bc", back_constraint=config,
                                     num_inducing=30, inverse_samples=100, inverse_heldout=20)


def test_bc_layout_projects_in_one_step_and_round_trips(bc_model, tmp_path):
    from imfo_runtime.learning.model import human_features, load_model, save_model, train_imfo

    demos, config, model = bc_model
    assert model.report["rls_latent"] == "bc" and model.projection.method == "back_constraint"
    assert model.report["back_constraint"]["centres"] == 80
    np.testing.assert_array_equal(model.hls, model.rls)  # the joint layout: one latent space
    action = demos.actions[4]
    features = human_features(action.has, duration_columns=model.duration_columns)
    projected = model.project_human(action.has)
    np.testing.assert_allclose(projected, back_constraint_latent(model.back_constraint, features))
    rows = np.asarray(model.train_action_ids) == action.action_id
    np.testing.assert_allclose(projected, model.hls[rows], atol=1e-8)  # a training action: itself
    path = save_model(model, tmp_path / "bc.npz")
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.back_constraint.weights, model.back_constraint.weights)
    np.testing.assert_array_equal(loaded.project_human(action.has), projected)
    again = train_imfo(demos, seed=0, rls_latent="bc", back_constraint=config, num_inducing=30,
                       inverse_samples=100, inverse_heldout=20)
    assert save_model(again, tmp_path / "again.npz").read_bytes() == path.read_bytes()


def test_back_constraint_projection_needs_a_bc_model(bc_model):
    import dataclasses

    demos, _, model = bc_model
    without = dataclasses.replace(model, back_constraint=None)
    with pytest.raises(InputError, match="needs a model trained with layout bc"):
        without.project_human(np.asarray(demos.actions[0].has) + 1e-9)


@pytest.mark.slow  # ~25 s: the prefix recognition projects 2700 held-out frames by the GP
def test_latent_space_figures_of_a_bc_model(bc_model):
    import dataclasses

    from imfo_runtime.learning.evaluation import latent_space_figures
    from imfo_runtime.learning.gplvm import step_ratios

    demos, _, model = bc_model
    figures = latent_space_figures(model, seed=0, sets=1, timing_actions=3)
    objects = np.asarray([a.target for a in demos.actions for _ in range(a.frames)])
    assert figures["silhouette"]["hls"]["object"] == pytest.approx(silhouette(model.hls, objects))
    ratios = step_ratios(model.rls, np.asarray(model.train_action_ids))
    assert figures["training_steps"]["rls"]["count"] == 9
    assert figures["training_steps"]["rls"]["max"] == pytest.approx(ratios.max())
    assert figures["training_steps"]["rls"]["over_5"] == int(np.sum(ratios > 5))
    assert figures["heldout_steps"]["hls"]["count"] == 27  # one held-out set: 9 pairs x 3 speeds
    assert figures["recognition"]["actions"] == 27
    assert 0 < figures["project_ms_per_100_frames"] < 50  # one RBF expansion per action
    with pytest.raises(InputError, match="timing_actions: value 0"):
        latent_space_figures(model, sets=1, timing_actions=0)
    with pytest.raises(InputError, match="keeps no training set"):
        latent_space_figures(dataclasses.replace(model, training=None), sets=1)
