"""Eqs. 2-5 (E_HLS, E_RLS, E_EF, E_t) and the Table I protocol's sanity checks."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.learning.metrics import (
    PAPER_TABLE_I,
    cluster_covariances,
    end_effector_error,
    end_effector_rms,
    latent_consistency_error,
    latent_rms_mahalanobis,
    mahalanobis_squared,
    summarise,
    timing_abs_errors,
    timing_error,
)


def test_latent_error_is_zero_for_identical_trajectories():
    traj = np.random.default_rng(0).normal(size=(1, 20, 2)).repeat(5, axis=0)
    np.testing.assert_allclose(latent_consistency_error(traj, np.eye(2)), np.zeros(5), atol=1e-24)


def test_latent_error_known_value():
    base = np.zeros((2, 10, 2))
    base[0, :, 0], base[1, :, 0] = 0.3, -0.3  # mean is 0; each point 0.3 away along x
    covariance = np.diag([0.09, 4.0])  # x std 0.3: each point is 1 Mahalanobis unit away
    np.testing.assert_allclose(latent_consistency_error(base, covariance), [50.0, 50.0])


@settings(max_examples=30, deadline=None)
@given(scale=st.floats(0.01, 100.0), seed=st.integers(0, 1000))
def test_mahalanobis_is_invariant_to_rescaling_the_space(scale, seed):
    rng = np.random.default_rng(seed)
    traj = rng.normal(size=(6, 15, 2))
    cov = np.cov(rng.normal(size=(200, 2)), rowvar=False)
    np.testing.assert_allclose(latent_consistency_error(scale * traj, scale**2 * cov),
                               latent_consistency_error(traj, cov), rtol=1e-9)


def test_mahalanobis_matches_explicit_formula():
    rng = np.random.default_rng(2)
    diff = rng.normal(size=(7, 2))
    cov = np.array([[2.0, 0.3], [0.3, 0.5]])
    expected = np.einsum("ij,jk,ik->i", diff, np.linalg.inv(cov), diff)
    np.testing.assert_allclose(mahalanobis_squared(diff, cov), expected)


def test_cluster_covariances_per_speed():
    rng = np.random.default_rng(4)
    latent = np.r_[rng.normal(0, 1, (100, 2)), rng.normal(5, 0.1, (100, 2))]
    speeds = np.array(["low"] * 100 + ["high"] * 100)
    covs = cluster_covariances(latent, speeds)
    np.testing.assert_allclose(covs["low"], np.cov(latent[:100], rowvar=False), rtol=1e-6)
    assert covs["high"][0, 0] < 0.05
    with pytest.raises(InputError, match="at least 3"):
        cluster_covariances(latent[:2], speeds[:2])


def test_end_effector_and_timing_known_values():
    human = np.zeros((2, 4, 3))
    robot = human.copy()
    robot[..., 2] = 0.1  # 10 cm everywhere: squared 0.01
    np.testing.assert_allclose(end_effector_error(human, robot, spread=0.04), [25.0, 25.0])
    np.testing.assert_allclose(timing_error(np.array([10.0, 5.0]), np.array([11.0, 5.0])),
                               [1.0, 0.0])
    with pytest.raises(InputError, match="spread"):
        end_effector_error(human, robot, spread=0.0)
    with pytest.raises(InputError, match="durations"):
        timing_error(np.array([0.0]), np.array([1.0]))


def test_end_effector_rms_is_the_hand_computed_rms_distance():
    human = np.zeros((1, 4, 3))
    robot = human.copy()
    robot[0, :2, 0] = 0.03  # 3 cm on two frames
    robot[0, 2:, 1] = 0.04  # 4 cm on the other two
    expected = np.sqrt((0.03**2 + 0.03**2 + 0.04**2 + 0.04**2) / 4)  # 35.36 mm
    assert end_effector_rms(human, robot) == pytest.approx(expected, rel=1e-12)
    squared = end_effector_error(human, robot, spread=0.05)
    # unsquaring the cell: sqrt(E_EF / 100 * spread) is the RMS distance
    assert np.sqrt(squared.mean() / 100 * 0.05) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(InputError, match=r"must both be \(M, T, 3\)"):
        end_effector_rms(human, robot[..., :2])


def test_latent_rms_mahalanobis_unsquares_the_latent_error():
    base = np.zeros((2, 10, 2))
    base[0, :, 0], base[1, :, 0] = 0.3, -0.3
    covariance = np.diag([0.09, 4.0])  # every point one cluster sd from the mean trajectory
    assert latent_rms_mahalanobis(base, covariance) == pytest.approx(1.0)
    value = latent_consistency_error(base, covariance).mean()
    assert np.sqrt(2 * value / 100) == pytest.approx(latent_rms_mahalanobis(base, covariance))
    with pytest.raises(InputError, match=r"is not \(M, T, q\)"):
        latent_rms_mahalanobis(base[0], covariance)


def test_timing_abs_errors_of_a_single_action_unsquare_e_t():
    human, robot = np.array([10.0]), np.array([11.5])
    rel, diff = timing_abs_errors(human, robot)
    np.testing.assert_allclose(rel, [15.0])
    np.testing.assert_allclose(diff, [1.5])
    e_t = timing_error(human, robot)
    np.testing.assert_allclose(e_t, 100 * 0.15**2)  # E_t % = 100 * rel^2
    np.testing.assert_allclose(np.sqrt(e_t / 100) * 100, rel)  # sqrt(E_t / 100) = |rel|
    with pytest.raises(InputError, match="durations"):
        timing_abs_errors(np.array([0.0]), np.array([1.0]))


def test_physical_pools_the_actions_of_a_speed():
    from imfo_runtime.learning.evaluation import table_one

    speeds = ("low", "normal", "high")
    model = types.SimpleNamespace(hand_spread=0.04)
    human = np.zeros((2, 5, 3))
    near, far = human.copy(), human.copy()
    near[..., 2], far[..., 2] = 0.01, 0.03  # two actions: 1 cm and 3 cm everywhere
    paths = {s: [(human, near), (human, far)] for s in speeds}
    latent = {m: {s: [1.0, 3.0] for s in speeds} for m in ("E_HLS", "E_RLS")}
    human_s = {s: np.array([10.0, 10.0, 5.0, 5.0]) for s in speeds}
    robot_s = {s: np.array([11.0, 9.0, 5.5, 5.0]) for s in speeds}
    result = table_one._physical(model, latent, paths, human_s, robot_s)
    ef = result["E_EF"]["N"]
    assert ef["rms_mm"] == pytest.approx(1000 * np.sqrt((0.01**2 + 0.03**2) / 2))  # 22.4, not 20
    assert ef["rms_percent_of_spread"] == pytest.approx(ef["rms_mm"] / 1000 / 0.2 * 100)
    assert result["E_HLS"]["L"]["rms_mahalanobis"] == pytest.approx(np.sqrt(5.0))
    t = result["E_t"]["H"]
    assert t["mean_abs_rel_percent"] == pytest.approx((10 + 10 + 10 + 0) / 4)
    assert t["mean_abs_s"] == pytest.approx((1 + 1 + 0.5 + 0) / 4)
    assert t["rms_rel_percent"] == pytest.approx(np.sqrt(300 / 4))
    assert t["mean_human_s"] == pytest.approx(7.5)


def test_summarise_and_paper_table():
    s = summarise(np.array([1.0, 3.0]))
    assert s.to_dict() == {"mean": 2.0, "std": 1.0}
    assert PAPER_TABLE_I["E_RLS"]["H"]["mean"] == 5.1
    with pytest.raises(InputError, match="no metric values"):
        summarise(np.array([]))


# ---- the protocol on the session model (small M, two actions) ---------------------------------

_PAIRS = (("grasp", "cup_2"), ("place", "cup_1"))


@pytest.fixture(scope="module")
def small_record(small_imfo_model):
    from imfo_runtime.learning.evaluation import evaluate_model

    return evaluate_model(small_imfo_model, seed=11, M=3, pairs=_PAIRS)


def test_table_record_shape(small_record):
    for metric in ("E_HLS", "E_RLS", "E_EF", "E_t"):
        for key in ("L", "N", "H"):
            cell = small_record[metric][key]
            assert set(cell) == {"mean", "std"} and cell["mean"] >= 0 and cell["std"] >= 0
    assert 0.0 <= small_record["speed_accuracy"] <= 1.0
    assert small_record["details"]["M"] == 3
    for part in ("normaliser", "physical"):
        assert set(small_record[part]) == {"E_HLS", "E_RLS", "E_EF", "E_t"}
    for entry in small_record["normaliser"].values():
        assert set(entry) == {"text", "short", "unit", "value"}
        assert set(entry["value"]) == {"L", "N", "H"}
    for metric, keys in (("E_HLS", {"rms_mahalanobis"}), ("E_RLS", {"rms_mahalanobis"}),
                         ("E_EF", {"rms_mm", "rms_percent_of_spread"}),
                         ("E_t", {"mean_abs_rel_percent", "rms_rel_percent", "mean_abs_s",
                                  "mean_human_s"})):
        for key in ("L", "N", "H"):
            assert set(small_record["physical"][metric][key]) == keys


def test_normalisers_are_the_ones_divided_by(small_imfo_model, small_record):
    norm = small_record["normaliser"]
    q = small_imfo_model.hls.shape[1]
    for key in ("L", "N", "H"):
        assert norm["E_EF"]["value"][key] == small_imfo_model.hand_spread
        assert norm["E_HLS"]["value"][key] == norm["E_RLS"]["value"][key] == q
        human_s = small_record["physical"]["E_t"][key]["mean_human_s"]
        # mean of t^2 >= (mean t)^2, and the human durations are 4-19 s
        assert human_s**2 <= norm["E_t"]["value"][key] + 1e-9 and 16 < norm["E_t"]["value"][key] < 361
    assert norm["E_EF"]["unit"] == "m^2" and norm["E_t"]["unit"] == "s^2"
    assert "total variance of the training hand positions" in norm["E_EF"]["text"]


def test_physical_figures_unsquare_the_cells(small_imfo_model, small_record):
    spread = small_imfo_model.hand_spread
    q = small_imfo_model.hls.shape[1]
    phys = small_record["physical"]
    for key in ("L", "N", "H"):
        ef = small_record["E_EF"][key]["mean"]
        assert phys["E_EF"][key]["rms_mm"] == pytest.approx(1000 * np.sqrt(ef / 100 * spread))
        assert phys["E_EF"][key]["rms_percent_of_spread"] == pytest.approx(np.sqrt(ef / 100) * 100)
        assert small_record["details"]["E_EF_rms_mm"][key] == phys["E_EF"][key]["rms_mm"]
        e_t = small_record["E_t"][key]["mean"]
        t = phys["E_t"][key]
        assert t["rms_rel_percent"] == pytest.approx(np.sqrt(e_t / 100) * 100)
        assert t["mean_abs_rel_percent"] <= t["rms_rel_percent"] + 1e-9
        # |t_H - t_R| = |rel| * t_H, human durations under 20 s
        assert 0 <= t["mean_abs_s"] <= t["mean_abs_rel_percent"] / 100 * 20
        for metric in ("E_HLS", "E_RLS"):
            e = small_record[metric][key]["mean"]
            assert phys[metric][key]["rms_mahalanobis"] == pytest.approx(np.sqrt(q * e / 100))


def test_format_table_states_what_is_not_comparable(small_record):
    from imfo_runtime.learning.evaluation import format_table

    text = format_table(small_record)
    assert "half" not in text
    assert "not comparable" in text and "training actions" in text
    assert "hand var" in text and "mm RMS" in text and "q = 2" in text and "s mean" in text
    assert "paper mean" in text and "E_RLS  H" in text and "5.1 +/- 0.2" in text
    assert "speed accuracy" in text
    # a record from before the normaliser / physical fields still prints
    old = {m: small_record[m] for m in ("E_HLS", "E_RLS", "E_EF", "E_t")}
    old["speed_accuracy"] = 1.0
    assert "not comparable" in format_table(old)


def test_unperturbed_reproduction_scores_near_zero(small_imfo_model):
    from imfo_runtime.learning.evaluation import evaluate_model

    record = evaluate_model(small_imfo_model, seed=11, M=2, pairs=_PAIRS[:1],
                            perturbation_rms=0.0)
    for metric in ("E_HLS", "E_RLS"):
        for key in ("L", "N", "H"):
            assert record[metric][key]["mean"] == pytest.approx(0.0, abs=1e-9)
    for key in ("L", "N", "H"):
        assert record["E_EF"][key]["mean"] < 3.0
        assert record["E_t"][key]["mean"] < 3.0


def test_wrong_rotation_gives_a_large_error(small_imfo_model, small_record):
    from imfo_runtime.learning.evaluation import evaluate_model

    assoc = small_imfo_model.association
    turned = assoc._replace(rotation=np.array([[0.0, -1.0], [1.0, 0.0]]) @ assoc.rotation)
    broken = dataclasses.replace(small_imfo_model, association=turned)
    # blend: its joints come through the latent spaces (warp's follow the human's own path, so
    # its E_EF cannot see a broken G_T; the protocol's checks do: docs/metrics.md)
    record = evaluate_model(broken, seed=11, M=2, pairs=_PAIRS[:1], shaping="blend")
    worst = max(record["E_EF"][k]["mean"] for k in ("L", "N", "H"))
    assert worst >= 30.0
    plain = evaluate_model(small_imfo_model, seed=11, M=2, pairs=_PAIRS[:1], shaping="blend")
    assert worst > 10 * max(plain["E_EF"][k]["mean"] for k in ("L", "N", "H"))


def test_shuffled_latents_give_a_large_error(small_joint_model):
    from imfo_runtime.learning.evaluation import evaluate_model

    # the joint layout's projection refines on the human GPLVM's latents, so permuting them
    # breaks it; the sector layout (the default) projects through its back-constraint and
    # never reads them (its shuffled-latents losses: bench/correspondence.py, README)
    model = small_joint_model
    order = np.random.default_rng(0).permutation(len(model.hls))
    hls_model = model.hls_model._replace(latent=model.hls_model.latent[order])
    broken = dataclasses.replace(model, hls_model=hls_model)
    record = evaluate_model(broken, seed=11, M=2, pairs=_PAIRS[:1], shaping="blend")
    assert max(record["E_EF"][k]["mean"] for k in ("L", "N", "H")) >= 30.0


def test_speed_separation_counts_every_held_out_action(small_imfo_model):
    from imfo_runtime.learning.evaluation import speed_separation

    result = speed_separation(small_imfo_model, seed=11, sets=2, pairs=_PAIRS)
    assert result["actions"] == 2 * 3 * len(_PAIRS)
    assert result["frames"] == 100 * result["actions"]
    assert sum(sum(row.values()) for row in result["confusion"].values()) == result["actions"]
    assert len(result["missed"]) == round((1 - result["per_action"]) * result["actions"])
    # the duration column puts every frame among its own speed, even a small model's
    assert result["per_action"] >= 0.9 and result["per_frame"] >= 0.9


def test_speed_separation_of_shuffled_labels_is_near_chance(small_imfo_model):
    from imfo_runtime.learning.evaluation import speed_separation

    speeds = np.random.default_rng(0).permutation(small_imfo_model.train_speeds)
    broken = dataclasses.replace(small_imfo_model, train_speeds=speeds)
    result = speed_separation(broken, seed=11, sets=1, pairs=_PAIRS)
    assert result["per_frame"] < 0.6


def test_speed_separation_refuses_bad_sets(small_imfo_model):
    from imfo_runtime.learning.evaluation import speed_separation

    with pytest.raises(InputError, match="sets: value 0 is not an integer >= 1"):
        speed_separation(small_imfo_model, seed=1, sets=0)


# ---- Table I cells on a hand-built case (stand-in model and reproductions) ---------------------

_CENTRES = {"low": (0.0, 0.0), "normal": (10.0, 0.0), "high": (20.0, 0.0)}
_SIGNS = (1.0, -1.0, 0.0)  # the M = 3 copies: +d, -d and 0 around their mean (0)
_EF_OFFSET_M = (0.01, 0.02, 0.0)  # grip above the hand: E_EF = 100 * off^2 / 0.01 = 1, 4, 0 %
_ROBOT_S = (11.0, 9.0, 10.0)  # human 10 s: E_t = 100 * 0.1^2 = 1, 1, 0 %
# per held-out action: its speed, the HLS offset a (x) and the RLS offset b (y) of the copies
_HELD_OUT = (("low", 0.4, 0.2), ("low", 0.2, 0.6), ("high", 0.8, 0.2))


def _hand_built_record(monkeypatch, M=3):
    """evaluate_model on three held-out actions with reproductions built by hand.

    Each speed's training cluster is the square (+-1, +-1) around its centre, so S = 4/3 I and a
    latent offset d has squared Mahalanobis norm 3 d^2 / 4: a copy at +-a scores
    100 * (3 a^2 / 4) / q = 37.5 a^2 % (q = 2), the copy at the mean 0.
    """
    from imfo_runtime.learning.evaluation import table_one
    from imfo_runtime.learning.model import IMFOModel
    from imfo_runtime.learning.reproduction import Reproduction

    square = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
    speeds = ("low", "normal", "high")
    points = np.concatenate([square + _CENTRES[s] for s in speeds])

    class StandIn(IMFOModel):  # an IMFOModel for the type checks, none of its fitted parts
        hls = rls = points

        def __init__(self):
            for name, value in (("train_speeds", np.repeat(speeds, 4)), ("hand_spread", 0.01),
                                ("inverse", types.SimpleNamespace(method="stand-in")),
                                ("association", types.SimpleNamespace(reflected=False))):
                object.__setattr__(self, name, value)

        def project_human(self, has):  # every frame at the centre of the action's own speed
            return np.tile(_CENTRES[speeds[int(has[0, 1])]], (len(has), 1))

    model = StandIn()
    held_out = []
    for index, (speed, _, _) in enumerate(_HELD_OUT):
        has = np.zeros((3, 11))
        has[:, 1] = speeds.index(speed)
        has[:, 6:9] = [[0.3, 0.0, 0.2], [0.4, 0.1, 0.2], [0.5, 0.2, 0.3]]  # the hand moves
        has[:, 10] = [0.0, 5.0, 10.0]  # 10 s
        held_out.append(types.SimpleNamespace(kind="reach", target="cup_1", speed=speed,
                                              action_id=index, has=has))
    drawn = iter(range(len(held_out) * M))

    def tagged(has, *, rng, rms):  # copy k of action i: tag i * M + k in column 0
        copy = np.array(has)
        copy[:, 0] = next(drawn)
        return copy

    def reproduced(model, has, *, check_speed, shaping):
        action, copy = divmod(int(has[0, 0]), M)
        speed, a, b = _HELD_OUT[action]
        centre, sign = np.array(_CENTRES[speed]), _SIGNS[copy]
        joints = np.zeros((3, 6))
        joints[:, :3] = has[:, 6:9] + [0.0, 0.0, _EF_OFFSET_M[copy]]
        duration = _ROBOT_S[copy]
        return Reproduction(
            times=np.linspace(0.0, duration, 3), joints=joints, grasp=np.zeros(3, dtype=int),
            hls=np.tile(centre + [sign * a, 0.0], (3, 1)),
            rls=np.tile(centre + [0.0, sign * b], (3, 1)), variance=np.zeros(3),
            requested_duration=duration, achieved_duration=duration, decoded_duration=duration,
            peak_speed_ratio=0.5, clipped_frames=0, rectified_steps=0, inverse_method="rbf",
            shape_duration=duration)

    monkeypatch.setattr(table_one, "perturb_has", tagged)
    monkeypatch.setattr(table_one, "reproduce", reproduced)
    monkeypatch.setattr(table_one, "hand_to_grip", np.asarray)
    monkeypatch.setattr(table_one, "grip_path", lambda joints: joints[:, :3])
    return table_one.evaluate_model(model, seed=0, M=M, held_out=held_out, workers=1)


def test_table_one_cells_are_the_hand_computed_means_and_stds(monkeypatch):
    record = _hand_built_record(monkeypatch)
    # E_HLS low: a = 0.4 gives 6, 6, 0; a = 0.2 gives 1.5, 1.5, 0. Pooled: mean 15 / 6 = 2.5,
    # population variance (2 * 3.5^2 + 2 * 2.5^2 + 2 * 1^2) / 6 = 6.5.
    assert record["E_HLS"]["L"]["mean"] == pytest.approx(2.5, rel=1e-6)
    assert record["E_HLS"]["L"]["std"] == pytest.approx(np.sqrt(6.5), rel=1e-6)
    # high: a = 0.8 gives 24, 24, 0: mean 16, variance (2 * 8^2 + 16^2) / 3 = 128
    assert record["E_HLS"]["H"]["mean"] == pytest.approx(16.0, rel=1e-6)
    assert record["E_HLS"]["H"]["std"] == pytest.approx(np.sqrt(128.0), rel=1e-6)
    # E_RLS low: b = 0.2 gives 1.5, 1.5, 0; b = 0.6 gives 13.5, 13.5, 0: mean 5, variance
    # (2 * 3.5^2 + 2 * 8.5^2 + 2 * 5^2) / 6 = 36.5; high: 1.5, 1.5, 0: mean 1, variance 0.5
    assert record["E_RLS"]["L"]["mean"] == pytest.approx(5.0, rel=1e-6)
    assert record["E_RLS"]["L"]["std"] == pytest.approx(np.sqrt(36.5), rel=1e-6)
    assert record["E_RLS"]["H"]["mean"] == pytest.approx(1.0, rel=1e-6)
    assert record["E_RLS"]["H"]["std"] == pytest.approx(np.sqrt(0.5), rel=1e-6)
    for key in ("L", "H"):
        # E_EF 1, 4, 0 per action: mean 5/3, variance (4 + 49 + 25) / 27
        assert record["E_EF"][key]["mean"] == pytest.approx(5 / 3, rel=1e-12)
        assert record["E_EF"][key]["std"] == pytest.approx(np.sqrt(78 / 27), rel=1e-12)
        # E_t 1, 1, 0: mean 2/3, variance 2/9
        assert record["E_t"][key]["mean"] == pytest.approx(2 / 3, rel=1e-12)
        assert record["E_t"][key]["std"] == pytest.approx(np.sqrt(2) / 3, rel=1e-12)
    # no normal-speed action: its cells are None, and the record says why
    assert all(record[m]["N"] is None for m in ("E_HLS", "E_RLS", "E_EF", "E_t"))
    assert record["missing"]["E_EF"] == {"N": "no 'normal' action to evaluate"}
    assert record["speed_accuracy"] == 1.0


def test_table_one_physical_figures_of_the_hand_built_case(monkeypatch):
    record = _hand_built_record(monkeypatch)
    phys = record["physical"]
    # low: per-action RMS Mahalanobis sqrt(0.08) and sqrt(0.02) (squared 0.12, 0.12, 0 and
    # 0.03, 0.03, 0 over the copies), pooled sqrt((0.08 + 0.02) / 2)
    assert phys["E_HLS"]["L"]["rms_mahalanobis"] == pytest.approx(np.sqrt(0.05), rel=1e-6)
    # grip 1, 2, 0 cm off: RMS sqrt((1 + 4 + 0) / 3) cm = 12.91 mm, of a 0.1 m spread
    assert phys["E_EF"]["L"]["rms_mm"] == pytest.approx(10 * np.sqrt(5 / 3), rel=1e-12)
    assert phys["E_EF"]["L"]["rms_percent_of_spread"] == pytest.approx(
        np.sqrt(5 / 3) * 10, rel=1e-12)
    t = phys["E_t"]["H"]
    assert t["mean_abs_rel_percent"] == pytest.approx(20 / 3, rel=1e-12)  # 10, 10, 0 %
    assert t["rms_rel_percent"] == pytest.approx(np.sqrt(200 / 3), rel=1e-12)
    assert t["mean_abs_s"] == pytest.approx(2 / 3, rel=1e-12) and t["mean_human_s"] == 10.0
    assert record["normaliser"]["E_t"]["value"] == {"L": 100.0, "N": None, "H": 100.0}
    from imfo_runtime.learning.evaluation import format_table

    lines = format_table(record).splitlines()
    assert any(line.startswith("E_HLS  L") and "2.500 +/- 2.550" in line for line in lines)
    assert any(line.startswith("E_RLS  H") and "1.000 +/- 0.707" in line for line in lines)
