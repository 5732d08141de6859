"""The fleet across processes under failure: a robot process killed mid-task, the planner killed
and restarted; each against an undisturbed tray of the same run.

Every trial starts a fresh fleet (one planner process + ``--robots`` robot processes on loopback
Zenoh, ``imfo_runtime.fleet.nodes.launch``) filling one tray against ``--deadline`` (simulated
s, run ``--time-scale`` x faster than real time), and is one of:

- ``baseline``: nothing happens;
- ``robot_kill``: robot ``r1`` gets SIGKILL at a tray time drawn (seeded) from
  [20 %, 45 %] of the deadline. Measured: wall seconds from the kill to the observer receiving the
  planner's ``reassigned`` event (detection by the liveliness token + re-plan + publication), the
  planner's own drop-arrival -> publication time, and whether the tray completes (every object
  placed exactly once) and on time;
- ``planner_restart``: the planner gets SIGKILL at a drawn tray time in [5 %, 25 %] and a new
  planner process is started at once. Measured: wall seconds from the kill to ``planner_resumed``
  (mostly the new process's start-up), whether it resumed the same task (plan_seq continued) and
  the tray completes.

    python bench/fleet_failover.py [--reps 3] [--robots 2] [--deadline 45] [--time-scale 5]
                                   [--seed 0] [--json-out FILE]

Prints one JSON object and a short table; ``makespan_ratio`` is each scenario's mean makespan
over the baseline's, in the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from imfo_runtime.atomic import atomic_write_text  # noqa: E402
from imfo_runtime.fleet.nodes.launch import FleetLaunch, robot_names  # noqa: E402
from imfo_runtime.fleet.nodes.state import FleetTaskSpec  # noqa: E402

WINDOWS = {"robot_kill": (0.20, 0.45), "planner_restart": (0.05, 0.25)}


def _placed_once(launch: FleetLaunch) -> bool:
    count: dict[str, int] = {}
    for _, key, record in launch.events:
        if key.endswith("/fleet/progress") and record.get("event") == "step_finished" \
                and record.get("kind") == "place":
            count[record["object"]] = count.get(record["object"], 0) + 1
    return bool(count) and all(v == 1 for v in count.values())


def trial(scenario: str, spec: FleetTaskSpec, at_share: float, *, timeout: float) -> dict:
    """One fresh fleet, one scenario; the measured record."""
    record: dict = {"scenario": scenario, "completed": False}
    with FleetLaunch(spec, processes=True) as launch:
        started = launch.wait_event("task_started", timeout=60.0)
        if started is None:
            return {**record, "error": "task not started", "logs": launch.logs()}
        start_wall = started[2]["detail"]["tray_start_wall"]
        if scenario != "baseline":
            at = at_share * spec.deadline
            time.sleep(max(0.0, start_wall + at / spec.time_scale - time.time()))
            mark = len(launch.events)
            victim = "r1" if scenario == "robot_kill" else "fleet"
            killed = launch.kill(victim)
            record["killed_at_tray_s"] = (killed - start_wall) * spec.time_scale
            if scenario == "planner_restart":
                launch.start_member("fleet")
                seen = launch.wait_event("planner_resumed", timeout=60.0, after=mark)
                if seen is not None:
                    record["resume_wall_s"] = seen[0] - killed
                    record["resumed_plan_seq"] = seen[2]["plan_seq"]
            else:
                seen = launch.wait_event("reassigned", timeout=10.0, after=mark)
                if seen is not None:
                    record["reassign_wall_s"] = seen[0] - killed
                    record["planner_reassign_s"] = seen[2]["detail"]["latency_s"]
                    record["moved"] = seen[2]["detail"]["moved"]
                    record["replan_feasible"] = seen[2]["detail"]["feasible"]
                    record["replan_makespan"] = seen[2]["detail"]["planned_makespan"]
                else:
                    lost = launch.wait_event("robot_lost", timeout=1.0, after=mark)
                    record["moved"] = lost[2]["detail"]["moved"] if lost else None
        finished = launch.wait_event("task_finished", timeout=timeout)
        if finished is None:
            return {**record, "error": "tray not full", "logs": launch.logs()}
        result = finished[2]["detail"]
        record.update(completed=set(result["placed"]) == set(spec.objects),
                      placed_once=_placed_once(launch), makespan=result["makespan"],
                      error_pct=result["error_pct"], within_5pct=result["within_5pct"],
                      zone_overlaps=result["zone_overlaps"], resumed=result["resumed"],
                      placed=result["placed"])
    return record


def _mean(values: list[float]) -> float | None:
    return float(statistics.fmean(values)) if values else None


def summarise(trials: list[dict]) -> dict:
    """Per scenario: completion, on-time share, latencies (mean / max), makespan ratio."""
    out: dict = {}
    base = _mean([t["makespan"] for t in trials if t["scenario"] == "baseline"
                  and "makespan" in t])
    for scenario in ("baseline", "robot_kill", "planner_restart"):
        mine = [t for t in trials if t["scenario"] == scenario]
        done = [t for t in mine if t.get("completed")]
        row = {"trials": len(mine), "completed": len(done),
               "placed_once": sum(1 for t in done if t.get("placed_once")),
               "within_5pct": sum(1 for t in done if t.get("within_5pct")),
               "zone_overlaps": sum(t.get("zone_overlaps", 0) for t in done),
               "makespan_mean": _mean([t["makespan"] for t in done])}
        row["makespan_ratio"] = (row["makespan_mean"] / base
                                 if base and row["makespan_mean"] else None)
        for field in ("reassign_wall_s", "planner_reassign_s", "resume_wall_s"):
            values = [t[field] for t in mine if field in t]
            if values:
                row[f"{field}_mean"], row[f"{field}_max"] = _mean(values), max(values)
        out[scenario] = row
    kill = out["robot_kill"]
    out["targets"] = {
        "reassign_within_1s": bool(kill.get("reassign_wall_s_max") is not None
                                   and kill["reassign_wall_s_max"] < 1.0
                                   and kill.get("reassign_wall_s_max") is not None
                                   and len([t for t in trials if t["scenario"] == "robot_kill"
                                            and "reassign_wall_s" in t]) == kill["trials"]),
        "tray_completes_after_kill": kill["completed"] == kill["trials"] == kill["placed_once"],
        "planner_resumes": out["planner_restart"]["completed"] == out["planner_restart"]["trials"]
        == out["planner_restart"]["placed_once"],
    }
    return out


def _table(summary: dict) -> str:
    head = (f"{'scenario':<16} {'done':>5} {'once':>5} {'<=5%':>5} {'makespan':>9} {'ratio':>6} "
            f"{'latency mean/max (s)':>22}")
    lines = [head]
    for scenario in ("baseline", "robot_kill", "planner_restart"):
        row = summary[scenario]
        key = {"robot_kill": "reassign_wall_s", "planner_restart": "resume_wall_s"}.get(scenario)
        latency = (f"{row[key + '_mean']:.3f} / {row[key + '_max']:.3f}"
                   if key and f"{key}_mean" in row else "-")
        ms = f"{row['makespan_mean']:.2f}" if row["makespan_mean"] is not None else "-"
        ratio = f"{row['makespan_ratio']:.3f}" if row["makespan_ratio"] is not None else "-"
        lines.append(f"{scenario:<16} {row['completed']:>2}/{row['trials']:<2} "
                     f"{row['placed_once']:>5} {row['within_5pct']:>5} {ms:>9} {ratio:>6} "
                     f"{latency:>22}")
    lines.append("targets: " + ", ".join(f"{k}={v}" for k, v in summary["targets"].items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the bench; print JSON and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--deadline", type=float, default=45.0)
    parser.add_argument("--time-scale", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json-out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.robots < 2 or args.reps < 1:
        parser.error(f"--robots value {args.robots} needs >= 2 and --reps value {args.reps} >= 1")
    rng = np.random.default_rng(args.seed)
    spec = FleetTaskSpec.build(deadline=args.deadline, robots=robot_names(args.robots),
                               time_scale=args.time_scale)
    timeout = 4.0 * args.deadline / args.time_scale + 30.0
    trials = []
    for rep in range(args.reps):
        for scenario in ("baseline", "robot_kill", "planner_restart"):
            low, high = WINDOWS.get(scenario, (0.0, 0.0))
            share = float(rng.uniform(low, high))
            record = trial(scenario, spec, share, timeout=timeout)
            record["rep"] = rep
            trials.append(record)
            print(f"rep {rep} {scenario}: {json.dumps({k: v for k, v in record.items() if k not in ('placed', 'logs')})}",
                  file=sys.stderr, flush=True)
    summary = summarise(trials)
    report = {"config": {"reps": args.reps, "robots": args.robots, "deadline": args.deadline,
                         "time_scale": args.time_scale, "seed": args.seed,
                         "transport": "zenoh peers, tcp/127.0.0.1 full mesh, "
                                      "multicast scouting off, shared memory off",
                         "plant": "timed (each step takes its decided duration)"},
              "summary": summary, "trials": trials}
    text = json.dumps(report, indent=1)
    if args.json_out is not None:
        atomic_write_text(args.json_out, text + "\n")
    print(json.dumps({"config": report["config"], "summary": summary}))
    print(_table(summary))
    return 0 if all(summary["targets"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
