"""`imfo demos import FILE...`: BVH / C3D recordings or CSV actions into one demonstration set.

The handler parses arguments and delegates to ``imfo_runtime.demos`` (readers, then
``import_recording``; imported when first needed, so ``imfo --help`` stays fast). Several files
share one slow-down (the largest of their own) and, with no ``--thresholds``, one speed rule
(the tertiles of all their durations). ``--label [F.]S=KIND:TARGET[:GRASP]`` names segment S of
file F (default the first) by hand, instead of the nearest object.
"""

from __future__ import annotations

import argparse
import importlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imfo_runtime.errors import InputError

__all__ = ["IMPORTERS", "add_import_parser", "parse_label"]

_FORMATS = ("bvh", "c3d", "csv")
_SUFFIX_FORMATS = {".bvh": "bvh", ".c3d": "c3d", ".csv": "csv"}

IMPORTERS: dict[str, str | Callable[..., Any]] = {
    "bvh": "imfo_runtime.demos.bvh:read_bvh",
    "c3d": "imfo_runtime.demos.c3d_reader:read_c3d",
    "import_recording": "imfo_runtime.demos.import_recording:import_recording",
    "parse_mapping_text": "imfo_runtime.demos.skeleton:parse_mapping_text",
    "read_mapping_file": "imfo_runtime.demos.skeleton:read_mapping_file",
}
"""What ``imfo demos import`` calls, by name: ``"module:function"`` (imported when first needed,
so that argparse runs first) or a callable (tests put fakes here)."""


def _importer(name: str) -> Callable[..., Any]:
    entry = IMPORTERS[name]
    if callable(entry):
        return entry
    module, _, attr = entry.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"demos import: {module}.{attr} is not available in this installation "
                         f"({reason})") from None


def add_import_parser(demos_sub: argparse._SubParsersAction) -> None:
    """Add ``import`` to the ``demos`` group's subparsers."""
    imp_any = demos_sub.add_parser(
        "import", help="import motion-capture recordings (BVH, C3D) or CSV actions into one set",
        description="Import recordings into one demonstration set. BVH/C3D: each file is read "
                    "(--map, --units, --up), placed, cut into actions (--segment) and labelled; "
                    "CSV: one file per action (docs/demos.md). Action ids run on across the "
                    "files. Exit 2 on bad input, nothing written.")
    imp_any.add_argument("files", type=Path, nargs="+", metavar="FILE", help="recordings")
    imp_any.add_argument("--format", choices=_FORMATS, default=None,
                         help="bvh, c3d or csv (default: from the files' extension)")
    imp_any.add_argument("--segment", action=argparse.BooleanOptionalAction, default=None,
                         help="cut each BVH/C3D recording into actions (default) or keep it as "
                              "one action (--no-segment)")
    imp_any.add_argument("--map", default=None, metavar="M",
                         help="BVH/C3D joint (marker) names per role: a JSON file {role: name} "
                              "or text 'shoulder=RightArm,elbow=RightForeArm,...'")
    imp_any.add_argument("--units", choices=("m", "cm", "mm"), default=None,
                         help="the file's length unit (default: detected; CSV: metres, cm/mm "
                              "refused unless given)")
    imp_any.add_argument("--up", choices=("y", "z"), default=None,
                         help="the file's vertical axis (default: detected; CSV: z)")
    imp_any.add_argument("--thresholds", nargs=2, type=float, default=None,
                         metavar=("HIGH_BELOW", "LOW_FROM"),
                         help="speed-label thresholds (s); default: CSV 7 14, BVH/C3D the "
                              "tertiles of all the imported durations")
    imp_any.add_argument("--speed-threshold", type=float, default=None, metavar="V",
                         help="BVH/C3D segmentation threshold: fraction of the peak wrist "
                              "speed (default 0.15)")
    imp_any.add_argument("--frames", type=int, default=None, metavar="N",
                         help="BVH/C3D: frames per action (default: the importer's, 100)")
    imp_any.add_argument("--label", action="append", default=None, metavar="[F.]S=KIND:TARGET[:G]",
                         help="BVH/C3D: label segment S of file F (0-based; default file 0) by "
                              "hand, e.g. 1=reach:unknown or 0.2=place:cup_2:0 (grasp G "
                              "default: the object's usual grasp; -1 for unknown); repeatable")
    imp_any.add_argument("--kind", default=None, help="CSV: reach / grasp / place (else sidecar)")
    imp_any.add_argument("--target", default=None, help="CSV: the object (else sidecar)")
    imp_any.add_argument("--speed", default=None, help="CSV: the speed label (else duration)")
    imp_any.add_argument("--out", type=Path, required=True, help="output .npz")
    imp_any.add_argument("--json", action="store_true", help="print the report as JSON")
    imp_any.set_defaults(handler=_import)


def parse_label(text: str) -> tuple[int, int, tuple[str, str, int]]:
    """``[F.]S=KIND:TARGET[:GRASP]`` as ``(file index, segment index, (kind, target, grasp))``.

    Raises:
        InputError: one line naming ``--label``, the value and the form allowed.
    """
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.import_recording import check_label

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.schema import NO_GRASP, OBJECTS

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.targets import GRASP_OF_OBJECT

    form = ("[F.]S=KIND:TARGET[:GRASP] (F file and S segment indices from 0, e.g. "
            "1=reach:unknown or 0.2=place:cup_2:0)")
    where, _, label = text.partition("=")
    parts = label.split(":")
    try:
        file_text, _, segment_text = where.rpartition(".")
        file_index = int(file_text) if file_text else 0
        segment_index = int(segment_text)
        if file_index < 0 or segment_index < 0 or len(parts) not in (2, 3):
            raise ValueError
        kind, target = parts[0].strip(), parts[1].strip()
        if len(parts) == 3:
            grasp = int(parts[2])
        else:
            grasp = GRASP_OF_OBJECT[target] if target in OBJECTS else NO_GRASP
    except (ValueError, KeyError):
        raise InputError(f"--label: value {text!r} is not {form}") from None
    checked = check_label(f"--label: {text!r}:", (kind, target, grasp))
    return file_index, segment_index, (checked.kind, checked.target, checked.grasp_id)


def _labels_by_file(texts: list[str] | None, files: int) -> dict[int, dict[int, tuple[str, str, int]]]:
    chosen: dict[int, dict[int, tuple[str, str, int]]] = {}
    for text in texts or []:
        file_index, segment_index, label = parse_label(text)
        if file_index >= files:
            raise InputError(f"--label: value {text!r} names file {file_index}; "
                             f"{files} file(s) given (0..{files - 1})")
        if segment_index in chosen.setdefault(file_index, {}):
            raise InputError(f"--label: value {text!r} labels file {file_index} segment "
                             f"{segment_index} a second time")
        chosen[file_index][segment_index] = label
    return chosen


def _import_format(args: argparse.Namespace) -> str:
    if args.format is not None:
        return args.format
    found = {_SUFFIX_FORMATS.get(path.suffix.lower()) for path in args.files}
    if len(found) != 1 or None in found:
        names = ", ".join(sorted({path.suffix or "(none)" for path in args.files}))
        raise InputError(f"--format: not given and the file extensions ({names}) do not name "
                         "one of bvh, c3d, csv")
    return found.pop()


def _import_mapping(text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        if not path.is_file():
            raise InputError(f"--map: mapping file '{path}' does not exist")
        return dict(_importer("read_mapping_file")(path))
    return dict(_importer("parse_mapping_text")(text, source="--map"))


def _check_import_options(args: argparse.Namespace, fmt: str) -> None:
    if fmt == "csv":
        for flag, value in (("--map", args.map), ("--segment", args.segment), ("--label", args.label),
                            ("--speed-threshold", args.speed_threshold),
                            ("--frames", args.frames)):
            if value is not None:
                raise InputError(f"{flag}: value {value!r} does not apply to --format csv (one "
                                 "CSV file per action, in the robot frame)")
    else:
        for flag, value in (("--kind", args.kind), ("--target", args.target),
                            ("--speed", args.speed)):
            if value is not None:
                raise InputError(f"{flag}: value {value!r} applies to --format csv only ({fmt} "
                                 "actions are labelled from where they end)")
    if args.speed_threshold is not None and not 0 < args.speed_threshold < 1:
        raise InputError(f"--speed-threshold: value {args.speed_threshold:g} is not in (0, 1) "
                         "(a fraction of the peak wrist speed)")
    if args.frames is not None and args.frames < 2:
        raise InputError(f"--frames: value {args.frames} is not an integer >= 2")
    for path in args.files:
        if not path.is_file():
            raise FileNotFoundError(f"{fmt} file '{path}' does not exist")


def _import(args: argparse.Namespace) -> int:
    if len(args.files) == 1 and (args.files[0] / "meta" / "info.json").is_file():
        # late import: a LeRobot dataset folder (docs/lerobot.md) has its own reader and options
        from imfo_runtime.cli.demos_lerobot import import_lerobot_dataset

        return import_lerobot_dataset(args)
    fmt = _import_format(args)
    _check_import_options(args, fmt)
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import make_thresholds, save_demos

    limits = None if args.thresholds is None else make_thresholds(
        high_below=args.thresholds[0], low_from=args.thresholds[1])
    if fmt == "csv":
        demos, reports = _import_csv_files(args, limits or make_thresholds())
    else:
        demos, reports = _import_recordings(args, fmt, limits)
    if not len(demos):
        raise InputError(f"demos import: no action found in {len(args.files)} {fmt} file(s) "
                         "(try --no-segment or --speed-threshold)")
    path = save_demos(demos, args.out)
    files = [str(p) for p in args.files]
    if args.json:
        print(json.dumps({"out": str(path), "format": fmt, "files": files,
                          "actions": len(demos), "report": reports}, indent=2, default=str))
    else:
        for entry in reports:
            ids = entry.get("action_ids", [])
            span = f"ids {ids[0]}..{ids[-1]}" if ids else "no action"
            print(f"{entry['file']}: {len(ids)} action(s) ({span})")
            for note in entry.get("notes", []):
                print(f"  note: {note}")
            if isinstance(entry.get("time_scale"), int | float) and entry["time_scale"] != 1.0:
                print(f"  slowed x{entry['time_scale']:.3g} to keep the JACO's limits")
            segments = entry.get("segments")
            for seg in segments if isinstance(segments, list) else []:
                if isinstance(seg, dict) and seg.get("status") == "skipped":
                    print(f"  skipped segment {seg.get('index')}: {seg.get('reason')}")
        limits_used = demos.meta.get("thresholds", {})
        print(f"wrote {path}: {len(demos)} actions from {len(files)} {fmt} file(s); speeds: "
              + ", ".join(f"{sum(a.speed == s for a in demos)} {s}"
                          for s in ("low", "normal", "high"))
              + (f" (high < {limits_used['high_below']:.3g} s <= normal < "
                 f"{limits_used['low_from']:.3g} s <= low)" if limits_used else ""))
    return 0


def _import_csv_files(args: argparse.Namespace, limits) -> tuple[Any, list[dict[str, Any]]]:
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import import_csv_actions

    demos = import_csv_actions(args.files, kind=args.kind, target=args.target, speed=args.speed,
                               high_below=limits.high_below, low_from=limits.low_from,
                               units=args.units, up_axis=args.up)
    notes = list(demos.meta.get("notes", []))
    reports = []
    for path, action in zip(args.files, demos, strict=True):
        where = f"'{path}'"
        reports.append({"file": str(path), "action_ids": [action.action_id],
                        "kind": action.kind, "target": action.target, "speed": action.speed,
                        "duration_s": round(action.duration, 4), "frames": action.frames,
                        "notes": [n for n in notes if where in n]})
    return demos, reports


def _import_pass(args, reader, import_recording, mapping, segment, limits, *,
                 time_scale: float | None):
    """Every file read and imported, ids running on; ``time_scale`` None: each file's own."""
    actions: list[Any] = []
    metas: list[dict[str, Any]] = []
    reports: list[dict[str, Any]] = []
    next_id = 0
    labels = _labels_by_file(args.label, len(args.files))
    for number, path in enumerate(args.files):
        recording = reader(path, mapping=mapping, units=args.units, up_axis=args.up)
        options: dict[str, Any] = {"segment": segment, "speed_threshold": args.speed_threshold,
                                   "thresholds": limits, "first_action_id": next_id}
        if number in labels:
            options["labels"] = labels[number]
        if time_scale is not None:
            options["time_scale"] = time_scale
        if args.frames is not None:
            options["frames"] = args.frames
        result = import_recording(recording, **options)
        found = list(result.demos)
        ids = [a.action_id for a in found]
        taken = {a.action_id for a in actions}
        clash = [i for i in ids if i in taken]
        if clash:
            raise InputError(f"demos import: '{path}' gave action id {clash[0]} twice "
                             f"(first_action_id {next_id})")
        actions.extend(found)
        metas.append(dict(result.demos.meta))
        reports.append({"file": str(path), "action_ids": ids, **_plain(result.report)})
        next_id = max([next_id - 1, *ids]) + 1
    return actions, metas, reports


def _import_recordings(args: argparse.Namespace, fmt: str,
                       limits) -> tuple[Any, list[dict[str, Any]]]:
    """Each file read and imported (ids running on); several files share the largest of their
    slow-downs; with no --thresholds the speed labels are the tertiles of all the files'
    durations together (one set, one rule)."""
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import DemoSet

    mapping = _import_mapping(args.map)
    reader = _importer(fmt)
    import_recording = _importer("import_recording")
    segment = True if args.segment is None else bool(args.segment)
    actions, metas, reports = _import_pass(args, reader, import_recording, mapping, segment,
                                           limits, time_scale=None)
    common = max((float(m.get("time_scale", 1.0)) for m in metas), default=1.0)
    if len(args.files) > 1 and any(float(m.get("time_scale", 1.0)) < common for m in metas):
        # one set, one slow-down: the files keep their speeds relative to each other
        own = [r.get("time_scale") for r in reports]
        actions, metas, reports = _import_pass(args, reader, import_recording, mapping,
                                               segment, limits, time_scale=common)
        reports = [{**r, "own_time_scale": o} for r, o in zip(reports, own, strict=True)]
    thresholds = dict(metas[0].get("thresholds", {})) if metas else {}
    if limits is None and len(args.files) > 1 and actions:
        # late import: keeps mujoco, scipy off this module's import path
        from imfo_runtime.demos.human_retarget import relative_speed_labels

        speeds = relative_speed_labels([a.duration for a in actions])
        actions = [a.with_speed(speed) for a, speed in zip(actions, speeds.labels, strict=True)]
        thresholds = speeds.thresholds.to_dict()
    elif limits is not None:
        thresholds = limits.to_dict()
    meta = {**(metas[0] if metas else {}), "source": fmt, "files": [p.name for p in args.files],
            "thresholds": thresholds, "overrides": {}, "seed": None,
            "imports": [{k: v for k, v in m.items() if k not in ("schema_version", "overrides")}
                        for m in metas]}
    meta.pop("segments", None)  # per file, under "imports"
    meta.pop("retargeted", None)
    meta["retargeted"] = [a.action_id for a in actions]
    return DemoSet(tuple(actions), meta), reports


def _plain(report: Any) -> dict[str, Any]:
    """The importer's report as JSON-ready data (keys that clash with ours are prefixed)."""
    data = json.loads(json.dumps(dict(report or {}), default=str))
    return {(f"report_{k}" if k in ("file", "action_ids") else k): v for k, v in data.items()}
