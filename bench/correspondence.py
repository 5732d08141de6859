"""The learned correspondence per teacher: every method on the generalisation grid, the folds, cross-speed.

For each teacher (the generator's robot side, ``imfo demos generate --teacher NAME``):

1. the shipped-size set (30 actions, seed 0) with that teacher's robot rows; a model trained on it
   (``imfo train`` settings, seed ``--train-seed``);
2. the generalisation grid (``same``, ``displaced``, ``durations``, ``combined``) with the truth
   made by the same teacher, every method side by side (ours: correspond (default), warp, blend,
   decoder; baselines: replay, retarget, dmp, promp, residual_linear, direct_gp);
3. the default on the same model with its training latents shuffled (what the default owes to
   the latent spaces), cell by cell;
4. with ``--folds K``: the teacher's triplet set (10 spatial actions x 3 speeds) evaluated by
   k-fold against its recorded robot rows, and cross-speed (a held-out action reproduced at its
   twin's duration, scored against the twin's robot rows).

The verdicts are issue 23's: the default lowest (or within 1 mm of the best) in every cell; path
RMS <= 10 mm on same / displaced and <= 15 mm on durations / combined; end error <= 10 mm; for
``retarget`` the default within 1 mm of ``warp`` in every cell. Prints the JSON, then a table per
teacher and a summary.

    .venv/bin/python bench/correspondence.py [--teachers all] [--directions 2] [--folds 5]
        [--out out/correspondence.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

BEST_MARGIN_MM = 1.0
PATH_LIMIT_MM = {"same": 10.0, "displaced": 10.0, "durations": 15.0, "combined": 15.0,
                 "folds": 10.0, "cross_speed": 15.0}
END_LIMIT_MM = 10.0
SHUFFLE_LOSS = 0.2


def _key(row: dict) -> tuple:
    return (row["set"], row["displacement_m"], row["duration_s"])


def _is_cell_row(row: dict) -> bool:
    """Whether a row is its cell's figure: the folds and cross-speed sets add one row per speed
    (and twin speed) beside their all-speeds row, and those are breakdowns, not cells."""
    return row.get("speed", "all") == "all" and row.get("twin_speed") in (None, "all")


def verdicts(rows: list[dict], *, teacher: str, default: str) -> list[dict]:
    """Issue 23's verdict per cell (module docstring) of one teacher's rows.

    Args:
        rows: the teacher's rows (grid, folds and cross-speed; per-speed breakdowns are skipped,
            since ``(set, displacement, duration)`` does not tell them from the all-speeds row).
        teacher: the teacher's name (``retarget`` is judged by its gap to ``warp``).
        default: the default method's name.

    Returns:
        One record per cell with ``cell`` = ``[set, displacement, duration]`` and ``passed``.
    """
    cells: dict[tuple, dict[str, dict]] = {}
    for row in rows:
        if _is_cell_row(row):
            cells.setdefault(_key(row), {})[row["method"]] = row
    out = []
    for key, by_method in cells.items():
        ours = by_method.get(default)
        if ours is None or ours["path_rms_mm"] is None:
            out.append({"cell": list(key), "passed": False, "detail": "default refused or absent"})
            continue
        others = {m: r["path_rms_mm"] for m, r in by_method.items()
                  if m != default and r["path_rms_mm"] is not None}
        best_name = min(others, key=others.get) if others else None
        best = others[best_name] if best_name else float("inf")
        record = {"cell": list(key), "default_path_mm": ours["path_rms_mm"],
                  "default_end_mm": ours["end_error_mm"], "best_other": best_name,
                  "best_other_path_mm": best if best_name else None}
        if teacher == "retarget":
            warp = by_method.get("warp")
            gap = None if warp is None or warp["path_rms_mm"] is None else \
                abs(ours["path_rms_mm"] - warp["path_rms_mm"])
            record["gap_to_warp_mm"] = gap
            record["passed"] = gap is not None and gap <= BEST_MARGIN_MM
            # the letter asks |gap| <= 1 mm; a default lower than warp by more is reported too,
            # apart from one higher by more (a regression)
            record["no_worse_than_warp"] = gap is not None and \
                ours["path_rms_mm"] <= warp["path_rms_mm"] + BEST_MARGIN_MM
        else:
            limit = PATH_LIMIT_MM.get(key[0], 15.0)
            record["lowest_or_within_1mm"] = ours["path_rms_mm"] <= best + BEST_MARGIN_MM
            record["path_within_limit"] = ours["path_rms_mm"] <= limit
            record["end_within_limit"] = (ours["end_error_mm"] or 0.0) <= END_LIMIT_MM
            record["passed"] = bool(record["lowest_or_within_1mm"] and record["path_within_limit"]
                                    and record["end_within_limit"])
        out.append(record)
    return out


def _shuffle_rows(rows: list[dict], shuffled: list[dict], default: str) -> list[dict]:
    mine = {_key(r): r for r in rows if r["method"] == default}
    out = []
    for row in shuffled:
        ours = mine.get(_key(row))
        if ours is None or ours["path_rms_mm"] in (None, 0) or row["path_rms_mm"] is None:
            continue
        loss = row["path_rms_mm"] / ours["path_rms_mm"] - 1.0
        out.append({"cell": list(_key(row)), "default_path_mm": ours["path_rms_mm"],
                    "shuffled_path_mm": row["path_rms_mm"], "loss": loss})
    return out


def run_teacher(teacher: str, args: argparse.Namespace) -> dict:
    """Every figure of one teacher (module steps 1-4)."""
    from imfo_runtime.demos.synth import generate_demos
    from imfo_runtime.learning import train_imfo
    from imfo_runtime.learning.evaluation import (
        DEFAULT_METHOD,
        METHOD_NAMES,
        evaluate_generalisation,
        shuffled_latents,
    )
    from imfo_runtime.learning.evaluation.heldout import (
        DEFAULT_DISPLACEMENTS,
        DEFAULT_DURATIONS,
        build_heldout_sets,
    )

    started = time.perf_counter()
    demos = generate_demos(seed=0, teacher=teacher)
    tic = time.perf_counter()
    model = train_imfo(demos, seed=args.train_seed, rls_latent=args.latent)
    train_seconds = time.perf_counter() - tic
    heldout = build_heldout_sets(seed=args.seed, displacements=DEFAULT_DISPLACEMENTS,
                                 durations=DEFAULT_DURATIONS, directions=args.directions,
                                 teacher=teacher)
    methods = tuple(args.methods or METHOD_NAMES)
    result = evaluate_generalisation(model, list(heldout.cases), train_demos=demos,
                                     methods=methods)
    rows = result["rows"]
    shuffled = evaluate_generalisation(shuffled_latents(model, seed=0), list(heldout.cases),
                                       train_demos=demos, methods=(DEFAULT_METHOD,))
    record = {"teacher": teacher, "train_seconds": train_seconds, "cases": len(heldout.cases),
              "dropped": len(heldout.dropped), "rows": rows,
              "method_seconds": result["seconds"],
              "shuffled": _shuffle_rows(rows, shuffled["rows"], DEFAULT_METHOD)}
    if args.folds:
        from imfo_runtime.learning.evaluation.folds import evaluate_folds

        # two spatial actions per (kind, object): a held-out triplet leaves the other one
        triplets = generate_demos(seed=0, teacher=teacher, triplets=True,
                                  per_speed=args.triplet_actions)
        folds = evaluate_folds(triplets, folds=args.folds, seed=args.seed, methods=methods,
                               train={"rls_latent": args.latent,
                                      **({"num_steps": args.fold_steps} if args.fold_steps
                                         else {})})
        record["fold_rows"] = folds["rows"]
        rows = rows + folds["rows"]
    record["verdicts"] = verdicts(rows, teacher=teacher, default=DEFAULT_METHOD)
    record["seconds"] = time.perf_counter() - started
    return record


def _table(record: dict, default: str) -> str:
    from imfo_runtime.learning.evaluation import format_generalisation

    lines = [f"== teacher {record['teacher']} ({record['cases']} cases, model trained in "
             f"{record['train_seconds']:.0f} s, {record['seconds']:.0f} s in all)",
             format_generalisation(record["rows"] + record.get("fold_rows", []))]
    failed = [v for v in record["verdicts"] if not v["passed"]]
    lines.append(f"verdict: {len(record['verdicts']) - len(failed)}/{len(record['verdicts'])} "
                 "cells pass")
    for v in failed:
        lines.append(f"  FAIL {v['cell']}: {default} {v.get('default_path_mm')} mm path, "
                     f"{v.get('default_end_mm')} mm end; best other {v.get('best_other')} "
                     f"{v.get('best_other_path_mm')} mm" +
                     (f"; gap to warp {v['gap_to_warp_mm']}" if "gap_to_warp_mm" in v else ""))
    if record["shuffled"]:
        worst = max(record["shuffled"], key=lambda r: r["loss"])
        lines.append(f"latents shuffled: largest loss {100 * worst['loss']:+.0f} % path RMS at "
                     f"{worst['cell']} ({worst['default_path_mm']:.1f} -> "
                     f"{worst['shuffled_path_mm']:.1f} mm)")
    return "\n".join(lines)


TABLE_SETS = ("same", "displaced", "durations", "combined", "folds", "cross_speed")
TABLE_METHODS = ("correspond", "warp", "residual_linear", "direct_gp", "dmp", "promp", "blend",
                 "decoder", "replay", "retarget")


def _set_cells(record: dict) -> dict[str, dict[str, list[float]]]:
    """Per set, per method, the path RMS of each cell (folds and cross-speed: the all-speeds row)."""
    cells: dict[str, dict[str, list[float]]] = {}
    for row in record["rows"] + record.get("fold_rows", []):
        if not _is_cell_row(row) or row["path_rms_mm"] is None:
            continue
        cells.setdefault(row["set"], {}).setdefault(row["method"], []).append(row["path_rms_mm"])
    return cells


def summarise(record: dict) -> dict:
    """One teacher's tally: cells passed of its verdicts, the largest shuffled-latents loss."""
    tally = {"teacher": record["teacher"],
             "cells_passed": sum(v["passed"] for v in record["verdicts"]),
             "cells": len(record["verdicts"]),
             "largest_shuffle_loss": max((s["loss"] for s in record.get("shuffled", [])),
                                         default=None)}
    if any("no_worse_than_warp" in v for v in record["verdicts"]):
        tally["cells_no_worse_than_warp"] = sum(bool(v.get("no_worse_than_warp"))
                                                for v in record["verdicts"])
    return tally


def rejudge(payload: dict) -> tuple[dict, list[str]]:
    """A run's JSON with its verdicts and summary judged afresh from its rows.

    Args:
        payload: a run's JSON (``--out``), possibly written by an older verdict rule.

    Returns:
        The payload with each teacher's ``verdicts`` and the ``summary`` recomputed, and one line
        per cell whose ``passed`` differs from the file's.
    """
    default = payload["default"]
    records, changed = [], []
    for record in payload["teachers"]:
        rows = record["rows"] + record.get("fold_rows", [])
        fresh = verdicts(rows, teacher=record["teacher"], default=default)
        stored = {tuple(v["cell"]): v for v in record.get("verdicts", [])}
        for verdict in fresh:
            old = stored.get(tuple(verdict["cell"]))
            if old is not None and bool(old["passed"]) != bool(verdict["passed"]):
                changed.append(f"{record['teacher']} {verdict['cell']}: "
                               f"{'pass' if old['passed'] else 'FAIL'} -> "
                               f"{'pass' if verdict['passed'] else 'FAIL'} "
                               f"({default} {old.get('default_path_mm')} -> "
                               f"{verdict.get('default_path_mm')} mm)")
        records.append(dict(record, verdicts=fresh))
    return dict(payload, teachers=records, summary=[summarise(r) for r in records]), changed


def markdown_tables(payload: dict) -> str:
    """The README's per-teacher summary and docs/metrics.md's per-set table from a run's JSON.

    README: per set, the mean over its cells of the default, of the other method with the lowest
    mean, and of ``retarget``; then the cells passed. docs/metrics.md: every method's mean over
    the set's cells, the worst cell in brackets where a set has more than one.
    """
    default = payload["default"]
    summary = {s["teacher"]: s for s in payload["summary"]}
    head = ["| teacher | " + " | ".join(TABLE_SETS) + " | cells passed |",
            "|" + "---|" * (len(TABLE_SETS) + 2)]
    full = ["| teacher | set | cells | " + " | ".join(
                m + (" *" if m == default else "") for m in TABLE_METHODS) + " |",
            "|" + "---|" * (len(TABLE_METHODS) + 3)]
    failing = ["| teacher | cells passed | shuffled latents: largest loss | failing cells "
               "(correspond path / end mm; best other) |", "|---|---|---|---|"]
    for record in payload["teachers"]:
        cells = _set_cells(record)
        line = [record["teacher"]]
        for name in TABLE_SETS:
            by_method = cells.get(name, {})
            means = {m: sum(v) / len(v) for m, v in by_method.items()}
            ours = means.get(default)
            others = {m: v for m, v in means.items() if m != default}
            if ours is None or not others:
                line.append("-")
                continue
            best = min(others, key=lambda m: others[m])
            line.append(f"{ours:.1f} · {best} {others[best]:.1f} · {means.get('retarget', float('nan')):.1f}")
            row = [record["teacher"], name, str(len(by_method[default]))]
            for method in TABLE_METHODS:
                values = by_method.get(method)
                if not values:
                    row.append("-")
                elif len(values) == 1:
                    row.append(f"{values[0]:.1f}")
                else:
                    row.append(f"{sum(values) / len(values):.1f} ({max(values):.1f})")
            full.append("| " + " | ".join(row) + " |")
        tally = summary.get(record["teacher"], {})
        passed = f"{tally.get('cells_passed', '?')}/{tally.get('cells', '?')}"
        if "cells_no_worse_than_warp" in tally:
            passed += f" ({tally['cells_no_worse_than_warp']}/{tally['cells']} no worse than warp)"
        line.append(passed)
        head.append("| " + " | ".join(line) + " |")
        failing.append(_failing_line(record, tally))
    return "\n".join(head) + "\n\n" + "\n".join(full) + "\n\n" + "\n".join(failing)


def _failing_line(record: dict, tally: dict) -> str:
    """docs/metrics.md's row of one teacher's failing cells (path / end mm; best other)."""
    paths = {(r["method"],) + _key(r): r["path_rms_mm"]
             for r in record["rows"] + record.get("fold_rows", []) if _is_cell_row(r)}
    parts = []
    for verdict in record["verdicts"]:
        if verdict["passed"] or "default_path_mm" not in verdict:
            continue
        set_name, displacement, duration = verdict["cell"]
        where = (f"{set_name} {round(100 * displacement)} cm "
                 f"{'own' if duration is None else f'{duration:g} s'}")
        text = f"{where}: {verdict['default_path_mm']:.1f}/{verdict['default_end_mm']:.1f}"
        if "gap_to_warp_mm" in verdict:
            warp = paths.get(("warp", set_name, displacement, duration))
            text += f" (warp {warp:.1f}; gap {verdict['gap_to_warp_mm']:.1f})"
        elif verdict.get("best_other"):
            text += f" ({verdict['best_other']} {verdict['best_other_path_mm']:.1f})"
        parts.append(text)
    loss = tally.get("largest_shuffle_loss")
    shuffled = "-" if loss is None else f"{100 * loss:+.0f} %"
    return (f"| {record['teacher']} | {tally.get('cells_passed', '?')}/{tally.get('cells', '?')} "
            f"| {shuffled} | {'; '.join(parts) or 'none'} |")


def main(argv: list[str] | None = None) -> int:
    from imfo_runtime.demos.teachers import TEACHERS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teachers", nargs="+", default=["all"],
                        help=f"teachers ({', '.join(TEACHERS)}) or all")
    parser.add_argument("--seed", type=int, default=1, help="held-out sets' seed (1)")
    parser.add_argument("--train-seed", type=int, default=0, help="training seed (0)")
    parser.add_argument("--directions", type=int, default=2,
                        help="displacement directions per cell (2; the protocol's full 8 "
                             "quadruple the time, the cells are the same)")
    parser.add_argument("--methods", nargs="+", default=None, help="methods (default all)")
    parser.add_argument("--folds", type=int, default=0, help="k-fold and cross-speed (0: off)")
    parser.add_argument("--fold-steps", type=int, default=None,
                        help="optimiser steps of each fold's model (default imfo train's)")
    parser.add_argument("--triplet-actions", type=int, default=18,
                        help="spatial actions of the triplet set (18: two per kind and object, "
                             "each at three speeds)")
    parser.add_argument("--latent", choices=("auto", "joint", "hls", "pca", "bc", "sector"),
                        default="auto",
                        help="the trained model's latent layout (imfo train --latent; auto, "
                             "its default: sector on these sets)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--tables", type=Path, default=None, metavar="JSON",
                        help="print the README and docs/metrics.md tables of a run's JSON "
                             "(written with --out), its verdicts judged afresh from its rows "
                             "(changed ones on stderr), and exit; runs nothing")
    args = parser.parse_args(argv)
    if args.tables is not None:
        try:
            # judged afresh: a file written before a verdict rule's fix keeps its stale verdicts
            payload, changed = rejudge(json.loads(args.tables.read_text()))
            text = markdown_tables(payload)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"bench/correspondence.py: --tables value {str(args.tables)!r} is not a run's "
                  f"JSON ({exc})", file=sys.stderr)
            return 2
        for line in changed:
            print(f"re-judged: {line}", file=sys.stderr)
        print(text)
        return 0
    teachers = list(TEACHERS) if args.teachers == ["all"] else args.teachers
    for name in teachers:
        if name not in TEACHERS:
            print(f"bench/correspondence.py: --teachers value {name!r} is not one of "
                  f"{', '.join(TEACHERS)}", file=sys.stderr)
            return 2
    from imfo_runtime import enable_float64

    enable_float64()  # before any JAX array: the GPLVMs need float64
    from imfo_runtime.learning.evaluation import DEFAULT_METHOD

    records = [run_teacher(name, args) for name in teachers]
    summary = [summarise(r) for r in records]
    payload = {"default": DEFAULT_METHOD, "directions": args.directions, "seed": args.seed,
               "teachers": records, "summary": summary}
    text = json.dumps(payload, indent=2)
    if args.out is not None:
        from imfo_runtime.atomic import atomic_write_text

        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text + "\n")
    print(text)
    print()
    for record in records:
        print(_table(record, DEFAULT_METHOD))
        print()
    print("summary: " + "; ".join(
        f"{s['teacher']} {s['cells_passed']}/{s['cells']} cells"
        + ("" if "cells_no_worse_than_warp" not in s
           else f" ({s['cells_no_worse_than_warp']}/{s['cells']} no worse than warp + 1 mm)")
        + ("" if s["largest_shuffle_loss"] is None
           else f", shuffled latents up to {100 * s['largest_shuffle_loss']:+.0f} %")
        for s in summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
