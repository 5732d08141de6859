"""`imfo record`, `imfo replay`: record a runtime's traffic to MCAP (or a rosbag2), play it back.

Handlers only parse and delegate to ``imfo_runtime.runtime.recording`` / ``.replay``; Zenoh and
the ``mcap`` library are imported inside them so ``imfo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from imfo_runtime.cli.runtime import bus_arguments

__all__ = ["register"]

_FLUSH_S = 0.1  # lets Zenoh's TX task send the last puts before the session closes


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``record`` and ``replay`` to ``sub``."""
    rec = sub.add_parser(
        "record", help="record a runtime's messages to an MCAP file (until SIGINT/SIGTERM)",
        description="Subscribe to the runtime's keys and write an MCAP file: one channel per key "
                    "with its JSON Schema, log time = the message's wall_time, plus Foxglove "
                    "channels (docs/recording.md). The file appears complete at --out when the "
                    "recording ends.")
    rec.add_argument("keyexpr", nargs="*", default=None,
                     help="key expression(s) to record (default: <prefix>/<robot-id>/**)")
    rec.add_argument("--out", type=Path, required=True, metavar="FILE",
                     help="the recording (run.mcap; with --ros2, the rosbag2 folder)")
    rec.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                     help="stop after this many wall-clock seconds (default: until SIGINT/SIGTERM)")
    rec.add_argument("--no-foxglove", dest="foxglove", action="store_false",
                     help="leave out the Foxglove channels (transforms, scene, joints, log)")
    rec.add_argument("--ros2", action="store_true",
                     help="write a rosbag2 (MCAP storage, ROS 2 message types) instead")
    bus_arguments(rec, listen=False)
    rec.set_defaults(handler=_run_record)

    rep = sub.add_parser(
        "replay", help="republish a recording's messages at their recorded spacing",
        description="Put the bus messages of an MCAP recording on Zenoh again, in log-time order, "
                    "at the recorded spacing divided by --speed; commands only with --commands.")
    rep.add_argument("recording", type=Path, help="an MCAP file from imfo record / --record")
    rep.add_argument("--speed", type=float, default=1.0, metavar="X",
                     help="1 = recorded pace (default), 2 = twice as fast; > 0 and <= 1000")
    rep.add_argument("--commands", action="store_true",
                     help="also replay cmd/* keys (they would drive a live runtime's arm)")
    rep.add_argument("--timeout", type=float, default=3.0, metavar="SECONDS",
                     help="how long to wait for a subscriber before the first message (default 3)")
    bus_arguments(rep, listen=False)
    rep.set_defaults(handler=_run_replay)


def _run_record(args: argparse.Namespace) -> int:
    # late import: keeps zenoh and mcap off this module's import path
    from imfo_runtime.runtime.client import Client

    # late import: keeps zenoh and mcap off this module's import path
    from imfo_runtime.runtime.recording import record

    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration {args.duration!r}: must be > 0 seconds")
    if args.ros2 and not args.foxglove:
        raise ValueError("--no-foxglove applies to MCAP recordings; a --ros2 bag has no Foxglove channels")
    with Client(connect=args.connect, prefix=args.prefix, robot_id=args.robot_id,
                zenoh_config=args.zenoh_config) as client:
        record(out=args.out, key_exprs=tuple(args.keyexpr or ()), keys=client.keys,
               session=client.session, duration_s=args.duration, ros2=args.ros2,
               foxglove=args.foxglove)
    return 0


def _run_replay(args: argparse.Namespace) -> int:
    # late import: keeps zenoh and mcap off this module's import path
    from imfo_runtime.runtime.client import Client

    # late import: keeps zenoh and mcap off this module's import path
    from imfo_runtime.runtime.replay import check_speed, load_replay, replay

    speed = check_speed(args.speed)
    if not args.timeout >= 0:
        raise ValueError(f"--timeout {args.timeout!r}: must be >= 0 seconds")
    entries = load_replay(args.recording, include_commands=args.commands)
    stop = threading.Event()
    previous = {signum: signal.signal(signum, lambda *_: stop.set())
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Client(connect=args.connect, prefix=args.prefix, robot_id=args.robot_id,
                    zenoh_config=args.zenoh_config) as client:
            report = replay(entries, session=client.session, speed=speed,
                            match_timeout_s=args.timeout, stop=stop)
            time.sleep(_FLUSH_S)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    print(f"imfo replay: {len(report.sent_ns)} of {len(entries)} messages replayed at {speed:g}x",
          file=sys.stderr)
    return 0
