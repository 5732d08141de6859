"""reproduce() per shaping: time per 100-frame action, and where the default's speed shape comes from.

Part 1 (speed): the median wall time of ``reproduce(model, action, duration=d)`` per shaping, on
the held-out ``same`` actions at their own and at new durations, side by side (ratio to
``blend``), against the 100 ms target.

Part 2 (ablation of the default ``warp``, on the ``durations`` set): the same warp and IK with
the change of shape from the human's speed to the requested one taken from

- ``demonstrations`` (the default): the recognised demonstrations' grip paths in chord frames;
- ``decoder``: the GP decoder's reproductions at the two durations (``shaping="decoder"``), in
  chord frames: the latent spaces give the shape;
- ``none``: no change (the human's path time-scaled: ``retarget``);
- ``demonstrations, latents shuffled``: the default on a model whose training latents are
  permuted against their rows (what the recognition owes to the latent geometry).

Path RMS (mm) of the grip site vs the JACO's ground truth at equal phase, per requested duration.

    .venv/bin/python bench/reproduce.py [--model MODEL] [--seed 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from imfo_runtime import enable_float64

TARGET_MS = 100.0
DURATIONS = (4.0, 6.0, 10.0, 16.0, 20.0, 24.0)


def _model(path: Path | None):
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning import load_model, train_imfo

    if path is not None:
        return load_model(path)
    return train_imfo(load_demos("data/demos.npz"), seed=0)


def _timings(model, cases, repeats: int) -> dict[str, dict[str, float]]:
    from imfo_runtime.learning.reproduction import SHAPINGS, reproduce

    out = {}
    for shaping in SHAPINGS:
        samples = []
        for case in cases:
            human = case.human
            for duration in (human.duration, 1.3 * human.duration):
                reproduce(model, human, duration=duration, shaping=shaping, check_speed=False)
                for _ in range(repeats):
                    tic = time.perf_counter()
                    reproduce(model, human, duration=duration, shaping=shaping,
                              check_speed=False)
                    samples.append(1000.0 * (time.perf_counter() - tic))
        out[shaping] = {"median_ms": statistics.median(samples), "max_ms": max(samples),
                        "calls": len(samples)}
    for record in out.values():
        record["ratio_to_blend"] = record["median_ms"] / out["blend"]["median_ms"]
    return out


def _warped_path(model, has, duration, source):
    from imfo_runtime.learning.reproduction import (
        from_chord,
        reproduce,
        to_chord,
        warp_human_path,
        warp_joints,
    )
    from imfo_runtime.robot.kinematics import grip_path

    warp = warp_human_path(model, has, duration=duration)
    if source == "none":
        warp = warp._replace(grip=warp.human_grip, shift=0.0 * warp.shift)
    elif source == "decoder":
        own = float(has[-1, 10] - has[0, 10])
        at = {d: to_chord(grip_path(reproduce(model, has, duration=d, shaping="decoder",
                                              check_speed=False).joints))
              for d in (duration, own)}
        shift = from_chord(at[duration] - at[own], warp.human_grip)
        warp = warp._replace(grip=warp.human_grip + shift, shift=shift)
    return grip_path(warp_joints(warp))


def _ablation(model, cases) -> dict[str, dict[str, float]]:
    from imfo_runtime.errors import InputError
    from imfo_runtime.learning.evaluation import shuffled_latents
    from imfo_runtime.robot.kinematics import grip_path

    shuffled = shuffled_latents(model, seed=0)
    sources = {"demonstrations": (model, "demonstrations"), "decoder": (model, "decoder"),
               "none": (model, "none"),
               "demonstrations, latents shuffled": (shuffled, "demonstrations")}
    table: dict[str, dict[str, list[float]]] = {name: {} for name in sources}
    for case in cases:
        truth = grip_path(np.asarray(case.truth.joints))
        for name, (chosen, source) in sources.items():
            try:
                path = _warped_path(chosen, np.asarray(case.human.has), case.duration_s, source)
            except InputError:
                continue
            rms = 1000.0 * float(np.sqrt(np.mean(np.sum((path - truth) ** 2, axis=1))))
            table[name].setdefault(f"{case.duration_s:g}", []).append(rms)
    return {name: {d: float(np.mean(v)) for d, v in cells.items()} | {
        "mean": float(np.mean([np.mean(v) for v in cells.values()]))}
        for name, cells in table.items()}


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None,
                        help="model file (default: train one on data/demos.npz, seed 0)")
    parser.add_argument("--seed", type=int, default=1, help="held-out set seed (1)")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per action (3)")
    args = parser.parse_args(argv)

    from imfo_runtime.learning.evaluation import build_heldout_sets

    started = time.perf_counter()
    model = _model(args.model)
    sets = build_heldout_sets(seed=args.seed, sets=("same", "durations"), durations=DURATIONS)
    same = [c for c in sets.cases if c.set == "same"]
    durations = [c for c in sets.cases if c.set == "durations"]
    record = {"seed": args.seed, "target_ms": TARGET_MS,
              "timing": _timings(model, same, args.repeats),
              "shape_sources_path_rms_mm": _ablation(model, durations)}
    record["seconds"] = time.perf_counter() - started
    print(json.dumps(record, indent=2))
    print("\nreproduce() per 100-frame action (median ms; ratio to blend):")
    for shaping, row in record["timing"].items():
        verdict = "meets" if row["median_ms"] <= TARGET_MS else "MISSES"
        print(f"  {shaping:8s} {row['median_ms']:7.1f} ms  x{row['ratio_to_blend']:.2f}  "
              f"({verdict} the {TARGET_MS:g} ms target)")
    print("\nwarp's change of shape from ... : path RMS (mm) vs the truth per requested duration")
    print("  " + f"{'source':34s}" + "".join(f"{d:>7g}" for d in DURATIONS) + "   mean")
    for name, cells in record["shape_sources_path_rms_mm"].items():
        print("  " + f"{name:34s}" + "".join(f"{cells.get(f'{d:g}', float('nan')):7.1f}"
                                            for d in DURATIONS) + f"{cells['mean']:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
