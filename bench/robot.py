"""Time the JACO's kinematics and control: FK, warm-started and cold IK, path IK, servo steps.

Run: ``.venv/bin/python bench/robot.py [--seed S]``. Prints one JSON object, then a short table.
Targets (not asserted): a warm-started IK solve well under 5 ms (a demo set needs 100 solves per
action x 30 actions); a tracked trajectory of T seconds in well under T seconds of wall time.
Also reports tracking errors of a smooth joint trajectory with and without feed-forward.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from imfo_runtime.robot import (  # noqa: E402
    HOME_Q,
    build_jaco_model,
    forward_kinematics,
    grasp_target,
    grip_path,
    reset_to_home,
    solve_ik,
    solve_ik_path,
    track_trajectory,
)


def _per_call_us(fn, count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        fn()
    return (time.perf_counter() - start) / count * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    figures: dict[str, object] = {"python": platform.python_version(), "mujoco": mujoco.__version__}

    forward_kinematics(HOME_Q)
    figures["fk_us"] = _per_call_us(lambda: forward_kinematics(HOME_Q), 2000)
    q_path = HOME_Q + np.linspace(0, 0.5, 100)[:, None]
    figures["grip_path_100_us"] = _per_call_us(lambda: grip_path(q_path), 50)

    targets = np.column_stack(
        [rng.uniform(-0.4, 0.4, 40), rng.uniform(-0.65, -0.3, 40), rng.uniform(0.05, 0.5, 40)]
    )
    cold = []
    for target in targets:
        start = time.perf_counter()
        solve_ik(target)
        cold.append((time.perf_counter() - start) * 1e3)
    figures["ik_cold_position_ms_median"] = statistics.median(cold)
    figures["ik_cold_position_ms_max"] = max(cold)

    grasp = grasp_target("cup_1", 0)
    # A reach onto the handle from 25 cm above and 20 cm aside (inside the pose workspace).
    start_pos = grasp.position + np.array([0.2, 0.0, 0.25])
    path = start_pos + np.linspace(0, 1, 100)[:, None] * (grasp.position - start_pos)
    q0 = solve_ik(path[0], target_rot=grasp.rotation).q
    for label, rot in (("position", None), ("pose", grasp.rotation)):
        start = time.perf_counter()
        result = solve_ik_path(path, target_rot=rot, q_init=q0)
        elapsed = time.perf_counter() - start
        figures[f"ik_warm_{label}_ms_per_solve"] = elapsed / len(path) * 1e3
        figures[f"ik_warm_{label}_converged"] = int(result.converged.sum())
        figures[f"ik_warm_{label}_max_error_m"] = float(result.position_error.max())

    model = build_jaco_model(scene=True)
    data = mujoco.MjData(model)
    times = np.linspace(0.0, 8.0, 101)
    profile = 1.0 - np.cos(2 * np.pi * 0.25 * times)
    q_ref = HOME_Q + 0.1 * profile[:, None] * np.array([1, 1, -1, 1, -1, 1])
    for label, feedforward in (("plain", False), ("feedforward", True)):
        reset_to_home(model, data)
        start = time.perf_counter()
        tracked = track_trajectory(model, data, times, q_ref, feedforward=feedforward)
        elapsed = time.perf_counter() - start
        figures[f"track_{label}_max_error_rad"] = tracked.max_error
        figures[f"track_{label}_wall_s_for_8s"] = elapsed
    figures["servo_step_us"] = figures["track_feedforward_wall_s_for_8s"] / 4000 * 1e6

    print(json.dumps(figures, indent=2))
    print()
    print(f"{'figure':40s} value")
    for key, value in figures.items():
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:40s} {shown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
