"""Tray scenario speed: wall vs simulated time and where the wall time goes (cProfile buckets).

Runs the one-arm tray scenario (``run_tray_scenario``, as ``imfo scenario tray`` does) for
``--reps`` trays with ``--seed`` twice: once plain (the honest wall time and real-time factor;
cProfile slows Python-heavy code down) and once under cProfile, then checks that both runs gave
the same report (the scenario is deterministic for a seed) and prints JSON and a short table.
``--warmup`` trays (default 1) run first, unmeasured: JAX compiles the reproduction on first use
(``imfo scenario tray`` pays that once per process; its ``warmup`` wall time is in the JSON).

Both runs report wall and process CPU time and a real-time factor for each (``cpu_s``,
``real_time_factor_cpu``): on a machine shared with other work the wall figure mostly measures
the neighbours, the CPU figure what this process spent. The profile is timed with the wall
clock (``--clock wall``, the default: cProfile's own, cheap to read); ``--clock cpu`` times it
with process CPU time instead, which ignores the neighbours but costs a system call per event
(the profile overhead roughly doubles and lands on the functions called most often).

Buckets (entry functions):

- ``reproduction``: ``imfo_runtime/learning/reproduction/*`` and ``execution/reproducer.py``;
- ``ik``: ``robot/kinematics.py`` ``solve_ik*``;
- ``mujoco_step``: the MuJoCo builtins ``mj_step``, ``mj_step1``, ``mj_step2``, ``mj_forward``,
  ``mj_inverse``;
- ``grasp``: ``execution/grasp.py``;
- ``control``: ``robot/control.py``;
- ``other``: everything else (the executor, planner, scene, events, other MuJoCo calls outside
  the buckets, ...).

Two attributions per bucket:

- ``inclusive``: the cumulative time of the bucket's entry functions when called from outside
  the bucket (cProfile ``cumtime`` per caller edge); buckets nest (IK inside reproduction,
  ``mj_step`` inside control), so these overlap and do not sum to the wall time;
- ``exclusive`` (the shares in the table): innermost entry wins. Each function's self time
  (``tottime``, per caller edge) goes to the bucket whose entry function is nearest above it on
  the call stack; a bucket's own entry function is its own context. The call context of a
  function is taken from its callers in proportion to the cumulative time of each caller edge
  (cProfile keeps one level of callers, so deeper stacks are approximated the way gprof does).
  These sum to the profiled total, so ``mujoco_step`` is all time inside those five calls and
  ``control`` is the servo's own Python around them.

    .venv/bin/python bench/scenario_profile.py                  # trains the small test model
    .venv/bin/python bench/scenario_profile.py --model out/model.npz --reps 2
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import re
import sys
import time
from pathlib import Path

from imfo_runtime import enable_float64

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SMALL_MODEL = {"trainer": "sparse", "num_steps": 150, "num_inducing": 100,
               "inverse_samples": 300, "inverse_heldout": 100}
BUCKETS = ("reproduction", "ik", "mujoco_step", "grasp", "control")
_MJ_STEP = re.compile(r"mujoco\._functions\.(mj_step|mj_step1|mj_step2|mj_forward|mj_inverse)>")
TARGET_RTF = 20.0


def bucket_of(key: tuple[str, int, str]) -> str | None:
    """The bucket whose entry function ``key`` (a pstats (file, line, name)) is, or None.

    Args:
        key: ``(filename, lineno, funcname)`` as cProfile records it.

    Returns:
        One of :data:`BUCKETS`, or None for a function that is no bucket's entry.
    """
    filename, _, name = key
    path = filename.replace("\\", "/")
    if filename == "~":
        return "mujoco_step" if _MJ_STEP.search(name) else None
    if "imfo_runtime/learning/reproduction/" in path or path.endswith(
            "imfo_runtime/execution/reproducer.py"):
        return "reproduction"
    if path.endswith("imfo_runtime/robot/kinematics.py") and name.startswith("solve_ik"):
        return "ik"
    if path.endswith("imfo_runtime/execution/grasp.py"):
        return "grasp"
    if path.endswith("imfo_runtime/robot/control.py"):
        return "control"
    return None


def attribute(stats: pstats.Stats, *, iterations: int = 60) -> dict[str, dict[str, float]]:
    """Inclusive and exclusive (innermost entry wins) seconds per bucket; see the module doc.

    Args:
        stats: a cProfile run's statistics.
        iterations: fixed-point sweeps for the call contexts (the call graph may have cycles).

    Returns:
        ``{bucket or "other": {"inclusive_s": ..., "exclusive_s": ...}}``, ``"total"``
        (sum of all self time) and ``"context"`` ({pstats key: {bucket: share of its calls}}).
    """
    table = stats.stats  # key -> (cc, nc, tt, ct, callers {caller: (cc, nc, tt, ct)})
    names = (*BUCKETS, "other")
    own = {key: bucket_of(key) for key in table}
    inclusive = dict.fromkeys(names, 0.0)
    for key, (_, _, _, _, callers) in table.items():
        bucket = own[key]
        if bucket is None:
            continue
        if not callers:
            inclusive[bucket] += table[key][3]
        for caller, edge in callers.items():
            if own.get(caller) != bucket:
                inclusive[bucket] += edge[3]
    # context[key][b]: share of key's calls made with bucket b innermost on the stack.
    context = {key: ({own[key]: 1.0} if own[key] else {"other": 1.0}) for key in table}
    for _ in range(iterations):
        changed = 0.0
        for key, (_, _, _, _, callers) in table.items():
            if own[key] is not None or not callers:
                continue
            total = sum(edge[3] for edge in callers.values())
            mix: dict[str, float] = {}
            for caller, edge in callers.items():
                share = edge[3] / total if total > 0 else 1.0 / len(callers)
                for b, w in context.get(caller, {"other": 1.0}).items():
                    mix[b] = mix.get(b, 0.0) + share * w
            changed = max(changed, *(abs(mix.get(b, 0.0) - context[key].get(b, 0.0))
                                     for b in names))
            context[key] = mix
        if changed < 1e-9:
            break
    exclusive = dict.fromkeys(names, 0.0)
    for key, (_, _, tt, _, callers) in table.items():
        if own[key] is not None or not callers:
            for b, w in context[key].items():
                exclusive[b] += tt * w
            continue
        for caller, edge in callers.items():  # self time per caller edge, in that caller's context
            for b, w in (context.get(caller, {"other": 1.0})).items():
                exclusive[b] += edge[2] * w
    out = {b: {"inclusive_s": inclusive[b], "exclusive_s": exclusive[b]} for b in names}
    out["other"]["inclusive_s"] = None  # "other" has no entry functions
    out["total"] = {"exclusive_s": sum(exclusive.values())}
    out["context"] = context  # type: ignore[assignment]
    return out


def top_tottime(stats: pstats.Stats, context: dict, count: int = 15) -> list[dict[str, object]]:
    """The ``count`` functions with the most self time.

    Args:
        stats: a cProfile run's statistics.
        context: the call contexts from :func:`attribute`.
        count: how many rows.

    Returns:
        Rows {function, calls, tottime_s, cumtime_s, per_call_us, bucket}; ``bucket`` is the
        bucket most of the function's calls were made in (its own, for an entry function).
    """
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:count]
    out = []
    for key, (_, nc, tt, ct, _) in rows:
        filename, line, name = key
        short = name if filename == "~" else f"{_short(filename)}:{line}({name})"
        out.append({"function": short, "calls": int(nc), "tottime_s": tt, "cumtime_s": ct,
                    "per_call_us": 1e6 * tt / max(nc, 1),
                    "bucket": max(context[key].items(), key=lambda bw: bw[1])[0]})
    return out


def _short(filename: str) -> str:
    path = filename.replace("\\", "/")
    for marker in ("imfo_runtime/", "site-packages/"):
        if marker in path:
            return path.split(marker, 1)[1]
    return Path(path).name


def _model(path: Path | None, seed: int):
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning.model import load_model, train_imfo

    demos = load_demos(ROOT / "data" / "demos.npz")
    if path is not None:
        return load_model(path), demos
    return train_imfo(demos, seed=seed, **SMALL_MODEL), demos


def _run(reps: int, seed: int, reproducer, durations):
    from imfo_runtime.execution import run_tray_scenario

    tic, cpu = time.perf_counter(), time.process_time()
    report = run_tray_scenario(reps=reps, seed=seed, reproducer=reproducer, durations=durations)
    return report, time.perf_counter() - tic, time.process_time() - cpu


def _times(sim_s: float, wall_s: float, cpu_s: float) -> dict[str, float]:
    return {"wall_s": wall_s, "cpu_s": cpu_s, "sim_s": sim_s,
            "real_time_factor": sim_s / wall_s, "real_time_factor_cpu": sim_s / cpu_s}


def main(argv: list[str] | None = None) -> int:
    """Run the scenario plain and under cProfile; print the JSON, then a table.

    Args:
        argv: command-line arguments (None: ``sys.argv``).

    Returns:
        0 (1 when the plain and the profiled run's reports differ).
    """
    enable_float64()  # before any JAX array: the GPLVMs need float64
    from imfo_runtime.errors import InputError

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None,
                        help="a trained model (default: train the small test model)")
    parser.add_argument("--reps", type=int, default=2, help="trays per run (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="scenario and training seed")
    parser.add_argument("--warmup", type=int, default=1,
                        help="trays run first and not measured (JAX compilation; default 1)")
    parser.add_argument("--no-plain", action="store_true",
                        help="skip the unprofiled run (the real-time factor is then profiled)")
    parser.add_argument("--clock", default="wall",
                        help="the profile's clock: wall (default) or cpu (process time)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.clock not in ("cpu", "wall"):
        raise InputError(f"--clock {args.clock!r}: need cpu or wall")
    if args.reps < 1:
        raise InputError(f"--reps {args.reps}: need a whole number >= 1")
    if args.warmup < 0:
        raise InputError(f"--warmup {args.warmup}: need a whole number >= 0")

    from imfo_runtime.execution import latent_setup

    tic = time.perf_counter()
    model, demos = _model(args.model, args.seed)
    model_s = time.perf_counter() - tic
    reproducer, durations = latent_setup(model, demos)
    result: dict[str, object] = {"reps": args.reps, "seed": args.seed, "model_seconds": model_s,
                                 "model": str(args.model or f"small, seed {args.seed}"),
                                 "target_real_time_factor": TARGET_RTF, "clock": args.clock,
                                 "load_average": list(os.getloadavg())}
    if args.warmup:
        warm, warm_wall, warm_cpu = _run(args.warmup, args.seed, reproducer, durations)
        result["warmup"] = {"reps": args.warmup, "wall_s": warm_wall, "cpu_s": warm_cpu,
                            "sim_s": warm.sim_time_s}
    plain = None
    if not args.no_plain:
        plain, plain_wall, plain_cpu = _run(args.reps, args.seed, reproducer, durations)
        result["plain"] = _times(plain.sim_time_s, plain_wall, plain_cpu)
    profiler = (cProfile.Profile(time.process_time) if args.clock == "cpu"
                else cProfile.Profile())
    profiler.enable()
    profiled, prof_wall, prof_cpu = _run(args.reps, args.seed, reproducer, durations)
    profiler.disable()
    stats = pstats.Stats(profiler)
    buckets = attribute(stats)
    total = buckets.pop("total")["exclusive_s"]
    context = buckets.pop("context")
    for entry in buckets.values():
        entry["exclusive_share"] = entry["exclusive_s"] / total
        inc = entry["inclusive_s"]
        entry["inclusive_share"] = None if inc is None else inc / total
    same = plain is None or plain.to_dict() == profiled.to_dict()
    result["profiled"] = {**_times(profiled.sim_time_s, prof_wall, prof_cpu),
                          "profiled_self_time_s": total}
    result.update(buckets=buckets, top_tottime=top_tottime(stats, context), same_report=same,
                  within_10pct=profiled.within_10pct, grasp_retries=profiled.grasp_retries)
    if plain is not None:
        result["profile_overhead"] = prof_cpu / result["plain"]["cpu_s"]
    result["load_average_after"] = list(os.getloadavg())
    text = json.dumps(result, indent=2, default=float)
    print(text)
    if args.out is not None:
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    _table(result)
    return 0 if same else 1


def _table(result: dict) -> None:
    run = result.get("plain", result["profiled"])
    load = "/".join(f"{x:.1f}" for x in result["load_average"])
    print(f"\ntray scenario, {result['reps']} trays, seed {result['seed']}: {run['sim_s']:.0f} s "
          f"simulated in {run['wall_s']:.1f} s wall = {run['real_time_factor']:.1f}x real time, "
          f"{run['cpu_s']:.1f} s CPU = {run['real_time_factor_cpu']:.1f}x (target "
          f"{TARGET_RTF:.0f}x; load {load}; profiled run {result['profiled']['cpu_s']:.1f} s CPU"
          + (f", overhead x{result['profile_overhead']:.2f}" if "profile_overhead" in result
             else "") + f"; same report: {result['same_report']})")
    print(f"{'bucket (' + result['clock'] + ')':<14}{'exclusive s':>12}{'share':>8}"
          f"{'inclusive s':>13}{'share':>8}")
    for name, entry in result["buckets"].items():
        inc = entry["inclusive_s"]
        inc_txt = (f"{inc:>13.2f}{100 * entry['inclusive_share']:>7.1f}%" if inc is not None
                   else f"{'-':>13}{'-':>8}")
        print(f"{name:<14}{entry['exclusive_s']:>12.2f}{100 * entry['exclusive_share']:>7.1f}%"
              + inc_txt)
    print(f"\n{'top tottime':<64}{'calls':>9}{'tot s':>8}{'cum s':>8}{'us/call':>9}  bucket")
    for row in result["top_tottime"]:
        print(f"{row['function'][:63]:<64}{row['calls']:>9}{row['tottime_s']:>8.2f}"
              f"{row['cumtime_s']:>8.2f}{row['per_call_us']:>9.1f}  {row['bucket']}")


if __name__ == "__main__":
    sys.exit(main())
