"""Latent-space benchmark (issue 30): the Fig. 5 figures of every latent model side by side.

Trains each latent model on the demonstrations (default data/demos.npz, seed 0), or reads model
files given with --model NAME=PATH, and prints JSON and a table: silhouette by speed / kind /
object in HLS and RLS, the largest frame-to-frame step over the median step of every training
and held-out projected trajectory, held-out speed recognition from a 30 % prefix beside the raw
wrist+time k-NN, the projection time per 100 frames and the training time. With --checks, also
the two checks of `imfo evaluate --check` that judge the latent spaces themselves
(latent_reconstruction on the largest displacement, robot_decoding on `same`), on the held-out
sets of --check-seed, without the reproduction methods (seconds, not minutes).

    .venv/bin/python bench/latent.py                       # every latent model, trained here
    .venv/bin/python bench/latent.py --models joint sector # today's model and the sector layout
    .venv/bin/python bench/latent.py --model today=out/model.npz --json out/latent.json
    .venv/bin/python bench/latent.py --models sector --checks --inducing 300
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime import enable_float64  # noqa: E402  (after the sys.path line)
from imfo_runtime.atomic import atomic_write_bytes  # noqa: E402
from imfo_runtime.demos import load_demos  # noqa: E402
from imfo_runtime.learning import load_model, train_imfo  # noqa: E402
from imfo_runtime.learning.evaluation import (  # noqa: E402
    build_heldout_sets,
    format_latent_space_figures,
    latent_space_figures,
    protocol_checks,
)
from imfo_runtime.learning.evaluation.generalisation import latent_rows  # noqa: E402
from imfo_runtime.learning.evaluation.heldout import DEFAULT_DISPLACEMENTS  # noqa: E402
from imfo_runtime.learning.gplvm import BackConstraintConfig  # noqa: E402

LATENT_CHECKS = ("latent_reconstruction", "robot_decoding")
"""The checks of ``imfo evaluate --check`` that judge the model's latent spaces, not a method."""

# name -> train_imfo keyword arguments (the latent layout and its options)
MODELS: dict[str, dict] = {
    "joint": {"rls_latent": "joint"},
    "bc": {"rls_latent": "bc"},
    "bc_dynamics": {"rls_latent": "bc", "back_constraint": BackConstraintConfig(dynamics_weight=1e4)},
    "bc_exact": {"rls_latent": "bc", "trainer": "exact"},
    "sector": {"rls_latent": "sector"},
    "sector_exact": {"rls_latent": "sector", "trainer": "exact"},
}


def main(argv: list[str] | None = None) -> int:
    """Train (or load) the models, measure them, print the table (and JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=Path, default=ROOT / "data" / "demos.npz")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sets", type=int, default=4, help="held-out sets of 27 actions")
    parser.add_argument("--models", nargs="*", choices=list(MODELS), default=list(MODELS))
    parser.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                        help="a trained model file to measure as well")
    parser.add_argument("--inducing", type=int, default=100,
                        help="inducing points of the sparse fits (default 100, as imfo train)")
    parser.add_argument("--checks", action="store_true",
                        help="also imfo evaluate's latent_reconstruction and robot_decoding")
    parser.add_argument("--check-seed", type=int, default=1,
                        help="seeds the held-out sets of --checks (imfo evaluate --seed; default 1)")
    parser.add_argument("--json", type=Path, default=None, help="write the records here")
    args = parser.parse_args(argv)
    if args.inducing < 1:
        parser.error(f"--inducing: value {args.inducing} is not an integer >= 1")
    enable_float64()
    records: dict[str, dict] = {}
    heldout: dict[str, list] = {}  # teacher -> the held-out cases of --checks

    def measure(name: str, model) -> None:
        records[name] = {**records.get(name, {}),
                         **latent_space_figures(model, seed=args.seed, sets=args.sets)}
        if args.checks:
            if model.teacher not in heldout:
                heldout[model.teacher] = list(build_heldout_sets(
                    seed=args.check_seed, sets=("same", "displaced"),
                    displacements=(max(DEFAULT_DISPLACEMENTS),), teacher=model.teacher).cases)
            rows = latent_rows(model, heldout[model.teacher], model.training.demos)
            records[name]["latent_rows"] = rows
            records[name]["latent_checks"] = [
                check for check in protocol_checks({"latent": rows}, method="replay")
                if check["check"] in LATENT_CHECKS]

    for name in args.models:
        demos = load_demos(args.demos)
        started = time.perf_counter()
        model = train_imfo(demos, seed=args.seed, source=str(args.demos),
                           num_inducing=args.inducing, **MODELS[name])
        records[name] = {"train_seconds": time.perf_counter() - started}
        measure(name, model)
        print(f"{name}: trained in {records[name]['train_seconds']:.1f} s, measured in "
              f"{records[name]['seconds']:.1f} s", file=sys.stderr)
    for entry in args.model:
        name, _, path = entry.partition("=")
        if not path:
            parser.error(f"--model: value {entry!r} is not NAME=PATH")
        measure(name, load_model(path))
    print(format_latent_space_figures(records))
    for name, record in records.items():
        for check in record.get("latent_checks", []):
            print(f"{name}: {check['check']} {'passed' if check['passed'] else 'FAILED'}: "
                  f"{check['detail']}")
    if args.json is not None:
        atomic_write_bytes(args.json, json.dumps(records, indent=2).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
