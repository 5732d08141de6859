"""LeRobot v3.0 datasets (issue 28, point 4): export -> import bit for bit, plain-pyarrow files that
say what info.json declares, numpy's statistics, episode boundaries, one-line refusals, the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from imfo_runtime.atomic import atomic_directory
from imfo_runtime.cli import main
from imfo_runtime.demos import DemoSet, load_demos, save_demos
from imfo_runtime.demos.lerobot import (
    CODEBASE_VERSION,
    INFO_PATH,
    LEROBOT_FEATURES,
    QUANTILES,
    demos_to_lerobot,
    export_lerobot,
    read_lerobot,
    task_text,
)
from imfo_runtime.errors import InputError

SHIPPED = Path(__file__).resolve().parents[2] / "data" / "demos.npz"
NUMERIC = {"float64": np.float64, "int64": np.int64}


@pytest.fixture(scope="module")
def mixed_set() -> DemoSet:
    """The shipped 30 actions plus hand-made ones: an unknown target (grasp -1), a place, ids
    with gaps, an override and extra meta keys: everything a demos file can hold."""
    from _fixtures_demos import build_action

    shipped = load_demos(SHIPPED)
    extra = (build_action(action_id=40, frames=7, duration=3.3, grasp=-1, target="unknown",
                          speed="high"),
             build_action(action_id=57, frames=2, duration=19.7, kind="place", target="tray",
                          speed="normal", grasp=2))
    meta = {**dict(shipped.meta), "overrides": {"57": "normal"}, "teacher": "trailing",
            "notes": ["made by hand, \u00fcnicode kept"]}
    return DemoSet((*shipped.actions, *extra), meta)


@pytest.fixture(scope="module")
def dataset(mixed_set, tmp_path_factory) -> Path:
    return export_lerobot(mixed_set, tmp_path_factory.mktemp("lerobot") / "jaco_demos")


def _json(root: Path, name: str) -> dict:
    return json.loads((root / name).read_text(encoding="utf-8"))


def _data(root: Path) -> pa.Table:
    return pa.concat_tables(pq.read_table(p) for p in sorted((root / "data").glob("*/*.parquet")))


def _as_numpy(table: pa.Table, name: str) -> np.ndarray:
    column = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(column.type):
        return column.flatten().to_numpy().reshape(len(column), column.type.list_size)
    return column.to_numpy()


# ------------------------------------------------------------------------------- round trip


def test_export_then_import_gives_back_every_bit(mixed_set, dataset, tmp_path):
    back = read_lerobot(dataset)
    assert len(back) == len(mixed_set) == 32
    for before, after in zip(mixed_set, back, strict=True):
        assert after.has.dtype == after.ras.dtype == np.float64
        assert after.has.tobytes() == before.has.tobytes()  # the last bit, -0.0 and NaN-free
        assert after.ras.tobytes() == before.ras.tobytes()
        assert np.array_equal(after.has, before.has) and np.array_equal(after.ras, before.ras)
        assert (after.action_id, after.kind, after.target, after.speed) == \
            (before.action_id, before.kind, before.target, before.speed)
    assert dict(back.meta) == dict(mixed_set.meta)
    # the demos file written from the import is the same bytes as the original's
    assert save_demos(back, tmp_path / "b.npz").read_bytes() == \
        save_demos(mixed_set, tmp_path / "a.npz").read_bytes()


def test_float32_would_not_have_been_lossless(mixed_set):
    # LeRobot's default dtype: the data really needs the float64 columns the export declares
    has = mixed_set.has_matrix()
    assert not np.array_equal(has.astype(np.float32).astype(np.float64), has)
    assert all(f["dtype"] == "float64" for n, f in LEROBOT_FEATURES.items()
               if n not in ("speed_index", "frame_index", "episode_index", "index", "task_index"))


# ------------------------------------------------------------------------- the files themselves


def test_info_json_is_v3_and_its_templates_name_the_files(mixed_set, dataset):
    info = _json(dataset, INFO_PATH)
    assert info["codebase_version"] == CODEBASE_VERSION == "v3.0"
    assert info["total_episodes"] == 32 and info["splits"] == {"train": "0:32"}
    assert info["total_frames"] == sum(a.frames for a in mixed_set)
    assert info["total_tasks"] == len({task_text(a) for a in mixed_set})
    assert isinstance(info["fps"], int) and info["fps"] >= 1
    assert (dataset / info["data_path"].format(chunk_index=0, file_index=0)).is_file()
    assert info["video_path"] is None
    assert list(info["features"]) == list(LEROBOT_FEATURES)


def test_every_parquet_file_reads_with_plain_pyarrow_as_info_declares(dataset):
    features = _json(dataset, INFO_PATH)["features"]
    files = sorted(dataset.rglob("*.parquet"))
    assert {p.relative_to(dataset).as_posix() for p in files} == {
        "data/chunk-000/file-000.parquet", "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet"}
    for path in files:
        assert pq.read_table(path).num_rows > 0
    data = pq.read_table(dataset / "data/chunk-000/file-000.parquet")
    assert data.column_names == list(features)
    for name, feature in features.items():
        column = data.column(name)
        arrow = pa.from_numpy_dtype(NUMERIC[feature["dtype"]])
        if feature["shape"] == [1]:
            assert column.type == arrow, name
        else:
            assert pa.types.is_fixed_size_list(column.type), name
            assert column.type.value_type == arrow and column.type.list_size == feature["shape"][0]
        if feature["names"] is not None:
            assert len(feature["names"]) == feature["shape"][0]
    # one row group per episode, as LeRobot writes them
    meta = pq.ParquetFile(dataset / "data/chunk-000/file-000.parquet").metadata
    assert meta.num_row_groups == 32 and meta.row_group(31).num_rows == 2


def test_tasks_parquet_has_the_task_texts_as_its_pandas_index(mixed_set, dataset):
    tasks = pq.read_table(dataset / "meta/tasks.parquet")
    assert tasks.column_names == ["task_index", "task"]
    texts = tasks.column("task").to_pylist()
    assert tasks.column("task_index").to_pylist() == list(range(len(texts)))
    assert texts == list(dict.fromkeys(task_text(a) for a in mixed_set))
    assert "reach unknown at high speed" in texts
    pandas = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas["index_columns"] == ["task"]  # what LeRobot's tasks.iloc[i].name reads


def test_stats_json_is_numpys_statistics_of_the_data(dataset):
    stats, data = _json(dataset, "meta/stats.json"), _data(dataset)
    assert set(stats) == set(LEROBOT_FEATURES)
    for name in LEROBOT_FEATURES:
        values = _as_numpy(data, name).reshape(data.num_rows, -1)
        assert np.array_equal(stats[name]["min"], values.min(axis=0)), name
        assert np.array_equal(stats[name]["max"], values.max(axis=0)), name
        assert np.array_equal(stats[name]["mean"], values.mean(axis=0)), name
        assert np.array_equal(stats[name]["std"], values.std(axis=0)), name
        assert stats[name]["count"] == [data.num_rows]
        for q in QUANTILES:
            key = f"q{round(q * 100):02d}"
            assert np.array_equal(stats[name][key], np.quantile(values, q, axis=0)), (name, key)
    assert sorted(k for k in stats["action"]) == ["count", "max", "mean", "min", "q01", "q10",
                                                  "q50", "q90", "q99", "std"]


def test_episodes_match_the_actions_row_for_row(mixed_set, dataset):
    episodes = pq.read_table(dataset / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    data = _data(dataset)
    tasks = pq.read_table(dataset / "meta/tasks.parquet").column("task").to_pylist()
    state, action = _as_numpy(data, "observation.state"), _as_numpy(data, "action")
    start = 0
    for index, (episode, act) in enumerate(zip(episodes, mixed_set, strict=True)):
        stop = start + act.frames
        assert (episode["episode_index"], episode["length"]) == (index, act.frames)
        assert (episode["dataset_from_index"], episode["dataset_to_index"]) == (start, stop)
        assert episode["tasks"] == [task_text(act)]
        assert (episode["data/chunk_index"], episode["data/file_index"]) == (0, 0)
        rows = slice(start, stop)
        assert np.array_equal(_as_numpy(data, "episode_index")[rows], np.full(act.frames, index))
        assert np.array_equal(_as_numpy(data, "frame_index")[rows], np.arange(act.frames))
        assert {tasks[i] for i in _as_numpy(data, "task_index")[rows]} == {task_text(act)}
        assert np.array_equal(state[rows], act.joints)
        # action: the next frame's joints; the last frame holds its own
        assert np.array_equal(action[start:stop - 1], act.joints[1:])
        assert np.array_equal(action[stop - 1], act.joints[-1])
        assert np.array_equal(_as_numpy(data, "observation.human_arm")[rows], act.has)
        assert np.array_equal(_as_numpy(data, "timestamp")[rows], act.ras[:, 7])
        assert set(_as_numpy(data, "speed_index")[rows]) == {("low", "normal", "high").index(
            act.speed)}
        assert np.array_equal(episode["stats/observation.state/mean"], act.joints.mean(axis=0))
        start = stop
    assert np.array_equal(_as_numpy(data, "index"), np.arange(start))


# ------------------------------------------------------------------------------ bad datasets


def _copy(dataset: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(dataset, tmp_path / "copy"))


def _edit_json(root: Path, name: str, change) -> None:
    data = _json(root, name)
    change(data)
    (root / name).write_text(json.dumps(data), encoding="utf-8")


def _rewrite_data(root: Path, change) -> None:
    path = root / "data/chunk-000/file-000.parquet"
    pq.write_table(change(pq.read_table(path)), path)


def test_corrupted_info_json_is_one_line_naming_it(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    (root / INFO_PATH).write_text('{"codebase_version": "v3.0", "fps":', encoding="utf-8")
    with pytest.raises(InputError, match=r"meta/info\.json is not valid JSON") as caught:
        read_lerobot(root)
    assert "\n" not in str(caught.value) and str(root) in str(caught.value)


@pytest.mark.parametrize(("change", "pattern"), [
    (lambda i: i.update(codebase_version="v2.1"),
     r"field 'codebase_version' value 'v2\.1' is not supported \(this version reads 'v3\.0'\)"),
    (lambda i: i.update(fps=0), r"field 'fps' value 0 is not an integer > 0"),
    (lambda i: i["features"].pop("observation.human_arm"),
     r"feature 'observation\.human_arm' is missing: the dataset has no human arm"),
    (lambda i: i["features"].pop("action"), r"feature 'action' is missing"),
    (lambda i: i["features"]["observation.state"].update(shape=[7]),
     r"feature 'observation\.state' field 'shape' value \[7\] is not \[6\]"),
    (lambda i: i["features"]["index"].update(dtype="string"),
     r"feature 'index' field 'dtype' value 'string' is not one of int64"),
    (lambda i: i.update(total_frames=5), r"field 'total_frames' value 5 is not the 3009 data rows"),
])
def test_bad_info_json_fields_are_named(dataset, tmp_path, change, pattern):
    root = _copy(dataset, tmp_path)
    _edit_json(root, INFO_PATH, change)
    with pytest.raises(InputError, match=pattern) as caught:
        read_lerobot(root)
    assert "\n" not in str(caught.value)


def test_a_robot_only_lerobot_dataset_is_refused_naming_the_human_side(dataset, tmp_path):
    # what another LeRobot source looks like: state and action (float32), no human arm, no imfo.json
    root = _copy(dataset, tmp_path)
    (root / "meta/imfo.json").unlink()
    _rewrite_data(root, lambda t: t.drop_columns(["observation.human_arm"]))
    _edit_json(root, INFO_PATH, lambda i: i["features"].pop("observation.human_arm"))
    with pytest.raises(InputError, match=r"'observation\.human_arm' is missing.*robot-only"):
        read_lerobot(root)


def test_a_missing_data_column_is_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    _rewrite_data(root, lambda t: t.drop_columns(["observation.human_arm"]))
    with pytest.raises(InputError, match=r"data column 'observation\.human_arm' is missing "
                                         r"\(meta/info\.json declares it\)"):
        read_lerobot(root)


def test_a_column_of_another_dtype_than_declared_is_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    float32 = pa.list_(pa.float32(), 6)
    _rewrite_data(root, lambda t: t.set_column(
        t.column_names.index("observation.state"), "observation.state",
        t.column("observation.state").cast(float32)))
    with pytest.raises(InputError, match=r"data column 'observation\.state' has type "
                                         r"fixed_size_list<.*float>\[6\], not the float64 x 6"):
        read_lerobot(root)


def test_episode_boundaries_that_disagree_with_the_data_are_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    path = root / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    starts = table.column("dataset_from_index").to_pylist()
    starts[3] += 1
    pq.write_table(table.set_column(table.column_names.index("dataset_from_index"),
                                    "dataset_from_index", pa.array(starts)), path)
    with pytest.raises(InputError, match=r"episode 3: episodes fields .*\(3, 301, 400\) are not "
                                         r"\(3, 300, 400\)"):
        read_lerobot(root)


def test_a_frame_index_that_does_not_restart_per_episode_is_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)

    def shift(table: pa.Table) -> pa.Table:
        frames = table.column("frame_index").to_pylist()
        frames[100] = 100  # episode 1 starts at row 100 with frame 0
        return table.set_column(table.column_names.index("frame_index"), "frame_index",
                                pa.array(frames, type=pa.int64()))

    _rewrite_data(root, shift)
    with pytest.raises(InputError, match=r"data column 'frame_index' value 100 at row 100 is not 0"):
        read_lerobot(root)


def test_missing_imfo_json_and_disagreeing_speed_are_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    _edit_json(root, "meta/imfo.json", lambda m: m["episodes"][2].update(speed="low"))
    with pytest.raises(InputError, match=r"episode 2: data column 'speed_index' values \[2\] "
                                         r"differ from meta/imfo\.json speed 'low'"):
        read_lerobot(root)
    (root / "meta/imfo.json").unlink()
    with pytest.raises(InputError, match=r"meta/imfo\.json is missing"):
        read_lerobot(root)


def test_a_value_the_demos_schema_refuses_is_named_with_the_dataset(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    _edit_json(root, "meta/imfo.json", lambda m: m["episodes"][0].update(kind="throw"))
    with pytest.raises(InputError, match=r"lerobot dataset '.*': action 0: field 'kind' value "
                                         r"'throw' is not one of reach, grasp, place"):
        read_lerobot(root)


def test_an_empty_set_is_not_exported(tmp_path):
    with pytest.raises(InputError, match=r"field 'actions' is empty"):
        demos_to_lerobot(DemoSet(()))
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ writing safely


def test_a_failed_export_leaves_nothing_and_keeps_the_old_dataset(mixed_set, dataset, tmp_path,
                                                                  monkeypatch):
    target = _copy(dataset, tmp_path)
    before = {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()}

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pq, "ParquetWriter", broken)  # the data file: the last one written
    small = mixed_set.select(action_ids=[40])
    with pytest.raises(OSError, match="disk full"):
        export_lerobot(small, target, force=True)
    with pytest.raises(OSError, match="disk full"):
        export_lerobot(small, tmp_path / "new")
    after = {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]  # no temporary folder left


def test_atomic_directory_replaces_only_when_asked(tmp_path):
    target = tmp_path / "d"
    target.mkdir()
    (target / "old").write_text("1")
    with pytest.raises(FileExistsError, match="is not empty"):
        with atomic_directory(target) as tmp:
            (tmp / "new").write_text("2")
    assert [p.name for p in target.iterdir()] == ["old"]
    with atomic_directory(target, replace=True) as tmp:
        (tmp / "new").write_text("2")
    assert [p.name for p in target.iterdir()] == ["new"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


# ----------------------------------------------------------------------------------------- CLI


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("imfo: error: ")
    return err


def test_cli_export_then_import_round_trip(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["demos", "export", "--format", "lerobot", str(SHIPPED), str(out)]) == 0
    assert "30 episodes, 3000 frames" in capsys.readouterr().out
    assert main(["demos", "import", str(out), "--out", str(tmp_path / "back.npz")]) == 0
    assert (tmp_path / "back.npz").read_bytes() == SHIPPED.read_bytes()


def test_cli_refusals_are_one_line_and_exit_2(dataset, tmp_path, capsys):
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("mine")
    cases = [
        (["demos", "export", "--format", "rosbag", str(SHIPPED), str(tmp_path / "x")],
         "--format: value 'rosbag' is not one of lerobot"),
        (["demos", "export", str(SHIPPED), str(dataset)], "is not empty (give --force"),
        (["demos", "export", "--force", str(SHIPPED), str(occupied)],
         "is not a LeRobot dataset (meta/info.json is missing)"),
        (["demos", "export", str(SHIPPED), str(occupied / "keep.txt")], "is a file"),
        (["demos", "import", str(dataset), "--units", "mm", "--out", str(tmp_path / "b.npz")],
         "--units: value 'mm' does not apply to a LeRobot dataset folder"),
    ]
    for argv, expected in cases:
        assert main(argv) == 2, argv
        assert expected in _one_line_error(capsys)
    assert [p.name for p in occupied.iterdir()] == ["keep.txt"]
    assert not (tmp_path / "x").exists() and not (tmp_path / "b.npz").exists()


def test_cli_force_replaces_an_existing_dataset(dataset, tmp_path, capsys):
    target = _copy(dataset, tmp_path)
    assert main(["demos", "export", "--force", str(SHIPPED), str(target)]) == 0
    assert _json(target, INFO_PATH)["total_episodes"] == 30
    assert len(read_lerobot(target)) == 30
