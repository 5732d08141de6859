"""Demonstration files: ``.npz`` (no pickle, JSON meta with schema version) and CSV recordings.

The ``.npz`` layout (see docs/demos.md): ``has`` (N, 11) and ``ras`` (N, 8) float64, every action's
frames stacked in order; ``frames``, ``action_id`` (A,) int64; ``kind``, ``target``, ``speed`` (A,)
unicode; ``meta`` the UTF-8 bytes of a JSON object (uint8) holding ``schema_version``.

The archive is written member by member with a fixed zip timestamp (``np.savez`` stamps the
current time into every member, so two saves of the same data would differ in bytes) and through
:func:`~imfo_runtime.atomic.atomic_path`, so a failure never leaves a half-written file. The result
is an ordinary ``.npz``: ``np.load(path, allow_pickle=False)`` reads it.
"""

from __future__ import annotations

import csv
import io
import json
import os
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from imfo_runtime.atomic import atomic_path, atomic_write_text
from imfo_runtime.demos.labels import label_speed, make_thresholds
from imfo_runtime.demos.schema import (
    HAS_COLUMNS,
    RAS_COLUMNS,
    SCHEMA_VERSION,
    Action,
    DemoSet,
    check_schema_version,
    validate_action,
)
from imfo_runtime.errors import FrameError, InputError
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.kinematics import grip_path

__all__ = [
    "CSV_COLUMNS",
    "export_csv_action",
    "import_csv_action",
    "import_csv_actions",
    "load_demos",
    "save_demos",
]

CSV_COLUMNS: tuple[str, ...] = (
    "t", *HAS_COLUMNS[:9], "grasp", *RAS_COLUMNS[:6],
)
"""Columns of a recorded action's CSV file (header row required, any order)."""

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_REQUIRED = ("meta", "has", "ras", "frames", "action_id", "kind", "target", "speed")


def _npz_bytes_member(archive: zipfile.ZipFile, name: str, array: np.ndarray) -> None:
    info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    with archive.open(info, "w", force_zip64=True) as member:
        np.lib.format.write_array(member, np.ascontiguousarray(array), allow_pickle=False)


def save_demos(demos: DemoSet, path: str | os.PathLike[str]) -> Path:
    """Write a set to ``path`` (.npz) atomically; same set, same bytes.

    Args:
        demos: the (validated) set.
        path: the target file.

    Returns:
        The target path.
    """
    meta = json.dumps(dict(demos.meta), sort_keys=True, allow_nan=False).encode("utf-8")
    arrays: dict[str, np.ndarray] = {
        "meta": np.frombuffer(meta, dtype=np.uint8),
        "has": demos.has_matrix() if len(demos) else np.zeros((0, len(HAS_COLUMNS))),
        "ras": demos.ras_matrix() if len(demos) else np.zeros((0, len(RAS_COLUMNS))),
        "frames": np.array([a.frames for a in demos], dtype=np.int64),
        "action_id": np.array([a.action_id for a in demos], dtype=np.int64),
        "kind": np.array([a.kind for a in demos], dtype="<U16"),
        "target": np.array([a.target for a in demos], dtype="<U16"),
        "speed": np.array([a.speed for a in demos], dtype="<U16"),
    }
    target = Path(path)
    with atomic_path(target, suffix=".npz") as tmp:
        with zipfile.ZipFile(tmp, mode="w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, array in arrays.items():
                _npz_bytes_member(archive, name, array)
    return target


def _read_npz(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    where = f"demos file '{path}'"
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":
        raise InputError(f"{where}: not an .npz archive (truncated or corrupt; first bytes "
                         f"{magic!r})")
    try:
        with np.load(path, allow_pickle=False) as archive:
            missing = [name for name in _REQUIRED if name not in archive.files]
            if missing:
                raise InputError(f"{where}: entry '{missing[0]}' is missing (not a demos file, "
                                 "or truncated)")
            meta = json.loads(bytes(archive["meta"].astype(np.uint8)).decode("utf-8"))
            if not isinstance(meta, dict):
                raise InputError(f"{where}: entry 'meta' is not a JSON object")
            check_schema_version(meta.get("schema_version"), source=where)
            arrays = {name: archive[name] for name in _REQUIRED if name != "meta"}
    except InputError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError,
            UnicodeDecodeError) as exc:
        if isinstance(exc, FileNotFoundError | IsADirectoryError | PermissionError):
            raise
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{where}: truncated or corrupt ({reason})") from None
    return meta, arrays


def load_demos(path: str | os.PathLike[str]) -> DemoSet:
    """Read and validate a set written by :func:`save_demos`.

    Raises:
        FileNotFoundError: no such file.
        InputError: unknown schema version, truncated/corrupt file, or any invalid action
            (one line naming the action, field and value).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demos file '{path}' does not exist")
    meta, arrays = _read_npz(path)
    where = f"demos file '{path}'"
    frames = arrays["frames"].astype(np.int64)
    count = frames.shape[0]
    for name in ("action_id", "kind", "target", "speed"):
        if arrays[name].shape != (count,):
            raise InputError(f"{where}: entry '{name}' has shape {arrays[name].shape}, not "
                             f"({count},) like 'frames'")
    total = int(frames.sum()) if count else 0
    for name in ("has", "ras"):
        if arrays[name].ndim != 2 or arrays[name].shape[0] != total:
            raise InputError(f"{where}: entry '{name}' has shape {arrays[name].shape}, not "
                             f"({total}, ...) rows as 'frames' says (truncated or corrupt)")
    if np.any(frames < 0):
        raise InputError(f"{where}: entry 'frames' holds a negative count")
    stops = np.cumsum(frames)
    actions = []
    for index in range(count):
        start, stop = int(stops[index] - frames[index]), int(stops[index])
        actions.append(Action(
            has=arrays["has"][start:stop], ras=arrays["ras"][start:stop],
            kind=str(arrays["kind"][index]), target=str(arrays["target"][index]),
            speed=str(arrays["speed"][index]), action_id=int(arrays["action_id"][index]),
        ))
    return DemoSet(tuple(actions), meta)


def _sidecar(path: Path) -> dict[str, Any]:
    side = path.with_suffix(".json")
    if not side.is_file():
        return {}
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"sidecar '{side}': not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"sidecar '{side}': not a JSON object")
    return data


_POSITION_COLUMNS = CSV_COLUMNS[1:10]
_UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_UP_AXES = ("z", "y")
_MAX_METRES = 5.0
"""A joint-centre coordinate beyond this (m) is no person's arm next to the JACO: the file's
positions are in cm or mm."""
_MS_SPAN = 600.0
"""A single action whose timestamps span more than this (s) but under 60 s once divided by 1000
was logged in milliseconds (the protocol's durations are 1..60 s)."""


def _decode_csv(path: Path, notes: list[str]) -> str:
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        notes.append(f"csv '{path}': line {line} is not UTF-8 (byte {data[exc.start]:#04x}); "
                     "the file was read as Latin-1")
        return data.decode("latin-1")


def _delimiter(header_line: str) -> str:
    counts = {sep: header_line.count(sep) for sep in (",", ";", "\t")}
    return max(counts, key=lambda sep: counts[sep]) if any(counts.values()) else ","


def _read_csv_rows(path: Path, notes: list[str] | None = None
                   ) -> tuple[np.ndarray, list[int]]:
    """The :data:`CSV_COLUMNS` values of every data row and each row's line number in the file.

    Accepts a UTF-8 byte-order mark, ``,`` ``;`` or tab separators (with ``;`` or tab a decimal
    comma is read as a point) and Latin-1 bytes (read as Latin-1, with a note in ``notes``).
    """
    notes = [] if notes is None else notes
    text = _decode_csv(path, notes)
    first = next((line for line in text.splitlines()
                  if line.strip() and not line.lstrip().startswith("#")), "")
    sep = _delimiter(first)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=sep)
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        for row in reader:
            if not any(cell.strip() for cell in row) or row[0].lstrip().startswith("#"):
                continue
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise InputError(f"csv '{path}': line {reader.line_num} is not valid CSV ({exc})") from None
    if not rows:
        raise InputError(f"csv '{path}': empty file (line 1: header row "
                         f"{', '.join(CSV_COLUMNS)} expected)")
    header = [name.strip() for name in rows[0]]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        raise InputError(f"csv '{path}': column '{missing[0]}' is missing from the header on "
                         f"line {lines[0]} (columns: {', '.join(CSV_COLUMNS)}; separator "
                         f"{sep!r})")
    where = [header.index(name) for name in CSV_COLUMNS]
    values = np.empty((len(rows) - 1, len(CSV_COLUMNS)))
    for index, row in enumerate(rows[1:]):
        line = lines[index + 1]
        if len(row) != len(header):
            raise InputError(f"csv '{path}': line {line} has {len(row)} values, the header "
                             f"{len(header)}")
        for out, col in enumerate(where):
            cell = row[col].strip()
            if sep != ",":
                cell = cell.replace(",", ".")
            try:
                values[index, out] = float(cell)
            except ValueError:
                raise InputError(f"csv '{path}': line {line} column '{CSV_COLUMNS[out]}' value "
                                 f"{row[col]!r} is not a number") from None
    return values, lines[1:]


def _check_choice(path: Path, name: str, value: str | None, allowed: tuple[str, ...]) -> None:
    if value is not None and value not in allowed:
        raise InputError(f"csv '{path}': field '{name}' value {value!r} is not one of "
                         f"{', '.join(allowed)}")


def _convert_units(path: Path, values: np.ndarray, lines: list[int], units: str | None,
                   up_axis: str | None, notes: list[str]) -> np.ndarray:
    """Positions to metres (refusing cm/mm unless ``units`` says so), y-up to z-up, ms to s."""
    values = values.copy()
    positions = values[:, 1:10]
    if units is None:
        finite = np.where(np.isfinite(positions), np.abs(positions), 0.0)
        if finite.size and finite.max() > _MAX_METRES:
            row, col = (int(i) for i in np.unravel_index(np.argmax(finite), finite.shape))
            guess = "mm" if finite.max() > 300.0 else "cm"
            raise InputError(f"csv '{path}': line {lines[row]} column '{_POSITION_COLUMNS[col]}' "
                             f"value {positions[row, col]:g} is not a position in metres "
                             f"(|value| > {_MAX_METRES:g} m; looks like {guess}: convert with "
                             f"--units {guess})")
    elif units != "m":
        positions *= _UNIT_SCALE[units]
        notes.append(f"csv '{path}': positions converted from {units} to m")
    if up_axis == "y":
        # y up -> z up: a +90 degree turn about x, (x, y, z) -> (x, -z, y), for each joint centre.
        for base in (0, 3, 6):
            y, z = positions[:, base + 1].copy(), positions[:, base + 2].copy()
            positions[:, base + 1], positions[:, base + 2] = -z, y
        notes.append(f"csv '{path}': y-up positions turned to z-up")
    values[:, 1:10] = positions
    times = values[:, 0]
    if times.size >= 2 and np.all(np.isfinite(times)):
        span = float(times[-1] - times[0])
        if span > _MS_SPAN and span / 1000.0 <= 60.0:
            values[:, 0] = times / 1000.0
            notes.append(f"csv '{path}': column 't' spans {span:g} (milliseconds: converted to "
                         f"{span / 1000.0:g} s)")
    return values


WRIST_FK_TOLERANCE = 0.05
"""Largest distance (m) between a recorded wrist and the JACO's grip site (its forward kinematics
of the same row) plus the retargeting offset: kinesthetic teaching holds the two together."""


def _check_wrist_against_joints(path: Path, action: Action, lines: list[int],
                                notes: list[str] | None) -> None:
    """Where a row has both, the wrist should sit where the robot row's grip site puts it: a
    note (not a refusal: a person's wrist centre is not the robot's grip) names the worst line."""

    gap = np.linalg.norm(grip_path(action.joints) - hand_to_grip(action.has[:, 6:9]), axis=1)
    worst = int(np.argmax(gap))
    if gap[worst] > WRIST_FK_TOLERANCE and notes is not None:
        line = lines[worst] if worst < len(lines) else "?"
        notes.append(f"csv '{path}': line {line}: field 'wrist' is {1000 * gap[worst]:.0f} mm "
                     f"from the JACO's grip site of j1..j6 plus the retargeting offset (more "
                     f"than {1000 * WRIST_FK_TOLERANCE:.0f} mm: wrong units, axes or joint "
                     "columns?)")


def _validated(path: Path, action: Action, lines: list[int],
               notes: list[str] | None = None) -> Action:
    """:func:`validate_action`, its error prefixed with the file and the frame's line; then the
    wrist against the robot row's forward kinematics (a note)."""
    try:
        checked = validate_action(action)
        _check_wrist_against_joints(path, checked, lines, notes)
        return checked
    except InputError as exc:
        message = str(exc)
        if isinstance(exc, FrameError) and exc.frame < len(lines):
            raise InputError(f"csv '{path}': line {lines[exc.frame]}: {message}") from None
        raise InputError(f"csv '{path}': {message}") from None


def import_csv_action(
    path: str | os.PathLike[str],
    *,
    kind: str | None = None,
    target: str | None = None,
    speed: str | None = None,
    action_id: int | None = None,
    high_below: float = 7.0,
    low_from: float = 14.0,
    units: str | None = None,
    up_axis: str | None = None,
    notes: list[str] | None = None,
) -> Action:
    """Read one recorded action from a CSV file (columns :data:`CSV_COLUMNS`, header first).

    Labels come from the arguments, else from a sidecar ``<name>.json`` next to the file
    (keys ``kind``, ``target``, ``speed``, ``action_id``); a missing speed is labelled from the
    duration with the thresholds. Timestamps are shifted so the first one is 0 (recorders log
    clock time); everything else is checked by :func:`validate_action`.

    The reader takes a UTF-8 byte-order mark, ``,`` ``;`` or tab separators (a decimal comma
    with ``;`` / tab), and Latin-1 bytes (with a note). Positions must be metres: a coordinate
    beyond 5 m is refused as cm/mm unless ``units`` ("m", "cm", "mm") says what the file holds
    (then converted); ``up_axis="y"`` turns y-up positions to z-up. Timestamps logged in
    milliseconds (a span over 600 that is under 60 s once divided by 1000) are converted, with
    a note. Every error names the file and, where there is one, the line.

    Args:
        notes: a list that receives one line per conversion made (decoding, units, time).

    Returns:
        The validated action.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"csv '{path}' does not exist")
    _check_choice(path, "units", units, tuple(_UNIT_SCALE))
    _check_choice(path, "up_axis", up_axis, _UP_AXES)
    notes = [] if notes is None else notes
    side = _sidecar(path)
    values, lines = _read_csv_rows(path, notes)
    values = _convert_units(path, values, lines, units, up_axis, notes)
    kind = kind if kind is not None else side.get("kind")
    target = target if target is not None else side.get("target")
    action_id = action_id if action_id is not None else side.get("action_id", 0)
    for name, value in (("kind", kind), ("target", target)):
        if value is None:
            raise InputError(f"csv '{path}': field '{name}' is not given (pass it, or put it in "
                             f"the sidecar {path.with_suffix('.json').name})")
    assert kind is not None and target is not None  # the loop above raised otherwise
    times = values[:, 0] - (values[0, 0] if values.shape[0] and np.isfinite(values[0, 0]) else 0.0)
    grasp = values[:, 10:11]
    has = np.hstack([values[:, 1:10], grasp, times[:, None]])
    ras = np.hstack([values[:, 11:17], grasp, times[:, None]])
    if speed is None:
        speed = side.get("speed")
    if speed is None:
        make_thresholds(high_below=high_below, low_from=low_from)
        duration = float(times[-1]) if times.size >= 2 and np.isfinite(times[-1]) else float("nan")
        speed = label_speed(duration, high_below=high_below, low_from=low_from) \
            if duration > 0 else "normal"  # an invalid time column is reported by validation
    return _validated(path, Action(has, ras, kind, target, speed, action_id), lines, notes)


def import_csv_actions(
    paths: Iterable[str | os.PathLike[str]],
    *,
    kind: str | None = None,
    target: str | None = None,
    speed: str | None = None,
    high_below: float = 7.0,
    low_from: float = 14.0,
    units: str | None = None,
    up_axis: str | None = None,
    first_action_id: int = 0,
) -> DemoSet:
    """Read one CSV file per action into a set; ids are ``first_action_id``, +1, ... in order.

    Labels given (argument or sidecar) that differ from the duration's label are recorded as
    hand overrides in ``meta["overrides"]``, so a later relabel keeps them. ``units`` and
    ``up_axis`` as in :func:`import_csv_action`; its notes are kept in ``meta["notes"]``.
    """
    limits = make_thresholds(high_below=high_below, low_from=low_from)
    actions: list[Action] = []
    overrides: dict[str, str] = {}
    files: list[str] = []
    notes: list[str] = []
    for index, path in enumerate(paths, start=first_action_id):
        action = import_csv_action(path, kind=kind, target=target, speed=speed, action_id=index,
                                   high_below=limits.high_below, low_from=limits.low_from,
                                   units=units, up_axis=up_axis, notes=notes)
        auto = label_speed(action.duration, high_below=limits.high_below, low_from=limits.low_from)
        if action.speed != auto:
            overrides[str(index)] = action.speed
        actions.append(action)
        files.append(Path(path).name)
    if not actions:
        raise InputError("import_csv_actions: field 'paths' is empty (one CSV file per action)")
    return DemoSet(tuple(actions), {"schema_version": SCHEMA_VERSION, "source": "csv",
                                    "files": files, "seed": None,
                                    "thresholds": limits.to_dict(), "overrides": overrides,
                                    "notes": notes})


def export_csv_action(action: Action, path: str | os.PathLike[str], *,
                      sidecar: bool = True) -> Path:
    """Write one action as a CSV file in the import format (and its JSON sidecar), atomically."""
    path = Path(path)
    table = np.hstack([action.has[:, 10:11], action.has[:, :9], action.has[:, 9:10],
                       action.ras[:, :6]])
    lines = [",".join(CSV_COLUMNS)]
    lines += [",".join(repr(float(v)) for v in row) for row in table]
    atomic_write_text(path, "\n".join(lines) + "\n")
    if sidecar:
        meta: Mapping[str, Any] = {"kind": action.kind, "target": action.target,
                                   "speed": action.speed, "action_id": action.action_id}
        atomic_write_text(path.with_suffix(".json"), json.dumps(meta, sort_keys=True) + "\n")
    return path
