"""`imfo evaluate --demos D --folds K` from the command line."""

from __future__ import annotations

import json

import pytest

from imfo_runtime.cli import main


@pytest.fixture(scope="module")
def grouped_path(tmp_path_factory):
    """12 synthetic actions: 4 spatial actions (2 per (kind, object)) at 5, 10 and 16 s."""
    from imfo_runtime.demos import save_demos
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.demos.synth import synthesize_action

    actions, groups = [], []
    for kind, target, seed in (("reach", "cup_1", 100), ("reach", "cup_1", 101),
                               ("grasp", "cup_2", 102), ("grasp", "cup_2", 103)):
        group = []
        for duration in (5.0, 10.0, 16.0):
            group.append(len(actions))
            actions.append(synthesize_action(kind=kind, target=target, duration=duration,
                                             seed=seed, frames=30, action_id=len(actions)))
        groups.append(group)
    path = tmp_path_factory.mktemp("folds") / "grouped.npz"
    save_demos(DemoSet(tuple(actions), {"spatial_groups": groups, "teacher": "retarget"}), path)
    return path


@pytest.fixture(scope="module")
def imported_path(tmp_path_factory, grouped_path):
    """The same actions marked as an import's: every robot row retargeted, none recorded."""
    from imfo_runtime.demos import load_demos, save_demos

    demos = load_demos(grouped_path)
    path = tmp_path_factory.mktemp("folds") / "imported.npz"
    save_demos(demos.replace_actions(demos.actions, retargeted=list(demos.action_ids)), path)
    return path


def _one_line_error(capsys, argv, message):
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert message in err, err


@pytest.mark.parametrize(("folds", "allowed"), [("1", "[2, 4]"), ("5", "[2, 4]")])
def test_fold_count_outside_the_groups_exits_2(grouped_path, capsys, folds, allowed):
    _one_line_error(capsys, ["evaluate", "--demos", str(grouped_path), "--folds", folds],
                    f"folds: value {folds} is not an integer in {allowed} (the file's 4 spatial "
                    "groups and ungrouped actions")


def test_ungrouped_count_is_the_paired_actions(grouped_path, tmp_path, capsys):
    from imfo_runtime.demos import load_demos, save_demos

    demos = load_demos(grouped_path)
    meta = {k: v for k, v in demos.meta.items() if k != "spatial_groups"}
    plain = save_demos(type(demos)(demos.actions, meta), tmp_path / "plain.npz")
    _one_line_error(capsys, ["evaluate", "--demos", str(plain), "--folds", "13"],
                    "folds: value 13 is not an integer in [2, 12] (the file's 12 paired actions)")


def test_a_file_without_robot_rows_of_its_own_exits_2(imported_path, capsys):
    _one_line_error(capsys, ["evaluate", "--demos", str(imported_path), "--folds", "2"],
                    f"{imported_path}: the file has no robot rows of its own (all 12 actions' "
                    "robot rows were retargeted")


def test_missing_and_misplaced_options_exit_2(grouped_path, tmp_path, capsys):
    _one_line_error(capsys, ["evaluate", "--folds", "2"], "--folds: value 2 needs --demos FILE")
    _one_line_error(capsys, ["evaluate", "--seed", "1"], "evaluate: --model is required")
    _one_line_error(capsys, ["evaluate", "--demos", str(grouped_path), "--folds", "2",
                             "--steps", "0"], "--steps: value 0 is not an integer >= 1")
    _one_line_error(capsys, ["evaluate", "--demos", str(grouped_path), "--folds", "2",
                             "--check"], "--check: the protocol's checks need the generator's")
    _one_line_error(capsys, ["evaluate", "--demos", str(grouped_path), "--folds", "2",
                             "--model", "m.npz"], "--model: value 'm.npz' is not used with --folds")
    _one_line_error(capsys, ["evaluate", "--model", "m.npz", "--seed", "1", "--steps", "5"],
                    "--steps: value 5 applies only with --folds")
    _one_line_error(capsys, ["evaluate", "--demos", str(tmp_path / "none.npz"), "--folds", "2"],
                    "none.npz")


@pytest.fixture(scope="module")
def folds_json(grouped_path):
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        status = main(["evaluate", "--demos", str(grouped_path), "--folds", "4", "--steps", "20",
                       "--methods", "warp", "replay", "retarget", "--seed", "2", "--json"])
    return status, json.loads(buffer.getvalue())


def test_as_many_folds_as_groups_gives_rows_in_the_generalisation_interface(folds_json):
    status, report = folds_json
    assert status == 0
    rows = report["generalisation"]
    assert {r["set"] for r in rows} == {"folds", "cross_speed"}
    assert {r["truth"] for r in rows} == {"recorded"} and {r["teacher"] for r in rows} == {
        "retarget"}
    overall = {(r["method"], r["set"]): r for r in rows if r["speed"] == "all"}
    assert {k[0] for k in overall} == {"warp", "replay", "retarget"}
    for (_, set_name), row in overall.items():
        assert row["n"] == (12 if set_name == "folds" else 24) and row["folds"] == 4
        for key in ("path_rms_mm", "end_error_mm", "joint_rms_pct", "path_rms_mm_max"):
            assert row[key] is not None and row[key] >= 0.0
    assert overall[("replay", "folds")]["path_rms_mm"] > 5.0  # the held-out action is not copied
    folds = report["folds"]
    assert folds["plan"]["seed"] == 2 and len(folds["plan"]["folds"]) == 4
    assert folds["train"] == {"num_steps": 20} and len(folds["fold_seconds"]) == 4
    assert all(entry["train_actions"] == 9 for entry in folds["fold_seconds"])


def test_text_output_is_a_table_per_set(grouped_path, capsys):
    status = main(["evaluate", "--demos", str(grouped_path), "--folds", "4", "--steps", "20",
                   "--methods", "retarget", "--seed", "2"])
    captured = capsys.readouterr()
    assert status == 0
    assert "folds: 4 folds over 12 actions (seed 2), teacher retarget, truth recorded" in captured.out
    assert "cross_speed: 4 folds over 12 actions" in captured.out
    assert captured.out.count("\nretarget ") == 2 and "fold 3: 3 held out" in captured.out
    assert "fold 4/4: train" in captured.err
