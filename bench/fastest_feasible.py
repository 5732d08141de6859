"""The fastest feasible duration: the project's search against an upward walk, side by side.

For every action of the shipped set and each of ``correspond`` and ``warp``, the reproduction is
asked at ``--duration`` (1 s: too fast for every action) and the fastest duration within the
JACO's speed and acceleration limits is found by

- ``search`` (the project's, ``imfo_runtime/duration_search.py``): bracketed from below and
  above, then bisected to 0.01 s;
- ``upward walk`` (the rule before it, kept here as the baseline): from the refused duration
  times its limit ratio, rescale by the ratio found (x 1.02, rounded up to 0.1 s) until the
  reproduction is within the limits, at most 8 rounds.

Both answers are checked: the answer is within the limits, the one 0.01 s faster is not (the
search's claim), and the upward walk's answer less 0.3 s is tried (where it is within the limits,
the walk overshot the fastest by at least 0.3 s). Figures: seconds over the search's answer,
evaluations and wall time per search.

    .venv/bin/python bench/fastest_feasible.py [--model MODEL] [--duration 1.0] [--out F]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

from imfo_runtime import enable_float64

SHAPINGS = ("correspond", "warp")


def _model(path: Path | None):
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning import load_model, train_imfo

    if path is not None:
        return load_model(path)
    return train_imfo(load_demos("data/demos.npz"), seed=0)


def _counted(model, action, shaping: str):
    """A feasibility test that counts its reproductions (and their limit factor)."""
    from imfo_runtime.learning.reproduction import reproduce, within_limits

    calls = [0]

    def factor(duration: float) -> tuple[bool, float]:
        calls[0] += 1
        rep = reproduce(model, action, duration=duration, shaping=shaping, check_speed=False)
        ok = within_limits(rep.times, rep.joints)
        return ok, max(rep.peak_speed_ratio, math.sqrt(max(rep.peak_accel_ratio, 0.0)))

    return factor, calls


def upward_walk(factor, requested: float, *, rounds: int = 8, resolution: float = 0.1) -> float:
    """The baseline: rescale upward from the refused duration until within the limits."""
    _, ratio = factor(requested)
    duration = requested * ratio
    for _ in range(rounds):
        ok, ratio = factor(duration)
        if ok:
            return math.ceil(duration / resolution - 1e-9) * resolution
        duration = min(60.0, math.ceil(duration * ratio * 1.02 / resolution) * resolution)
    return duration


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    enable_float64()
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.duration_search import fastest_feasible
    from imfo_runtime.learning.reproduction import MAX_DURATION

    model = _model(args.model)
    demos = load_demos("data/demos.npz")
    rows = []
    for index, action in enumerate(demos.actions):
        for shaping in SHAPINGS:
            factor, calls = _counted(model, action, shaping)
            first_ok, first_ratio = factor(args.duration)
            if first_ok:
                continue
            calls[0] = 0
            tic = time.perf_counter()
            found = fastest_feasible(lambda d, f=factor: f(d)[0], guess=args.duration * first_ratio,
                                     lower=args.duration, upper=MAX_DURATION)
            search_s, search_calls = time.perf_counter() - tic, calls[0]
            calls[0] = 0
            tic = time.perf_counter()
            walked = upward_walk(factor, args.duration)
            walk_s, walk_calls = time.perf_counter() - tic, calls[0]
            rows.append({
                "action": index, "shaping": shaping, "search_s": found, "walk_s": walked,
                "search_feasible": found is not None and factor(found)[0],
                "search_minus_001_feasible": found is not None and factor(round(found - 0.01, 2))[0],
                "walk_feasible": factor(walked)[0],
                "walk_minus_03_feasible": factor(walked - 0.3)[0],
                "search_calls": search_calls, "walk_calls": walk_calls,
                "search_ms": 1000 * search_s, "walk_ms": 1000 * walk_s})
    over = [r["walk_s"] - r["search_s"] for r in rows if r["search_s"] is not None]
    summary = {
        "cases": len(rows), "requested_s": args.duration,
        "search_answer_feasible": sum(r["search_feasible"] for r in rows),
        "search_answer_minus_001_feasible": sum(r["search_minus_001_feasible"] for r in rows),
        "walk_answer_feasible": sum(r["walk_feasible"] for r in rows),
        "walk_minus_03_feasible": sum(r["walk_minus_03_feasible"] for r in rows),
        "walk_over_search_s": {"median": statistics.median(over), "max": max(over),
                               "min": min(over)},
        "search_calls_median": statistics.median(r["search_calls"] for r in rows),
        "walk_calls_median": statistics.median(r["walk_calls"] for r in rows),
        "search_ms_median": statistics.median(r["search_ms"] for r in rows),
        "walk_ms_median": statistics.median(r["walk_ms"] for r in rows),
    }
    summary["time_ratio_search_over_walk"] = summary["search_ms_median"] / summary["walk_ms_median"]
    report = {"summary": summary, "rows": rows}
    print(json.dumps(summary, indent=1))
    print(f"{'':22}{'search':>10}{'upward walk':>14}")
    print(f"{'answer within limits':22}{summary['search_answer_feasible']:>10}"
          f"{summary['walk_answer_feasible']:>14}   of {len(rows)}")
    print(f"{'faster one still OK':22}{summary['search_answer_minus_001_feasible']:>10}"
          f"{summary['walk_minus_03_feasible']:>14}   (-0.01 s / -0.3 s)")
    print(f"{'median evaluations':22}{summary['search_calls_median']:>10}"
          f"{summary['walk_calls_median']:>14}")
    print(f"{'median ms per search':22}{summary['search_ms_median']:>10.0f}"
          f"{summary['walk_ms_median']:>14.0f}")
    print(f"upward walk over the search: median {summary['walk_over_search_s']['median']:.2f} s, "
          f"max {summary['walk_over_search_s']['max']:.2f} s")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
