"""`imfo demos import DATASET/` for a LeRobot v3.0 dataset folder: back to a demonstrations file.

``imfo demos import`` hands a single folder holding ``meta/info.json`` here; the reader is
``imfo_runtime.demos.lerobot`` (imported when called, so that ``imfo --help`` needs no pyarrow).
"""

from __future__ import annotations

import argparse
import json

from imfo_runtime.errors import InputError

__all__ = ["import_lerobot_dataset"]

# The options of `imfo demos import` that say how to read a recording; a LeRobot dataset says it
# all itself (docs/lerobot.md), so each one given is refused rather than silently ignored.
_RECORDING_OPTIONS = ("format", "segment", "map", "units", "up", "thresholds", "speed_threshold",
                      "frames", "label", "kind", "target", "speed")


def import_lerobot_dataset(args: argparse.Namespace) -> int:
    """Read the LeRobot dataset folder ``args.files[0]`` and write ``args.out`` (.npz).

    Args:
        args: ``imfo demos import``'s parsed arguments (one folder in ``files``).

    Returns:
        0.

    Raises:
        InputError: a recording option given, or a malformed dataset (one line naming it).
    """
    for name in _RECORDING_OPTIONS:
        value = getattr(args, name, None)
        if value is not None:
            flag = "--" + name.replace("_", "-")
            raise InputError(f"{flag}: value {value!r} does not apply to a LeRobot dataset folder "
                             f"('{args.files[0]}' holds meta/info.json; its labels and times "
                             "are read from it)")
    # late import: keeps pyarrow, mujoco, scipy off this module's import path
    from imfo_runtime.demos import read_lerobot, save_demos

    demos = read_lerobot(args.files[0])
    path = save_demos(demos, args.out)
    if args.json:
        print(json.dumps({"out": str(path), "format": "lerobot", "files": [str(args.files[0])],
                          "actions": len(demos), "frames": sum(a.frames for a in demos)},
                         indent=2))
    else:
        print(f"wrote {path}: {len(demos)} actions from LeRobot dataset '{args.files[0]}'")
    return 0
