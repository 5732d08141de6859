"""Exact-GPLVM inference benchmark: today's (reference) decode/projection vs the cached paths.

Same data as bench/gplvm.py (generate_demos(seed=0) stacked HAS, 3000 x 11; held-out frames from
generate_demos(seed=1)); an exact model fitted here (trainer="exact", seed 0; minutes under load)
or loaded with --model (an npz of gplvm_to_arrays, e.g. written earlier with --save-model).
Both paths run in this one process, in turns, under the same BLAS setting as the public API:
- decoding of 100 latents (training latents + 0.01): first call (JIT compile) and steady-state
  median, and the largest relative difference of mean and variance (cached vs reference);
- projection of the 100 held-out frames: first call and steady-state median, and the quality on
  the same frames: the per-frame objective (the reference's definition) and the reconstruction
  RMSE of decoding the projected latents (standardised), plus the share of frames whose objective
  is at most the reference's;
- the cache build (once per model), separately.
Prints JSON then a table, with the load average before and after.

    .venv/bin/python bench/gplvm_inference.py --save-model /tmp/exact.npz   # fit, then bench
    .venv/bin/python bench/gplvm_inference.py --model /tmp/exact.npz        # bench a saved model
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from imfo_runtime import enable_float64  # noqa: E402  (after the sys.path line above)
from imfo_runtime.learning.gplvm import (  # noqa: E402
    decode_latent,
    fit_gplvm,
    gplvm_from_arrays,
    gplvm_to_arrays,
    project_to_latent,
)
from imfo_runtime.learning.gplvm import model as gplvm_model  # noqa: E402
from imfo_runtime.learning.gplvm import project as gplvm_project  # noqa: E402
from imfo_runtime.learning.gplvm.blas import blas_threads  # noqa: E402
from imfo_runtime.learning.gplvm.project import (  # noqa: E402
    decode_standardised_reference,
    predict_standardised,
    project_standardised_reference,
)

TARGETS = {"project_ms": 50.0, "decode_ms": 1.0}


def load_data() -> tuple[np.ndarray, np.ndarray]:
    """(training HAS (N, 11), 100 held-out frames) as bench/gplvm.py uses them."""
    from imfo_runtime.demos.synth import generate_demos

    return generate_demos(seed=0).has_matrix(), np.asarray(generate_demos(seed=1).actions[0].has)


@blas_threads(1)
def reference_decode(model, points: np.ndarray):
    """Today's decode_latent body (uncached)."""
    mean, variance = decode_standardised_reference(model, jnp.asarray(points))
    return np.asarray(mean), np.asarray(variance)


@blas_threads(1)
def reference_project(model, frames: np.ndarray) -> np.ndarray:
    """Today's project_to_latent body (uncached, 12 steps, 3 candidate starts)."""
    standardised = (frames - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    return np.asarray(project_standardised_reference(model, jnp.asarray(standardised), 0.0))


def timed(function, *, repeats: int) -> dict:
    """First call (includes compilation) and the median of `repeats` later calls, in ms."""
    started = time.perf_counter()
    jax.block_until_ready(function())
    first = 1e3 * (time.perf_counter() - started)
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        jax.block_until_ready(function())
        times.append(1e3 * (time.perf_counter() - started))
    return {"first_call_ms": first, "steady_ms": statistics.median(times), "repeats": repeats}


@blas_threads(1)
def projection_quality(model, frames: np.ndarray, latent: np.ndarray) -> dict:
    """Per-frame objective (reference definition) and reconstruction RMSE, standardised."""
    targets = (frames - np.asarray(model.data_mean)) / np.asarray(model.data_std)
    mean, variance = predict_standardised(model, jnp.asarray(latent))
    total = np.asarray(variance) + float(np.exp(model.kernel.log_noise_variance))
    residual = targets - np.asarray(mean)
    objective = 0.5 * targets.shape[1] * np.log(total) + 0.5 * np.sum(residual**2, 1) / total
    return {"objective": objective, "rmse": float(np.sqrt(np.mean(residual**2)))}


def run(model, held_out: np.ndarray, *, repeats: int) -> dict:
    """All measurements on one model (see module docstring)."""
    points = np.asarray(model.latent[:100]) + 0.01
    gplvm_model._CACHE.clear()
    started = time.perf_counter()
    with blas_threads(1):
        jax.block_until_ready(gplvm_model.inference_cache(model))
    build_s = time.perf_counter() - started
    decode = {
        "reference": timed(lambda: reference_decode(model, points), repeats=repeats),
        "cached": timed(lambda: decode_latent(model, points), repeats=5 * repeats),
    }
    ref_mean, ref_var = reference_decode(model, points)
    new_mean, new_var = decode_latent(model, points)
    decode["max_rel_diff_mean"] = float(np.max(np.abs(new_mean - ref_mean) / np.abs(ref_mean)))
    decode["max_rel_diff_variance"] = float(np.max(np.abs(new_var - ref_var) / np.abs(ref_var)))
    gplvm_project.CACHED_PROJECTION = True  # off by default (see project.CACHED_PROJECTION)
    project = {
        "reference": timed(lambda: reference_project(model, held_out), repeats=max(3, repeats // 4)),
        "cached": timed(lambda: project_to_latent(model, held_out), repeats=max(3, repeats // 2)),
    }
    ref_quality = projection_quality(model, held_out, reference_project(model, held_out))
    new_quality = projection_quality(model, held_out, project_to_latent(model, held_out))
    for name, quality in (("reference", ref_quality), ("cached", new_quality)):
        project[name].update(
            objective_mean=float(np.mean(quality["objective"])),
            objective_median=float(np.median(quality["objective"])),
            rmse=quality["rmse"],
        )
    project["share_frames_not_worse"] = float(
        np.mean(new_quality["objective"] <= ref_quality["objective"] + 1e-9)
    )
    for record in (decode, project):
        record["speedup"] = record["reference"]["steady_ms"] / record["cached"]["steady_ms"]
    return {"cache_build_s": build_s, "decode_100": decode, "project_100": project}


def print_table(report: dict) -> None:
    print(f"\nmodel: N={report['model']['N']} D={report['model']['D']}  load {report['load']}")
    print(f"cache build (once per model): {report['cache_build_s']:.2f} s")
    header = f"{'':12s} {'path':10s} {'first ms':>9s} {'steady ms':>10s} {'x':>6s} {'objective mean/median':>24s} {'RMSE':>7s}"
    print(header)
    print("-" * len(header))
    for task in ("decode_100", "project_100"):
        record = report[task]
        for path in ("reference", "cached"):
            row = record[path]
            quality = ""
            if "objective_mean" in row:
                quality = f"{row['objective_mean']:11.2f}/{row['objective_median']:<11.2f} {row['rmse']:7.4f}"
            ratio = f"{record['speedup']:6.1f}" if path == "cached" else ""
            print(
                f"{task:12s} {path:10s} {row['first_call_ms']:9.1f} {row['steady_ms']:10.2f}"
                f" {ratio:>6s} {quality}"
            )
    decode = report["decode_100"]
    print(
        f"decode max rel diff: mean {decode['max_rel_diff_mean']:.1e}, variance"
        f" {decode['max_rel_diff_variance']:.1e}; projection frames not worse:"
        f" {report['project_100']['share_frames_not_worse']:.0%}; targets {json.dumps(TARGETS)}"
    )


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, help="npz of gplvm_to_arrays (else fit one)")
    parser.add_argument("--save-model", type=Path, help="write the fitted model here (npz)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    y, held_out = load_data()
    load_before = os.getloadavg()
    fit_s = None
    if args.model is not None:
        with np.load(args.model, allow_pickle=False) as arrays:
            model = gplvm_from_arrays(dict(arrays))
    else:
        started = time.perf_counter()
        model = fit_gplvm(y, trainer="exact", seed=args.seed).model
        fit_s = time.perf_counter() - started
        if args.save_model is not None:
            with tempfile.NamedTemporaryFile(dir=args.save_model.parent, suffix=".npz", delete=False) as tmp:
                np.savez(tmp, **gplvm_to_arrays(model))
            os.replace(tmp.name, args.save_model)
    report = {
        "model": {"N": int(model.latent.shape[0]), "D": int(model.data.shape[1]), "fit_s": fit_s},
        "targets": TARGETS,
        **run(model, held_out, repeats=args.repeats),
    }
    report["load"] = {"before": [round(v, 2) for v in load_before],
                      "after": [round(v, 2) for v in os.getloadavg()], "cores": os.cpu_count()}
    print(json.dumps(report, indent=2))
    print_table(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
