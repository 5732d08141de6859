"""The shipped real recording in the loop: imported, merged with the generator's set, trained on,
and held-out movements reproduced by every method (data/README.md: origin and licence)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imfo_runtime.cli import main

RECORDING = Path(__file__).resolve().parents[2] / "data" / "recordings" / "bvhtools_test_0-80s.bvh"
DEMOS = Path(__file__).resolve().parents[2] / "data" / "demos.npz"
HELD_OUT = (3, 6, 9, 12)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("real")
    out = folder / "real.npz"
    # seated where the generator's demonstrator sits, as issue 14 imported it: the walking
    # person's hanging hand then goes below the table top (issue 24), allowed here so that the
    # learning figures below stay those of issue 14 (--place auto is checked in tests/demos)
    status = main(["demos", "import", str(RECORDING), "--place", "seated", "--allow-below-table",
                   "--out", str(out), "--json"])
    assert status == 0
    return folder, out


def test_the_real_recording_imports_as_reaches_toward_no_object(imported, capsys):
    from imfo_runtime.demos import load_demos, summarize_demos

    _, path = imported
    demos = load_demos(path)
    assert len(demos) == 14
    assert {(a.kind, a.target, a.grasp) for a in demos} == {("reach", "unknown", -1)}
    meta = demos.meta
    # detected, not given: centimetres, y up, 30 fps; every robot row retargeted
    imports = meta["imports"][0]
    assert (imports["units"], imports["up_axis"]) == ("cm", "y")
    assert imports["frame_rate"] == pytest.approx(30.0, rel=1e-3)
    assert meta["retargeted"] == list(range(14))
    assert 3.0 < meta["time_scale"] < 6.0  # a person is several times faster than the JACO
    durations = [a.duration / meta["time_scale"] for a in demos]
    assert 0.5 < min(durations) and max(durations) < 4.0  # the person's own reaches, in s
    summary = summarize_demos(demos)
    assert summary["limits_ok"] and {a.speed for a in demos} == {"low", "normal", "high"}
    # seated as the generator's demonstrator: the hanging hand goes through the table, which
    # info reports (exit 1 unless --allow-violations); auto placement lifts it onto the table
    assert not summary["scene_ok"] and imports["placement"] == "fixed"
    assert summary["scene_contacts"][0]["obstacle"] == "table"
    assert main(["demos", "info", str(path)]) == 1
    assert main(["demos", "info", str(path), "--allow-violations"]) == 0
    auto = path.parent / "auto.npz"
    assert main(["demos", "import", str(RECORDING), "--out", str(auto)]) == 0
    assert summarize_demos(load_demos(auto))["scene_ok"]


@pytest.fixture(scope="module")
def mixed(imported):
    """The generator's 30 demonstrations + 10 real reaches; 4 real reaches held out."""
    from imfo_runtime.demos import load_demos
    from imfo_runtime.learning.model import train_imfo

    folder, path = imported
    train, test, merged = folder / "train.npz", folder / "test.npz", folder / "mixed.npz"
    # the generator's rule (7 / 14 s on the JACO) so that the two sets merge
    relabelled = folder / "relabelled.npz"
    assert main(["demos", "relabel", str(path), "--high-below", "7", "--low-from", "14",
                 "--out", str(relabelled)]) == 0
    path = relabelled
    assert main(["demos", "split", str(path), "--holdout", *map(str, HELD_OUT), "--train",
                 str(train), "--test", str(test)]) == 0
    assert main(["demos", "merge", str(DEMOS), str(train), "--out", str(merged)]) == 0
    demos = load_demos(merged)
    # the default layout (sector here) at its own 300 steps: at 80 (this fixture's steps with
    # the joint layout) the blend of a held-out real reach needed 1.08 x the JACO's
    # acceleration limit at the human's 4.45 s
    model = train_imfo(demos, seed=0, trainer="sparse", num_steps=300, num_inducing=60,
                       inverse_samples=300, inverse_heldout=60)
    return model, demos, load_demos(test)


def _grip_errors(joints: np.ndarray, human: np.ndarray) -> tuple[float, float]:
    """End error and path RMS (mm) against the human's retargeted path, at equal phases."""
    from imfo_runtime.robot.human import hand_to_grip
    from imfo_runtime.robot.kinematics import grip_path

    truth = hand_to_grip(human[:, 6:9])
    phase = np.linspace(0.0, 1.0, len(joints))
    wanted = np.stack([np.interp(phase, np.linspace(0.0, 1.0, len(truth)), c) for c in truth.T], 1)
    path = grip_path(joints)
    distance = np.linalg.norm(path - wanted, axis=1)
    return 1000 * float(distance[-1]), 1000 * float(np.sqrt(np.mean(distance ** 2)))


def test_held_out_real_reaches_reproduced_by_every_method(mixed, capsys):
    from imfo_runtime.learning.evaluation.methods import MethodRequest, make_method, run_method
    from imfo_runtime.learning.reproduction import reproduce

    model, train_demos, test = mixed
    from imfo_runtime.learning.reproduction.speed_blend import demonstration_bank, recognise

    # a recording is shaped by recordings only: every pick is one of the real training reaches
    real = set(model.real_action_ids)
    assert len(real) == 10 and real == set(train_demos.meta["retargeted"])
    for action in test:
        rows = recognise(model, action.has).rows
        picked = demonstration_bank(model, frames=action.frames).action_ids[rows]
        assert rows.size and set(int(i) for i in picked) <= real
    figures: dict[str, list[tuple[float, float]]] = {}
    refusals: dict[str, int] = {}
    for action in test:
        warp = reproduce(model, action)
        figures.setdefault("warp", []).append(_grip_errors(warp.joints, action.has))
        blend = reproduce(model, action, shaping="blend")
        # mixed training: the blend keeps to reaches (real or generated), weights in [0, 1]
        assert {train_demos.by_id(i).kind for i in blend.blend_actions} == {"reach"}
        assert all(-1e-9 <= w <= 1 + 1e-9 for w in blend.blend_weights)
        figures.setdefault("blend", []).append(_grip_errors(blend.joints, action.has))
        for name in ("replay", "retarget", "dmp", "promp"):
            method = make_method(name, model=model, train_demos=train_demos)
            request = MethodRequest(np.asarray(action.has), action.kind, action.target,
                                    action.grasp, action.duration)
            result = run_method(method, request)
            if result.refused:
                # a refusal names a slower duration that is feasible; a user would ask for it
                assert result.fastest_feasible_s > action.duration, (name, result)
                refusals[name] = refusals.get(name, 0) + 1
                result = run_method(method, request._replace(duration=result.fastest_feasible_s))
                assert not result.refused, (name, result.reason)
            figures.setdefault(name, []).append(_grip_errors(result.trajectory.joints, action.has))
    mean = {name: np.mean(values, axis=0) for name, values in figures.items()}
    # warp goes where the held-out human went; replaying the nearest demonstration does not
    assert mean["warp"][0] < 2.0 and mean["warp"][1] < 5.0
    assert mean["replay"][0] > 50.0 and mean["replay"][1] > 10 * mean["warp"][1]
    # the no-learning IK of the human's path is the importer's own robot rows here
    assert mean["retarget"][1] < 1.0
    # DMP / ProMP reach the human's end point but not along the human's path
    assert mean["dmp"][0] < 2.0 and mean["dmp"][1] > mean["warp"][1]
    # the warp never needs a slower duration than the one the held-out human took
    assert "warp" not in refusals and "blend" not in refusals
    print(json.dumps({"mean_end_rms_mm": {k: [round(float(v), 2) for v in m]
                                           for k, m in mean.items()},
                      "refused": refusals}))


def test_held_out_real_reaches_slowed_keep_the_human_path(mixed):
    """Slower than the person: the recognised real reaches are different movements (not one at
    several speeds), so the warp re-times the human's path instead of adding their differences
    (which measured up to 457 mm off the path and 3.7 x the speed limit at 8 s)."""
    from imfo_runtime.learning.reproduction import reproduce
    from imfo_runtime.learning.reproduction.speed_warp import SHAPE_AGREEMENT, warp_human_path

    model, _, test = mixed
    for action in test:
        warp = warp_human_path(model, np.asarray(action.has), duration=8.0)
        assert warp.shape_spread > SHAPE_AGREEMENT and not warp.shape_used
        for duration in (8.0, 1.5 * action.duration):
            result = reproduce(model, action, duration=duration)
            assert not result.shape_used and result.path_shift_mm == 0.0
            assert result.peak_speed_ratio <= 1.0
            assert abs(result.achieved_duration - duration) < 0.05 * duration
            end_mm, rms_mm = _grip_errors(result.joints, action.has)
            assert end_mm < 2.0 and rms_mm < 5.0, (action.action_id, duration, end_mm, rms_mm)


def test_evaluate_on_the_held_out_real_reaches(mixed):
    from imfo_runtime.learning.evaluation import evaluate_model

    model, _, test = mixed
    record = evaluate_model(model, seed=1, M=3, held_out=list(test.actions))
    assert record["details"]["held_out"] == list(HELD_OUT)
    assert record["details"]["perturbations"] == 3 * len(HELD_OUT)
    # no low-speed reach is held out: its cells say why instead of a number
    assert record["E_EF"]["L"] is None and "no 'low' action" in record["missing"]["E_EF"]["L"]
    for key in ("N", "H"):  # a number, and the one its unsquared figure is made from
        cell, spread = record["E_EF"][key], record["normaliser"]["E_EF"]["value"][key]
        assert cell["mean"] > 0 and cell["std"] >= 0
        assert record["physical"]["E_EF"][key]["rms_mm"] == pytest.approx(
            1000 * np.sqrt(cell["mean"] / 100 * spread), rel=1e-9)
