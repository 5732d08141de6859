"""The sector layout (issue 30): speed classes as rotations of one shared action layout, the
prefix recognised within each sector, one-step projection, determinism, bad settings refused;
and the "sector" layout of the IMFO model end to end."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm import (
    SectorLayoutConfig,
    fit_sector_gplvm,
    sector_latent,
    sector_prefix_costs,
    silhouette,
)
from imfo_runtime.learning.gplvm.sector_layout import (
    layout_inputs,
    sector_layout_from_arrays,
    sector_layout_to_arrays,
    sector_of_duration,
)

TINY = {"centres": 60, "steps": 60, "decoder_inducing": 40, "decoder_steps": 30}


@pytest.fixture(scope="module")
def nine(learning_demos):
    """Three spatial actions of the shipped set, each at the three speeds (fast to fit)."""
    from imfo_runtime.demos.schema import DemoSet

    pairs = (("reach", "cup_1"), ("grasp", "bowl"), ("place", "cup_2"))
    chosen = [next(a for a in learning_demos.actions if (a.kind, a.target, a.speed) == (*p, s))
              for s in ("high", "normal", "low") for p in pairs]
    return DemoSet(tuple(chosen), dict(learning_demos.meta))


def _rows(demos):
    from imfo_runtime.learning.model import human_features

    has = np.concatenate([human_features(a.has, duration_columns=1) for a in demos.actions])
    codes = np.concatenate([np.full(a.frames, ("high", "normal", "low").index(a.speed))
                            for a in demos.actions])
    ids = np.concatenate([np.full(a.frames, a.action_id) for a in demos.actions])
    return np.hstack([has, demos.ras_matrix()]), codes, ids


@pytest.fixture(scope="module")
def fitted(nine):
    y, codes, ids = _rows(nine)
    fit, layout = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                   config=SectorLayoutConfig(**TINY), num_inducing=30, seed=0)
    return y, codes, ids, fit, layout


def _angle(points):
    return np.arctan2(points[:, 1], points[:, 0])


def test_a_sector_is_the_shared_layout_rotated(fitted):
    y, codes, _, fit, layout = fitted
    latent = np.asarray(fit.model.latent)
    np.testing.assert_allclose(sector_latent(layout, y[:, :12]), latent, atol=1e-10)
    frames = y[:100, :12]  # one action: placed in each sector in turn
    placed = [sector_latent(layout, frames, sector=k) for k in range(3)]
    turn = 2 * np.pi / 3
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    # the same frames in the next sector: exactly the same points turned by 2 pi / 3
    np.testing.assert_allclose(placed[0] @ rotation.T, placed[1], atol=1e-12)
    np.testing.assert_allclose(placed[1] @ rotation.T, placed[2], atol=1e-12)
    # every training point lies inside its own sector (within pi / 3 of its direction)
    offset = (_angle(latent) - turn * codes + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(offset)) < np.pi / 3
    assert silhouette(latent, codes) > 0.5


def test_the_same_action_sits_at_the_same_place_in_every_sector(nine, fitted):
    """Each action's versions at the other speeds, rotated back, are nearer it than the other
    actions of their sector are (what the per-class recognition relies on)."""
    _, codes, ids, fit, layout = fitted
    latent = np.asarray(fit.model.latent)
    by_id = {a.action_id: a for a in nine.actions}
    turn = 2 * np.pi / 3
    hits = 0
    for action in nine.actions:
        own = latent[ids == action.action_id]
        k = ("high", "normal", "low").index(action.speed)
        for other in range(3):
            if other == k:
                continue
            back = -turn * (other - k)
            rotation = np.array([[np.cos(back), -np.sin(back)], [np.sin(back), np.cos(back)]])
            candidates = {i: latent[ids == i] @ rotation.T for i in np.unique(ids[codes == other])}
            nearest = min(candidates, key=lambda i: np.mean(np.linalg.norm(
                candidates[i] - own, axis=1)))
            hits += (by_id[nearest].kind, by_id[nearest].target) == (action.kind, action.target)
    assert hits == 18  # 9 actions x 2 other sectors


def test_sector_of_duration_at_the_thresholds(fitted):
    layout = fitted[4]
    np.testing.assert_array_equal(
        sector_of_duration(layout, np.array([0.1, 6.999, 7.0, 13.999, 14.0, 40.0])),
        [0, 0, 1, 1, 2, 2])


def test_a_prefix_is_recognised_in_its_own_sector(nine, fitted):
    y, codes, ids, fit, layout = fitted
    gplvm = fit.model
    rows = np.asarray(gplvm.data)[:, 10:12] * np.asarray(gplvm.data_std)[10:12] + \
        np.asarray(gplvm.data_mean)[10:12]
    durations = np.array([np.mean([a.duration for a in nine.actions if a.speed == s])
                          for s in ("high", "normal", "low")])
    right = 0
    for action in nine.actions:
        costs = sector_prefix_costs(layout, action.has, durations=durations,
                                    train_latent=np.asarray(gplvm.latent),
                                    train_phase=rows[:, 0] / rows[:, 1], train_ids=ids,
                                    train_sectors=codes)
        assert costs.shape == (action.frames, 3)
        assert np.all(np.diff(costs, axis=0) >= 0)  # cumulative: a longer prefix costs more
        right += int(np.argmin(costs[29])) == ("high", "normal", "low").index(action.speed)
    assert right == len(nine.actions)  # training actions: their own sector, from 30 frames
    with pytest.raises(InputError, match=r"durations: shape \(2,\) is not \(3,\)"):
        sector_prefix_costs(layout, nine.actions[0].has, durations=durations[:2],
                            train_latent=np.asarray(gplvm.latent),
                            train_phase=rows[:, 0] / rows[:, 1], train_ids=ids, train_sectors=codes)


def test_same_seed_same_numbers_other_seed_other_centres(fitted):
    y, codes, ids, fit, layout = fitted
    again, same = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                   config=SectorLayoutConfig(**TINY), num_inducing=30, seed=0)
    np.testing.assert_array_equal(np.asarray(again.model.latent), np.asarray(fit.model.latent))
    _, other = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                config=SectorLayoutConfig(**{**TINY, "steps": 0}),
                                num_inducing=30, seed=1)
    assert not np.array_equal(other.constraint.centres, same.constraint.centres)
    back = sector_layout_from_arrays(sector_layout_to_arrays(layout))
    np.testing.assert_array_equal(sector_latent(back, y[:50, :12]), sector_latent(layout, y[:50, :12]))


def test_the_decoder_is_fitted_again_on_the_fixed_latents(fitted):
    """decoder_inducing > 0: the same latents, a decoder with that many inducing points and a
    lower bound than the layout fit's own decoder; 0: the layout fit's decoder as it was."""
    import jax.numpy as jnp

    from imfo_runtime.learning.gplvm.objectives import GPLVMParams, sparse_negative_bound

    y, codes, _, fit, _ = fitted
    plain, _ = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                config=SectorLayoutConfig(**{**TINY, "decoder_inducing": 0}),
                                num_inducing=30, seed=0)
    np.testing.assert_array_equal(np.asarray(plain.model.latent), np.asarray(fit.model.latent))
    assert np.shape(plain.model.inducing) == (30, 2) and np.shape(fit.model.inducing) == (40, 2)
    assert plain.evaluations == TINY["steps"] + 1
    assert fit.evaluations == TINY["steps"] + TINY["decoder_steps"] + 2
    assert fit.loss_history.shape == (fit.evaluations,)

    def bound(model):
        return float(sparse_negative_bound(
            GPLVMParams(model.latent, model.kernel, model.inducing), jnp.asarray(model.data)))

    assert bound(fit.model) < bound(plain.model)
    assert fit.final_loss == pytest.approx(bound(fit.model), rel=1e-6)  # the refit is the last


def test_the_fit_reports_every_chunk_and_runs_exactly_its_steps(fitted, monkeypatch):
    """Progress after every CHUNK_STEPS steps, counted across the layout's and the decoder's fit
    (60 + 30 steps: chunks end at 25, 50, 60, then 85, 90); the last chunk's extra steps change
    nothing: the same model as one chunk of each fit's exact length."""
    import imfo_runtime.learning.gplvm.sector_layout as sector_module

    y, codes, _, fit, _ = fitted
    reports = []

    def callback(steps, loss, *, losses):
        reports.append((steps, len(losses)))
        assert loss == losses[-1]
        return False

    chunked, _ = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                  config=SectorLayoutConfig(**TINY), num_inducing=30, seed=0,
                                  callback=callback)
    assert sector_module.CHUNK_STEPS == 25
    assert reports == [(25, 25), (50, 25), (60, 10), (85, 25), (90, 5)]
    np.testing.assert_array_equal(chunked.loss_history, fit.loss_history)  # callback changes nothing
    monkeypatch.setattr(sector_module, "CHUNK_STEPS", 60)  # the layout's 60 steps in one chunk
    whole, _ = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                config=SectorLayoutConfig(**{**TINY, "decoder_steps": 60}),
                                num_inducing=30, seed=0)
    np.testing.assert_allclose(np.asarray(whole.model.latent), np.asarray(fit.model.latent),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(whole.loss_history[:61], fit.loss_history[:61], rtol=1e-9)


def test_a_stop_ends_the_layout_fit_at_its_chunk_and_skips_the_decoder(fitted):
    y, codes, _, _, _ = fitted
    stopped, _ = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                  config=SectorLayoutConfig(**TINY), num_inducing=30, seed=0,
                                  callback=lambda steps, loss: steps >= 25)
    assert stopped.stopped_early and stopped.steps == 25
    assert stopped.loss_history.shape == (26,) and np.shape(stopped.model.inducing) == (30, 2)
    never, _ = fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                                config=SectorLayoutConfig(**TINY), num_inducing=30, seed=0,
                                stop_requested=lambda: True)
    assert never.stopped_early and never.steps == 0 and never.loss_history.shape == (1,)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("width", 0.0, "width: value 0.0 is not a number > 0"),
    ("width", -1.0, "width: value -1.0 is not a number > 0"),
    ("spread", float("inf"), "spread: value inf is not a number > 0"),
    ("radius", True, "radius: value True is not a number > 0"),
    ("centres", 1, "centres: value 1 is not an integer >= 2"),
    ("steps", -1, "steps: value -1 is not an integer >= 0"),
    ("decoder_inducing", -1, "decoder_inducing: value -1 is not an integer >= 0"),
    ("decoder_inducing", 2.5, "decoder_inducing: value 2.5 is not an integer >= 0"),
    ("decoder_steps", 0, "decoder_steps: value 0 is not an integer >= 1"),
])
def test_bad_settings_name_the_field(field, value, message):
    with pytest.raises(InputError, match=message):
        SectorLayoutConfig(**{field: value})


def test_bad_fit_inputs(fitted):
    y, codes, _, _, layout = fitted
    config = SectorLayoutConfig(**TINY)
    with pytest.raises(InputError, match=r"boundaries: \[14.0, 7.0\] are not 2 increasing"):
        fit_sector_gplvm(y, sector_codes=codes, boundaries=np.array([14.0, 7.0]), config=config)
    with pytest.raises(InputError, match="sector_codes: shape"):
        fit_sector_gplvm(y, sector_codes=codes[:-1], boundaries=np.array([7.0, 14.0]),
                         config=config)
    with pytest.raises(InputError, match=r"not \(N >= 60, >= 12\)"):
        fit_sector_gplvm(y[:, :11], sector_codes=codes, boundaries=np.array([7.0, 14.0]),
                         config=config)
    with pytest.raises(InputError, match=r"sector: value 3 is not an integer in \[0, 3\)"):
        sector_latent(layout, y[:5, :12], sector=3)
    with pytest.raises(InputError, match="duration: not a finite duration > 0 s"):
        layout_inputs(y[:5, :11], duration=0.0)


@pytest.mark.parametrize(("args", "word"), [
    (["--latent", "sector", "--bc-width", "0"], "--bc-width"),
    (["--latent", "sector", "--bc-width", "-2"], "--bc-width"),
    (["--latent", "joint", "--bc-width", "2"], "--bc-width"),
    (["--latent", "sector", "--dynamics", "1"], "--dynamics"),
])
def test_cli_refuses_bad_sector_settings(args, word, tmp_path):
    from _fixtures_learning import refused_train

    assert word in refused_train(tmp_path, *args)


@pytest.fixture(scope="module")
def sector_model(nine):
    from imfo_runtime.learning.model import train_imfo

    config = SectorLayoutConfig(**TINY)
    return config, train_imfo(nine, seed=0, rls_latent="sector", sector_layout=config,
                              num_inducing=30, inverse_samples=100, inverse_heldout=20)


def test_sector_layout_projects_in_one_step_and_round_trips(nine, sector_model, tmp_path):
    from imfo_runtime.learning.model import human_features, load_model, save_model, train_imfo

    config, model = sector_model
    assert model.report["rls_latent"] == "sector" and model.projection.method == "sector"
    assert model.report["sector_layout"]["centres"] == 60
    np.testing.assert_array_equal(model.hls, model.rls)
    action = nine.actions[4]
    projected = model.project_human(action.has)
    features = human_features(action.has, duration_columns=1)
    np.testing.assert_allclose(projected, sector_latent(model.sector_layout, features))
    rows = np.asarray(model.train_action_ids) == action.action_id
    np.testing.assert_allclose(projected, model.hls[rows], atol=1e-8)  # a training action: itself
    path = save_model(model, tmp_path / "sector.npz")
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.project_human(action.has), projected)
    reports = []  # the workbench's live curve: every chunk of the layout's and decoder's fit
    again = train_imfo(nine, seed=0, rls_latent="sector", sector_layout=config, num_inducing=30,
                       inverse_samples=100, inverse_heldout=20,
                       callback=lambda stage, steps, total, loss: reports.append(
                           (stage, steps, total)))
    assert reports == [("joint", s, 90) for s in (25, 50, 60, 85, 90)]
    assert save_model(again, tmp_path / "again.npz").read_bytes() == path.read_bytes()


def test_a_stop_ends_a_sector_training_at_its_chunk(nine):
    """The workbench's Stop reaches inside the sector fit: the model is the one of the steps
    done, marked stopped, without the decoder's fit."""
    from imfo_runtime.learning.model import train_imfo

    reports = []
    model = train_imfo(nine, seed=0, rls_latent="sector", sector_layout=SectorLayoutConfig(**TINY),
                       num_inducing=30, inverse_samples=100, inverse_heldout=20,
                       callback=lambda stage, steps, total, loss: reports.append(steps) or True)
    assert reports == [25]
    assert model.report["stopped_early"] is True and np.shape(model.rls_model.inducing) == (30, 2)


def test_sector_layout_refuses_what_it_cannot_hold(nine, sector_model):
    import dataclasses

    from imfo_runtime.learning.model import train_imfo

    _, model = sector_model
    with pytest.raises(InputError, match="needs a model trained with layout sector"):
        dataclasses.replace(model, sector_layout=None).project_human(
            np.asarray(nine.actions[0].has) + 1e-9)
    with pytest.raises(InputError, match="layout sector needs latent_dim 2"):
        train_imfo(nine, rls_latent="sector", latent_dim=3)
    with pytest.raises(InputError, match="'algorithm1' has no back-constrained form"):
        train_imfo(nine, rls_latent="sector", trainer="algorithm1")
    from imfo_runtime.demos.schema import DemoSet

    one_speed = DemoSet(tuple(a for a in nine.actions if a.speed == "high"), dict(nine.meta))
    with pytest.raises(InputError, match=r"speed classes \['high'\]; layout sector needs at least 2"):
        train_imfo(one_speed, rls_latent="sector")


def test_prefix_recognition_of_a_sector_model_decides_per_prefix(sector_model):
    """speed_recognition's "latent" entry of a sector model is the within-sector search's
    decision on each whole prefix (not a vote of frames)."""
    from imfo_runtime.learning.evaluation import speed_recognition
    from imfo_runtime.learning.evaluation.table_one import novel_actions

    _, model = sector_model
    record = speed_recognition(model, seed=0, sets=1, prefixes=(0.3,))
    entry = record["rows"][0]["latent"]
    order = ["high", "normal", "low"]
    gplvm = model.hls_model
    rows = np.asarray(gplvm.data)[:, 10:12] * np.asarray(gplvm.data_std)[10:12] + \
        np.asarray(gplvm.data_mean)[10:12]
    expected = 0
    for group in novel_actions(seed=0):
        for speed in ("low", "normal", "high"):
            costs = sector_prefix_costs(
                model.sector_layout, group[speed].has,
                durations=np.array([model.durations[s][0] for s in order]),
                train_latent=model.hls, train_phase=rows[:, 0] / rows[:, 1],
                train_ids=np.asarray(model.train_action_ids),
                train_sectors=np.array([order.index(s) for s in model.train_speeds]))
            expected += order[int(np.argmin(costs[29]))] == speed
    assert entry["total"] == 27 and entry["correct"] == expected
    assert expected > 27 / 3 + 3  # well above chance with three spatial actions trained


def test_recognition_rotates_the_query_into_each_sector(nine, sector_model):
    """recognise() time-modulates the query to each class's duration: with the sector layout
    that is the same path rotated into the class's sector, and each class's pick is the query's
    own spatial action (the demonstrations a reproduction takes its speed shapes from)."""
    from imfo_runtime.learning.reproduction import demonstration_bank, recognise
    from imfo_runtime.learning.reproduction.timing import time_modulate

    _, model = sector_model
    query = nine.actions[1]  # grasp bowl, high
    found = recognise(model, time_modulate(query.has, 8.0))
    order = sorted(model.durations, key=lambda name: model.durations[name][0])
    paths = [found.hls[name] for name in order]
    for first, second in zip(paths, paths[1:], strict=False):
        turn = np.arctan2(second[:, 1], second[:, 0]) - np.arctan2(first[:, 1], first[:, 0])
        np.testing.assert_allclose((turn + np.pi) % (2 * np.pi) - np.pi, 2 * np.pi / 3,
                                   atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(second, axis=1), np.linalg.norm(first, axis=1),
                                   atol=1e-9)
    bank = demonstration_bank(model, frames=query.frames)
    picked = {int(i) for i in bank.action_ids[found.rows]}
    own = {a.action_id for a in nine.actions if (a.kind, a.target) == (query.kind, query.target)}
    assert picked == own


def test_latent_space_figures_of_a_sector_model(nine, sector_model):
    from imfo_runtime.learning.evaluation import format_latent_space_figures, latent_space_figures

    _, model = sector_model
    figures = latent_space_figures(model, seed=0, sets=1, timing_actions=3)
    speeds = np.asarray(model.train_speeds)
    pairs = np.asarray([f"{a.kind}/{a.target}" for a in nine.actions for _ in range(a.frames)])
    within = np.mean([silhouette(model.hls[speeds == s], pairs[speeds == s])
                      for s in ("low", "normal", "high")])
    assert figures["silhouette_within_speed"]["hls"]["kind_object"] == pytest.approx(within)
    assert figures["silhouette"]["rls"]["speed"] == pytest.approx(silhouette(model.rls, speeds))
    assert figures["heldout_steps"]["hls"]["count"] == 27
    assert 0 < figures["project_ms_per_100_frames"] < 50  # one RBF expansion and a rotation
    table = format_latent_space_figures({"sector": figures})
    assert f"{within:+.3f}" in table
    # the no-learning baseline is the GPLVMs' own training rows, not their latents
    rows = np.asarray(model.hls_model.data)
    data_within = np.mean([silhouette(rows[speeds == s], pairs[speeds == s])
                           for s in ("low", "normal", "high")])
    baseline = figures["silhouette_data"]
    assert baseline["has"]["kind_object_in_speed"] == pytest.approx(data_within)
    assert baseline["ras"]["speed"] == pytest.approx(
        silhouette(np.asarray(model.rls_model.data), speeds))
    assert abs(baseline["has"]["speed"] - figures["silhouette"]["hls"]["speed"]) > 0.1
    assert "HAS rows kind/obj in speed" in table and f"{data_within:+.3f}" in table
