"""The generalisation protocol on its full grid: every method, every held-out set, one run.

Rows: set x displacement x requested duration; columns: methods; cells: path RMS / end error (mm)
against the JACO's ground truth, the share of a displacement followed, refusals. Then the
protocol's checks on the model, on three broken copies of it (latents shuffled, G_T turned 90
deg, projection replaced by a copy of the nearest training trajectory) and on the ``replay``
baseline posing as the model: each broken one must fail a check. Prints the JSON, then the
tables.

    .venv/bin/python bench/generalisation.py [--model MODEL] [--train-demos data/demos.npz]
        [--seed 1] [--directions 8] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from imfo_runtime import enable_float64


def _model(path: Path | None, train_demos):
    from imfo_runtime.learning import load_model, train_imfo

    if path is not None:
        return load_model(path)
    return train_imfo(train_demos, seed=0)


def _cells(rows, method, set_name):
    return {(r["displacement_m"], r["duration_s"]): r for r in rows
            if r["method"] == method and r["set"] == set_name}


def issue_targets(rows, *, ours: str) -> list[dict]:
    """The reproduction targets (issue 13), each with the measured figures and pass / fail."""
    out = []

    def target(name, passed, detail):
        out.append({"target": name, "passed": bool(passed), "detail": detail})

    def below(set_name, others, *, margin=0.0):
        mine = _cells(rows, ours, set_name)
        for key, row in sorted(mine.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0.0)):
            for other in others:
                theirs = _cells(rows, other, set_name).get(key)
                if row["path_rms_mm"] is None or theirs is None or theirs["path_rms_mm"] is None:
                    continue
                where = f"{set_name} {key[0]:g} m {key[1] or 'own'} s"
                if margin:
                    target(f"{where}: within {margin:g} mm RMS of {other}",
                           row["path_rms_mm"] <= theirs["path_rms_mm"] + margin,
                           f"{row['path_rms_mm']:.1f} vs {theirs['path_rms_mm']:.1f} mm")
                else:
                    target(f"{where}: path below {other}",
                           row["path_rms_mm"] < theirs["path_rms_mm"],
                           f"{row['path_rms_mm']:.1f} vs {theirs['path_rms_mm']:.1f} mm")

    for key, row in sorted(_cells(rows, ours, "displaced").items()):
        target(f"displaced {key[0]:g} m: end <= 10 mm mean, <= 25 mm max, follow >= 0.95",
               row["end_error_mm"] is not None and row["end_error_mm"] <= 10.0
               and row["end_error_mm_max"] <= 25.0 and row["follow"] >= 0.95,
               f"end {row['end_error_mm']:.1f} mm (max {row['end_error_mm_max']:.1f}), "
               f"follow {row['follow']:.3f}")
    below("displaced", ("replay", "dmp", "promp"))
    below("displaced", ("retarget",), margin=5.0)
    below("durations", ("replay", "retarget", "dmp", "promp"))
    below("combined", ("replay", "retarget", "dmp", "promp"))
    for set_name in ("durations", "combined"):
        worst = max((r["peak_speed_ratio_max"] for r in _cells(rows, ours, set_name).values()
                     if r.get("peak_speed_ratio_max") is not None), default=None)
        target(f"{set_name}: answered cases inside the speed limits",
               worst is not None and worst <= 1.0, f"largest peak speed / limit {worst}")
    mine, blend = _cells(rows, ours, "same"), _cells(rows, "blend", "same")
    for key, row in mine.items():
        if key in blend and row["path_rms_mm"] is not None:
            target("same: path within 10 % of blend",
                   row["path_rms_mm"] <= 1.1 * blend[key]["path_rms_mm"],
                   f"{row['path_rms_mm']:.1f} vs {blend[key]['path_rms_mm']:.1f} mm")
    return out


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None,
                        help="model file (default: train one on --train-demos, seed 0)")
    parser.add_argument("--train-demos", type=Path, default=Path("data/demos.npz"))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--directions", type=int, default=8)
    parser.add_argument("--quick", action="store_true",
                        help="a reduced grid (10 cm, 4 directions, 4 s and 16 s)")
    args = parser.parse_args(argv)

    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning.evaluation import (
        DEFAULT_METHOD,
        METHOD_NAMES,
        build_heldout_sets,
        check_training_demos,
        copied_projection,
        evaluate_generalisation,
        format_generalisation,
        protocol_checks,
        rotated_association,
        shuffled_latents,
    )
    from imfo_runtime.learning.evaluation.heldout import DEFAULT_DISPLACEMENTS, DEFAULT_DURATIONS

    started = time.perf_counter()
    train_demos = load_demos(args.train_demos)
    model = _model(args.model, train_demos)
    check_training_demos(model, train_demos, source=str(args.train_demos))
    displacements = (0.1,) if args.quick else DEFAULT_DISPLACEMENTS
    durations = (4.0, 16.0) if args.quick else DEFAULT_DURATIONS
    directions = 4 if args.quick else args.directions
    tic = time.perf_counter()
    heldout = build_heldout_sets(seed=args.seed, displacements=displacements,
                                 durations=durations, directions=directions)
    build_seconds = time.perf_counter() - tic
    result = evaluate_generalisation(model, list(heldout.cases), train_demos=train_demos,
                                     methods=METHOD_NAMES)
    report = {"generalisation": result["rows"], "latent": result["latent"]}
    checks = {f"model ({DEFAULT_METHOD}, the default)": protocol_checks(report,
                                                                         method=DEFAULT_METHOD),
              "model (warp)": protocol_checks(report, method="warp"),
              "model (blend)": protocol_checks(report, method="blend"),
              "replay posing as the model": protocol_checks(report, method="replay")}
    # the broken models run on the sets the checks read, with ours and the two it is held to
    check_cases = [c for c in heldout.cases if c.set in ("same", "displaced", "durations")]
    broken = {"latents shuffled": shuffled_latents(model, seed=0),
              "G_T turned 90 deg": rotated_association(model, degrees=90.0),
              "projection copies a training trajectory": copied_projection(model)}
    for name, broken_model in broken.items():
        broken_result = evaluate_generalisation(broken_model, check_cases,
                                                train_demos=train_demos,
                                                methods=(DEFAULT_METHOD, "replay",
                                                         "retarget"))
        checks[name] = protocol_checks({"generalisation": broken_result["rows"],
                                        "latent": broken_result["latent"]},
                                       method=DEFAULT_METHOD)
    record = {
        "seed": args.seed, "cases": len(heldout.cases), "dropped": len(heldout.dropped),
        "dropped_cases": list(heldout.dropped),
        "grid": {"displacements_m": list(displacements), "durations_s": list(durations),
                 "directions": directions},
        "generalisation": result["rows"], "latent": result["latent"],
        "method_seconds": result["seconds"], "build_seconds": build_seconds,
        "checks": checks, "targets": issue_targets(result["rows"], ours=DEFAULT_METHOD),
        "seconds": time.perf_counter() - started,
    }
    print(json.dumps(record, indent=2))
    print()
    print(format_generalisation(result["rows"]))
    print(f"cases {len(heldout.cases)}, dropped as out of the JACO's reach {len(heldout.dropped)}")
    for row in result["latent"]:
        print(f"latent {row['set']} {100 * row['displacement_m']:.0f} cm: reconstruction "
              f"{row['hls_reconstruction_mm']:.1f} mm, nearest training "
              f"{row['nearest_training_mm']:.1f} mm, robot decoding {row['rls_path_mm']:.1f} mm")
    print("\nchecks (pass/FAIL):")
    for name, results in checks.items():
        verdicts = ", ".join(f"{c['check']} {'pass' if c['passed'] else 'FAIL'}" for c in results)
        print(f"  {name}: {verdicts}")
    print(f"\n{time.perf_counter() - started:.0f} s in all; per method: " + ", ".join(
        f"{k} {v:.0f} s" for k, v in result["seconds"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
