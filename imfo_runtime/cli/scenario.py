"""``imfo scenario tray``: the tray-filling service scenario (paper Sec. 4.2).

Example::

    imfo scenario tray --reps 20 --seed 0 --model out/model.npz --json --plot out/tray.png

Runs ``--reps`` successful tray fillings headless (faster than real time; ``--realtime`` paces
the simulation to the wall clock for watching) and prints, per repetition, the commanded vs
actual filling time, their relative difference, the speeds used and the grasp retries, then how
many trays were within 10 % (the paper: 17 of 20) and 5 %.

``--displace R`` (metres, in [0, 0.5]) moves each object's start spot R m in a direction drawn
from ``--seed`` (same seed, same placements) and shows the JACO the human demonstrations toward
the displaced objects (``imfo_runtime.execution.placement``); 0 (the default) is the plain
scenario, with the same report.
"""

from __future__ import annotations

import argparse
import json
import sys

from imfo_runtime.errors import InputError
from imfo_runtime.figures_scenario import plot_scenario

__all__ = ["register"]

_EPILOG = """\
The JACO's trajectories come from the trained IMFO model (--model, from `imfo train`); without
--model one is trained from --demos first (seeded by --seed; takes a while). The planner's fuzzy
durations are learned from the same demonstrations. JSON keys: reps, within_10pct, within_5pct,
grasp_retries, seed, policy, summary {...}, trays [{rep, requested, commanded, actual,
relative_difference, speeds, grasp_retries, disturbances, ...}]; with --displace also
displacement {displace, object_offsets {object: [dx, dy]}, draws}. With --robots N > 1 (a
fleet of N JACOs around the one tray, imfo_runtime.fleet.tray_run) also robots,
arm_contacts (contact episodes between two arms, MuJoCo), arm_contact_steps, reassigned
(objects handed over after --drop), zone_overlap_steps, zone_intrusions, and per tray
assignment, arm_contacts, reassigned, zone.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``imfo scenario`` (with its ``tray`` subcommand) to ``sub``."""
    parser = sub.add_parser("scenario", help="run the tray-filling service scenario",
                            description="Service scenarios of the paper (Sec. 4.2).")
    scenarios = parser.add_subparsers(dest="scenario", metavar="SCENARIO", required=True)
    tray = scenarios.add_parser(
        "tray", help="fill trays for a queue of customers against their deadlines",
        description="Fill trays (bowl, two cups) for a queue of customers arriving about every "
                    "2.0 min; report commanded vs actual filling time per tray.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    tray.add_argument("--reps", type=int, default=20, help="successful tray fillings (default 20)")
    tray.add_argument("--seed", type=int, default=0,
                      help="seeds the customer queue and the disturbances (default 0)")
    tray.add_argument("--model", metavar="MODEL", help="trained IMFO model (from `imfo train`)")
    tray.add_argument("--demos", default=None, metavar="FILE",
                      help="demonstrations (the human actions reproduced, fuzzy durations; "
                           "training without --model); default: the set the --model file "
                           "keeps, else data/demos.npz")
    tray.add_argument("--period", type=float, default=120.0, metavar="SECONDS",
                      help="mean customer arrival period (default 120 s, the paper's 2.0 min)")
    tray.add_argument("--policy", choices=("fill", "planner"), default="fill",
                      help="fill: scale the planner's plan onto the deadline (default); "
                           "planner: the planner's requested durations as they are")
    tray.add_argument("--displace", type=float, default=0.0, metavar="METRES",
                      help="move each object's start spot this far (0 to 0.5 m) in a direction "
                           "drawn from --seed; the JACO is shown the human demonstrations "
                           "toward the moved objects (default 0: the demonstrated spots)")
    tray.add_argument("--robots", type=int, default=1, metavar="N",
                      help="JACOs around the one tray (1 to 3; default 1: the one-arm scenario)")
    tray.add_argument("--layout", default=None, metavar="NAME",
                      help="with --robots > 1: where the arms stand (ring: around the tray, any "
                           "arm any object; sides: r1 opposite r0 across cup_2's slot, r1 takes "
                           "cup_2 only; across: the same about cup_1's slot, r1 takes cup_1; "
                           "docs/fleet.md; default: the layout whose tray the "
                           "planner finds fastest, said on stderr with why it is no faster)")
    tray.add_argument("--objects", type=int, default=3, metavar="N",
                      help="with --robots > 1: objects on the tray (3, or 4: and cup_3, a copy "
                           "of cup_2 on a slot of its own; docs/fleet.md; default 3)")
    tray.add_argument("--drop", metavar="ROBOT:K",
                      help="with --robots > 1: ROBOT drops out of the first tray after placing "
                           "K objects; its other objects are reassigned")
    tray.add_argument("--no-disturbances", action="store_true",
                      help="an ideal line: no noise, no late objects, no early customer")
    tray.add_argument("--json", action="store_true", help="print the report as JSON")
    tray.add_argument("--plot", metavar="PNG", help="write commanded vs actual per tray (PNG)")
    tray.add_argument("--realtime", action="store_true",
                      help="pace the simulation to the wall clock (for watching)")
    tray.add_argument("--realtime-factor", type=float, default=1.0, metavar="X",
                      help="with --realtime: simulated seconds per wall second (default 1)")
    tray.set_defaults(handler=_run_tray)


def _run_tray(args: argparse.Namespace) -> int:

    if args.reps < 1:
        raise InputError(f"--reps {args.reps}: need a whole number >= 1")
    if not args.period > 0:
        raise InputError(f"--period {args.period}: need a number of seconds > 0")
    if not args.realtime_factor > 0:
        raise InputError(f"--realtime-factor {args.realtime_factor}: need a number > 0")
    if not 0.0 <= args.displace <= 0.5:  # also refuses nan
        raise InputError(f"--displace {args.displace}: need a distance in [0, 0.5] m")
    if not 1 <= args.robots <= 3:
        raise InputError(f"--robots {args.robots}: need a whole number in [1, 3]")
    drop = _parse_drop(args.drop, args.robots)
    # late import: keeps mujoco off this module's import path
    from imfo_runtime.fleet.scene import FLEET_LAYOUTS

    if args.layout is not None and args.layout not in FLEET_LAYOUTS:
        raise InputError(f"--layout {args.layout!r}: need one of {', '.join(FLEET_LAYOUTS)}")
    if args.objects not in (3, 4) or (args.objects != 3 and args.robots < 2):
        raise InputError(f"--objects {args.objects}: need 3, or 4 with --robots >= 2 (the "
                         "one-arm scene has three objects)")
    if args.robots > 1 and (args.displace > 0 or args.realtime):
        raise InputError(f"--robots {args.robots}: --displace and --realtime are one-arm only")

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import load_demos

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.execution import (
        DisturbanceConfig,
        ExecutorConfig,
        RealtimePacer,
        ScenarioConfig,
        format_report,
        latent_setup,
        run_tray_scenario,
    )

    model = None
    if args.model:
        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning import load_model

        model = load_model(args.model)
    demos_path = args.demos or "data/demos.npz"
    kept = getattr(model, "training", None)
    if args.demos is None and kept is not None:
        demos = kept.demos  # the model's own set, wherever the command runs
    else:
        demos = load_demos(demos_path)
    if model is None:
        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning import train_imfo

        print(f"imfo: no --model given: training one from {demos_path} (seed {args.seed})",
              file=sys.stderr)
        model = train_imfo(demos, seed=args.seed, source=str(demos_path))
    reproducer, durations = latent_setup(model, demos)
    config = ScenarioConfig(period=args.period, displace=args.displace)
    if args.no_disturbances:
        config = ScenarioConfig(period=args.period, early_customer=False,
                                disturbances=DisturbanceConfig.none(), displace=args.displace)
    pacer = RealtimePacer(speed=args.realtime_factor) if args.realtime else None
    if args.robots > 1:
        # late import: keeps mujoco off this module's import path
        from imfo_runtime.fleet.extras import tray_objects

        # late import: keeps mujoco off this module's import path
        from imfo_runtime.fleet.scenario import run_fleet_scenario

        if args.layout is None:  # the planner's fastest layout for this tray, said with why
            # late import: keeps mujoco off this module's import path
            from imfo_runtime.fleet.layout_choice import choose_layout

            choice = choose_layout(args.robots, reproducer=reproducer, durations=durations,
                                   objects=tray_objects(args.objects),
                                   config=ExecutorConfig(duration_policy=args.policy))
            args.layout = choice.layout
            print(f"imfo: --robots {args.robots}: {choice.describe()}", file=sys.stderr)
        report = run_fleet_scenario(
            reps=args.reps, seed=args.seed, reproducer=reproducer, durations=durations,
            robots=args.robots, config=config,
            executor_config=ExecutorConfig(duration_policy=args.policy), drop=drop,
            layout=args.layout, objects=tray_objects(args.objects))
    else:
        report = run_tray_scenario(
            reps=args.reps, seed=args.seed, reproducer=reproducer, durations=durations,
            config=config, executor_config=ExecutorConfig(duration_policy=args.policy),
            pacer=pacer)
    if args.plot:

        plot_scenario(report, args.plot)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, sort_keys=True))
        print(f"imfo: {report.reps} trays, {report.sim_time_s:.0f} s simulated in "
              f"{report.runtime_s:.1f} s", file=sys.stderr)
    else:
        print(format_report(report))
        if args.robots > 1:
            data = report.to_dict()
            print(f"robots {data['robots']}: arm-arm contacts {data['arm_contacts']}, "
                  f"reassigned {data['reassigned']}, zone overlaps {data['zone_overlap_steps']}")
    return 0


def _parse_drop(text: str | None, robots: int) -> dict[int, dict[str, int]] | None:
    """``--drop ROBOT:K`` as {tray 0: {ROBOT: K}}; InputError naming the value otherwise."""

    if text is None:
        return None
    name, _, count = text.partition(":")
    names = [f"r{k}" for k in range(robots)]
    if robots < 2 or name not in names or not count.isdigit():
        raise InputError(f"--drop {text!r}: need ROBOT:K with ROBOT one of {names} (and "
                         "--robots >= 2), K a whole number of objects")
    return {0: {name: int(count)}}
