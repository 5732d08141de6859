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
    assert verdicts["robot_decoding"]
    assert verdicts["same_path"]
    # blend goes where the object was demonstrated: the follow check fails it, honestly
    assert not verdicts["displaced_follow"]


def test_warp_follows_the_moved_target(small_imfo_model, check_cases, learning_demos):
    verdicts = _verdicts(small_imfo_model, check_cases, learning_demos, method="warp",
                         methods=("warp", "replay"))
    assert verdicts["same_path"] and verdicts["displaced_follow"]


def _durations_rows(ours, theirs):
    return [{"method": method, "set": "durations", "duration_s": d, "path_rms_mm": v}
            for method, values in (("warp", ours), ("retarget", theirs))
            for d, v in zip((4.0, 16.0), values, strict=True)]


def test_speed_shape_passes_only_below_the_time_scaled_human_path():
    def verdict(ours, theirs):
        checks = protocol_checks({"generalisation": _durations_rows(ours, theirs),
                                  "latent": []}, method="warp")
        return next(c for c in checks if c["check"] == "speed_shape")

    assert verdict((10.0, 12.0), (20.0, 14.0))["passed"]
    failed = verdict((16.0, 12.0), (12.0, 14.0))
    assert not failed["passed"] and "retarget (time-scaled) 13.0 mm" in failed["detail"]
    assert not verdict((None, None), (12.0, 14.0))["passed"]


def test_retarget_passes_follow_and_replay_posing_as_the_model_fails(small_imfo_model,
                                                                      check_cases,
                                                                      learning_demos):
    result = evaluate_generalisation(small_imfo_model, check_cases, train_demos=learning_demos,
                                     methods=("replay", "retarget"))
    report = {"generalisation": result["rows"], "latent": result["latent"]}
    replay = {c["check"]: c["passed"] for c in protocol_checks(report, method="replay")}
    retarget = {c["check"]: c["passed"] for c in protocol_checks(report, method="retarget")}
    assert not replay["displaced_follow"] and retarget["displaced_follow"]


def test_the_model_reconstructs_a_moved_action_better_than_copying(small_joint_model, check_cases,
                                                                   learning_demos):
    # latent_reconstruction's 2.5 % gain is inside the seed-to-seed spread of this small model
    # (2 of 6 models, seeds 0-2 on the old and the 1e-9-grid data, miss it by 0.5-3.5 mm of
    # ~160 mm; issue 30): the check keeps its gain, this test asserts only that the latent
    # reconstruction of the 20 cm move beats copying the nearest training action at all, which
    # copied_projection (a tie) and shuffled latents (far worse) fail.
    # The joint layout's: the sector layout (the default since issue 30) fails this, measured on
    # the session model: its one-step projection of the 20 cm move decodes 203.4 mm from the
    # wrist path, copying the nearest training action 164.1 mm (README, issue 30).
    result = evaluate_generalisation(small_joint_model, check_cases, train_demos=learning_demos,
                                     methods=("blend", "replay"))
    worst = max((r for r in result["latent"] if r["set"] == "displaced"),
                key=lambda r: r["displacement_m"])
    assert worst["hls_reconstruction_mm"] < worst["nearest_training_mm"]
    copied = evaluate_generalisation(copied_projection(small_joint_model), check_cases,
                                     train_demos=learning_demos, methods=("blend", "replay"))
    worst_copied = max((r for r in copied["latent"] if r["set"] == "displaced"),
                       key=lambda r: r["displacement_m"])
    assert worst_copied["hls_reconstruction_mm"] >= worst_copied["nearest_training_mm"] - 1e-6


@pytest.mark.parametrize(("breaker", "failing"), [
    (lambda m: shuffled_latents(m, seed=0), ("latent_reconstruction", "robot_decoding")),
    (lambda m: rotated_association(m, degrees=90.0), ("robot_decoding", "same_path")),
    (copied_projection, ("latent_reconstruction",)),
])
def test_broken_models_fail(small_imfo_model, check_cases, learning_demos, breaker, failing):
    # the session model is the sector layout, which fails latent_reconstruction unbroken too
    # (test_the_model_reconstructs_a_moved_action_better_than_copying): that verdict here says
    # nothing about the breakers; robot_decoding and same_path do
    verdicts = _verdicts(breaker(small_imfo_model), check_cases, learning_demos)
    for name in failing:
        assert not verdicts[name], name


def test_a_report_without_the_sets_fails_every_check():
    checks = protocol_checks({"generalisation": [], "latent": []}, method="blend")
    assert [c["passed"] for c in checks] == [False] * 5
    assert "no displaced set" in checks[0]["detail"]
