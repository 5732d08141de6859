"""The protocol's checks fail broken models and a baseline posing as the model."""

from __future__ import annotations

import pytest

from imfo_runtime.learning.evaluation import (
    build_heldout_sets,
    copied_projection,
    evaluate_generalisation,
    protocol_checks,
    rotated_association,
    shuffled_latents,
)


@pytest.fixture(scope="module")
def check_cases():
    return list(build_heldout_sets(seed=1, sets=("same", "displaced"), displacements=(0.2,),
                                   directions=4).cases)


def _verdicts(model, cases, demos, method="blend", methods=("blend", "replay")):
    result = evaluate_generalisation(model, cases, train_demos=demos, methods=methods)
    checks = protocol_checks({"generalisation": result["rows"], "latent": result["latent"]},
                             method=method)
    return {c["check"]: c["passed"] for c in checks}


def test_the_model_passes_the_model_checks(small_imfo_model, check_cases, learning_demos):
    verdicts = _verdicts(small_imfo_model, check_cases, learning_demos)
    assert verdicts["latent_reconstruction"] and verdicts["robot_decoding"]
    assert verdicts["same_path"]
    # blend goes where the object was demonstrated: the follow check fails it, honestly
    assert not verdicts["displaced_follow"]


def test_retarget_passes_follow_and_replay_posing_as_the_model_fails(small_imfo_model,
                                                                      check_cases,
                                                                      learning_demos):
    result = evaluate_generalisation(small_imfo_model, check_cases, train_demos=learning_demos,
                                     methods=("replay", "retarget"))
    report = {"generalisation": result["rows"], "latent": result["latent"]}
    replay = {c["check"]: c["passed"] for c in protocol_checks(report, method="replay")}
    retarget = {c["check"]: c["passed"] for c in protocol_checks(report, method="retarget")}
    assert not replay["displaced_follow"] and retarget["displaced_follow"]


@pytest.mark.parametrize(("breaker", "failing"), [
    (lambda m: shuffled_latents(m, seed=0), ("latent_reconstruction", "robot_decoding")),
    (lambda m: rotated_association(m, degrees=90.0), ("robot_decoding", "same_path")),
    (copied_projection, ("latent_reconstruction",)),
])
def test_broken_models_fail(small_imfo_model, check_cases, learning_demos, breaker, failing):
    verdicts = _verdicts(breaker(small_imfo_model), check_cases, learning_demos)
    for name in failing:
        assert not verdicts[name], name


def test_a_report_without_the_sets_fails_every_check():
    checks = protocol_checks({"generalisation": [], "latent": []}, method="blend")
    assert [c["passed"] for c in checks] == [False] * 4
    assert "no displaced set" in checks[0]["detail"]
