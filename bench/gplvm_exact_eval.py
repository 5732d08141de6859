"""What one exact-GPLVM objective evaluation costs on this machine (issue 17's fit target).

The exact fit's time is (evaluations) x (cost of one value + gradient of -log p(Y|X, beta)); the
cost is O(N^3): a Cholesky of the N x N covariance and, for the gradient's trace term, its inverse.
This prints that cost at ``--frames`` N (jitted ``jax.value_and_grad`` of
``exact_negative_log_likelihood`` on seeded 11-D data; min and median of ``--repeats`` calls),
numpy's Cholesky and inverse of an N x N SPD matrix beside it, and how many evaluations a fit may
spend to be ``--speedup`` x faster than GPy's ``--gpy-seconds`` (bench/gplvm.py measures both).

    .venv/bin/python bench/gplvm_exact_eval.py                 # N = 3000
    .venv/bin/python bench/gplvm_exact_eval.py --frames 1000

Prints one JSON object, then a short table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from imfo_runtime import enable_float64

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _timed(fn, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return times


def measure(*, frames: int, repeats: int, seed: int) -> dict:
    """Seconds per exact value + gradient at ``frames`` rows, and numpy's O(N^3) pieces."""
    import jax
    import jax.numpy as jnp

    from imfo_runtime.learning.gplvm.kernel import KernelParams
    from imfo_runtime.learning.gplvm.objectives import GPLVMParams, exact_negative_log_likelihood

    rng = np.random.default_rng(seed)
    targets = jnp.asarray(rng.standard_normal((frames, 11)))
    params = GPLVMParams(jnp.asarray(rng.standard_normal((frames, 2))),
                         KernelParams(jnp.zeros(2), jnp.asarray(0.0), jnp.asarray(-2.0)), None)
    value_and_grad = jax.jit(jax.value_and_grad(exact_negative_log_likelihood))
    jax.block_until_ready(value_and_grad(params, targets))  # compile
    evaluation = _timed(lambda: jax.block_until_ready(value_and_grad(params, targets)), repeats)
    spd = rng.standard_normal((frames, frames))
    spd = spd @ spd.T + frames * np.eye(frames)
    cholesky = _timed(lambda: np.linalg.cholesky(spd), repeats)
    inverse = _timed(lambda: np.linalg.inv(spd), repeats)
    return {"frames": frames, "repeats": repeats,
            "evaluation_s": {"min": min(evaluation), "median": float(np.median(evaluation))},
            "numpy_cholesky_s": min(cholesky), "numpy_inverse_s": min(inverse)}


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gpy-seconds", type=float, default=494.0,
                        help="GPy-full's time to its NLL (bench/gplvm.py; default 494 s)")
    parser.add_argument("--speedup", type=float, default=25.0, help="target (default 25x)")
    args = parser.parse_args(argv)
    if args.frames < 10 or args.repeats < 1:
        parser.error(f"--frames {args.frames} / --repeats {args.repeats}: need >= 10 and >= 1")
    record = measure(frames=args.frames, repeats=args.repeats, seed=args.seed)
    budget = args.gpy_seconds / args.speedup
    record["target"] = {"gpy_seconds": args.gpy_seconds, "speedup": args.speedup,
                        "fit_seconds_allowed": budget,
                        "evaluations_allowed": budget / record["evaluation_s"]["min"]}
    print(json.dumps(record, indent=2))
    print(f"exact value + gradient at N = {args.frames}: {record['evaluation_s']['min']:.3f} s "
          f"(median {record['evaluation_s']['median']:.3f}); numpy Cholesky "
          f"{record['numpy_cholesky_s']:.3f} s, inverse {record['numpy_inverse_s']:.3f} s")
    print(f"{args.speedup:g}x GPy's {args.gpy_seconds:g} s = {budget:.1f} s = "
          f"{record['target']['evaluations_allowed']:.1f} evaluations at that cost")
    return 0


if __name__ == "__main__":
    sys.exit(main())
