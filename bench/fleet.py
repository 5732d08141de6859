"""Two JACOs vs one on the same tray at the same deadline slack (issue 15 item 2), side by side.

Run: ``.venv/bin/python bench/fleet.py [--model M] [--reps 20] [--slack 1.15] [--seed 0]
[--objects 3|4|3,4|NAMES]``. For one and for two robots (``fleet.scene.fleet_layout``,
``--layout auto`` by default: the planner's fastest layout for the tray; ``r0`` is the one-arm
robot in both runs, ``r1`` works on one end of the tray; ``fleet.plan.fleet_setup``) in the same run, on the SAME tray: the planner's
fastest tray (``fleet.plan.plan_tray``), a deadline of ``slack`` x that, then ``--reps`` trays
filled (objects jittered a few mm, seeded) by ``fleet.TrayRun`` in the fleet cell with the
shared-zone reservation.
``--objects 4``: the 4-object tray (``fleet.extras``: ``cup_3``, a copy of ``cup_2`` on a
slot 11 cm west of ``cup_2``'s, handed at the robot's ``cup_2`` spot once that is free);
``3,4``: both trays, one after the other. Per tray and fleet: placement error when each place
ended and at the tray's end (``knocked``: an object moved > 1 cm after its place, or tilted
> 0.2 rad). Prints one JSON object, then a short table. Targets: two robots' tray time
<= 0.7 x one robot's on 3 objects, 0.6 on 4 (issue 25); every tray within 5 % of its commanded time; 0 arm-arm contacts (MuJoCo).

Without ``--model`` a small latent model is trained from data/demos.npz first (seeded).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from imfo_runtime import enable_float64

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGETS = {"ratio_two_over_one": 0.6, "within_5pct_share": 1.0, "arm_contacts": 0}
RATIO_TARGETS = {3: 0.7, 4: 0.6}
"""Issue 25's two / one robot targets by the tray's object count (else ``TARGETS``')."""
SMALL_MODEL = {"trainer": "sparse", "num_steps": 150, "num_inducing": 100,
               "inverse_samples": 300, "inverse_heldout": 100}


def _setup(path: Path | None, seed: int):
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.execution.scenario import latent_setup
    from imfo_runtime.learning.model import load_model, train_imfo

    demos = load_demos(ROOT / "data" / "demos.npz")
    model = load_model(path) if path is not None else train_imfo(demos, seed=seed,
                                                                 **SMALL_MODEL)
    return latent_setup(model, demos)


def bound(cell, options: dict, *, reproducer, durations, objects: tuple[str, ...]) -> float:
    """The soonest tray any allowed split could give with no zone at all: the least, over the
    splits (and, where the planner searches them, each robot's allowed orders, from the
    demonstrated start of its first reach as ``fleet.plan.start_poses`` has it), of the busiest
    robot's sum of fastest step durations (s)."""
    import itertools

    from imfo_runtime.fleet.plan import order_rules, reach_start, robot_work, sequence_rules

    reach = options.get("reach")
    orders = options.get("orders")
    permute = bool(options.get("permute"))
    rules = order_rules(cell, objects) if permute else sequence_rules(
        objects, options.get("contiguous", True), orders)
    robots = list(cell.arms)

    def allowed(robot: str, objs: tuple[str, ...]) -> bool:
        return (rules[robot] if isinstance(rules, dict) else rules)(objs)

    def busy(robot: str, objs: tuple[str, ...]) -> float:
        tried = [o for o in itertools.permutations(objs) if allowed(robot, o)] if permute \
            else [objs]
        best_share = float("inf")
        for order in tried:
            start = reach_start(reproducer, order[0]) if permute else None
            steps = robot_work(cell.arms[robot], order, reproducer=reproducer,
                               durations=durations,
                               q_from=cell.arms[robot].rest_q if start is None else start).steps
            best_share = min(best_share, sum(s.fastest for s in steps))
        return best_share

    best = float("inf")
    for combo in itertools.product(robots, repeat=len(objects)):
        order = {r: tuple((orders or {}).get(r, objects)) for r in robots}
        split = {r: tuple(o for o in order[r] if combo[objects.index(o)] == r) for r in robots}
        if reach is not None and any(o not in reach[r] for r, objs in split.items() for o in objs):
            continue
        if not permute and not all(allowed(r, objs) for r, objs in split.items() if objs):
            continue
        best = min(best, max(busy(r, objs) for r, objs in split.items() if objs))
    return best


def run_fleet(robots: int, *, reps: int, slack: float, seed: int, reproducer, durations,
              objects: tuple[str, ...], layout: str = "sides", rehearsal: bool = True) -> dict:
    """``reps`` trays with ``robots`` JACOs at ``slack`` x their fastest tray; plain figures."""
    from imfo_runtime.execution.config import ExecutorConfig
    from imfo_runtime.fleet import TrayRun, fleet_setup, plan_tray, tray_spots
    from imfo_runtime.fleet.plan import SOONEST
    from imfo_runtime.fleet.scenario import rehearse

    cell, options = fleet_setup(robots, layout, reproducer=reproducer, objects=objects,
                                 durations=durations)
    # as the scenario: trays at the planner's fastest until its bound is what the JACO can do
    rehearsals = rehearse(cell, objects, reproducer=reproducer, durations=durations,
                          config=ExecutorConfig(), options=options) if rehearsal else 0
    fastest = plan_tray(cell, objects, deadline=SOONEST, reproducer=reproducer,
                        durations=durations, **options).fastest_makespan
    deadline = slack * fastest
    plan = plan_tray(cell, objects, deadline=deadline, reproducer=reproducer, durations=durations,
                     **options)
    rng = np.random.default_rng(seed)
    trays, wall0 = [], time.perf_counter()
    from imfo_runtime.robot import MOVABLE_OBJECTS
    for rep in range(reps):
        cell.reset()
        # the one-arm scene's three first (the same draws as a 3-object tray), then the extras
        jitter = {name: tuple(float(v) for v in rng.uniform(-0.004, 0.004, 2))
                  for name in [o for o in objects if o in MOVABLE_OBJECTS]
                  + [o for o in objects if o not in MOVABLE_OBJECTS]}
        cell.reset_objects(spots=tray_spots(cell, plan.assignment), object_offsets=jitter)
        result = TrayRun(cell, objects, deadline=deadline, reproducer=reproducer,
                         durations=durations, plan=plan, reset=False, **options).run()
        errors = result.placement_errors()
        trays.append({"rep": rep, "success": result.success, "failure": result.failure,
                      "commanded": result.deadline, "actual": result.actual,
                      "relative_difference": result.relative_difference,
                      "arm_contacts": result.contact_episodes,
                      "arm_contact_steps": result.contact_steps,
                      "zone_overlap_steps": result.zone["overlap_steps"],
                      "zone_intrusions": result.zone["intrusions"],
                      "unplanned_zone_enters": result.zone["unplanned_enters"],
                      "zone_events": [(round(e["t"], 2), e["robot"], e["what"])
                                      for e in result.zone["events"]],
                      "max_placement_error_m": max(errors.values(), default=float("nan")),
                      "placement_errors_m": errors, "served": result.served,
                      "final": result.final,
                      "max_final_error_m": max((f["error"] for f in result.final.values()),
                                               default=float("nan")),
                      "knocked": sorted(o for o, f in result.final.items()
                                        if f["moved"] > 0.01 or f["tilt"] > 0.2)})
    actual = [t["actual"] for t in trays]
    return {
        "robots": robots, "layout": layout,
        "bases": [dict(b._asdict()) for b in cell.bases],
        "rest": {r: [float(v) for v in a.rest_q] for r, a in cell.arms.items()},
        "reach": {r: sorted(o) for r, o in options.get("reach", {}).items()},
        "landing": list(options.get("landing", objects)),
        "assignment": {r: list(o) for r, o in plan.assignment.items()},
        "rehearsals": rehearsals, "fastest_s": fastest, "no_zone_bound_s": bound(cell, options, reproducer=reproducer,
                                                        durations=durations, objects=objects),
        "deadline_s": deadline, "plan_scale": plan.scale,
        "reps": reps, "successes": sum(t["success"] for t in trays),
        "within_5pct": sum(t["success"] and abs(t["relative_difference"]) <= 0.05
                           for t in trays),
        "mean_actual_s": float(np.mean(actual)),
        "max_abs_relative_difference": float(max(abs(t["relative_difference"]) for t in trays)),
        "arm_contacts": sum(t["arm_contacts"] for t in trays),
        "zone_overlap_steps": sum(t["zone_overlap_steps"] for t in trays),
        "zone_intrusions": sum(t["zone_intrusions"] for t in trays),
        "unplanned_zone_enters": sum(t["unplanned_zone_enters"] for t in trays),
        "max_placement_error_m": float(max(t["max_placement_error_m"] for t in trays)),
        "max_final_error_m": float(max(t["max_final_error_m"] for t in trays)),
        "knocked": sum(len(t["knocked"]) for t in trays),
        "orders": {r: list(o) for r, o in options.get("orders", {}).items()},
        "wall_s": time.perf_counter() - wall0, "trays": trays,
    }


def _ratio_target(objects: tuple[str, ...]) -> float:
    return RATIO_TARGETS.get(len(objects), TARGETS["ratio_two_over_one"])


def _object_sets(text: str) -> list[tuple[str, ...]]:
    """``--objects``: counts (``3``, ``4``, ``3,4``) or one comma list of object names."""
    from imfo_runtime.fleet.extras import tray_objects

    parts = [p.strip() for p in text.split(",") if p.strip()]
    if parts and all(p.isdigit() for p in parts):
        return [tray_objects(int(p)) for p in parts]
    return [tuple(parts)]


def compare(objects: tuple[str, ...], *, reps: int, slack: float, seed: int, reproducer,
            durations, layout: str, rehearsal: bool = True) -> dict:
    """One and two robots on one tray of ``objects``: both runs, the ratio and the bound
    (``layout`` ``auto``: the two robots in the layout whose tray the planner finds fastest,
    ``fleet.layout_choice``, as ``imfo scenario tray --robots 2``; one robot is ``r0`` in
    every layout)."""
    if layout == "auto":
        from imfo_runtime.fleet.layout_choice import choose_layout

        layout = choose_layout(2, reproducer=reproducer, durations=durations,
                               objects=objects).layout
    runs = {n: run_fleet(n, reps=reps, slack=slack, seed=seed, reproducer=reproducer,
                         durations=durations, objects=objects, layout=layout,
                         rehearsal=rehearsal) for n in (1, 2)}
    ratio = runs[2]["mean_actual_s"] / runs[1]["mean_actual_s"]
    total = sum(r["reps"] for r in runs.values())
    within = sum(r["within_5pct"] for r in runs.values())
    contacts = sum(r["arm_contacts"] for r in runs.values())
    return {"objects": list(objects), "layout": layout, "ratio_two_over_one": ratio,
            "ratio_bound_no_zone": runs[2]["no_zone_bound_s"] / runs[1]["no_zone_bound_s"],
            "within_5pct": within, "trays": total, "arm_contacts": contacts,
            "ratio_target": _ratio_target(objects),
            "met": {"ratio_two_over_one": ratio <= _ratio_target(objects),
                    "within_5pct": within == total, "arm_contacts": contacts == 0},
            "fleets": {str(n): r for n, r in runs.items()}}


def main(argv: list[str] | None = None) -> int:
    """Run both fleets on each tray, print JSON and a table."""
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None, help="trained model (imfo train)")
    parser.add_argument("--reps", type=int, default=20, help="trays per fleet (default 20)")
    parser.add_argument("--slack", type=float, default=1.15,
                        help="deadline = slack x the fleet's fastest tray (default 1.15)")
    parser.add_argument("--seed", type=int, default=0, help="seeds training and the jitter")
    parser.add_argument("--objects", default="3",
                        help="the tray: 3, 4 (with cup_3), 3,4 (both, one after the other) or "
                             "a comma list of object names (default 3: bowl,cup_1,cup_2)")
    parser.add_argument("--layout", default="auto", choices=("auto", "sides", "across", "ring"),
                        help="fleet layout (fleet.scene.fleet_layout; default auto: the "
                             "planner's fastest for the tray, as imfo scenario tray)")
    parser.add_argument("--no-rehearsal", action="store_true",
                        help="plan from the demonstrations' bound alone (no rehearsal trays, "
                             "fleet.scenario.rehearse)")
    args = parser.parse_args(argv)
    if args.reps < 1 or not args.slack >= 1.0:
        parser.error(f"--reps {args.reps} / --slack {args.slack}: need reps >= 1, slack >= 1")
    try:
        sets = _object_sets(args.objects)
    except Exception as exc:  # InputError: one line naming the value
        parser.error(f"--objects {args.objects!r}: {exc}")
    reproducer, durations = _setup(args.model, args.seed)
    results = [compare(objects, reps=args.reps, slack=args.slack, seed=args.seed,
                       reproducer=reproducer, durations=durations, layout=args.layout,
                       rehearsal=not args.no_rehearsal)
               for objects in sets]
    out = {"slack": args.slack, "seed": args.seed, "layout": args.layout,
           "model": str(args.model) if args.model else "small, trained", "targets": TARGETS}
    if len(results) == 1:
        out.update(results[0])
    else:
        out["trays_by_objects"] = {str(len(r["objects"])): r for r in results}
    print(json.dumps(out, indent=2))
    print(f"{'objects':>7} {'robots':>6} {'fastest s':>9} {'deadline s':>10} {'mean actual s':>13} "
          f"{'within 5%':>9} {'contacts':>8} {'zone overlaps':>13} {'worst place mm':>14} "
          f"{'worst final mm':>14} {'knocked':>7}  assignment")
    for res in results:
        for n, r in res["fleets"].items():
            print(f"{len(res['objects']):>7} {n:>6} {r['fastest_s']:>9.1f} {r['deadline_s']:>10.1f} "
                  f"{r['mean_actual_s']:>13.1f} {r['within_5pct']:>4}/{r['reps']:<4} "
                  f"{r['arm_contacts']:>8} {r['zone_overlap_steps']:>13} "
                  f"{1000 * r['max_placement_error_m']:>14.1f} "
                  f"{1000 * r['max_final_error_m']:>14.1f} {r['knocked']:>7}  {r['assignment']}")
    for res in results:
        print(f"{len(res['objects'])} objects: two / one robot tray time "
              f"{res['ratio_two_over_one']:.3f} (target <= {res['ratio_target']}; "
              f"best any allowed split could do without a zone: "
              f"{res['ratio_bound_no_zone']:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
