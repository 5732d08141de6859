"""`imfo demos ...`: generate, inspect, import, relabel and plot demonstration files.

Handlers only parse arguments and delegate to ``imfo_runtime.demos`` (imported inside, so that
``imfo --help`` stays fast).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from imfo_runtime.errors import InputError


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
    info.set_defaults(handler=_info)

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
    return 0


def _import_csv(args: argparse.Namespace) -> int:
    from imfo_runtime.demos import import_csv_actions, save_demos

    demos = import_csv_actions(args.files, kind=args.kind, target=args.target, speed=args.speed,
                               high_below=args.high_below, low_from=args.low_from)
    path = save_demos(demos, args.out)
    print(f"wrote {path}: {len(demos)} actions from {len(args.files)} CSV file(s)")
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
