"""LeRobot datasets: a demonstrations file as a LeRobotDataset v3.0 folder, and back, losslessly.

One action is one episode; its frames are the dataset's frames. The folder (docs/lerobot.md):

- ``meta/info.json``: ``codebase_version`` "v3.0", ``fps``, ``robot_type``, the totals, the
  ``data_path`` template and the ``features`` (dtype, shape, names of every column);
- ``meta/stats.json``: per feature min, max, mean, std (numpy's, over every frame), count and the
  exact quantiles q01, q10, q50, q90, q99;
- ``meta/tasks.parquet``: the task texts ("reach cup_1 at high speed") and their ``task_index``;
- ``meta/episodes/chunk-000/file-000.parquet``: per episode its length, tasks, row range in the
  data, data file and the same statistics per episode;
- ``data/chunk-000/file-000.parquet``: one row per frame, one row group per episode;
- ``meta/imfo.json``: what LeRobot has no place for (the set's meta, each episode's action id,
  kind, target and speed label), read back by the import.

Columns: ``observation.state`` (j1..j6, rad), ``action`` (the next frame's j1..j6: the joint
position the JACO is commanded to next; the last frame holds its own), ``observation.grasp_id``,
``observation.human_arm`` (the 11 HAS columns), ``speed_index`` (0 low, 1 normal, 2 high),
``timestamp`` (the RAS time, s), ``frame_index``, ``episode_index``, ``index``, ``task_index``.

Every float column is float64, LeRobot's float32 default would round the data: the import gives
back the same bits (HAS from ``observation.human_arm``; RAS from ``observation.state``,
``observation.grasp_id`` and ``timestamp``). The frames keep their own clock: an action's frame
rate is (T - 1) / duration and differs between actions, so ``fps`` is nominal (the median rate,
rounded) and ``timestamp`` is the time. A dataset with no human side (any other LeRobot source) is
refused with one line naming the missing feature: a demonstrations file pairs the two arms.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from jaxtyping import Int, Shaped

from imfo_runtime.atomic import atomic_directory
from imfo_runtime.demos.schema import (
    HAS_COLUMNS,
    RAS_COLUMNS,
    SPEEDS,
    Action,
    DemoSet,
)
from imfo_runtime.errors import InputError

__all__ = [
    "CODEBASE_VERSION",
    "DATA_PATH",
    "EPISODES_PATH",
    "IMFO_META_PATH",
    "INFO_PATH",
    "LEROBOT_FEATURES",
    "QUANTILES",
    "ROBOT_TYPE",
    "STATS_PATH",
    "TASKS_PATH",
    "LeRobotTables",
    "demos_to_lerobot",
    "export_lerobot",
    "feature_stats",
    "is_lerobot_dataset",
    "lerobot_to_demos",
    "read_lerobot",
    "task_text",
]

CODEBASE_VERSION = "v3.0"
"""The LeRobotDataset layout written and read (``meta/info.json`` ``codebase_version``)."""
ROBOT_TYPE = "kinova_jaco"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
IMFO_META_PATH = "meta/imfo.json"
"""Our own file beside LeRobot's: what LeRobot's metadata has no place for."""
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
_CHUNKS_SIZE = 1000  # LeRobot's defaults: files per chunk folder, MB per data file
_FILE_SIZE_MB = 100
_IMFO_FORMAT = "imfo-demos"
_IMFO_VERSION = 1

QUANTILES: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
"""The quantiles of ``stats.json`` (LeRobot's q01 .. q99; here exact, numpy's linear rule)."""

STATE, ACTION, GRASP, HUMAN_ARM, SPEED = ("observation.state", "action", "observation.grasp_id",
                                          "observation.human_arm", "speed_index")
_JOINTS = list(RAS_COLUMNS[:6])

LEROBOT_FEATURES: dict[str, dict[str, Any]] = {
    STATE: {"dtype": "float64", "shape": [6], "names": _JOINTS},
    ACTION: {"dtype": "float64", "shape": [6], "names": _JOINTS},
    GRASP: {"dtype": "float64", "shape": [1], "names": ["grasp_id"]},
    HUMAN_ARM: {"dtype": "float64", "shape": [11], "names": list(HAS_COLUMNS)},
    SPEED: {"dtype": "int64", "shape": [1], "names": ["speed"]},
    "timestamp": {"dtype": "float64", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""The ``features`` of ``meta/info.json``, in column order (docs/lerobot.md says what each is)."""

_ARROW_TYPES = {"float64": pa.float64(), "float32": pa.float32(), "int64": pa.int64()}


class LeRobotTables(NamedTuple):
    """A LeRobot v3.0 dataset in memory: the JSON files as dicts, the parquet files as tables.

    Attributes:
        info: ``meta/info.json``.
        stats: ``meta/stats.json``: feature -> statistic -> list of numbers.
        imfo: ``meta/imfo.json``: the set's meta and each episode's action id and labels.
        tasks: ``meta/tasks.parquet`` (``task_index``, ``task``; pandas reads ``task`` as index).
        episodes: ``meta/episodes/chunk-000/file-000.parquet``.
        data: ``data/chunk-000/file-000.parquet``, one row per frame.
        episode_rows: the data rows' episode boundaries, (A + 1,), for one row group per episode.
    """

    info: dict[str, Any]
    stats: dict[str, dict[str, list[Any]]]
    imfo: dict[str, Any]
    tasks: pa.Table
    episodes: pa.Table
    data: pa.Table
    episode_rows: Int[np.ndarray, " A1"]


def task_text(action: Action) -> str:
    """The episode's LeRobot task: ``"<kind> <target> at <speed> speed"``."""
    return f"{action.kind} {action.target} at {action.speed} speed"


def feature_stats(values: Shaped[np.ndarray, " N *k"]) -> dict[str, list[Any]]:
    """LeRobot's statistics of one feature over frames: per column min, max, mean, std, count, q*.

    Args:
        values: (N,) or (N, k) the feature's values, one row per frame.

    Returns:
        ``{"min", "max", "mean", "std", "count", "q01", ...}``, each a list of k numbers (count: [N]);
        std is the population one (numpy's default, as LeRobot's).
    """
    columns = values.reshape(values.shape[0], -1)
    stats: dict[str, list[Any]] = {
        "min": columns.min(axis=0).tolist(),
        "max": columns.max(axis=0).tolist(),
        "mean": columns.mean(axis=0).tolist(),
        "std": columns.std(axis=0).tolist(),
        "count": [int(columns.shape[0])],
    }
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = np.quantile(columns, q, axis=0).tolist()
    return stats


def _frame_columns(demos: DemoSet, task_of: Mapping[str, int]) -> dict[str, np.ndarray]:
    """Every feature's values, frames stacked action after action."""
    has, ras = demos.has_matrix(), demos.ras_matrix()
    nxt = [np.vstack([a.joints[1:], a.joints[-1:]]) for a in demos]
    frames = [a.frames for a in demos]
    return {
        STATE: ras[:, :6],
        ACTION: np.vstack(nxt),
        GRASP: ras[:, 6],
        HUMAN_ARM: has,
        SPEED: np.concatenate([np.full(n, SPEEDS.index(a.speed), dtype=np.int64)
                               for a, n in zip(demos, frames, strict=True)]),
        "timestamp": ras[:, 7],
        "frame_index": np.concatenate([np.arange(n, dtype=np.int64) for n in frames]),
        "episode_index": np.repeat(np.arange(len(frames), dtype=np.int64), frames),
        "index": np.arange(sum(frames), dtype=np.int64),
        "task_index": np.concatenate([np.full(n, task_of[task_text(a)], dtype=np.int64)
                                      for a, n in zip(demos, frames, strict=True)]),
    }


def _arrow_column(values: np.ndarray, feature: Mapping[str, Any]) -> pa.Array:
    kind = _ARROW_TYPES[feature["dtype"]]
    if list(feature["shape"]) == [1]:
        return pa.array(values.reshape(-1), type=kind)
    width = int(feature["shape"][0])
    flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=kind)
    return pa.FixedSizeListArray.from_arrays(flat, width)


def _nominal_fps(demos: DemoSet) -> int:
    rates = [(a.frames - 1) / a.duration for a in demos]
    return max(1, int(round(float(np.median(rates)))))


def demos_to_lerobot(demos: DemoSet) -> LeRobotTables:
    """A demonstrations set as the tables and JSON files of a LeRobot v3.0 dataset (no I/O).

    Args:
        demos: a validated set with at least one action.

    Returns:
        The dataset's files in memory (:class:`LeRobotTables`).

    Raises:
        InputError: the set is empty.
    """
    if not len(demos):
        raise InputError("demos: field 'actions' is empty (a LeRobot dataset needs one episode "
                         "or more)")
    tasks = list(dict.fromkeys(task_text(a) for a in demos))
    task_of = {task: index for index, task in enumerate(tasks)}
    columns = _frame_columns(demos, task_of)
    data = pa.table({name: _arrow_column(columns[name], feature)
                     for name, feature in LEROBOT_FEATURES.items()})
    stats = {name: feature_stats(columns[name]) for name in LEROBOT_FEATURES}
    rows = np.concatenate([[0], np.cumsum([a.frames for a in demos])]).astype(np.int64)
    per_episode: dict[str, list[Any]] = {
        "episode_index": list(range(len(demos))),
        "tasks": [[task_text(a)] for a in demos],
        "length": [a.frames for a in demos],
        "data/chunk_index": [0] * len(demos),
        "data/file_index": [0] * len(demos),
        "dataset_from_index": rows[:-1].tolist(),
        "dataset_to_index": rows[1:].tolist(),
        "meta/episodes/chunk_index": [0] * len(demos),
        "meta/episodes/file_index": [0] * len(demos),
    }
    for name in LEROBOT_FEATURES:
        episode_stats = [feature_stats(columns[name][start:stop])
                         for start, stop in zip(rows[:-1], rows[1:], strict=True)]
        for key in episode_stats[0]:
            per_episode[f"stats/{name}/{key}"] = [s[key] for s in episode_stats]
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(demos),
        "total_frames": int(rows[-1]),
        "total_tasks": len(tasks),
        "chunks_size": _CHUNKS_SIZE,
        "data_files_size_in_mb": _FILE_SIZE_MB,
        "video_files_size_in_mb": 200,
        "fps": _nominal_fps(demos),
        "splits": {"train": f"0:{len(demos)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": {name: dict(feature) for name, feature in LEROBOT_FEATURES.items()},
    }
    imfo = {
        "format": _IMFO_FORMAT,
        "version": _IMFO_VERSION,
        "speed_index": list(SPEEDS),
        "demos_meta": dict(demos.meta),
        "episodes": [{"episode_index": index, "action_id": a.action_id, "kind": a.kind,
                      "target": a.target, "speed": a.speed}
                     for index, a in enumerate(demos)],
    }
    return LeRobotTables(info=info, stats=stats, imfo=imfo, tasks=_tasks_table(tasks),
                         episodes=pa.table(per_episode), data=data, episode_rows=rows)


def _tasks_table(tasks: Sequence[str]) -> pa.Table:
    """``task_index`` and ``task``, with the pandas metadata that makes ``task`` the index, as
    LeRobot's ``pd.read_parquet(meta/tasks.parquet)`` expects (``tasks.iloc[i].name``)."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()),
                      "task": pa.array(list(tasks), type=pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode("utf-8")})


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _write_parquet(path: Path, table: pa.Table, rows: np.ndarray | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if rows is None:
        pq.write_table(table, path)
        return
    # one row group per episode, as LeRobot writes them: a reader of one episode reads one group
    with pq.ParquetWriter(path, table.schema) as writer:
        for start, stop in zip(rows[:-1], rows[1:], strict=True):
            writer.write_table(table.slice(int(start), int(stop - start)))


def is_lerobot_dataset(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a folder holding ``meta/info.json`` (a LeRobot dataset's mark)."""
    return (Path(path) / INFO_PATH).is_file()


def export_lerobot(demos: DemoSet, out: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Write a set as a LeRobot v3.0 dataset folder, atomically (a temporary folder renamed).

    Args:
        demos: the set (at least one action).
        out: the dataset folder; it must not exist or be empty, unless ``force``.
        force: replace an existing LeRobot dataset folder (one holding ``meta/info.json``);
            any other non-empty folder is never replaced.

    Returns:
        ``out``.

    Raises:
        InputError: ``out`` is a file, or a non-empty folder without ``force``, or not a LeRobot
            dataset with ``force``; the set is empty.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"OUT: value '{out}' is a file, not a dataset folder")
    occupied = out.is_dir() and any(out.iterdir())
    if occupied and not force:
        raise InputError(f"OUT: folder '{out}' is not empty (give --force to replace a LeRobot "
                         "dataset there, or an empty or new folder)")
    if occupied and not is_lerobot_dataset(out):
        raise InputError(f"OUT: folder '{out}' is not a LeRobot dataset ({INFO_PATH} is "
                         "missing); --force replaces only a LeRobot dataset")
    tables = demos_to_lerobot(demos)
    with atomic_directory(out, replace=force) as tmp:
        _write_json(tmp / INFO_PATH, tables.info)
        _write_json(tmp / STATS_PATH, tables.stats)
        _write_json(tmp / IMFO_META_PATH, tables.imfo)
        _write_parquet(tmp / TASKS_PATH, tables.tasks)
        _write_parquet(tmp / EPISODES_PATH.format(chunk_index=0, file_index=0), tables.episodes)
        _write_parquet(tmp / DATA_PATH.format(chunk_index=0, file_index=0), tables.data,
                       tables.episode_rows)
    return out


# ---------------------------------------------------------------------------------------- read


def _read_json(root: Path, name: str) -> dict[str, Any]:
    path = root / name
    where = f"lerobot dataset '{root}'"
    if not path.is_file():
        raise InputError(f"{where}: {name} is missing")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}: {name} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{where}: {name} is not a JSON object")
    return data


def _read_parquet_folder(root: Path, folder: str) -> pa.Table:
    """Every ``folder/chunk-*/file-*.parquet`` in order, concatenated (as LeRobot's reader)."""
    where = f"lerobot dataset '{root}'"
    paths = sorted((root / folder).glob("*/*.parquet"))
    if not paths:
        raise InputError(f"{where}: {folder}/ holds no parquet file (chunk-*/file-*.parquet)")
    tables = []
    for path in paths:
        try:
            tables.append(pq.read_table(path))
        except (pa.ArrowException, OSError) as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"{where}: {path.relative_to(root)} is not a readable parquet file "
                             f"({reason})") from None
    try:
        return pa.concat_tables(tables)
    except pa.ArrowInvalid as exc:
        raise InputError(f"{where}: {folder}/ files differ in their columns ({exc})") from None


def _check_info(info: Mapping[str, Any], where: str) -> dict[str, dict[str, Any]]:
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise InputError(f"{where}: {INFO_PATH} field 'codebase_version' value {version!r} is not "
                         f"supported (this version reads {CODEBASE_VERSION!r})")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
        raise InputError(f"{where}: {INFO_PATH} field 'fps' value {fps!r} is not an integer > 0")
    features = info.get("features")
    if not isinstance(features, dict):
        raise InputError(f"{where}: {INFO_PATH} field 'features' value {features!r} is not an "
                         "object of feature name -> {dtype, shape, names}")
    if HUMAN_ARM not in features:
        raise InputError(f"{where}: {INFO_PATH} feature '{HUMAN_ARM}' is missing: the dataset "
                         "has no human arm (HAS), and a demonstrations file pairs the human with "
                         "the robot (robot-only LeRobot datasets are refused)")
    for name, expected in LEROBOT_FEATURES.items():
        feature = features.get(name)
        if not isinstance(feature, dict):
            raise InputError(f"{where}: {INFO_PATH} feature '{name}' is missing (expected dtype "
                             f"{expected['dtype']}, shape {expected['shape']})")
        dtype, shape = feature.get("dtype"), feature.get("shape")
        allowed = ("float64", "float32") if expected["dtype"] == "float64" else ("int64",)
        if dtype not in allowed:
            raise InputError(f"{where}: {INFO_PATH} feature '{name}' field 'dtype' value "
                             f"{dtype!r} is not one of {', '.join(allowed)}")
        if not isinstance(shape, list | tuple) or list(shape) != expected["shape"]:
            raise InputError(f"{where}: {INFO_PATH} feature '{name}' field 'shape' value "
                             f"{shape!r} is not {expected['shape']}")
    return features


def _column(data: pa.Table, name: str, feature: Mapping[str, Any], where: str) -> np.ndarray:
    """The column as numpy, (N,) or (N, k), after checking it has the declared dtype and shape."""
    if name not in data.column_names:
        raise InputError(f"{where}: data column '{name}' is missing ({INFO_PATH} declares it)")
    column = data.column(name).combine_chunks()
    kind = _ARROW_TYPES[feature["dtype"]]
    width = int(feature["shape"][0])
    declared = f"{feature['dtype']} x {width}"
    if column.null_count:
        raise InputError(f"{where}: data column '{name}' holds {column.null_count} null value(s)")
    if width == 1 and column.type == kind:
        return np.asarray(column.to_numpy(zero_copy_only=False))
    listed = pa.types.is_fixed_size_list(column.type) or pa.types.is_list(column.type)
    if width == 1 or not listed or column.type.value_type != kind:
        raise InputError(f"{where}: data column '{name}' has type {column.type}, not the "
                         f"{declared} that {INFO_PATH} declares")
    values = column.flatten()
    if len(values) != width * len(column) or (
            pa.types.is_list(column.type)
            and np.any(np.asarray(column.value_lengths().to_numpy()) != width)):
        raise InputError(f"{where}: data column '{name}' rows are not {width} values long, as "
                         f"{INFO_PATH} declares")
    return np.asarray(values.to_numpy(zero_copy_only=False)).reshape(len(column), width)


def _check_rows(columns: Mapping[str, np.ndarray], episodes: pa.Table, info: Mapping[str, Any],
                where: str) -> np.ndarray:
    """The episodes' row boundaries (A + 1,), after checking index, episode_index and
    frame_index against each other and the episodes table."""
    total = columns["index"].shape[0]
    if info.get("total_frames") != total:
        raise InputError(f"{where}: {INFO_PATH} field 'total_frames' value "
                         f"{info.get('total_frames')!r} is not the {total} data rows")
    if not np.array_equal(columns["index"], np.arange(total)):
        row = int(np.argmax(columns["index"] != np.arange(total)))
        raise InputError(f"{where}: data column 'index' value {columns['index'][row]} at row "
                         f"{row} is not {row} (rows numbered 0, 1, ...)")
    for name in ("episode_index", "length", "dataset_from_index", "dataset_to_index"):
        if name not in episodes.column_names:
            raise InputError(f"{where}: episodes column '{name}' is missing")
    lengths = np.asarray(episodes.column("length").to_numpy(), dtype=np.int64)
    starts = np.asarray(episodes.column("dataset_from_index").to_numpy(), dtype=np.int64)
    stops = np.asarray(episodes.column("dataset_to_index").to_numpy(), dtype=np.int64)
    order = np.asarray(episodes.column("episode_index").to_numpy(), dtype=np.int64)
    count = len(order)
    if info.get("total_episodes") != count:
        raise InputError(f"{where}: {INFO_PATH} field 'total_episodes' value "
                         f"{info.get('total_episodes')!r} is not the {count} episodes listed")
    rows = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    for index in range(count):
        if order[index] != index or starts[index] != rows[index] or stops[index] != rows[index + 1]:
            raise InputError(f"{where}: episode {index}: episodes fields 'episode_index', "
                             f"'dataset_from_index', 'dataset_to_index' ({order[index]}, "
                             f"{starts[index]}, {stops[index]}) are not ({index}, {rows[index]}, "
                             f"{rows[index + 1]}) from the lengths")
    if rows[-1] != total:
        raise InputError(f"{where}: episodes field 'length' adds up to {rows[-1]} frames, the data "
                         f"has {total}")
    expected_episode = np.repeat(np.arange(count), lengths)
    expected_frame = np.concatenate([np.arange(n) for n in lengths]) if count else np.zeros(0)
    for name, expected in (("episode_index", expected_episode), ("frame_index", expected_frame)):
        bad = columns[name] != expected
        if np.any(bad):
            row = int(np.argmax(bad))
            raise InputError(f"{where}: data column '{name}' value {columns[name][row]} at row "
                             f"{row} is not {expected[row]} (the episodes' lengths)")
    return rows


def _episode_labels(imfo: Mapping[str, Any], count: int, where: str) -> list[dict[str, Any]]:
    if imfo.get("format") != _IMFO_FORMAT or imfo.get("version") != _IMFO_VERSION:
        raise InputError(f"{where}: {IMFO_META_PATH} fields 'format', 'version' "
                         f"({imfo.get('format')!r}, {imfo.get('version')!r}) are not "
                         f"({_IMFO_FORMAT!r}, {_IMFO_VERSION})")
    episodes = imfo.get("episodes")
    if not isinstance(episodes, list) or len(episodes) != count:
        got = len(episodes) if isinstance(episodes, list) else repr(episodes)
        raise InputError(f"{where}: {IMFO_META_PATH} field 'episodes' holds {got} entries, not "
                         f"the dataset's {count} episodes")
    for index, entry in enumerate(episodes):
        missing = [key for key in ("action_id", "kind", "target", "speed")
                   if not isinstance(entry, dict) or key not in entry]
        if missing:
            raise InputError(f"{where}: {IMFO_META_PATH} episode {index}: field '{missing[0]}' "
                             "is missing")
    return episodes


def lerobot_to_demos(info: Mapping[str, Any], imfo: Mapping[str, Any], episodes: pa.Table,
                     data: pa.Table, *, where: str = "lerobot dataset") -> DemoSet:
    """The demonstrations set a LeRobot v3.0 dataset exported by :func:`export_lerobot` holds.

    Args:
        info: ``meta/info.json``.
        imfo: ``meta/imfo.json``.
        episodes: the episodes table (every ``meta/episodes`` file, concatenated).
        data: the data table (every ``data`` file, concatenated).
        where: the dataset's name in error messages.

    Returns:
        The validated set, bit for bit the one exported.

    Raises:
        InputError: one line naming the file, feature or column, the value and what is allowed.
    """
    features = _check_info(info, where)
    columns = {name: _column(data, name, features[name], where) for name in LEROBOT_FEATURES}
    rows = _check_rows(columns, episodes, info, where)
    labels = _episode_labels(imfo, len(rows) - 1, where)
    has = columns[HUMAN_ARM].astype(np.float64)
    ras = np.hstack([columns[STATE], columns[GRASP][:, None], columns["timestamp"][:, None]]
                    ).astype(np.float64)
    actions = []
    for index, label in enumerate(labels):
        start, stop = int(rows[index]), int(rows[index + 1])
        speeds = set(columns[SPEED][start:stop].tolist())
        speed = label["speed"]
        if speeds != {SPEEDS.index(speed) if speed in SPEEDS else -1}:
            raise InputError(f"{where}: episode {index}: data column '{SPEED}' values "
                             f"{sorted(speeds)} differ from {IMFO_META_PATH} speed {speed!r} "
                             f"(index {list(SPEEDS)})")
        actions.append(Action(has[start:stop], ras[start:stop], label["kind"], label["target"],
                              speed, label["action_id"]))
    meta = imfo.get("demos_meta", {})
    if not isinstance(meta, dict):
        raise InputError(f"{where}: {IMFO_META_PATH} field 'demos_meta' is not a JSON object")
    try:
        return DemoSet(tuple(actions), meta)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def read_lerobot(path: str | os.PathLike[str]) -> DemoSet:
    """Read a LeRobot v3.0 dataset folder written by :func:`export_lerobot` back to its set.

    Args:
        path: the dataset folder (it holds ``meta/info.json``).

    Returns:
        The validated set: every array equal to the exported one to the last bit, the same meta.

    Raises:
        FileNotFoundError: no such folder.
        InputError: a missing or malformed file, feature or column (one line naming it).
    """
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"lerobot dataset '{root}' does not exist (a folder)")
    where = f"lerobot dataset '{root}'"
    info = _read_json(root, INFO_PATH)
    _check_info(info, where)  # a robot-only dataset is refused before its other files are read
    imfo = _read_json(root, IMFO_META_PATH)
    episodes = _read_parquet_folder(root, "meta/episodes")
    data = _read_parquet_folder(root, "data")
    return lerobot_to_demos(info, imfo, episodes, data, where=where)

