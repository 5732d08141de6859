"""`imfo fleet`: start a fleet (one planner + N robots) on loopback and fill one tray.

Example::

    imfo fleet --robots 2 --deadline 40                 # planner and robots in this process
    imfo fleet --robots 2 --deadline 40 --processes     # one process each
    imfo fleet --robots 2 --processes --kill r1@12      # kill robot r1 at tray time 12 s
    imfo fleet --robots 2 --processes --secret-file F   # sign with the secret in F
    imfo fleet --robots 2 --processes --model M         # MuJoCo robots reproduce with model M
    imfo fleet --robots 2 --processes --plant timed     # timed stand-in robots (no physics)

The handler only parses and delegates to ``imfo_runtime.fleet.nodes.launch``; Zenoh is imported
inside it so ``imfo --help`` stays fast. Also runnable as ``python -m imfo_runtime.cli.fleet``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from imfo_runtime.cli.parsing import OneLineParser
from imfo_runtime.errors import InputError

__all__ = ["main", "register"]

_EPILOG = """\
Every member listens on a free tcp/127.0.0.1 port and connects to the others (multicast
scouting and shared memory off). Robots run in their own key spaces imfo/<robot>/...; the
planner's keys are imfo/fleet/... . A robot whose liveliness drops has its objects reassigned;
a restarted planner resumes from the robots' statuses. Every fleet message is signed (HMAC) with
the --secret-file's secret, or a random one made for this run, and taken only when signed so.
Keys, events, failures, signing: docs/fleet.md.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fleet`` to ``sub``."""
    fleet = sub.add_parser(
        "fleet", help="run N robots and a planner filling one tray against one deadline",
        description="Start the fleet (in this process, or one process per member with "
                    "--processes), wait for the tray, print the result.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    fleet.add_argument("--robots", type=int, default=2, help="number of robots (default 2)")
    fleet.add_argument("--deadline", type=float, default=None,
                       help="tray deadline in simulated seconds (default 40; 60 on MuJoCo, "
                            "whose fastest 2-robot plan is ~55 s)")
    fleet.add_argument("--time-scale", type=float, default=None,
                       help="simulated seconds per wall second (default 10; 2 on MuJoCo, what "
                            "its worlds keep up with on two shared cores)")
    fleet.add_argument("--processes", action="store_true",
                       help="one OS process per robot and one for the planner")
    fleet.add_argument("--kill", action="append", default=[], metavar="MEMBER@T",
                       help="kill a robot (or 'fleet', the planner, which is then restarted) "
                            "at tray time T (repeatable)")
    fleet.add_argument("--task-id", default="tray")
    fleet.add_argument("--timeout", type=float, default=120.0,
                       help="wall seconds to wait for the tray (default 120)")
    fleet.add_argument("--secret-file", type=Path, default=None, metavar="FILE",
                       help="the fleet's shared secret (>= 16 bytes), for members started "
                            "elsewhere too (default: a random one for this run, kept in a 0600 "
                            "temporary file while it runs)")
    fleet.add_argument("--unsigned", action="store_true",
                       help="sign nothing and take unsigned messages (anyone on the bus can "
                            "then forge fleet messages; for comparison only)")
    fleet.add_argument("--base-port", type=int, default=None, metavar="PORT",
                       help="listen on tcp/127.0.0.1:PORT, PORT+1, ... (robots, the planner, "
                            "the observer) instead of free ports found at start")
    fleet.add_argument("--plant", choices=("mujoco", "timed"), default="mujoco",
                       help="what each robot steps: its own MuJoCo world with the shared table, "
                            "tray and objects, the other arms mirrored (default), or a timed "
                            "stand-in without physics (fast; its status says plant 'timed')")
    fleet.add_argument("--model", type=Path, default=None, metavar="FILE",
                       help="trained IMFO model the MuJoCo robots reproduce actions with "
                            "(default: a minimum-jerk posture reproduction)")
    fleet.add_argument("--layout", choices=("ring", "sides"), default=None,
                       help="the robots' bases: around the tray, or one at each end, each "
                            "taking the objects whose slots it sees (2 robots at most; the "
                            "default for 2 MuJoCo robots: a far-side ring robot's places land "
                            "off their slots, docs/fleet.md); default ring otherwise")
    fleet.add_argument("--json", action="store_true", help="print the result as JSON only")
    fleet.set_defaults(handler=_run_fleet)


def _kills(items: Sequence[str], robots: tuple[str, ...]) -> list[tuple[float, str]]:
    out = []
    for item in items:
        name, _, at = item.partition("@")
        try:
            when = float(at)
        except ValueError:
            when = float("nan")
        if name not in robots + ("fleet",) or not when >= 0.0:
            raise InputError(f"--kill value {item!r}: give MEMBER@T with MEMBER one of "
                             f"{list(robots) + ['fleet']} and T >= 0 (tray seconds)")
        out.append((when, name))
    return sorted(out)


def run(args: argparse.Namespace) -> dict:
    """Run the fleet as ``args`` says (``fleet.nodes.launch.launch_tray``); return the planner's
    result (with ``robots`` and the member kills), or raise InputError when the tray did not
    finish in time."""
    # here, not at the top: keeps zenoh (the fleet's processes) off `imfo`'s start-up path
    from imfo_runtime.fleet.nodes.launch import launch_tray, robot_names

    # late import: keeps zenoh off `imfo`'s start-up path (as above)
    from imfo_runtime.fleet.nodes.state import FleetTaskSpec

    robots = robot_names(args.robots)
    layout = args.layout or ("sides" if args.plant == "mujoco" and len(robots) == 2 else "ring")
    mujoco = args.plant == "mujoco"
    deadline = args.deadline if args.deadline is not None else (60.0 if mujoco else 40.0)
    scale = args.time_scale if args.time_scale is not None else (2.0 if mujoco else 10.0)
    spec = FleetTaskSpec.build(task_id=args.task_id, deadline=deadline, robots=robots,
                               time_scale=scale, ordered=mujoco,
                               layout=layout)
    kills = _kills(args.kill, robots)

    if args.unsigned and args.secret_file is not None:
        raise InputError("--unsigned cannot go with --secret-file: give one of them")
    return launch_tray(spec, kills=kills, processes=args.processes, secret_file=args.secret_file,
                       unsigned=args.unsigned, timeout=args.timeout, base_port=args.base_port,
                       plant=args.plant, model=args.model)


def _table(result: dict) -> str:
    lines = [f"tray {result['task_id']}: {len(result['robots'])} robots "
             f"({'processes' if result['processes'] else 'in-process'}), deadline "
             f"{result['deadline']:.1f} s, full at {result['makespan']:.2f} s "
             f"({result['error_pct']:+.2f} %), zone overlaps {result['zone_overlaps']}",
             ("signed" if result.get("signed") else "UNSIGNED")
             + f"; messages refused unsigned or forged: planner {result.get('refused', 0)}, "
               f"observer {result.get('observer_refused', 0)}; as replays: planner "
               f"{result.get('stale', 0)}, observer {result.get('observer_stale', 0)}",
             f"{'object':<8} {'robot':<6} {'placed at (s)':>13}"]
    for obj, (robot, at) in sorted(result["placed"].items(), key=lambda kv: kv[1][1]):
        lines.append(f"{obj:<8} {robot:<6} {at:>13.2f}")
    for record in result["reassigned"]:
        lines.append(f"reassigned {record['moved']} of {record['robot']} in "
                     f"{1000 * record['latency_s']:.0f} ms -> {record['to']}")
    if result["resumed"]:
        lines.append(f"planner resumed {result['resumed']} time(s)")
    for obj, (robot, why) in sorted(result.get("failed", {}).items()):
        lines.append(f"FAILED {obj} ({robot}): {why}")
    for robot, world in sorted(result.get("worlds", {}).items()):
        off = [o for o, on in world["on_slot"].items() if not on]
        lines.append(f"world of {robot} (MuJoCo): arm-arm contacts {world['arm_contact_episodes']} "
                     f"({world['arm_contact_steps']} steps), conflicts {world['conflicts']}, "
                     f"lag {world['lag_s']:.2f} s, {world.get('speed_x') or 0.0:.1f}x real time "
                     "when not waiting, "
                     + (f"off their slots: {', '.join(off)}" if off else "every object on its slot"))
    return "\n".join(lines)


def _run_fleet(args: argparse.Namespace) -> int:
    def on_sigterm(signum, frame):  # noqa: ARG001
        sys.exit(128 + signum)  # unwinds through FleetLaunch.close: members stopped, secret removed

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    try:
        result = run(args)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
    print(json.dumps(result) if args.json else _table(result))
    if args.plant == "mujoco" and args.model is None:
        print("imfo fleet: no --model: the MuJoCo robots reproduced with a minimum-jerk posture "
              "path, whose cup places land off their slots; give --model FILE (imfo train)",
              file=sys.stderr)
    return 0 if result["within_5pct"] and result.get("success", True) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m imfo_runtime.cli.fleet``: the ``imfo fleet`` subcommand on its own."""
    parser = OneLineParser(prog="imfo")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["fleet", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.handler(args))
    except ValueError as exc:
        print(f"imfo: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
