"""`imfo runtime`, `imfo listen`, `imfo send`: run the Zenoh runtime, watch it, command it.

Handlers only parse and delegate to ``imfo_runtime.runtime``; Zenoh, MuJoCo and the models are
imported inside them so ``imfo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["bus_arguments", "register"]

_DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``runtime``, ``listen`` and ``send`` to ``sub``."""
    run = sub.add_parser(
        "runtime", help="run the robot / planner / executor nodes over Zenoh (until SIGINT/SIGTERM)",
        description="Run the asyncio runtime: JACO states at the control rate, planner decisions, "
                    "latent trajectories and task events on Zenoh; commands on cmd/<verb>.")
    run.add_argument("--nodes", default=None,
                     help="comma-separated nodes to run here (default: all three); a subset "
                          "needs --secret-file or --unsigned")
    run.add_argument("--split", default=None, metavar="GROUPS",
                     help="run the nodes as one process per '/'-separated group (e.g. "
                          "robot/planner,executor) sharing a secret generated for this run")
    run.add_argument("--for", dest="run_for", type=float, default=None, metavar="SECONDS",
                     help="stop after this many simulated seconds (default: run until stopped)")
    pace = run.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="clock", action="store_const", const="realtime",
                      help="pace simulated time to the wall clock (default)")
    pace.add_argument("--fast", dest="clock", action="store_const", const="fast",
                      help="simulate as fast as possible")
    run.set_defaults(clock="realtime")
    run.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                     help="control and state rate (default 100 Hz)")
    _bus_arguments(run, listen=True)
    run.add_argument("--demos", type=Path, default=None,
                     help="demo file (.npz) whose durations build the planner's fuzzy durations")
    run.add_argument("--model", type=Path, default=None,
                     help="trained IMFO model: the executor reproduces actions through its latent "
                          "spaces (the demonstrated human actions: --demos, default the "
                          "set the model file keeps)")
    run.add_argument("--executor", default="auto", choices=("auto", "builtin", "execution"),
                     help="task runner: imfo_runtime.execution's executor (grasp checks, in the "
                          "robot node's own MuJoCo world: needs the robot node in this process) "
                          "or the built-in one (planner node + cmd/track to the robot node, "
                          "success read from the published world); auto = execution when the "
                          "robot node runs here with --plant mujoco, else builtin")
    run.add_argument("--plant", default="mujoco", choices=("mujoco", "kinematic"),
                     help="the robot node's plant: its MuJoCo world with the objects (default), "
                          "or kinematic (joints set to the target, no physics, no objects; for "
                          "speed, and states say plant: kinematic)")
    run.add_argument("--control-priority", default=None, metavar="N|off",
                     help="SCHED_FIFO priority (1..99) of the robot's real-time control thread, "
                          "taken where the OS allows it, else time-shared (status/robot says "
                          "which); off: time-shared (default 40)")
    run.add_argument("--base", default=None, metavar="X,Y,YAW",
                     help="this robot's base pose in the shared world frame (m, m, rad), part of "
                          "its configuration and reported by status/robot (default 0,0,0)")
    run.add_argument("--secret-file", type=Path, default=None, metavar="FILE",
                     help="shared secret (>= 16 bytes) of this runtime's processes: every message "
                          "is signed with it and internal traffic (states, track events, plans) "
                          "from the other processes is accepted only when signed; give every "
                          "process the same file when nodes run in separate processes")
    run.add_argument("--unsigned", action="store_true",
                     help="run a subset of the nodes without a secret: their internal traffic is "
                          "sent and taken unsigned (any peer could forge or replay it)")
    run.add_argument("--shared-memory", action="store_true",
                     help="turn Zenoh's shared-memory transport on (off by default: each sending "
                          "process would leave ~17 MB mapped here until exit)")
    run.add_argument("--record", type=Path, default=None, metavar="FILE",
                     help="record this runtime's messages to an MCAP file in-process "
                          "(docs/recording.md); complete at FILE when the runtime stops")
    run.add_argument("--foxglove", default=None, metavar="HOST:PORT",
                     help="serve the runtime live to Foxglove (WebSocket, e.g. 127.0.0.1:8765); "
                          "loopback unless --allow-remote; off unless given")
    run.set_defaults(handler=_run_runtime)

    listen = sub.add_parser("listen", help="print a runtime's messages (pretty or JSON lines)")
    listen.add_argument("keyexpr", nargs="*", default=None,
                        help="key expression(s) (default: <prefix>/<robot-id>/**)")
    listen.add_argument("--json", action="store_true", help="one JSON object per line")
    listen.add_argument("--count", type=int, default=None, metavar="N",
                        help="exit after N messages")
    listen.add_argument("--for", dest="listen_for", type=float, default=None, metavar="SECONDS",
                        help="exit after this many wall-clock seconds")
    listen.add_argument("--exit-on-drop", action="store_true",
                        help="exit with status 3 when a node's liveliness drops (the runtime "
                             "stopped or its process died); drops are always printed")
    _bus_arguments(listen, listen=False)
    listen.set_defaults(handler=_run_listen)

    send = sub.add_parser("send", help="send a command (start, stop, deadline, speed, goto, track, "
                                       "object)",
                          description="Send cmd/<verb>. Fields come from the JSON argument and/or "
                                      "the options; schema_version is added.")
    send.add_argument("verb", help="start | stop | deadline | speed | goto | track | object")
    send.add_argument("json", nargs="?", default=None, help="command fields as a JSON object")
    send.add_argument("--raw", default=None, metavar="TEXT",
                      help="send TEXT exactly as given, unchecked (to try the runtime's checks)")
    send.add_argument("--deadline", type=float, default=None, help="seconds from task start")
    send.add_argument("--object", default=None, help="cup_1 | cup_2 | bowl (start, object)")
    send.add_argument("--at", type=float, nargs=2, default=None, metavar=("X", "Y"),
                      help="where to stand the object on the table, m in the robot's frame "
                           "(object)")
    send.add_argument("--task-id", default=None, help="task id (start)")
    send.add_argument("--speed", default=None, help="low | normal | high (start, speed)")
    send.add_argument("--speed-scale", type=float, default=None,
                      help="fraction [0.05, 1] of the joint speed limits (speed)")
    send.add_argument("--q", type=float, nargs=6, default=None, metavar="RAD",
                      help="six joint angles (goto)")
    send.add_argument("--duration", type=float, default=None, help="seconds (goto)")
    send.add_argument("--wait", type=float, default=0.5, metavar="SECONDS",
                      help="how long to wait for an error answer (default 0.5)")
    send.add_argument("--timeout", type=float, default=3.0, metavar="SECONDS",
                      help="how long to look for a runtime subscribed to the command (default 3)")
    _bus_arguments(send, listen=False)
    send.set_defaults(handler=_run_send)


def bus_arguments(parser: argparse.ArgumentParser, *, listen: bool) -> None:
    """Add the bus options (``--connect``, ``--prefix``, ``--robot``, ``--zenoh-config``; with
    ``listen``, ``--listen`` and ``--allow-remote``) to ``parser``."""
    _bus_arguments(parser, listen=listen)


def _bus_arguments(parser: argparse.ArgumentParser, *, listen: bool) -> None:
    if listen:
        parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                            help=f"endpoint to listen on (repeatable; default {_DEFAULT_ENDPOINT}, "
                                 "or tcp/127.0.0.1:0 with --connect)")
        parser.add_argument("--allow-remote", action="store_true",
                            help="allow a --listen endpoint (or --foxglove host) other machines can reach "
                                 "(0.0.0.0, [::], a LAN address); refused without it")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="endpoint to connect to (repeatable)"
                             + ("" if listen else f"; default {_DEFAULT_ENDPOINT}"))
    parser.add_argument("--prefix", default="imfo", help="key prefix (default imfo)")
    parser.add_argument("--robot", "--robot-id", dest="robot_id", default="jaco1", metavar="ID",
                        help="robot id: the key space is <prefix>/<ID>/... (default jaco1)")
    parser.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 config passed through (router mode, TLS, access control); "
                             "multicast scouting stays off")


def _run_runtime(args: argparse.Namespace) -> int:
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.app import RuntimeConfig, run_runtime

    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.bus import read_secret, refuse_remote_listen

    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.nodes import parse_base_pose, parse_node_list

    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.split_launch import require_secret

    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.wiring import planner_from_demos, runner_from_model

    # before the model loads; the session refuses again what a --zenoh-config file lists
    refuse_remote_listen(args.listen or (), allow_remote=args.allow_remote)
    if args.split is not None:
        return _run_split(args)
    nodes = parse_node_list(args.nodes or "robot,planner,executor")
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.realtime import parse_priority

    priority = ({} if args.control_priority is None
                else {"control_priority": parse_priority(args.control_priority)})
    require_secret(nodes, has_secret=args.secret_file is not None, unsigned=args.unsigned)
    observers = _observers(args)  # bad --record / --foxglove refused before anything loads
    secret = None if args.secret_file is None else read_secret(args.secret_file)
    base = None if args.base is None else parse_base_pose(args.base)
    plan, plan_info = planner_from_demos(args.demos) if "planner" in nodes else (None, None)
    world = "robot" in nodes and args.plant == "mujoco"
    runner, runner_info = (runner_from_model(model_path=args.model, demos_path=args.demos,
                                             executor=args.executor, world=world)
                           if "executor" in nodes else (None, None))
    config = RuntimeConfig(
        observers=observers, nodes=nodes, prefix=args.prefix, robot_id=args.robot_id,
        listen=tuple(args.listen) if args.listen else None,
        connect=tuple(args.connect or ()), zenoh_config=args.zenoh_config, clock=args.clock,
        rate_hz=args.rate, run_for=args.run_for, runner=runner, runner_info=runner_info,
        plan=plan, plan_info=plan_info, secret=secret, unsigned=args.unsigned,
        shared_memory=args.shared_memory,
        allow_remote=args.allow_remote, base=base, plant=args.plant, **priority)
    status = run_runtime(config)
    args.exit_without_teardown = True  # see cli.main: the process ends once everything closed
    return status


def _run_split(args: argparse.Namespace) -> int:
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.split_launch import parse_split, run_split

    groups = parse_split(args.split)
    for flag, given in (("--nodes", args.nodes), ("--connect", args.connect),
                        ("--zenoh-config", args.zenoh_config), ("--secret-file", args.secret_file),
                        ("--unsigned", args.unsigned or None), ("--record", args.record),
                        ("--foxglove", args.foxglove)):
        if given is not None:
            raise ValueError(f"--split cannot go with {flag}: the launch chooses the groups, "
                             "their endpoints and their (generated) secret")
    if args.listen and len(args.listen) != 1:
        raise ValueError(f"--split: give at most one --listen endpoint (got {len(args.listen)})")
    endpoint = args.listen[0] if args.listen else _DEFAULT_ENDPOINT
    passthrough = ["--fast" if args.clock == "fast" else "--realtime", "--rate", repr(args.rate),
                   "--prefix", args.prefix, "--robot", args.robot_id]
    for flag, value in (("--for", args.run_for), ("--base", args.base), ("--demos", args.demos),
                        ("--model", args.model), ("--control-priority", args.control_priority)):
        if value is not None:
            passthrough += [flag, str(value)]
    passthrough += ["--executor", args.executor, "--plant", args.plant]
    passthrough += ["--allow-remote"] if args.allow_remote else []
    passthrough += ["--shared-memory"] if args.shared_memory else []
    return run_split(groups, endpoint=endpoint, passthrough=passthrough)
def _observers(args: argparse.Namespace) -> tuple[Any, ...]:
    """What ``--record`` and ``--foxglove`` start on the runtime's session (checked here, before
    the runtime starts)."""
    observers: list[Any] = []
    if args.foxglove is not None:
        # late import: the foxglove SDK loads only for --foxglove
        from imfo_runtime.runtime.foxglove_live import FoxgloveLive, parse_foxglove_address

        address = parse_foxglove_address(args.foxglove, allow_remote=args.allow_remote)

        def serve_foxglove(session: Any, keys: Any) -> Any:
            live = FoxgloveLive(session=session, key_exprs=(keys.everything,), address=address)
            print(f"imfo runtime: Foxglove view on ws://{live.address.host}:{live.address.port}",
                  file=sys.stderr, flush=True)
            return live

        observers.append(serve_foxglove)
    if args.record is not None:
        # late import: mcap loads only for --record
        from imfo_runtime.runtime.recording import McapSink, Recorder

        if args.record.is_dir():
            raise ValueError(f"--record {str(args.record)!r} is a folder; give a file such as run.mcap")
        path = args.record

        def start_recording(session: Any, keys: Any) -> Any:
            sink = McapSink(path, metadata={"key_exprs": keys.everything, "prefix": keys.prefix,
                                            "robot_id": keys.robot_id})
            print(f"imfo runtime: recording {keys.everything} to {path}", file=sys.stderr, flush=True)
            return Recorder(session=session, sink=sink, key_exprs=(keys.everything,))

        observers.append(start_recording)
    return tuple(observers)


def _run_listen(args: argparse.Namespace) -> int:
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.listen import listen

    if args.count is not None and args.count < 1:
        raise ValueError(f"--count {args.count}: must be >= 1")
    return listen(key_exprs=tuple(args.keyexpr or ()), as_json=args.json, count=args.count,
                  duration_s=args.listen_for, connect=args.connect, prefix=args.prefix,
                  robot_id=args.robot_id, zenoh_config=args.zenoh_config,
                  exit_on_drop=args.exit_on_drop, out=sys.stdout)


def _run_send(args: argparse.Namespace) -> int:
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.client import Client, build_command

    if args.raw is not None:
        if args.json is not None:
            raise ValueError("give either the JSON argument or --raw TEXT, not both")
        command: object = args.raw
    else:
        command = build_command(args.verb, _send_fields(args))  # refuse bad input before connecting
    try:
        with Client(connect=args.connect, prefix=args.prefix, robot_id=args.robot_id,
                    zenoh_config=args.zenoh_config) as client:
            outcome = client.send(args.verb, command, wait_s=args.wait,  # type: ignore[arg-type]
                                  match_timeout_s=args.timeout)
    except TimeoutError as exc:
        print(f"imfo: error: {exc}", file=sys.stderr)
        return 1
    if outcome.error is not None:
        print(f"imfo: error: runtime refused {outcome.key}: {outcome.error}", file=sys.stderr)
        return 1
    print(f"sent {outcome.key} (command_id {outcome.command_id})")
    return 0


def _send_fields(args: argparse.Namespace) -> dict[str, object]:
    fields: dict[str, object] = {}
    if args.json is not None:
        try:
            parsed = json.loads(args.json)
        except json.JSONDecodeError as exc:
            raise ValueError(f"JSON argument: {exc.msg} at char {exc.pos}; use --raw to send it anyway") from None
        if not isinstance(parsed, dict):
            raise ValueError(f"JSON argument: {type(parsed).__name__} is not an object")
        fields.update(parsed)
    options = {"deadline": args.deadline, "object": args.object, "task_id": args.task_id,
               "speed": args.speed, "speed_scale": args.speed_scale, "duration": args.duration,
               "q": args.q}
    fields.update({name: value for name, value in options.items() if value is not None})
    if args.at is not None:
        fields.update(x=args.at[0], y=args.at[1])
    return fields
