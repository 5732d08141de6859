"""Sparse GPLVM scaling bench (issue 17): `fit_gplvm(trainer="sparse", num_inducing=100)` at N frames.

Smooth 11-D data: `gplvm.toydata.toy_has_matrix` (seed 0; minimum-jerk HAS-shaped actions of 100
frames, three speed groups), ceil(N / 300) actions per speed, thinned evenly to exactly N rows.
Each size is fitted with the library defaults in a FRESH Python process (so JIT compilation is
counted, as a user's first fit pays it), and reports per N: wall seconds of `fit_gplvm`, compile
seconds (JAX's own compile events: tracing + lowering + XLA backend compile, summed), compilations,
persistent-cache hits, steps, the final negative bound per frame. Then the growth ratio
largest / smallest N and the targets (30,000 frames <= 60 s, growth <= 12x from 3,000 to 30,000).

    .venv/bin/python bench/gplvm_scaling.py                      # 3000 10000 30000, cache as default
    .venv/bin/python bench/gplvm_scaling.py --sizes 3000 30000 --cache off
    .venv/bin/python bench/gplvm_scaling.py --cache both         # each N cold (cache off) and warm

`--baseline DIR` also fits each size with the package under DIR (e.g. the last commit's:
`git archive HEAD imfo_runtime | tar -x -C DIR`), interleaved with ours, and prints the ratios
(ours / baseline) side by side; the baseline has no persistent cache, so compare it with "off".

`--cache off` sets IMFO_JAX_CACHE=0 in the worker (no persistent compilation cache: "off"), `on`
points the cache at a fresh temporary directory and fits in two processes (the first fills it,
"on-cold"; the second reads it, "on-warm"), `default` leaves the user's setting alone. Prints JSON, then a short table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from imfo_runtime import enable_float64

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TARGETS = {"seconds_at_30000": 60.0, "growth_3000_to_30000": 12.0}
COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


def smooth_data(count: int, *, seed: int = 0) -> np.ndarray:
    """(count, 11) smooth HAS-shaped rows: toy actions of 100 frames, thinned evenly to `count`."""
    from imfo_runtime.learning.gplvm.toydata import toy_has_matrix

    per_speed = max(1, math.ceil(count / 300))
    rows = toy_has_matrix(seed=seed, actions_per_speed=per_speed, frames=100)
    keep = np.round(np.linspace(0, rows.shape[0] - 1, count)).astype(int)
    return rows[keep]


def worker(count: int, seed: int, repeats: int) -> dict:
    """Fit once (or `repeats` times in this process) and return the figures of each fit."""
    import jax

    events: dict[str, float] = {}
    counts: dict[str, int] = {}

    def on_duration(name: str, seconds: float, **_: object) -> None:
        events[name] = events.get(name, 0.0) + seconds
        counts[name] = counts.get(name, 0) + 1

    def on_event(name: str, **_: object) -> None:
        counts[name] = counts.get(name, 0) + 1

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    jax.monitoring.register_event_listener(on_event)
    from imfo_runtime.learning.gplvm import fit_gplvm

    data = smooth_data(count, seed=seed)
    runs = []
    for _ in range(repeats):
        events.clear()
        counts.clear()
        started = time.perf_counter()
        fit = fit_gplvm(data, trainer="sparse", num_inducing=100, seed=seed)
        wall = time.perf_counter() - started
        runs.append(
            {
                "frames": count,
                "wall_seconds": wall,
                "fit_seconds": fit.seconds,
                "compile_seconds": sum(events.get(name, 0.0) for name in COMPILE_EVENTS),
                "backend_compile_seconds": events.get(COMPILE_EVENTS[2], 0.0),
                "compilations": counts.get(COMPILE_EVENTS[2], 0),
                "cache_hits": counts.get("/jax/compilation_cache/cache_hits", 0),
                "cache_misses": counts.get("/jax/compilation_cache/cache_misses", 0),
                "steps": fit.steps + (fit.warmup.steps if fit.warmup is not None else 0),
                "final_loss": fit.final_loss,
                "final_loss_per_frame": fit.final_loss / count,
            }
        )
    return {"runs": runs, "jax_cache_dir": jax.config.jax_compilation_cache_dir}


def run_size(count: int, *, seed: int, cache: str, root: str | None = None) -> list[dict]:
    """Run the worker for one size in a fresh process; returns its runs (labelled by cache mode).

    Args:
        count: frames.
        seed: data and fit seed.
        cache: "off", "on" (two processes: cold then warm) or "default".
        root: a directory holding another `imfo_runtime` to fit with instead (the baseline).

    Returns:
        One record per fitted process.
    """
    env = {key: value for key, value in os.environ.items() if not key.startswith("IMFO_JAX_")}
    repeats = 1
    with tempfile.TemporaryDirectory(prefix="imfo-jax-cache-") as directory:
        if cache == "off":
            env["IMFO_JAX_CACHE"] = "0"
        elif cache == "on":
            env["IMFO_JAX_CACHE_DIR"] = directory
            env.pop("IMFO_JAX_CACHE", None)
        labels = {"off": ["off"], "on": ["on-cold"], "default": ["default"]}[cache]
        if root is not None:
            labels = [f"baseline-{label}" for label in labels]
        commands = [[sys.executable, __file__, "--worker", str(count), "--seed", str(seed),
                     "--repeats", str(repeats)] + (["--root", root] if root else [])]
        if cache == "on":  # a second fresh process reads what the first wrote
            labels.append("on-warm")
            commands.append(commands[0])
        runs = []
        for label, command in zip(labels, commands, strict=True):
            done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise SystemExit(f"worker N={count} failed:\n{done.stderr[-3000:]}")
            record = json.loads(done.stdout.strip().splitlines()[-1])
            for run in record["runs"]:
                runs.append({**run, "cache": cache, "label": label,
                             "cache_dir_used": record["jax_cache_dir"] is not None})
    return runs


def summarise(runs: list[dict], sizes: list[int]) -> dict:
    """Growth ratio (largest / smallest size) per label and the targets' verdicts."""
    summary: dict[str, dict] = {}
    for label in sorted({run["label"] for run in runs}):
        by_size = {run["frames"]: run for run in runs if run["label"] == label}
        small, large = min(sizes), max(sizes)
        growth = by_size[large]["wall_seconds"] / by_size[small]["wall_seconds"]
        entry = {"growth": growth, "growth_sizes": [small, large]}
        if 30000 in by_size:
            entry["seconds_at_30000"] = by_size[30000]["wall_seconds"]
            entry["meets_seconds_target"] = by_size[30000]["wall_seconds"] <= TARGETS[
                "seconds_at_30000"]
        if small == 3000 and large == 30000:
            entry["meets_growth_target"] = growth <= TARGETS["growth_3000_to_30000"]
        summary[label] = entry
    return summary


def ratios(runs: list[dict]) -> dict:
    """Per N and label, our wall seconds / the baseline's (same size, cache off), if any."""
    base = {run["frames"]: run for run in runs if run["label"] == "baseline-off"}
    out: dict[str, dict[str, float]] = {}
    for run in runs:
        if run["label"].startswith("baseline") or run["frames"] not in base:
            continue
        reference = base[run["frames"]]
        out.setdefault(run["label"], {})[str(run["frames"])] = {
            "wall": run["wall_seconds"] / reference["wall_seconds"],
            "bound_per_frame_minus_baseline": run["final_loss_per_frame"]
            - reference["final_loss_per_frame"],
        }
    return out


def print_table(report: dict) -> None:
    """A short table: one row per (label, N)."""
    print(f"{'run':12} {'N':>6} {'wall s':>8} {'compile s':>9} {'#comp':>5} {'hits':>4} "
          f"{'steps':>5} {'bound/N':>9} {'x base':>7}")
    for run in report["runs"]:
        ratio = report["ratios_to_baseline"].get(run["label"], {}).get(str(run["frames"]))
        shown = f"{ratio['wall']:>7.3f}" if ratio else f"{'':>7}"
        print(f"{run['label']:12} {run['frames']:>6} {run['wall_seconds']:>8.2f} "
              f"{run['compile_seconds']:>9.2f} {run['compilations']:>5} {run['cache_hits']:>4} "
              f"{run['steps']:>5} {run['final_loss_per_frame']:>9.4f} {shown}")
    for label, entry in report["summary"].items():
        line = f"{label}: growth {entry['growth']:.2f}x ({entry['growth_sizes'][0]} -> " \
               f"{entry['growth_sizes'][1]}; target <= {TARGETS['growth_3000_to_30000']})"
        if "seconds_at_30000" in entry:
            line += f", 30000 frames {entry['seconds_at_30000']:.1f} s (target <= " \
                    f"{TARGETS['seconds_at_30000']:.0f})"
        print(line)


def main(argv: list[str] | None = None) -> int:
    """Command line entry (see the module docstring)."""
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[3000, 10000, 30000])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", choices=("default", "off", "on", "both"), default="both")
    parser.add_argument("--baseline", help="directory with a baseline imfo_runtime package")
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--root", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        if args.root:
            sys.path.insert(0, str(Path(args.root).resolve()))
        print(json.dumps(worker(args.worker, args.seed, args.repeats)))
        return 0
    if any(size < 12 for size in args.sizes):
        raise SystemExit(f"--sizes: {args.sizes} has a size below 12 frames")
    if args.baseline and not (Path(args.baseline) / "imfo_runtime").is_dir():
        raise SystemExit(f"--baseline: {args.baseline!r} holds no imfo_runtime package")
    modes = ["off", "on"] if args.cache == "both" else [args.cache]
    runs = []
    for mode in modes:
        for size in args.sizes:
            if args.baseline and mode == modes[0]:  # interleaved, same conditions
                runs.extend(run_size(size, seed=args.seed, cache="off", root=args.baseline))
            runs.extend(run_size(size, seed=args.seed, cache=mode))
    report = {
        "bench": "gplvm_scaling",
        "data": "gplvm.toydata.toy_has_matrix(seed) thinned to N rows, 11 columns",
        "fit": "fit_gplvm(trainer='sparse', num_inducing=100, seed) defaults, fresh process per fit",
        "cores": len(os.sched_getaffinity(0)),
        "load_average": os.getloadavg(),
        "targets": TARGETS,
        "runs": runs,
        "summary": summarise(runs, args.sizes),
        "baseline": args.baseline,
        "ratios_to_baseline": ratios(runs),
    }
    print(json.dumps(report, indent=1))
    print_table(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
