"""Time one planner decision (target <= 50 us) and the fuzzy operations under it.

Run: ``.venv/bin/python bench/planner.py [--number N] [--repeat R]``. Prints one JSON object, then
a short table. Each figure is the best of R repeats of N calls (the least disturbed by other
processes), with the median beside it.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imfo_runtime.timing import (  # noqa: E402
    Trapezoid,
    gmir,
    intersect,
    interval,
    plan_next_action,
)

TARGET_US = 50.0

T_B = Trapezoid(3, 6, 9, 10)
T_C = Trapezoid(5, 6, 9, 11)
ACTION = {"low": Trapezoid(12, 14, 16, 18), "normal": Trapezoid(8, 9, 11, 12),
          "high": Trapezoid(4, 5, 6, 7)}
TRAY = [ACTION] * 9  # three objects, reach-grasp-place each, three speed classes


def _cases() -> dict[str, object]:
    a_b = interval(0, 13) - T_C
    return {
        "decision: paper example (2 actions, 1 class)":
            lambda: plan_next_action(remaining=[T_B, T_C], deadline=20, elapsed=7),
        "decision: tray task, generous (9 actions, 3 classes)":
            lambda: plan_next_action(remaining=TRAY, deadline=200, elapsed=0),
        "decision: tray task, nominal":
            lambda: plan_next_action(remaining=TRAY, deadline=120, elapsed=0),
        "decision: tray task, tight":
            lambda: plan_next_action(remaining=TRAY, deadline=60, elapsed=0),
        "decision: tray task, impossible":
            lambda: plan_next_action(remaining=TRAY, deadline=20, elapsed=0),
        "intersect (paper A_B, T_B)": lambda: intersect(a_b, T_B),
        "trapezoid addition": lambda: T_B + T_C,
        "gmir of a trapezoid": lambda: gmir(T_B),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=5000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=7, help="repeats")
    args = parser.parse_args()
    results = []
    for name, fn in _cases().items():
        times = [t / args.number * 1e6
                 for t in timeit.repeat(fn, number=args.number, repeat=args.repeat)]
        results.append({"case": name, "best_us": round(min(times), 2),
                        "median_us": round(statistics.median(times), 2)})
    decisions = [r for r in results if r["case"].startswith("decision")]
    report = {
        "bench": "planner",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "number": args.number,
        "repeat": args.repeat,
        "target_us": TARGET_US,
        "worst_decision_best_us": max(r["best_us"] for r in decisions),
        "meets_target": all(r["best_us"] <= TARGET_US for r in decisions),
        "results": results,
    }
    print(json.dumps(report, indent=2))
    width = max(len(r["case"]) for r in results)
    print(f"\n{'case':<{width}}  {'best us':>8}  {'median us':>9}")
    for r in results:
        print(f"{r['case']:<{width}}  {r['best_us']:>8.2f}  {r['median_us']:>9.2f}")
    print(f"target: a decision <= {TARGET_US:.0f} us -> "
          f"{'met' if report['meets_target'] else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
