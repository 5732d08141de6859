"""Speed recognition on prefixes of held-out actions (learning/evaluation/speed_recognition.py)."""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest

from imfo_runtime.demos.labels import label_speed
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import table_one
from imfo_runtime.learning.evaluation.speed_recognition import (
    format_speed_recognition,
    speed_recognition,
)
from imfo_runtime.learning.gplvm import decode_latent

PREFIXES = (0.2, 0.3, 0.5, 1.0)
KNN = ("raw_knn", "raw_knn_wrist_time", "latent")
# the module itself (the package exports its function under the same name)
module = importlib.import_module("imfo_runtime.learning.evaluation.speed_recognition")


@pytest.fixture(scope="module")
def record(small_imfo_model):
    """One held-out set (27 actions) of seed 1 at the default prefixes, on the session model."""
    return speed_recognition(small_imfo_model, seed=1, sets=1, prefixes=PREFIXES)


def test_duration_rule_only_at_the_end_and_exact(record):
    actions = [(entry[s], s) for entry in table_one.novel_actions(seed=1)
               for s in ("low", "normal", "high")]
    expected = sum(label_speed(float(a.has[-1, 10] - a.has[0, 10])) == s for a, s in actions)
    by_prefix = {row["prefix"]: row for row in record["rows"]}
    assert [by_prefix[p]["duration_rule"] for p in PREFIXES[:-1]] == [None] * 3
    assert [by_prefix[p]["latent_with_duration"] for p in PREFIXES[:-1]] == [None] * 3
    assert by_prefix[1.0]["duration_rule"] == {"accuracy": expected / 27, "correct": expected,
                                               "total": 27}
    assert expected == 27  # the held-out durations lie in their speed's band


def test_entries_are_fractions_with_consistent_counts(record):
    assert record["actions"] == 27 and record["prefixes"] == list(PREFIXES)
    for row, credit in zip(record["rows"], record["credit"], strict=True):
        assert row["frames"] == round(row["prefix"] * 100)
        for name in KNN:
            entry = row[name]
            assert entry["total"] == 27 and 0 <= entry["correct"] <= 27
            assert entry["accuracy"] == pytest.approx(entry["correct"] / 27)
            assert 0.0 <= entry["per_frame"] <= 1.0
        baselines = [row[n]["accuracy"] for n in ("duration_rule", "raw_knn", "raw_knn_wrist_time")
                     if row[n] is not None]
        assert credit["prefix"] == row["prefix"]
        assert credit["best_baseline"] == max(baselines)
        assert credit["latent"] == pytest.approx(row["latent"]["accuracy"] - max(baselines))
    last = record["rows"][-1]
    assert last["latent_with_duration"]["total"] == 27
    assert record["credit"][-1]["latent_with_duration"] == pytest.approx(
        last["latent_with_duration"]["accuracy"] - record["credit"][-1]["best_baseline"])
    text = format_speed_recognition(record)
    assert len(text.splitlines()) == 1 + 2 * len(PREFIXES) + 1 and "credit at p=0.20" in text


def test_shuffled_speed_labels_score_worse(small_imfo_model, record):
    rng = np.random.default_rng(0)
    shuffled = dataclasses.replace(small_imfo_model,
                                   train_speeds=rng.permutation(small_imfo_model.train_speeds))
    worse = speed_recognition(shuffled, seed=1, sets=1, prefixes=(0.5,))
    real = record["rows"][PREFIXES.index(0.5)]["latent"]["accuracy"]
    assert worse["rows"][0]["latent"]["accuracy"] < 0.6
    assert real >= worse["rows"][0]["latent"]["accuracy"] + 0.2


def test_train_demos_give_the_same_raw_frames(small_imfo_model, learning_demos, record):
    again = speed_recognition(small_imfo_model, seed=1, sets=1, prefixes=(0.2,),
                              train_demos=learning_demos)
    for name in KNN:
        assert again["rows"][0][name] == record["rows"][0][name]


def test_prefix_model_marginalises_duration_and_keeps_the_decoder(small_imfo_model):
    full = small_imfo_model.hls_model
    prefix = module._prefix_gplvm(small_imfo_model)
    assert np.shape(prefix.data) == (np.shape(full.data)[0], 11)
    points = np.asarray(full.latent)[::97]
    np.testing.assert_allclose(decode_latent(prefix, points)[0], decode_latent(full, points)[0][:, :11],
                               rtol=1e-9, atol=1e-9)


def test_held_out_sets_match_speed_separation(small_imfo_model, monkeypatch):
    seen: dict[str, list[int]] = {"ours": [], "table_one": []}
    real = table_one.novel_actions

    def recorder(name):
        def novel_actions(*, seed, **_):
            seen[name].append(int(seed))
            return real(seed=seed, pairs=(("reach", "cup_1"),))
        return novel_actions

    monkeypatch.setattr(module, "novel_actions", recorder("ours"))
    monkeypatch.setattr(table_one, "novel_actions", recorder("table_one"))
    result = speed_recognition(small_imfo_model, seed=5, sets=3, prefixes=(1.0,))
    assert result["actions"] == 9 and seen["ours"][0] == 5
    assert seen["table_one"] == seen["ours"][1:] and len(set(seen["ours"])) == 3


@pytest.mark.parametrize("kwargs, field", [
    ({"prefixes": (0.0,)}, "prefix"), ({"prefixes": (1.5,)}, "prefix"),
    ({"prefixes": (0.5, float("nan"))}, "prefix"), ({"prefixes": ()}, "prefixes"),
    ({"sets": 0}, "sets"), ({"sets": 1.5}, "sets"), ({"knn_k": 1}, "knn_k"),
])
def test_bad_arguments_raise(small_imfo_model, kwargs, field):
    with pytest.raises(InputError, match=field) as info:
        speed_recognition(small_imfo_model, seed=1, **kwargs)
    assert "\n" not in str(info.value)
