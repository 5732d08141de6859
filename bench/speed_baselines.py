"""Speed adaptation at unseen durations: DMP baselines vs the IMFO latent reproduction.

Nine actions (one per kind x object, seeded) are synthesised at low, normal and high speed; the
ground truth at an unseen duration d is the synthesiser's spatially equivalent action at d (its
shape morphs with speed, as a human's does). Two protocols, side by side in one run:

- "same_data": every method learns from these 27 demonstrations (our model is trained on them
  here, ~1 min), and is tested on the same actions at unseen durations;
- "novel": our model is the one given with --model (trained on data/demos.npz, which does not
  hold these actions), the DMPs still learn from the actions' own robot trajectories.

Methods, all producing the JACO joint trajectory at d, compared frame by frame at equal times,
error = RMS joint error in % of each joint's demonstrated range, averaged over joints:

- dmp_time_scaled: movement_primitives' DMP learned on the normal-speed robot trajectory of the
  action, its execution time set to d (the classic temporal scaling);
- dmp_interpolated: DMPs learned on the low-, normal- and high-speed versions of the action, the
  forcing-term weights interpolated linearly in duration between the two bracketing versions;
- imfo: ours, ``reproduce(model, normal human action, duration=d)`` (the human action is time
  modulated; the latent space recognises the action's demonstrations at each speed and they are
  blended in log-duration, :mod:`imfo_runtime.learning.reproduction.speed_blend`);
- imfo_decoder: the same with ``shaping="decoder"`` (the paper's path: the GP decoder's output
  along the projected latent trajectory gives the shape);
- imfo_human_at_d (reference): ours given the human demonstrating at d.

DMPs are integrated with the Euler step (the default RK4 step of movement_primitives 0.9 runs one
time step ahead). Prints JSON, then a table.

    .venv/bin/python bench/speed_baselines.py [--model MODEL] [--seed 3] [--durations 4.8 ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from imfo_runtime import enable_float64

DEFAULT_DURATIONS = (4.8, 7.5, 12.5, 19.5)
N_WEIGHTS = 20


def _dmp(times: np.ndarray, joints: np.ndarray):
    from movement_primitives.dmp import DMP

    duration = float(times[-1])
    dmp = DMP(n_dims=joints.shape[1], execution_time=duration, dt=duration / (len(times) - 1),
              n_weights_per_dim=N_WEIGHTS)
    dmp.imitate(times, joints)
    return dmp


def _run(dmp, duration: float, frames: int, *, weights: np.ndarray | None = None,
         start=None, goal=None) -> np.ndarray:
    dmp.execution_time_ = duration  # re-initialises the forcing term, keeps the weights
    dmp.dt_ = duration / (frames - 1)
    if weights is not None:
        dmp.forcing_term.weights_[:, :] = weights
    if start is not None:
        dmp.configure(start_y=start, goal_y=goal)
    times, joints = dmp.open_loop(step_function="euler")
    target = np.linspace(0.0, duration, frames)
    return np.stack([np.interp(target, times, joints[:, j]) for j in range(joints.shape[1])], 1)


def _interpolated(versions: dict[str, object], duration: float, frames: int) -> np.ndarray:
    learned = sorted(((a.duration, _dmp(a.times, a.joints)) for a in versions.values()),
                     key=lambda item: item[0])
    durations = np.array([d for d, _ in learned])
    weights = np.stack([dmp.forcing_term.weights_.copy() for _, dmp in learned])
    clamped = float(np.clip(duration, durations[0], durations[-1]))
    upper = int(np.clip(np.searchsorted(durations, clamped), 1, len(durations) - 1))
    share = (clamped - durations[upper - 1]) / (durations[upper] - durations[upper - 1])
    mixed = (1 - share) * weights[upper - 1] + share * weights[upper]
    normal = versions["normal"]
    dmp = _dmp(normal.times, normal.joints)
    return _run(dmp, duration, frames, weights=mixed, start=normal.joints[0],
                goal=normal.joints[-1])


def _error(joints: np.ndarray, truth: np.ndarray, joint_range: np.ndarray) -> float:
    return float(100.0 * np.sqrt(np.mean(((joints - truth) / joint_range) ** 2)))


def _on_uniform_times(times: np.ndarray, joints: np.ndarray, duration: float) -> np.ndarray:
    target = np.linspace(0.0, duration, len(times))
    return np.stack([np.interp(target, times, joints[:, j]) for j in range(6)], axis=1)


def _compare(model, entries, durations, joint_range) -> dict:
    from imfo_runtime.demos.synth import synthesize_action
    from imfo_runtime.learning import reproduce

    methods = ("dmp_time_scaled", "dmp_interpolated", "imfo", "imfo_decoder", "imfo_human_at_d")
    errors: dict[str, dict[str, list[float]]] = {m: {} for m in methods}
    seconds: dict[str, list[float]] = {m: [] for m in methods}
    skipped = []
    for entry in entries:
        versions = {s: entry[s] for s in ("low", "normal", "high")}
        normal = versions["normal"]
        frames = normal.frames
        for duration in durations:
            key = f"{duration:g}"
            try:
                truth_action = synthesize_action(kind=entry["kind"], target=entry["target"],
                                                 duration=duration, seed=entry["seed"],
                                                 frames=frames)
            except ValueError as exc:  # too fast for the JACO even in the synthesiser
                skipped.append(f"{entry['kind']}/{entry['target']} at {key} s: {exc}")
                continue
            truth = truth_action.joints
            results = {}
            tic = time.perf_counter()
            results["dmp_time_scaled"] = _run(_dmp(normal.times, normal.joints), duration, frames)
            seconds["dmp_time_scaled"].append(time.perf_counter() - tic)
            tic = time.perf_counter()
            results["dmp_interpolated"] = _interpolated(versions, duration, frames)
            seconds["dmp_interpolated"].append(time.perf_counter() - tic)
            for method, human, shaping in (("imfo", normal, "blend"),
                                           ("imfo_decoder", normal, "decoder"),
                                           ("imfo_human_at_d", truth_action, "blend")):
                tic = time.perf_counter()
                rep = reproduce(model, human, duration=duration, check_speed=False,
                                shaping=shaping)
                seconds[method].append(time.perf_counter() - tic)
                results[method] = _on_uniform_times(rep.times, rep.joints, duration)
            for method, joints in results.items():
                errors[method].setdefault(key, []).append(_error(joints, truth, joint_range))
    return {
        "actions": len(entries),
        "per_duration": {m: {k: float(np.mean(v)) for k, v in errors[m].items()} for m in methods},
        "mean": {m: float(np.mean([x for v in errors[m].values() for x in v])) for m in methods},
        "ms_per_call": {m: 1000 * float(np.median(seconds[m])) for m in methods},
        "skipped": skipped,
    }


def _same_data_model(entries, seed: int):
    from imfo_runtime.demos.schema import Action, DemoSet
    from imfo_runtime.learning import train_imfo

    actions = []
    for entry in entries:
        for speed in ("low", "normal", "high"):
            a = entry[speed]
            actions.append(Action(a.has, a.ras, a.kind, a.target, a.speed, len(actions)))
    return train_imfo(DemoSet(tuple(actions), {"source": "bench"}), seed=seed)


def main(argv: list[str] | None = None) -> int:
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None,
                        help="trained model for the 'novel' protocol (default: train one on "
                             "data/demos.npz)")
    parser.add_argument("--seed", type=int, default=3, help="seeds the actions")
    parser.add_argument("--durations", type=float, nargs="+", default=list(DEFAULT_DURATIONS))
    args = parser.parse_args(argv)

    from imfo_runtime.learning import load_model, train_imfo
    from imfo_runtime.learning.evaluation import novel_actions

    if args.model is None:
        from imfo_runtime.demos import load_demos

        novel_model = train_imfo(load_demos(Path(__file__).resolve().parents[1] / "data"
                                            / "demos.npz"), seed=0)
    else:
        novel_model = load_model(args.model)
    entries = novel_actions(seed=args.seed)
    tic = time.perf_counter()
    same_model = _same_data_model(entries, args.seed)
    train_seconds = time.perf_counter() - tic
    joint_range = np.asarray(novel_model.inverse.joint_range)
    summary = {
        "seed": args.seed, "durations": args.durations, "unit": "% of demonstrated joint range",
        "joint_range_rad": joint_range.tolist(),
        "same_data": {**_compare(same_model, entries, args.durations, joint_range),
                      "train_seconds": train_seconds},
        "novel": _compare(novel_model, entries, args.durations, joint_range),
    }
    print(json.dumps(summary, indent=2))
    for protocol in ("same_data", "novel"):
        block = summary[protocol]
        keys = list(block["per_duration"]["imfo"])
        print(f"\n[{protocol}] error, % of joint range (mean over {block['actions']} actions)")
        print(f"{'method':<18}" + "".join(f"{k + ' s':>9}" for k in keys)
              + f"{'mean':>9}{'ms/call':>9}")
        for method, row in block["per_duration"].items():
            print(f"{method:<18}" + "".join(f"{row[k]:>9.2f}" for k in keys)
                  + f"{block['mean'][method]:>9.2f}{block['ms_per_call'][method]:>9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
