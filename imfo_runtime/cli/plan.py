"""``imfo plan``: ask the time-informed planner about the next action of a task.

Example (the paper's worked example, Sec. 3.2)::

    imfo plan --durations "3,4,7,9" "3,6,9,10" "5,6,9,11" --deadline 20 --elapsed 7 --json

Action A is done (``--done 1``) after 7 s; B is planned against C: requested time 37/6 = 6.1667 s,
intersection (3, 6, 7, 8), prior total T_total = (11, 16, 25, 30).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence

from imfo_runtime.figures_timing import plot_intersection
from imfo_runtime.timing.fuzzy import Trapezoid, fuzzy_sum
from imfo_runtime.timing.planner import SINGLE_CLASS, plan_next_action

__all__ = ["parse_action_durations", "register"]

_EPILOG = """\
Each --durations item is one action, in task order: either "p,m,n,q" (one fuzzy duration for the
action; its speed class is reported as "normal"), or per speed class
"low=p,m,n,q;normal=p,m,n,q;high=p,m,n,q" (every action then needs the same classes; a plain
item is used for all of them). JSON keys: the PlannerDecision fields (requested_time, speed,
duration, feasible, expected_lateness, available, intersection, total, ...) plus prior_total
(the sum of all actions' durations at the plan's speed class, the paper's T_total), done,
actions. An impossible deadline is a decision with "feasible": false (exit 0).
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``imfo plan`` to ``sub``."""
    parser = sub.add_parser(
        "plan", help="plan the next action's requested time and speed against a deadline",
        description="Plan the next action of a task with the fuzzy time-informed planner "
                    "(paper Sec. 3.2).",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--durations", nargs="+", required=True, metavar="P,M,N,Q",
                        help="the task's actions in order, each a fuzzy duration (see below)")
    parser.add_argument("--deadline", required=True, metavar="SECONDS",
                        help="C_max: the task's deadline, seconds from its start (>= 0)")
    parser.add_argument("--elapsed", default="0", metavar="SECONDS",
                        help="real time the finished actions took in total (default 0)")
    parser.add_argument("--done", default="1", metavar="K",
                        help="how many of the actions are finished (default 1)")
    parser.add_argument("--json", action="store_true", help="print the decision as JSON")
    parser.add_argument("--figure", metavar="PNG",
                        help="also write a Fig. 3-style plot (available time vs the action's "
                             "duration and their intersection)")
    parser.set_defaults(handler=_run_plan)


def _number(field: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{field} {text!r}: not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{field} {text!r}: need a finite number")
    return value


def _quadruple(field: str, text: str):

    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 4:
        raise ValueError(f"{field} {text!r}: need four numbers p,m,n,q")
    values = []
    for part in parts:
        try:
            values.append(_number("", part))
        except ValueError:
            raise ValueError(f"{field} {text!r}: {part!r} is not a finite number") from None
    try:
        return Trapezoid(*values)
    except ValueError as exc:
        raise ValueError(f"{field}: {exc}") from None


def parse_action_durations(items: Sequence[str]) -> list[dict]:
    """Turn ``--durations`` items into the planner's ``remaining`` form (one dict per action).

    Raises:
        ValueError: a malformed item (the message names the item and its text).
    """

    parsed: list[dict | object] = []
    classes: list[str] = []
    for i, text in enumerate(items, start=1):
        field = f"--durations action {i}"
        if "=" not in text:
            parsed.append(_quadruple(field, text))
            continue
        table = {}
        for chunk in filter(None, (c.strip() for c in text.split(";"))):
            name, sep, value = chunk.partition("=")
            name = name.strip()
            if not sep or not name:
                raise ValueError(f"{field} {text!r}: need speed=p,m,n,q items separated by ';'")
            table[name] = _quadruple(f"{field} speed {name!r}", value)
        for name in table:
            if name not in classes:
                classes.append(name)
        parsed.append(table)
    names = classes or [SINGLE_CLASS]
    first = None
    for i, item in enumerate(parsed, start=1):
        if isinstance(item, dict):
            if first is None:
                first = (i, sorted(item))
            elif sorted(item) != first[1]:
                raise ValueError(f"--durations action {i} speeds {sorted(item)}: need the same "
                                 f"speed classes as action {first[0]} {first[1]}")
    return [item if isinstance(item, dict) else dict.fromkeys(names, item) for item in parsed]


def _fmt(value: float) -> str:
    return f"{value:.4f}".rstrip("0").rstrip(".") if math.isfinite(value) else str(value)


def _quad(values: Sequence[float] | None) -> str:
    return "empty" if values is None else "(" + ", ".join(_fmt(v) for v in values) + ")"


def _run_plan(args: argparse.Namespace) -> int:

    actions = parse_action_durations(args.durations)
    deadline = _number("--deadline", args.deadline)
    if deadline < 0:
        raise ValueError(f"--deadline {args.deadline!r}: need a number >= 0")
    elapsed = _number("--elapsed", args.elapsed)
    if elapsed < 0:
        raise ValueError(f"--elapsed {args.elapsed!r}: need a number >= 0")
    try:
        done = int(args.done)
    except ValueError:
        raise ValueError(f"--done {args.done!r}: not an integer") from None
    if not 0 <= done < len(actions):
        raise ValueError(f"--done {done}: need 0 <= K < {len(actions)} (the number of actions "
                         "given, one must be left to plan)")

    decision = plan_next_action(remaining=actions[done:], deadline=deadline, elapsed=elapsed,
                                action_index=done)
    prior_total = fuzzy_sum(action[decision.plan_speed] for action in actions).as_tuple()
    report = {**decision.to_dict(), "prior_total": list(prior_total), "done": done,
              "actions": len(actions)}
    if args.figure:

        plot_intersection(Trapezoid(*decision.available), actions[done][decision.plan_speed],
                          path=args.figure, labels=("available A", "duration T"))
        report["figure"] = str(args.figure)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    rows = [
        ("action", f"{done + 1} of {len(actions)} ({done} done, elapsed {_fmt(elapsed)} s, "
                   f"deadline {_fmt(deadline)} s)"),
        ("available A", _quad(decision.available)),
        ("intersection", _quad(decision.intersection)
         + (f"  height {_fmt(decision.intersection_height)}" if decision.intersection else "")),
        ("requested time", f"{_fmt(decision.requested_time)} s"),
        ("speed", f"{decision.speed}  (duration {_fmt(decision.duration)} s, plan "
                  f"{decision.plan_speed})"),
        ("predicted total", f"{_quad(decision.total)}  GMIR "
                            f"{_fmt(decision.predicted_completion)} s"),
        ("prior T_total", _quad(prior_total)),
        ("feasible", "yes" if decision.feasible else "no"),
        ("expected lateness", f"{_fmt(decision.expected_lateness)} s"),
    ]
    if args.figure:
        rows.append(("figure", str(args.figure)))
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    return 0
