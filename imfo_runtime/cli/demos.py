"""`imfo demos ...`: generate, inspect, import, merge, split, relabel and plot demonstration files.

Handlers only parse arguments and delegate to ``imfo_runtime.demos`` (imported inside, so that
``imfo --help`` stays fast).

Exit status: 0 done; 1 ``demos info`` found a set over the JACO's limits (``--allow-violations``
exits 0); 2 bad input (one line on stderr naming the option or file, the value and what is
allowed). Every output file is written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from imfo_runtime.errors import InputError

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


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demos`` group to ``sub``."""
    group = sub.add_parser("demos", help="demonstrations: generate, inspect, import, relabel, plot")
    demos_sub = group.add_subparsers(dest="demos_command", metavar="SUBCOMMAND", required=True)

    gen = demos_sub.add_parser("generate", help="generate the paper's 30 synthetic demonstrations")
    gen.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    gen.add_argument("--out", type=Path, default=Path("data/demos.npz"), help="output .npz")
    gen.add_argument("--per-speed", type=int, default=10, help="actions per speed class")
    gen.add_argument("--frames", type=int, default=100, help="frames per action")
    gen.add_argument("--figure", type=Path, default=None, help="also write the hand-path PNG")
    gen.set_defaults(handler=_generate)

    info = demos_sub.add_parser("info", help="counts, durations and limit checks of a demos file")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON for scripts")
    info.add_argument("--allow-violations", action="store_true",
                      help="exit 0 even when the limit checks are VIOLATED (for inspection; "
                           "default: exit 1)")
    info.set_defaults(handler=_info)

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
    imp_any.add_argument("--kind", default=None, help="CSV: reach / grasp / place (else sidecar)")
    imp_any.add_argument("--target", default=None, help="CSV: the object (else sidecar)")
    imp_any.add_argument("--speed", default=None, help="CSV: the speed label (else duration)")
    imp_any.add_argument("--out", type=Path, required=True, help="output .npz")
    imp_any.add_argument("--json", action="store_true", help="print the report as JSON")
    imp_any.set_defaults(handler=_import)

    merge = demos_sub.add_parser(
        "merge", help="merge demos files into one (ids renumbered 0.. in order)",
        description="Merge two or more demos files into one: the actions in file order with ids "
                    "renumbered 0, 1, ... (the old -> new ids are printed), labels overrides "
                    "carried over, meta['sources'] naming each input. Refused (exit 2) when the "
                    "inputs differ in schema version, frames per action or speed thresholds.")
    merge.add_argument("files", type=Path, nargs="+", metavar="FILE", help="two or more .npz")
    merge.add_argument("--out", type=Path, required=True, help="output .npz")
    merge.add_argument("--json", action="store_true", help="print the id map as JSON")
    merge.set_defaults(handler=_merge)

    split = demos_sub.add_parser(
        "split", help="split a demos file: held-out ids to --test, the rest to --train",
        description="Write the held-out actions to --test and the others to --train (ids kept). "
                    "Both files are written completely before either is renamed into place.")
    split.add_argument("file", type=Path)
    split.add_argument("--holdout", type=int, nargs="+", required=True, metavar="ID",
                       help="action ids to hold out")
    split.add_argument("--train", type=Path, required=True, help="output .npz: the rest")
    split.add_argument("--test", type=Path, required=True, help="output .npz: the held-out ids")
    split.add_argument("--json", action="store_true", help="print the split as JSON")
    split.set_defaults(handler=_split)

    imp = demos_sub.add_parser("import-csv", help="import real recordings (one CSV per action)")
    imp.add_argument("files", type=Path, nargs="+", help="CSV files (see docs/demos.md)")
    imp.add_argument("--out", type=Path, required=True, help="output .npz")
    imp.add_argument("--kind", default=None, help="reach / grasp / place (else from sidecar)")
    imp.add_argument("--target", default=None, help="cup_1 / cup_2 / bowl / tray (else sidecar)")
    imp.add_argument("--speed", default=None, help="low / normal / high (else from the duration)")
    imp.add_argument("--high-below", type=float, default=7.0, help="threshold (s), default 7")
    imp.add_argument("--low-from", type=float, default=14.0, help="threshold (s), default 14")
    imp.set_defaults(handler=_import_csv)

    exp = demos_sub.add_parser("export-csv", help="write every action as a CSV file + sidecar")
    exp.add_argument("file", type=Path)
    exp.add_argument("--out", type=Path, required=True, help="output folder")
    exp.set_defaults(handler=_export_csv)

    rel = demos_sub.add_parser("relabel", help="relabel speeds by thresholds, with overrides")
    rel.add_argument("file", type=Path)
    rel.add_argument("--high-below", type=float, default=None, help="new threshold (s)")
    rel.add_argument("--low-from", type=float, default=None, help="new threshold (s)")
    rel.add_argument("--override", action="append", default=[], metavar="ID=SPEED",
                     help="set one action's label by hand (repeatable)")
    rel.add_argument("--clear", action="append", type=int, default=[], metavar="ID",
                     help="drop one action's hand label (repeatable)")
    rel.add_argument("--out", type=Path, default=None, help="output (default: rewrite FILE)")
    rel.set_defaults(handler=_relabel)

    fig = demos_sub.add_parser("figure", help="PNG of the hand paths coloured by speed")
    fig.add_argument("file", type=Path)
    fig.add_argument("--out", type=Path, required=True, help="output .png")
    fig.set_defaults(handler=_figure)


def _generate(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import generate_demos, save_demos

    started = time.perf_counter()
    demos = generate_demos(seed=args.seed, per_speed=args.per_speed, frames=args.frames)
    elapsed = time.perf_counter() - started
    path = save_demos(demos, args.out)
    counts = ", ".join(f"{sum(a.speed == s for a in demos)} {s}" for s in ("low", "normal", "high"))
    print(f"wrote {path}: {len(demos)} actions ({counts}), {path.stat().st_size / 1024:.0f} KiB, "
          f"generated in {elapsed:.2f} s")
    if args.figure is not None:
        from imfo_runtime.figures_demos import plot_hand_paths

        print(f"wrote {plot_hand_paths(demos, path=args.figure)}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import format_summary, load_demos, summarize_demos

    summary = summarize_demos(load_demos(args.file))
    print(json.dumps(summary, sort_keys=True) if args.json else format_summary(summary))
    if summary["limits_ok"] or args.allow_violations:
        return 0
    from imfo_runtime.demos.summary import format_violation

    worst = summary["violations"][0] if summary["violations"] else None
    detail = format_violation(worst).strip() if worst else "limits VIOLATED"
    print(f"imfo: {args.file}: {detail} ({len(summary['violations'])} action(s) over a limit; "
          "--allow-violations exits 0)", file=sys.stderr)
    return 1


def _import_csv(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import import_csv_actions, save_demos

    demos = import_csv_actions(args.files, kind=args.kind, target=args.target, speed=args.speed,
                               high_below=args.high_below, low_from=args.low_from)
    path = save_demos(demos, args.out)
    print(f"wrote {path}: {len(demos)} actions from {len(args.files)} CSV file(s)")
    return 0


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
        for flag, value in (("--map", args.map), ("--segment", args.segment),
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
    fmt = _import_format(args)
    _check_import_options(args, fmt)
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
    for path in args.files:
        recording = reader(path, mapping=mapping, units=args.units, up_axis=args.up)
        options: dict[str, Any] = {"segment": segment, "speed_threshold": args.speed_threshold,
                                   "thresholds": limits, "first_action_id": next_id}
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


def _id_ranges(mapping: dict[int, int]) -> str:
    """``{0: 5, 1: 6, 2: 7}`` as ``0..2 -> 5..7`` (runs of consecutive ids), else listed."""
    pairs = sorted(mapping.items())
    runs: list[list[tuple[int, int]]] = []
    for old, new in pairs:
        if runs and old == runs[-1][-1][0] + 1 and new == runs[-1][-1][1] + 1:
            runs[-1].append((old, new))
        else:
            runs.append([(old, new)])
    return ", ".join(f"{r[0][0]}->{r[0][1]}" if len(r) == 1 else
                     f"{r[0][0]}..{r[-1][0]} -> {r[0][1]}..{r[-1][1]}" for r in runs)


def merge_demosets(sets: Sequence[Any], names: Sequence[str]) -> tuple[Any, list[dict[int, int]]]:
    """One set from several: ids renumbered 0.. in order, overrides carried, sources listed.

    Raises:
        InputError: the sets differ in schema version, frames per action or thresholds.
    """
    from imfo_runtime.demos import Action, DemoSet
    from imfo_runtime.demos.labels import thresholds_of

    if len(sets) < 2:
        raise InputError(f"demos merge: {len(sets)} file(s) given; merging needs two or more")
    first, first_name = sets[0], names[0]

    def frames_of(demos) -> int | None:
        counts = {a.frames for a in demos}
        return counts.pop() if len(counts) == 1 else None

    for demos, name in zip(sets[1:], names[1:], strict=True):
        version, base = demos.meta.get("schema_version"), first.meta.get("schema_version")
        if version != base:
            raise InputError(f"demos merge: '{name}' field 'schema_version' value {version!r} "
                             f"differs from {base!r} in '{first_name}' (convert first)")
        frames, base_frames = frames_of(demos), frames_of(first)
        if frames is not None and base_frames is not None and frames != base_frames:
            raise InputError(f"demos merge: '{name}' field 'frames' value {frames} per action "
                             f"differs from {base_frames} in '{first_name}' (resample to one "
                             "frame count first)")
        limits, base_limits = thresholds_of(demos), thresholds_of(first)
        if limits != base_limits:
            raise InputError(f"demos merge: '{name}' field 'thresholds' value "
                             f"{limits.high_below:g}/{limits.low_from:g} s differs from "
                             f"{base_limits.high_below:g}/{base_limits.low_from:g} s in "
                             f"'{first_name}' (imfo demos relabel one of them first)")
    actions, maps, overrides, sources = [], [], {}, []
    for demos, name in zip(sets, names, strict=True):
        mapping: dict[int, int] = {}
        for action in demos:
            new = len(actions)
            mapping[action.action_id] = new
            actions.append(Action(action.has, action.ras, action.kind, action.target,
                                  action.speed, new))
        for old, speed in dict(demos.meta.get("overrides", {})).items():
            if int(old) in mapping:
                overrides[str(mapping[int(old)])] = speed
        maps.append(mapping)
        sources.append({"file": name, "source": demos.meta.get("source"),
                        "seed": demos.meta.get("seed"), "actions": len(demos),
                        "ids": {str(k): v for k, v in mapping.items()}})
    seeds = {demos.meta.get("seed") for demos in sets}
    meta = {**dict(first.meta), "source": "merge", "sources": sources, "overrides": overrides,
            "seed": seeds.pop() if len(seeds) == 1 else None}
    return DemoSet(tuple(actions), meta), maps


def _merge(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import load_demos, save_demos

    sets = [load_demos(path) for path in args.files]
    merged, maps = merge_demosets(sets, [str(p) for p in args.files])
    path = save_demos(merged, args.out)
    if args.json:
        print(json.dumps({"out": str(path), "actions": len(merged),
                          "files": [{"file": str(f), "ids": {str(k): v for k, v in m.items()}}
                                    for f, m in zip(args.files, maps, strict=True)]}, indent=2))
    else:
        for name, mapping in zip(args.files, maps, strict=True):
            print(f"{name}: {len(mapping)} action(s), ids {_id_ranges(mapping) or '-'}")
        print(f"wrote {path}: {len(merged)} actions from {len(args.files)} files")
    return 0


def split_demoset(demos: Any, holdout: Sequence[int], *, source: str) -> tuple[Any, Any]:
    """(train, test): the actions whose ids are not / are in ``holdout`` (ids kept).

    Raises:
        InputError: an id not in the set, or a split that leaves either part empty.
    """
    known = set(demos.action_ids)
    for action_id in holdout:
        if action_id not in known:
            raise InputError(f"--holdout: value {action_id} is not an action id of '{source}' "
                             f"(ids {_id_list(sorted(known))})")
    held = set(holdout)
    if held == known:
        raise InputError(f"--holdout: holds out all {len(known)} actions of '{source}'; the "
                         "--train set would be empty")
    parts = []
    for part, keep in (("train", lambda i: i not in held), ("test", lambda i: i in held)):
        chosen = tuple(a for a in demos if keep(a.action_id))
        ids = {a.action_id for a in chosen}
        overrides = {k: v for k, v in dict(demos.meta.get("overrides", {})).items()
                     if int(k) in ids}
        parts.append(demos.replace_actions(chosen, overrides=overrides, split={
            "from": source, "part": part, "holdout": sorted(held)}))
    return parts[0], parts[1]


def _id_list(ids: Sequence[int]) -> str:
    if ids and list(ids) == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}..{ids[-1]}"
    return ", ".join(map(str, ids)) or "none"


def _split(args: argparse.Namespace) -> int:
    from imfo_runtime.atomic import atomic_path
    from imfo_runtime.demos import load_demos, save_demos

    if args.train.resolve() == args.test.resolve():
        raise InputError(f"--test: value '{args.test}' is the --train file too; give two files")
    demos = load_demos(args.file)
    train, test = split_demoset(demos, args.holdout, source=str(args.file))
    # Both written completely before either is renamed into place.
    with atomic_path(args.train, suffix=".npz") as train_tmp, \
            atomic_path(args.test, suffix=".npz") as test_tmp:
        save_demos(train, train_tmp)
        save_demos(test, test_tmp)
    if args.json:
        print(json.dumps({"train": {"file": str(args.train), "ids": list(train.action_ids)},
                          "test": {"file": str(args.test), "ids": list(test.action_ids)}},
                         indent=2))
    else:
        print(f"wrote {args.train}: {len(train)} actions; {args.test}: {len(test)} actions "
              f"(ids {_id_list(list(test.action_ids))})")
    return 0


def _export_csv(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import export_csv_action, load_demos

    demos = load_demos(args.file)
    for action in demos:
        export_csv_action(action, args.out / f"action_{action.action_id:03d}.csv")
    print(f"wrote {len(demos)} CSV files (+ JSON sidecars) to {args.out}")
    return 0


def _parse_override(text: str) -> tuple[int, str]:
    key, sep, speed = text.partition("=")
    try:
        if not sep:
            raise ValueError
        return int(key), speed.strip()
    except ValueError:
        raise InputError(f"--override: value {text!r} is not ID=SPEED (e.g. 3=high)") from None


def _relabel(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import load_demos, relabel, save_demos

    demos = load_demos(args.file)
    overrides: dict[int, str | None] = dict(_parse_override(text) for text in args.override)
    overrides.update({action_id: None for action_id in args.clear})
    result = relabel(demos, high_below=args.high_below, low_from=args.low_from,
                     overrides=overrides)
    path = save_demos(result, args.out or args.file)
    changed = sum(a.speed != b.speed for a, b in zip(demos, result, strict=True))
    print(f"wrote {path}: {changed} label(s) changed, {len(result.meta['overrides'])} override(s)")
    return 0


def _figure(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import load_demos
    from imfo_runtime.figures_demos import plot_hand_paths

    print(f"wrote {plot_hand_paths(load_demos(args.file), path=args.out)}")
    return 0
