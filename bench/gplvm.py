"""GPLVM benchmark: GPy (full and sparse) vs ours (sparse, exact, Algorithm 1) on the same data.

Trains everything in one run on the demonstrations' stacked HAS matrix (3000 x 11, generate_demos(seed=0),
else data/demos.npz, else the GPLVM stand-in data), all standardised per column the same way, and
prints JSON and a table: wall time, objective evaluations, NLL (GPy's objective definition: exact
-log p(Y|X) for full models, the negative Titsias bound for sparse ones) and reconstruction RMSE
(standardised), plus projection (100 frames) and decoding (100 latents) timings vs the targets.
It also evaluates GPy's own objective at OUR fitted parameters, to show the NLLs are the same quantity.

    .venv/bin/python bench/gplvm.py              # field-notes setup: GPy full 200 evals, sparse 1000
    .venv/bin/python bench/gplvm.py --quick      # GPy capped at 20 / 100 evaluations
    .venv/bin/python bench/gplvm.py --skip-gpy   # ours only

GPy is in the `bench` extra, not a runtime dependency.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime import enable_float64  # noqa: E402  (after the sys.path line above)
from imfo_runtime.learning.gplvm import (  # noqa: E402
    decode_latent,
    fit_gplvm,
    gplvm_nll,
    project_to_latent,
    reconstruction_rmse,
)

TARGETS = {"sparse_seconds": 10.0, "exact_seconds": 60.0, "project_ms": 50.0, "decode_ms": 1.0}


def load_has() -> tuple[np.ndarray, np.ndarray | None, str]:
    """(training HAS (N, 11), a held-out 100-frame action or None, where they came from)."""
    try:
        from imfo_runtime.demos.synth import generate_demos

        demos = generate_demos(seed=0)
        held_out = generate_demos(seed=1).actions[0].has
        return (
            demos.has_matrix(),
            np.asarray(held_out),
            "imfo_runtime.demos.synth.generate_demos(seed=0)",
        )
    except ImportError:
        pass
    demos_file = ROOT / "data" / "demos.npz"
    if demos_file.exists():
        from imfo_runtime.demos.io import load_demos

        return load_demos(demos_file).has_matrix(), None, str(demos_file)
    from imfo_runtime.learning.gplvm.toydata import toy_has_matrix

    return toy_has_matrix(seed=0), None, "gplvm.toydata.toy_has_matrix(seed=0) (stand-in)"


def standardise(y: np.ndarray) -> np.ndarray:
    """The same per-column standardisation fit_gplvm applies."""
    std = y.std(axis=0)
    return (y - y.mean(axis=0)) / np.where(std > 1e-12, std, 1.0)


def run_gpy(y_std: np.ndarray, *, full_evals: int, sparse_evals: int, seed: int) -> dict:
    """GPy 1.x GPLVM (RBF ARD + bias, its default) and SparseGPLVM (100 inducing, RBF)."""
    import GPy

    results = {}
    np.random.seed(seed)
    for name, evals in (("gpy_sparse", sparse_evals), ("gpy_full", full_evals)):
        if evals <= 0:
            continue
        started = time.perf_counter()
        if name == "gpy_full":
            model = GPy.models.GPLVM(y_std, 2)
        else:
            model = GPy.models.SparseGPLVM(y_std, 2, num_inducing=100)
        model.optimize(max_iters=evals)
        seconds = time.perf_counter() - started
        mean, _ = model.predict(model.X.values if hasattr(model.X, "values") else model.X)
        record = {
            "seconds": seconds,
            "evaluations": evals,
            "nll": float(np.squeeze(model.objective_function())),
            "rmse": float(np.sqrt(np.mean((mean - y_std) ** 2))),
        }
        if name == "gpy_sparse":
            started = time.perf_counter()
            model.infer_newX(y_std[:100], optimize=True)
            record["project_100_seconds"] = time.perf_counter() - started
        results[name] = record
        print(f"# {name}: {json.dumps(record)}", file=sys.stderr, flush=True)
    return results


def gpy_objective_at(model, *, sparse: bool) -> float:
    """GPy's objective evaluated at our fitted parameters (checks the NLL definitions agree)."""
    import GPy

    latent = np.asarray(model.latent)
    lengths = np.exp(np.asarray(model.kernel.log_lengthscales))
    kernel = GPy.kern.RBF(
        latent.shape[1],
        variance=float(np.exp(model.kernel.log_signal_variance)),
        lengthscale=lengths,
        ARD=True,
    )
    data = np.asarray(model.data)
    if sparse:
        gp = GPy.models.SparseGPRegression(
            latent, data, kernel=kernel, Z=np.asarray(model.inducing)
        )
    else:
        gp = GPy.models.GPRegression(latent, data, kernel=kernel)
    gp.likelihood.variance = float(np.exp(model.kernel.log_noise_variance))
    return float(np.squeeze(gp.objective_function()))


def timed_ms(function, *, repeats: int) -> float:
    """Median wall time in ms of repeated calls (after one warm-up call)."""
    function()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(1e3 * (time.perf_counter() - started))
    return statistics.median(times)


class Timeline:
    """Progress callback recording (seconds since start, steps, loss) after every chunk."""

    def __init__(self) -> None:
        self.started = time.perf_counter()
        self.points: list[tuple[float, int, float]] = []

    def __call__(self, step: int, loss: float) -> bool:
        self.points.append((time.perf_counter() - self.started, step, loss))
        return False

    def seconds_to_reach(self, target: float | None, *, offset: float = 0.0) -> float | None:
        """First time the loss was at or below `target` (None if never or no target)."""
        if target is None:
            return None
        for seconds, _, loss in self.points:
            if loss <= target:
                return offset + seconds
        return None


def record_of(fit) -> dict:
    return {
        "seconds": fit.seconds,
        "steps": fit.steps,
        "evaluations": fit.evaluations,
        "nll": gplvm_nll(fit.model),
        "rmse": reconstruction_rmse(fit.model),
    }


def run_ours(
    y: np.ndarray,
    held_out: np.ndarray,
    *,
    check_gpy: bool,
    seed: int,
    exact_steps: int | None,
    gpy: dict,
) -> dict:
    results = {}
    sparse_timeline = Timeline()
    sparse = fit_gplvm(y, trainer="sparse", seed=seed, callback=sparse_timeline)
    results["ours_sparse"] = record_of(sparse)
    # the callback also sees the coarse stage, whose (subset) bound never gets that low
    gpy_sparse = gpy.get("gpy_sparse", {}).get("nll")
    results["ours_sparse"]["seconds_to_gpy_sparse_nll"] = sparse_timeline.seconds_to_reach(
        gpy_sparse
    )
    # the library's own exact fit: its sparse warm-up (EXACT_WARMUP_INDUCING points) is timed too;
    # a sparse bound is never below the exact NLL, so the warm-up cannot reach GPy's NLL early
    exact_timeline = Timeline()
    exact = fit_gplvm(y, trainer="exact", seed=seed, num_steps=exact_steps, callback=exact_timeline)
    results["ours_exact"] = record_of(exact)
    results["ours_exact"]["seconds_with_sparse_warmup"] = exact.seconds
    results["ours_exact"]["warmup_seconds"] = exact.warmup.seconds if exact.warmup else 0.0
    results["ours_exact"]["seconds_to_gpy_full_nll_with_warmup"] = exact_timeline.seconds_to_reach(
        gpy.get("gpy_full", {}).get("nll")
    )
    algorithm1 = fit_gplvm(y, trainer="algorithm1", seed=seed)
    results["ours_algorithm1"] = record_of(algorithm1)
    if check_gpy:
        results["ours_sparse"]["gpy_objective_at_our_params"] = gpy_objective_at(
            sparse.model, sparse=True
        )
        results["ours_exact"]["gpy_objective_at_our_params"] = gpy_objective_at(
            exact.model, sparse=False
        )
    for name, fit in (("ours_sparse", sparse), ("ours_exact", exact)):
        model = fit.model
        latents = np.asarray(model.latent[:100])
        results[name]["project_100_ms"] = timed_ms(
            lambda model=model: project_to_latent(model, held_out), repeats=20
        )
        results[name]["decode_100_ms"] = timed_ms(
            lambda model=model, latents=latents: decode_latent(model, latents), repeats=50
        )
    return results


def compare_optimisers(y: np.ndarray, *, steps: int, seed: int) -> dict:
    """The sparse trainer from PCA (no coarse stage) under each optimiser, same step count."""
    results = {}
    for optimiser in ("lbfgs", "optax_lbfgs", "adam"):
        fit = fit_gplvm(
            y, trainer="sparse", num_steps=steps, warmup_steps=0, optimiser=optimiser, seed=seed
        )
        results[f"sparse_{optimiser}_{steps}"] = record_of(fit)
    return results


def print_table(report: dict) -> None:
    print(f"\ndata: {report['data']}  shape {report['shape']}")
    header = f"{'run':24s} {'seconds':>9s} {'evals':>6s} {'NLL':>11s} {'RMSE':>7s} {'proj ms':>8s} {'dec ms':>7s}"
    print(header)
    print("-" * len(header))
    for name, record in report["runs"].items():
        project = record.get(
            "project_100_ms", record.get("project_100_seconds", float("nan")) * 1e3
        )
        print(
            f"{name:24s} {record['seconds']:9.2f} {record['evaluations']:6d} {record['nll']:11.2f}"
            f" {record['rmse']:7.4f} {project:8.2f} {record.get('decode_100_ms', float('nan')):7.3f}"
        )
    print(f"targets: {json.dumps(TARGETS)}")


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="cap GPy at 20 (full) / 100 (sparse) evals"
    )
    parser.add_argument("--skip-gpy", action="store_true", help="run ours only")
    parser.add_argument("--skip-ours", action="store_true", help="run GPy only")
    parser.add_argument(
        "--compare-optimisers",
        type=int,
        default=0,
        metavar="STEPS",
        help="also run the sparse trainer with each optimiser for STEPS steps",
    )
    parser.add_argument(
        "--exact-steps", type=int, default=None, help="steps of our exact fit (default: library's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    y, held_out, source = load_has()
    if held_out is None:
        held_out = y[:100]
    y_std = standardise(y)
    runs: dict = {}
    if not args.skip_gpy:
        full_evals, sparse_evals = (20, 100) if args.quick else (200, 1000)
        runs.update(
            run_gpy(y_std, full_evals=full_evals, sparse_evals=sparse_evals, seed=args.seed)
        )
    if not args.skip_ours:
        gpy_runs = dict(runs)
        runs.update(
            run_ours(
                y,
                held_out,
                check_gpy=not args.skip_gpy,
                seed=args.seed,
                exact_steps=args.exact_steps,
                gpy=gpy_runs,
            )
        )
    if args.compare_optimisers:
        runs.update(compare_optimisers(y, steps=args.compare_optimisers, seed=args.seed))
    report = {"data": source, "shape": list(y.shape), "targets": TARGETS, "runs": runs}
    print(json.dumps(report, indent=2))
    print_table(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
