"""`imfo demos ...`: generate, inspect, import, merge, split, relabel and plot demonstration files.

Handlers only parse arguments and delegate to ``imfo_runtime.demos`` (imported inside, so that
``imfo --help`` stays fast).

Exit status: 0 done; 1 ``demos info`` found a set over the JACO's limits (``--allow-violations``
exits 0); 2 bad input (one line on stderr naming the option or file, the value and what is
allowed). Every output file is written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from imfo_runtime.atomic import atomic_path
from imfo_runtime.cli.demos_import import add_import_parser, add_inspect_parser
from imfo_runtime.cli.demos_pair import add_pair_parser
from imfo_runtime.errors import InputError
from imfo_runtime.figures_demos import plot_hand_paths

# Spelled out here so that `imfo --help` needs no import of the generator (tested equal to
# imfo_runtime.demos.teachers.TEACHERS).
TEACHER_NAMES = ("retarget", "approach_above", "wrist_tilt", "trailing", "grip_offset", "combined")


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
    gen.add_argument("--teacher", default=TEACHER_NAMES[0], metavar="NAME",
                     help="the robot rows' correspondence to the human's hand path: "
                          f"{', '.join(TEACHER_NAMES)} (default {TEACHER_NAMES[0]}: plain "
                          "retargeting; docs/teachers.md)")
    gen.add_argument("--triplets", action="store_true",
                     help="each spatial action at a high, a normal and a low duration "
                          "(meta spatial_groups; --per-speed spatial actions)")
    gen.set_defaults(handler=_generate)

    info = demos_sub.add_parser("info", help="counts, durations, limit and table checks of a demos file")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON for scripts")
    info.add_argument("--allow-violations", action="store_true",
                      help="exit 0 even when the limit or table checks are VIOLATED (for "
                           "inspection; default: exit 1)")
    info.set_defaults(handler=_info)

    add_import_parser(demos_sub)
    add_inspect_parser(demos_sub)
    add_pair_parser(demos_sub)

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

    lerobot = demos_sub.add_parser(
        "export", help="write a demos file as a dataset of another tool (LeRobot v3.0)",
        description="Write DEMOS as a LeRobotDataset v3.0 folder OUT (docs/lerobot.md): one "
                    "episode per action, float64 columns, written to a temporary folder and "
                    "renamed. `imfo demos import OUT --out FILE` reads it back, bit for bit.")
    lerobot.add_argument("file", type=Path, metavar="DEMOS", help="demos .npz")
    lerobot.add_argument("out", type=Path, metavar="OUT", help="dataset folder (new or empty)")
    lerobot.add_argument("--format", default="lerobot", help="lerobot (the only one so far)")
    lerobot.add_argument("--force", action="store_true",
                         help="replace an existing LeRobot dataset in OUT")
    lerobot.set_defaults(handler=_export)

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
    if args.teacher not in TEACHER_NAMES:
        raise InputError(f"--teacher: value {args.teacher!r} is not one of "
                         f"{', '.join(TEACHER_NAMES)}")
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import generate_demos, save_demos

    started = time.perf_counter()
    demos = generate_demos(seed=args.seed, per_speed=args.per_speed, frames=args.frames,
                           teacher=args.teacher, triplets=args.triplets)
    elapsed = time.perf_counter() - started
    path = save_demos(demos, args.out)
    counts = ", ".join(f"{sum(a.speed == s for a in demos)} {s}" for s in ("low", "normal", "high"))
    extra = "" if args.teacher == TEACHER_NAMES[0] else f", teacher {args.teacher}"
    if args.triplets:
        extra += f", {len(demos.meta['spatial_groups'])} spatial actions x 3 speeds"
    print(f"wrote {path}: {len(demos)} actions ({counts}), {path.stat().st_size / 1024:.0f} KiB, "
          f"generated in {elapsed:.2f} s{extra}")
    if args.figure is not None:

        print(f"wrote {plot_hand_paths(demos, path=args.figure)}")
    return 0


def _info(args: argparse.Namespace) -> int:
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import format_summary, load_demos, summarize_demos

    summary = summarize_demos(load_demos(args.file))
    print(json.dumps(summary, sort_keys=True) if args.json else format_summary(summary))
    if (summary["limits_ok"] and summary["scene_ok"]) or args.allow_violations:
        return 0
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.summary import format_scene_violation, format_violation

    if not summary["limits_ok"]:
        worst = summary["violations"][0] if summary["violations"] else None
        detail = format_violation(worst).strip() if worst else "limits VIOLATED"
        count = f"{len(summary['violations'])} action(s) over a limit"
    else:
        detail = format_scene_violation(summary["scene_contacts"][0]).strip()
        count = f"{len(summary['scene_contacts'])} contact(s) with the table or an object"
    print(f"imfo: {args.file}: {detail} ({count}; --allow-violations exits 0)", file=sys.stderr)
    return 1


def _import_csv(args: argparse.Namespace) -> int:
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import import_csv_actions, save_demos

    demos = import_csv_actions(args.files, kind=args.kind, target=args.target, speed=args.speed,
                               high_below=args.high_below, low_from=args.low_from)
    path = save_demos(demos, args.out)
    print(f"wrote {path}: {len(demos)} actions from {len(args.files)} CSV file(s)")
    return 0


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

    ``meta["spatial_groups"]`` (one spatial action at several speeds) are renumbered with the
    ids; the sets must share one teacher (``meta["teacher"]``, absent: "retarget"), since a
    model learns one correspondence from a file.

    Raises:
        InputError: the sets differ in schema version, frames per action, thresholds or teacher.
    """
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import Action, DemoSet

    # late import: keeps mujoco, scipy off this module's import path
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
        teacher, base_teacher = (d.meta.get("teacher", TEACHER_NAMES[0]) for d in (demos, first))
        if teacher != base_teacher:
            raise InputError(f"demos merge: '{name}' field 'teacher' value {teacher!r} differs "
                             f"from {base_teacher!r} in '{first_name}' (a model learns one "
                             "correspondence from a file)")
    actions, maps, overrides, sources, groups = [], [], {}, [], []
    retargeted: list[int] = []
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
        # which actions are real recordings (retargeted robot rows), under their new ids
        retargeted.extend(mapping[int(i)] for i in demos.meta.get("retargeted", [])
                          if int(i) in mapping)
        groups.extend([mapping[int(i)] for i in group if int(i) in mapping]
                      for group in demos.meta.get("spatial_groups", []))
        sources.append({"file": name, "source": demos.meta.get("source"),
                        "seed": demos.meta.get("seed"), "actions": len(demos),
                        "ids": {str(k): v for k, v in mapping.items()}})
    seeds = {demos.meta.get("seed") for demos in sets}
    meta = {**dict(first.meta), "source": "merge", "sources": sources, "overrides": overrides,
            "seed": seeds.pop() if len(seeds) == 1 else None, "retargeted": sorted(retargeted)}
    meta.pop("spatial_groups", None)
    if any("spatial_groups" in demos.meta for demos in sets):
        meta["spatial_groups"] = [group for group in groups if len(group) >= 2]
    return DemoSet(tuple(actions), meta), maps


def _merge(args: argparse.Namespace) -> int:
    # late import: keeps mujoco, scipy off this module's import path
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
        extra = {}
        if "spatial_groups" in demos.meta:  # the groups' members in this part (2 or more)
            kept = ([int(i) for i in group if int(i) in ids]
                    for group in demos.meta["spatial_groups"])
            extra["spatial_groups"] = [group for group in kept if len(group) >= 2]
        parts.append(demos.replace_actions(chosen, overrides=overrides, split={
            "from": source, "part": part, "holdout": sorted(held)}, **extra))
    return parts[0], parts[1]


def _id_list(ids: Sequence[int]) -> str:
    if ids and list(ids) == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}..{ids[-1]}"
    return ", ".join(map(str, ids)) or "none"


def _split(args: argparse.Namespace) -> int:
    # late import: keeps mujoco, scipy off this module's import path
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


EXPORT_FORMATS = ("lerobot",)


def _export(args: argparse.Namespace) -> int:
    if args.format not in EXPORT_FORMATS:
        raise InputError(f"--format: value {args.format!r} is not one of "
                         f"{', '.join(EXPORT_FORMATS)}")
    # late import: keeps pyarrow, mujoco, scipy off this module's import path
    from imfo_runtime.demos import export_lerobot, load_demos

    demos = load_demos(args.file)
    out = export_lerobot(demos, args.out, force=args.force)
    frames = sum(a.frames for a in demos)
    print(f"wrote {out}: LeRobot v3.0 dataset, {len(demos)} episodes, {frames} frames")
    return 0


def _export_csv(args: argparse.Namespace) -> int:
    # late import: keeps mujoco, scipy off this module's import path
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
    # late import: keeps mujoco, scipy off this module's import path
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
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import load_demos

    print(f"wrote {plot_hand_paths(load_demos(args.file), path=args.out)}")
    return 0
