"""`imfo train` and `imfo evaluate`: learn the IMFO model, print Table I.

Handlers parse arguments and delegate to ``imfo_runtime.learning`` (imported inside, so that
``imfo --help`` stays fast).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from imfo_runtime.errors import InputError
from imfo_runtime.figures_latent import plot_latent_spaces

# Spelled out here: importing them would load JAX before argparse runs (tested equal).
_SET_NAMES = ("same", "displaced", "durations", "combined")
_DEFAULT_DURATIONS = (4.0, 6.0, 10.0, 16.0, 20.0, 24.0)
"""The generator's held-out set's requested durations (s) when --durations is not given."""
_METHOD_NAMES = ("correspond", "warp", "blend", "decoder", "replay", "retarget", "dmp", "promp",
                 "residual_linear", "direct_gp")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` and ``evaluate`` subcommands to ``sub``."""
    train = sub.add_parser("train", help="learn the IMFO model (GPLVMs, G_T, INV_Tr) from demos")
    train.add_argument("--demos", type=Path, required=True, help="demonstrations (.npz)")
    train.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    train.add_argument("--trainer", choices=("sparse", "exact", "algorithm1"), default="sparse",
                       help="GPLVM trainer (default sparse)")
    train.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    train.add_argument("--steps", type=int, default=None, help="optimiser steps per fit")
    train.add_argument("--inducing", type=int, default=100, help="inducing points (sparse)")
    train.add_argument("--latent", choices=("auto", "joint", "hls", "pca", "bc", "sector"),
                       default="auto",
                       help="latent layout: auto (default: sector where the set has >= 2 speed "
                            "classes and enough frames, else joint; the choice is printed), "
                            "joint GPLVM, RLS from HLS, independent, "
                            "bc (joint, back-constrained: speed sectors, one-step projection), "
                            "or sector (one shared action layout rotated into a sector per speed)")
    train.add_argument("--bc-width", type=float, default=None, metavar="W",
                       help="--latent bc / sector: the RBF back-constraint's width (> 0, "
                            "standardised units; default 2 for bc, 4 for sector)")
    train.add_argument("--dynamics", type=float, default=None, metavar="WEIGHT",
                       help="--latent bc: weight of the dynamics prior over each trajectory "
                            "(>= 0; default 0: none)")
    train.add_argument("--duration-columns", type=int, default=None, metavar="K",
                       help="duration columns appended to HAS for the human GPLVM "
                            "(0..8; default 1; 0: timestamp only)")
    train.add_argument("--inverse", choices=("auto", "rbf", "decoder"), default="auto",
                       help="INV_Tr: chosen on held-out error (auto), or forced")
    train.add_argument("--inverse-samples", type=int, default=2000,
                       help="sampled JACO configurations for the RBF INV_Tr (default 2000)")
    train.add_argument("--json", action="store_true", help="print the training report as JSON")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(handler=_train)

    evaluate = sub.add_parser(
        "evaluate", help="Table I and the generalisation protocol (held-out sets, baselines); "
                         "--demos D --folds K: k-fold against D's own robot rows")
    evaluate.add_argument("--model", type=Path, default=None,
                          help="model file (.npz; required unless --folds)")
    evaluate.add_argument("--seed", type=int, default=None,
                          help="seeds the novel actions, the held-out sets and the perturbations "
                               "(required unless --folds); with --folds the split and every "
                               "fold's training (default 0)")
    evaluate.add_argument("--M", type=int, default=50, help="perturbations per action (50)")
    evaluate.add_argument("--shaping", choices=("correspond", "warp", "blend", "decoder"),
                          default="correspond",
                          help="Table I's reproduction: the human's path re-shaped for the "
                               "speed plus the departure the pairs teach (correspond, "
                               "default), re-shaped only (warp), the recognised demonstrations blended "
                               "in log-duration (blend) or the GP decoder (decoder, the "
                               "paper's path)")
    evaluate.add_argument("--sets", nargs="*", choices=_SET_NAMES, default=list(_SET_NAMES),
                          metavar="SET",
                          help="held-out sets: same displaced durations combined (default all; "
                               "none: Table I only)")
    evaluate.add_argument("--displacements", nargs="+", type=float, default=[0.05, 0.1, 0.2],
                          metavar="M", help="target displacements (m; default 0.05 0.1 0.2)")
    evaluate.add_argument("--durations", nargs="+", type=float, default=None, metavar="S",
                          help="requested durations (s; default 4 6 10 16 20 24); with --demos: "
                               "also rows of the held-out recordings at these durations, scored "
                               "without a truth (feasibility, peak ratios, smoothness, "
                               "departure from the human's retargeted path)")
    evaluate.add_argument("--directions", type=int, default=8,
                          help="horizontal directions per displacement (default 8)")
    evaluate.add_argument("--methods", nargs="+", choices=_METHOD_NAMES,
                          default=list(_METHOD_NAMES), metavar="METHOD",
                          help=f"methods to compare (default all: {' '.join(_METHOD_NAMES)})")
    evaluate.add_argument("--train-demos", type=Path, default=None,
                          help="the model's training demonstrations, the baselines' data "
                               "(default: the set the model file keeps; a file given is "
                               "checked against its sha256)")
    evaluate.add_argument("--demos", type=Path, default=None, metavar="HELD_OUT",
                          help="held-out demonstrations (e.g. imported recordings): Table I and "
                               "the generalisation rows on them instead of the generator's sets; "
                               "with --folds: the demonstrations to split")
    evaluate.add_argument("--folds", type=int, default=None, metavar="K",
                          help="k-fold over the paired actions of --demos (2..actions, or ..spatial "
                               "groups): each fold trains its own model (no --model), every method "
                               "reproduces each held-out action (and, for spatial groups, at each "
                               "twin's duration) scored against the recorded robot rows; only "
                               "--demos, --methods, --seed, --steps, --workers, --json apply")
    evaluate.add_argument("--steps", type=int, default=None, metavar="N",
                          help="with --folds: optimiser steps per GPLVM fit of each fold's model "
                               "(default the trainer's)")
    evaluate.add_argument("--teacher", default=None, metavar="NAME",
                          help="the correspondence the held-out truths follow (default: the "
                               "model's training teacher; docs/teachers.md)")
    evaluate.add_argument("--workers", type=int, default=None, metavar="N",
                          help="threads reproducing side by side (default: one per core, at "
                               "most 2; the figures do not depend on it)")
    evaluate.add_argument("--check", action="store_true",
                          help="exit 1 when a protocol check fails (docs/metrics.md)")
    evaluate.add_argument("--check-method", choices=_METHOD_NAMES, default="correspond",
                          help="the method --check checks (default correspond, the default "
                               "method)")
    evaluate.add_argument("--speed-sets", type=int, default=4,
                          help="sets of 27 held-out actions for the speed recognition (4)")
    evaluate.add_argument("--no-table", action="store_true", help="skip Table I")
    evaluate.add_argument("--json", action="store_true", help="print the report as JSON")
    evaluate.add_argument("--figures", type=Path, default=None,
                          help="folder for the latent-space figure (Fig. 5)")
    evaluate.set_defaults(handler=_evaluate)


def _train(args: argparse.Namespace) -> int:
    if not args.demos.is_file():
        raise FileNotFoundError(f"demos file '{args.demos}': no such file")
    if args.steps is not None and args.steps < 1:
        raise InputError(f"--steps: value {args.steps} is not an integer >= 1")
    if args.latent not in ("bc", "sector") and args.bc_width is not None:
        raise InputError(f"--bc-width: applies to --latent bc or sector only, not --latent "
                         f"{args.latent}")
    if args.latent != "bc" and args.dynamics is not None:
        raise InputError(f"--dynamics: applies to --latent bc only, not --latent {args.latent}")
    if args.bc_width is not None and not (math.isfinite(args.bc_width) and args.bc_width > 0):
        raise InputError(f"--bc-width: value {args.bc_width} is not a number > 0")
    if args.dynamics is not None and not (math.isfinite(args.dynamics) and args.dynamics >= 0):
        raise InputError(f"--dynamics: value {args.dynamics} is not a number >= 0")
    from tqdm import tqdm

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos import load_demos

    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning import DURATION_COLUMNS, save_model, train_imfo

    # late import: keeps jax, optax off this module's import path
    from imfo_runtime.learning.gplvm import BackConstraintConfig, SectorLayoutConfig

    bc_config = None
    sector_config = None
    if args.latent == "sector" and args.bc_width is not None:
        sector_config = SectorLayoutConfig(width=args.bc_width)
    if args.latent == "bc":
        bc_config = BackConstraintConfig(**{k: v for k, v in (("width", args.bc_width),
                                                            ("dynamics_weight", args.dynamics))
                                            if v is not None})

    demos = load_demos(args.demos)
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.summary import format_thin_groups, thin_real_groups

    warning = format_thin_groups(thin_real_groups(demos))
    if warning:
        print(f"imfo: {args.demos}: {warning}", file=sys.stderr)
    bars: dict[str, tqdm] = {}

    def progress(stage: str, steps: int, total: int, loss: float) -> None:
        if args.no_progress:
            return
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(total=total, desc=f"GPLVM {stage}", unit="step",
                                     file=sys.stderr, leave=True, dynamic_ncols=True)
        bar.update(steps - bar.n)
        bar.set_postfix(loss=f"{loss:.1f}")

    try:
        model = train_imfo(demos, seed=args.seed, trainer=args.trainer, num_steps=args.steps,
                           source=str(args.demos),
                           num_inducing=args.inducing, rls_latent=args.latent,
                           back_constraint=bc_config, sector_layout=sector_config,
                           inverse_method=args.inverse, inverse_samples=args.inverse_samples,
                           inverse_heldout=max(20, args.inverse_samples // 4),
                           duration_columns=(DURATION_COLUMNS if args.duration_columns is None
                                             else args.duration_columns),
                           callback=progress)
    finally:
        for bar in bars.values():
            bar.close()
    path = save_model(model, args.out)
    report = model.report
    kept = model.training
    if args.json:
        print(json.dumps({"model": str(path), **report, "seconds": model.timings,
                          "training_demos": {"path": kept.path, "sha256": kept.fingerprint}
                          if kept is not None else None}, indent=2))
    else:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) in "
              f"{model.timings.get('total', 0.0):.1f} s: trainer {report['trainer']}, "
              f"layout {report['rls_latent']}"
              + (f" (auto: {report['rls_latent_auto']})" if "rls_latent_auto" in report else "")
              + f", loss {report['final_loss']}")
        print(f"G_T: reflected {report['association_reflected']}, residual "
              f"{report['association_residual_rms']:.3g}; INV_Tr: {report['inverse_method']} "
              f"(joint error on the perturbed demonstrations' reproduction path: RBF "
              f"{report['inverse_heldout_rbf_percent']:.2f} %, decoder "
              f"{report['inverse_heldout_decoder_percent']:.2f} % of joint range; on sampled "
              f"configurations: RBF {report['inverse_sampled_rbf_percent']:.2f} %, decoder "
              f"{report['inverse_sampled_decoder_percent']:.2f} %)")
        if kept is not None:
            print(f"training set kept in the model: {kept.path} (sha256 {kept.fingerprint})")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning import evaluate_model, load_model

    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation import training_demos

    if args.workers is not None and args.workers < 1:

        raise InputError(f"--workers: value {args.workers} is not an integer >= 1")
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.teachers import check_teacher

    if args.teacher is not None:  # refused before the model is read
        check_teacher(args.teacher, field="--teacher")
    if args.folds is not None:
        return _folds(args)
    for name, value in (("--model", args.model), ("--seed", args.seed)):
        if value is None:
            raise InputError(f"evaluate: {name} is required (unless --demos D --folds K, where "
                             "each fold trains its own model)")
    if args.steps is not None:
        raise InputError(f"--steps: value {args.steps} applies only with --folds (the model "
                         "given is already trained)")
    model = load_model(args.model)
    args.teacher = model.teacher if args.teacher is None else args.teacher
    report: dict = {}
    held_out = train_demos = None
    if args.demos is not None or args.sets:  # the rows' baselines learn from the training set
        train_demos = training_demos(model, args.train_demos, field="--train-demos")
    if args.demos is not None:
        # late import: keeps mujoco, scipy off this module's import path
        from imfo_runtime.demos.io import load_demos

        held_out = load_demos(args.demos)
        _check_not_training(held_out, train_demos, source=str(args.demos))
    if not args.no_table:
        report["table"] = evaluate_model(model, seed=args.seed, M=args.M, shaping=args.shaping,
                                         held_out=None if held_out is None else tuple(held_out),
                                         workers=args.workers, teacher=args.teacher)
    if held_out is not None:
        report.update(_held_out_rows(model, held_out, train_demos, args))
        if args.durations is not None and "durations" in (args.sets or []) and \
                train_demos is not None:
            # late import: keeps jax, mujoco, optax, scipy off this module's import path
            from imfo_runtime.learning.evaluation import evaluate_new_durations

            report["new_durations"] = evaluate_new_durations(
                model, held_out, durations=args.durations, methods=tuple(args.methods),
                train_demos=train_demos)
    elif args.sets:
        report.update(_generalisation(model, train_demos, args))
    if args.figures is not None:
        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning.evaluation import latent_space_figures, novel_actions

        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning.reproduction import reproduce

        paths = []
        if held_out is not None:
            # the held-out recording's own actions (up to three), at their own durations, or
            # at the fastest feasible one when their own is too fast for the JACO
            # late import: keeps mujoco, scipy off this module's import path
            from imfo_runtime.errors import TooFastError

            for action in tuple(held_out)[:3]:
                try:
                    rep = reproduce(model, action, shaping=args.shaping)
                except TooFastError as exc:
                    if exc.fastest_s is None:
                        continue
                    rep = reproduce(model, action, duration=exc.fastest_s, shaping=args.shaping)
                paths.append((f"held-out {action.action_id} {action.kind} {action.target}, "
                              f"{rep.times[-1]:.1f} s", rep.hls, rep.rls))
        else:
            entry = novel_actions(seed=args.seed, pairs=(("reach", "cup_1"),))[0]
            for speed in ("low", "normal", "high"):
                rep = reproduce(model, entry[speed], shaping=args.shaping)
                paths.append((f"novel reach cup_1, {speed}", rep.hls, rep.rls))
        report["latent_spaces"] = latent_space_figures(model, seed=args.seed,
                                                       sets=args.speed_sets)
        report["figure"] = str(plot_latent_spaces(
            model, path=Path(args.figures) / "latent_spaces.png", trajectories=paths,
            figures=report["latent_spaces"]))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_report(report)
    failed = [c for c in report.get("checks", []) if not c["passed"] and c.get("gating", True)]
    return 1 if args.check and failed else 0


def _folds(args: argparse.Namespace) -> int:
    """``--demos D --folds K``: k-fold and cross-speed rows against D's own robot rows."""
    if args.demos is None:
        raise InputError(f"--folds: value {args.folds} needs --demos FILE (the demonstrations "
                         "to split)")
    if args.steps is not None and args.steps < 1:
        raise InputError(f"--steps: value {args.steps} is not an integer >= 1")
    if args.model is not None:
        raise InputError(f"--model: value '{args.model}' is not used with --folds (each fold "
                         "trains its own model on the other folds)")
    if args.check:
        raise InputError("--check: the protocol's checks need the generator's held-out sets "
                         "(run without --folds)")
    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.io import load_demos

    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation import evaluate_folds, format_folds

    demos = load_demos(args.demos)
    seed = 0 if args.seed is None else args.seed
    train = {} if args.steps is None else {"num_steps": args.steps}

    def progress(fold: int, folds: int, entry: dict) -> None:
        print(f"fold {fold + 1}/{folds}: train {entry['train_s']:.1f} s, evaluate "
              f"{entry['evaluate_s']:.1f} s", file=sys.stderr, flush=True)

    result = evaluate_folds(demos, folds=args.folds, seed=seed, methods=tuple(args.methods),
                            train=train, workers=args.workers, source=str(args.demos),
                            progress=progress)
    if args.json:
        print(json.dumps({"generalisation": result["rows"],
                          "folds": {"demos": str(args.demos), "train": train,
                                    **{k: v for k, v in result.items() if k != "rows"}}},
                         indent=2))
    else:
        print(format_folds(result))
    return 0


def _check_not_training(held_out, train_demos, *, source: str) -> None:
    import numpy as np

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.demos.fingerprint import quantise_values

    for action in held_out:
        has = quantise_values(action.has)  # the training set is kept on the 1e-9 grid
        for trained in train_demos:
            if has.shape == trained.has.shape and np.array_equal(has,
                                                                 quantise_values(trained.has)):
                raise InputError(f"{source}: action {action.action_id} is training action "
                                 f"{trained.action_id} of the model's training set (held-out "
                                 "demonstrations must not be training ones)")


def _held_out_rows(model, held_out, train_demos, args: argparse.Namespace) -> dict:
    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation import evaluate_generalisation

    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation.heldout import cases_from_demos

    cases = cases_from_demos(held_out)
    result = evaluate_generalisation(model, cases, train_demos=train_demos,
                                     methods=tuple(args.methods), workers=args.workers)
    retargeted = list(held_out.meta.get("retargeted", []))
    return {"generalisation": result["rows"], "latent": result["latent"], "dropped": [],
            "grid": {"sets": ["demos"], "demos": str(args.demos), "cases": len(cases),
                     "methods": list(args.methods), "truth_retargeted": retargeted},
            "seconds": result["seconds"],
            "checks": [{"check": "protocol", "passed": False,
                        "detail": "the protocol's checks need the generator's held-out sets "
                                  "(run without --demos)"}] if args.check else []}


def _generalisation(model, train_demos, args: argparse.Namespace) -> dict:
    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation import (
        build_heldout_sets,
        evaluate_generalisation,
        latent_use_check,
        protocol_checks,
        shuffled_latents,
        speed_recognition,
    )

    heldout = build_heldout_sets(seed=args.seed, sets=tuple(args.sets),
                                 displacements=tuple(args.displacements),
                                 durations=tuple(args.durations or _DEFAULT_DURATIONS),
                                 directions=args.directions,
                                 teacher=args.teacher)
    methods = tuple(args.methods)
    if args.check:  # the checks compare with replay and judge the checked method
        methods += tuple(m for m in ("replay", args.check_method) if m not in methods)
    result = evaluate_generalisation(model, list(heldout.cases), train_demos=train_demos,
                                     methods=methods, workers=args.workers)
    report = {"generalisation": result["rows"], "latent": result["latent"],
              "dropped": list(heldout.dropped),
              "grid": {"sets": list(args.sets), "displacements_m": list(args.displacements),
                       "durations_s": list(args.durations or _DEFAULT_DURATIONS),
                       "directions": args.directions,
                       "methods": list(methods), "cases": len(heldout.cases),
                       "teacher": args.teacher},
              "seconds": result["seconds"],
              "speed_recognition": speed_recognition(model, seed=args.seed, sets=args.speed_sets,
                                                     train_demos=train_demos)}
    report["checks"] = protocol_checks(report, method=args.check_method)
    same = [c for c in heldout.cases if c.set == "same"]
    if args.check and same:  # what the checked method owes the latent spaces
        shuffled = evaluate_generalisation(shuffled_latents(model, seed=args.seed), same,
                                           train_demos=train_demos, methods=(args.check_method,),
                                           workers=args.workers)
        report["checks"].append(latent_use_check(result["rows"], shuffled["rows"],
                                                 method=args.check_method))
    return report


def _print_report(report: dict) -> None:
    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning import format_table

    # late import: keeps jax, mujoco, optax, scipy off this module's import path
    from imfo_runtime.learning.evaluation import (
        format_generalisation,
        format_speed_recognition,
    )

    if "table" in report:
        print(format_table(report["table"]))
    if "new_durations" in report:
        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning.evaluation import format_new_durations

        print()
        print(format_new_durations(report["new_durations"]))
    if "generalisation" in report:
        print()
        print(format_generalisation(report["generalisation"]))
        dropped = report["dropped"]
        if dropped:
            print(f"dropped (the JACO cannot reach the placement): {len(dropped)} cases")
        for row in report["latent"]:
            print(f"latent, {row['set']} {100 * row['displacement_m']:.0f} cm: human GPLVM "
                  f"reconstruction {row['hls_reconstruction_mm']:.1f} mm RMS (nearest training "
                  f"action {row['nearest_training_mm']:.1f} mm); robot decoding of G_T(HLS) "
                  f"{row['rls_path_mm']:.1f} mm from the truth")
        if "speed_recognition" in report:
            print()
            print(format_speed_recognition(report["speed_recognition"]))
        print()
        for check in report["checks"]:
            verdict = "pass" if check["passed"] else (
                "FAIL" if check.get("gating", True) else "fails (reported, not gated)")
            print(f"check {check['check']}: {verdict} ({check['detail']})")
    if "latent_spaces" in report:
        # late import: keeps jax, mujoco, optax, scipy off this module's import path
        from imfo_runtime.learning.evaluation import format_latent_space_figures

        print(format_latent_space_figures({"this model": report["latent_spaces"]}))
    if "figure" in report:
        print(f"wrote {report['figure']}")
