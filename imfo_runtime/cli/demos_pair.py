"""`imfo demos pair HUMAN ROBOT_LOG --out PAIRED.npz`: a human recording joined with a robot log.

The handler only parses and delegates: the human side is a demonstrations file imported from one
recording (``imfo demos import``) or a ``.bvh`` / ``.c3d`` recording imported with the default
options; the log is read by :func:`imfo_runtime.demos.robot_log.read_robot_log` and paired by
:func:`imfo_runtime.demos.pairing.pair_demos` (docs/demos.md, "pair"). Exit 0 when written, 2 on
bad input (one line).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from imfo_runtime.errors import InputError

__all__ = ["add_pair_parser", "parse_offset"]

_RECORDINGS = {".bvh": "read_bvh", ".c3d": "read_c3d"}


def add_pair_parser(demos_sub: argparse._SubParsersAction) -> None:
    """Add ``demos pair`` to the ``demos`` subcommands."""
    pair = demos_sub.add_parser(
        "pair", help="join a human recording with a robot joint log (CSV, ROS 2 bag, MCAP)")
    pair.add_argument("human", type=Path, metavar="HUMAN",
                      help="demos file from one recording (.npz), or a .bvh / .c3d recording")
    pair.add_argument("robot_log", type=Path, metavar="ROBOT_LOG",
                      help="CSV joint log, rosbag2 directory, .mcap, .db3 or ROS 1 .bag")
    pair.add_argument("--out", type=Path, required=True, help="paired demonstrations (.npz)")
    pair.add_argument("--offset", default="auto", metavar="S|auto",
                      help="robot clock minus human clock (s); auto: estimated from the wrist "
                           "and grip speeds (default)")
    pair.add_argument("--topic", default=None, help="the bag's JointState topic (default: the "
                                                    "only one)")
    pair.add_argument("--json", action="store_true", help="print the report as JSON")
    pair.set_defaults(handler=_pair)


def parse_offset(text: str) -> float | None:
    """``--offset``: None for ``auto``, else a finite number of seconds (``InputError``)."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InputError(f"--offset: value {text!r} is not 'auto' or a finite number of seconds")
    return value


def _human(path: Path) -> Any:
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime import demos

    if not path.exists():
        raise FileNotFoundError(f"HUMAN '{path}' does not exist")
    suffix = path.suffix.lower()
    if suffix in _RECORDINGS:
        recording = getattr(demos, _RECORDINGS[suffix])(path)
        return demos.import_recording(recording).demos
    if suffix != ".npz":
        raise InputError(f"HUMAN: '{path}' is not a demonstrations file (.npz) or a recording "
                         f"({', '.join(_RECORDINGS)})")
    return demos.load_demos(path)


def _pair(args: argparse.Namespace) -> int:
    offset = parse_offset(args.offset)
    # late import: keeps mujoco, scipy, rosbags off this module's import path
    from imfo_runtime.demos import pair_demos, read_robot_log, save_demos

    human = _human(args.human)
    log = read_robot_log(args.robot_log, topic=args.topic)
    result = pair_demos(human, log, offset=offset)
    path = save_demos(result.demos, args.out)
    report = result.report
    if args.json:
        print(json.dumps({"out": str(path), **report}, indent=2))
        return 0
    how = (f"estimated, correlation {result.correlation:.4f}" if report["offset_method"] == "auto"
           else f"given, correlation {result.correlation:.4f}")
    source = f"topic {log.topic}" if log.topic else "columns " + ", ".join(log.columns)
    print(f"robot log {log.source}: {len(log.times)} samples, "
          f"{log.times[0]:.3f}..{log.times[-1]:.3f} s, {source}")
    for row in report["actions"]:
        print(f"  action {row['action_id']} ({row['kind']} {row['target']}, {row['speed']}): "
              f"robot {row['robot_start_s']:.3f}..{row['robot_stop_s']:.3f} s, "
              f"{row['log_samples']} samples, peak joint speed {row['peak_speed_ratio']:.2f} "
              "of the limit")
    print(f"wrote {path}: {len(result.demos)} paired action(s); clock offset "
          f"{result.offset:.6f} s ({how})")
    return 0
