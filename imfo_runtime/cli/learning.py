"""`imfo train` and `imfo evaluate`: learn the IMFO model, print Table I.

Handlers parse arguments and delegate to ``imfo_runtime.learning`` (imported inside, so that
``imfo --help`` stays fast).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from imfo_runtime.errors import InputError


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
    train.add_argument("--latent", choices=("joint", "hls", "pca"), default="joint",
                       help="latent layout: joint GPLVM (default), RLS from HLS, or independent")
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

    evaluate = sub.add_parser("evaluate", help="Table I (E_HLS, E_RLS, E_EF, E_t) of a model")
    evaluate.add_argument("--model", type=Path, required=True, help="model file (.npz)")
    evaluate.add_argument("--seed", type=int, required=True,
                          help="seeds the novel actions and their perturbations")
    evaluate.add_argument("--M", type=int, default=50, help="perturbations per action (50)")
    evaluate.add_argument("--shaping", choices=("blend", "decoder"), default="blend",
                          help="where reproduced joints come from: the recognised demonstrations "
                               "blended in log-duration (blend, default) or the GP decoder "
                               "(decoder, the paper's path)")
    evaluate.add_argument("--json", action="store_true", help="print Table I as JSON")
    evaluate.add_argument("--figures", type=Path, default=None,
                          help="folder for the latent-space figure (Fig. 5)")
    evaluate.set_defaults(handler=_evaluate)


def _train(args: argparse.Namespace) -> int:
    if not args.demos.is_file():
        raise FileNotFoundError(f"demos file '{args.demos}': no such file")
    if args.steps is not None and args.steps < 1:
        raise InputError(f"--steps: value {args.steps} is not an integer >= 1")
    from tqdm import tqdm

    from imfo_runtime.demos import load_demos
    from imfo_runtime.learning import DURATION_COLUMNS, save_model, train_imfo

    demos = load_demos(args.demos)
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
                           num_inducing=args.inducing, rls_latent=args.latent,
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
    if args.json:
        print(json.dumps({"model": str(path), **report, "seconds": model.timings}, indent=2))
    else:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) in "
              f"{model.timings.get('total', 0.0):.1f} s: trainer {report['trainer']}, "
              f"layout {report['rls_latent']}, loss {report['final_loss']}")
        print(f"G_T: reflected {report['association_reflected']}, residual "
              f"{report['association_residual_rms']:.3g}; INV_Tr: {report['inverse_method']} "
              f"(joint error on the perturbed demonstrations' reproduction path: RBF "
              f"{report['inverse_heldout_rbf_percent']:.2f} %, decoder "
              f"{report['inverse_heldout_decoder_percent']:.2f} % of joint range; on sampled "
              f"configurations: RBF {report['inverse_sampled_rbf_percent']:.2f} %, decoder "
              f"{report['inverse_sampled_decoder_percent']:.2f} %)")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from imfo_runtime.learning import evaluate_model, format_table, load_model

    model = load_model(args.model)
    record = evaluate_model(model, seed=args.seed, M=args.M, shaping=args.shaping)
    if args.figures is not None:
        from imfo_runtime.figures_latent import plot_latent_spaces
        from imfo_runtime.learning.evaluation import novel_actions
        from imfo_runtime.learning.reproduce import reproduce

        entry = novel_actions(seed=args.seed, pairs=(("reach", "cup_1"),))[0]
        paths = []
        for speed in ("low", "normal", "high"):
            rep = reproduce(model, entry[speed], shaping=args.shaping)
            paths.append((f"novel reach cup_1, {speed}", rep.hls, rep.rls))
        figure = plot_latent_spaces(model, path=Path(args.figures) / "latent_spaces.png",
                                    trajectories=paths)
        record.setdefault("details", {})["figure"] = str(figure)
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        print(format_table(record))
        if args.figures is not None:
            print(f"wrote {record['details']['figure']}")
    return 0
