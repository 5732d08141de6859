"""Fig. 5's claims measured in notebook 02 (issue 30): `LatentFiguresView` and its rows."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from workbench.latent_figures import (
    CONTINUITY_LIMIT,
    SPEED_SILHOUETTE_TARGET,
    LatentFiguresView,
    latent_figure_rows,
)


def _record(*, speed=0.5, worst=5.0, over=0, latent=0.75, raw=0.74):
    spaces = ("hls", "rls")
    return {
        "silhouette": {s: {"speed": speed, "kind": 0.1, "object": 0.4, "kind_object": 0.2}
                       for s in spaces},
        "training_steps": {s: {"max": worst, "over_5": over} for s in spaces},
        "heldout_steps": {s: {"max": 2.0, "over_5": 0} for s in spaces},
        "recognition": {"prefix": 0.3, "actions": 27, "latent": latent,
                        "raw_knn_wrist_time": raw},
        "project_ms_per_100_frames": 3.21,
    }


def _holds(rows):
    return {row["figure"].split(" (")[0]: row["holds"] for row in rows}


def test_each_claim_holds_at_its_limit_and_fails_just_past_it():
    at = _holds(latent_figure_rows(_record(speed=SPEED_SILHOUETTE_TARGET, worst=CONTINUITY_LIMIT)))
    assert at["silhouette by speed"] is True
    assert at["largest step / median step, training"] is True
    assert at["speed recognised from a 30% prefix"] is True  # 0.75 > 0.74
    assert at["silhouette by kind"] == ""  # describes, claims nothing
    past = _holds(latent_figure_rows(_record(speed=0.499, worst=5.01, over=1, latent=0.74)))
    assert past["silhouette by speed"] is False
    assert past["largest step / median step, training"] is False
    assert past["training trajectories over 5x"] is False
    assert past["speed recognised from a 30% prefix"] is False  # a tie with the k-NN loses


def test_the_view_measures_the_model_shows_failures_and_goes_stale_with_a_new_model():
    calls = []

    def measure(model, *, seed, sets):
        calls.append((model, seed, sets))
        return _record(speed=-0.014)

    view = LatentFiguresView(sets=2, seed=3, measure=measure)
    assert view.button.disabled and view.measure() is None
    assert "model: none yet" in view.message.text
    first = SimpleNamespace(name="first")
    view.set_model(first)
    assert not view.button.disabled and not view.stale.stale  # nothing measured yet
    record = view.measure()
    assert calls == [(first, 3, 2)] and record["silhouette"]["hls"]["speed"] == -0.014
    assert "1 of 6 claims fail on this model" == view.status.value
    assert "<b style='color:#b00'>fails</b>" in view.table.value and "54 held-out" in \
        view.table.value
    assert "latent_space_figures.csv" in view.downloads.value
    assert json.loads(json.dumps(view.rows))[0]["HLS"] == -0.014
    view.set_model(SimpleNamespace(name="second"))
    assert view.stale.stale and "the model changed" in view.stale.reason


def test_a_model_without_its_training_set_is_one_line_and_bad_sets_refused():
    from imfo_runtime.errors import InputError

    def refuse(model, *, seed, sets):
        raise InputError("model: keeps no training set (schema 2); train it again")

    view = LatentFiguresView(SimpleNamespace(), measure=refuse)
    assert view.measure() is None
    assert view.message.text == "model: keeps no training set (schema 2); train it again"
    with pytest.raises(ValueError, match=r"^sets: value 0 is not an integer >= 1$"):
        LatentFiguresView(sets=0)


def test_it_measures_a_real_model(small_imfo_model):
    view = LatentFiguresView(small_imfo_model)
    record = view.measure()
    assert record is not None and len(view.rows) == 12
    assert view.rows[0]["HLS"] == round(record["silhouette"]["hls"]["speed"], 3)
    within, data = view.rows[4], view.rows[5]  # the latent space beside its own data rows
    assert within["RLS"] == round(record["silhouette_within_speed"]["rls"]["kind_object"], 3)
    assert data["HLS"] == round(record["silhouette_data"]["has"]["kind_object_in_speed"], 3)
    assert "data rows" in data["figure"] and data["holds"] == ""
