"""Live re-timing: the rest of a running action re-timed to a new finish, latent shape vs stretch.

Three parts, latent and stretch side by side in one run (ratios latent / stretch in the summary):

- ``latent`` (the executor's default): the rest takes its shape from the latent model's
  reproduction of the action at the new total duration (``LatentReproducer``, shaping "warp"),
  entered at the progress made so far and joined C2 (:mod:`imfo_runtime.execution.retiming`);
- ``stretch`` (no learning): the old trajectory's rest time-stretched, the same junction, goal
  and limit treatment;
- ``naive`` (core part only): the plain stretch with no junction treatment at all, the old rest
  replayed faster or slower from the switch (what "just re-time it" does to the velocity).

Part "deadline" (the issue's target, literally): the task reach -> grasp -> place of cup_1 under
a 30 s deadline in MuJoCo; at 25 / 50 / 75 % of one of its actions (each in turn) the task's
deadline is cut by 30 % (to 21 s). The planner re-makes that action's decision and the executor
re-times the rest of it; "the new time" is the re-made decision's finish. A cut too late to
keep (the place) gets the fastest feasible finish, flagged.

Part "remaining": a one-action task (reach cup_1, deadline 12 s); the deadline moved mid-motion
to ``now + factor x (old finish - now)``, factors x0.5, x0.7, x0.75, x1.5.

Both executor parts are measured on the servo's commands (every 2 ms physics step): the position
and velocity jump at the switch (departure from the linear extrapolation of the steps before),
peak joint speed and acceleration over the whole run against ARM_SPEED_LIMIT / ARM_ACCEL_LIMIT,
steps the servo had to rate-limit (0: the reference kept the limits), the action's achieved vs
requested finish, the grip site's end point vs the unswitched run's (mm), and how far the latent
and stretched grip paths lie apart after the switch (mm).

Part "core" calls the retimer directly on the model's reproductions of reach, grasp and place of
cup_1 (12 s, no scene fit): the junction jumps of the spline the player fits, peak ratios,
achieved vs requested remaining time, the end error (mm), and the grip-path gap (RMS, mm) to the
model's own reproduction at the new speed (the shape each method should follow).

    .venv/bin/python bench/retiming.py                    # trains the small test model (~20 s)
    .venv/bin/python bench/retiming.py --model out/model.npz
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime import enable_float64  # noqa: E402  (after the sys.path line above)
from imfo_runtime.execution import TraySim  # noqa: E402

SWITCHES = (0.25, 0.5, 0.75)
FACTORS = (0.5, 0.7, 0.75, 1.5)
METHODS = ("latent", "stretch")
CORE_METHODS = (*METHODS, "naive")
BASE_S = 12.0
TASK_DEADLINE_S = 30.0
DEADLINE_CUT = 0.7
TARGETS = {"finish_error_pct": 5.0, "velocity_jump_pct_of_limit": 1.0, "peak_ratio": 1.0}
SMALL_MODEL = {"trainer": "sparse", "num_steps": 150, "num_inducing": 100,
               "inverse_samples": 300, "inverse_heldout": 100}


def _model(path: Path | None, seed: int):
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning.model import load_model, train_imfo

    demos = load_demos(ROOT / "data" / "demos.npz")
    if path is not None:
        return load_model(path), demos
    return train_imfo(demos, seed=seed, **SMALL_MODEL), demos


class LoggedSim(TraySim):
    """A TraySim whose every physics step logs the servo's command (time, q, step velocity)."""

    def __init__(self) -> None:
        self.log: list[tuple[float, np.ndarray, np.ndarray, bool]] = []
        super().__init__()
        self.log.clear()  # the settling at reset is no part of any action

    def _record(self) -> None:
        command = self.servo.command
        self.log.append((self.time, command.q.copy(), command.step_velocity.copy(),
                         bool(np.any(command.rate_limited))))

    def step(self, *args, **kwargs):
        command = super().step(*args, **kwargs)
        self._record()
        return command

    def step_planned(self, *args, **kwargs):
        super().step_planned(*args, **kwargs)
        self._record()


def _executor_case(reproducer, durations, *, task, deadline_s: float, at: tuple | None,
                   method: str):
    """Run ``task``; ``at`` = (action index, share of its planned duration, new deadline as a
    function of (task time now, the action's planned finish)) moves the deadline once."""
    from imfo_runtime.execution import Deadline, ExecutorConfig, execute_task

    sim = LoggedSim()
    deadline = Deadline(deadline_s)
    events: list = []
    moved: dict[str, float] = {}
    start = sim.time

    def pacer(now: float) -> None:
        if at is None or moved:
            return
        started = [e for e in events if e.kind == "action_start" and e.step == at[0]]
        if not started:
            return
        begin, planned = started[-1].t, started[-1].commanded_duration
        if now - begin >= at[1] * planned:
            moved["deadline"] = at[2](now - start, begin - start + planned)
            deadline.set(moved["deadline"])

    result = execute_task(task, reproducer=reproducer, durations=durations, sim=sim,
                          deadline=deadline, emit=events.append, pacer=pacer,
                          config=ExecutorConfig(retime=method))
    return sim, events, result, start


def _command_metrics(sim, switch_t: float | None) -> dict[str, float]:
    from imfo_runtime.robot import ARM_ACCEL_LIMIT, ARM_SPEED_LIMIT

    times = np.array([row[0] for row in sim.log])
    q = np.array([row[1] for row in sim.log])
    v = np.array([row[2] for row in sim.log])
    dt = float(sim.dt)
    out = {
        "peak_speed_ratio": float(np.max(np.abs(v) / ARM_SPEED_LIMIT)),
        "peak_accel_ratio": float(np.max(np.abs(np.diff(v, axis=0)) / dt / ARM_ACCEL_LIMIT)),
        "rate_limited_steps": int(sum(row[3] for row in sim.log)),
    }
    if switch_t is not None:
        k = int(np.searchsorted(times, switch_t + 1e-9)) - 1  # the last step before the switch
        # Departure of the first new command from the extrapolation of the last old ones.
        jump = np.abs(v[k + 1] - (2 * v[k] - v[k - 1]))
        out["position_jump_rad"] = float(np.abs(q[k + 1] - (q[k] + v[k] * dt)).max())
        out["velocity_jump_rad_s"] = float(jump.max())
        out["velocity_jump_pct_of_limit"] = float(100.0 * np.max(jump / ARM_SPEED_LIMIT))
    return out


def _grip_after(sim, t_from: float) -> tuple[np.ndarray, np.ndarray]:
    from imfo_runtime.robot.kinematics import grip_path

    rows = [(row[0], row[1]) for row in sim.log if row[0] >= t_from - 1e-9]
    times = np.array([r[0] for r in rows])
    return times, grip_path(np.array([r[1] for r in rows]))


def _switched_row(sim, events, result, start, *, step: int, base_end) -> dict:
    """The figures of one switched run (``error`` when nothing was re-timed)."""
    retimed = [e for e in events if e.kind == "retimed"]
    if not retimed:
        return {"error": "no retimed event"}
    event = retimed[0]
    started = next(e for e in events if e.kind == "action_start" and e.step == step)
    ended = next(e for e in events if e.kind == "action_end" and e.step == step)
    achieved = ended.t - start
    action_start = started.t - start
    new_duration = event.requested_finish - action_start
    return {
        "shape": event.shape, "feasible": event.feasible, "retimed_step": event.step,
        "switch_time_s": event.switch_time, "old_finish_s": event.old_finish,
        "deadline_s": event.deadline, "requested_finish_s": event.requested_finish,
        "planned_finish_s": event.new_finish, "achieved_finish_s": achieved,
        "fastest_feasible_s": event.fastest_feasible_s,
        "finish_error_s": achieved - event.requested_finish,
        "finish_error_pct": 100.0 * abs(achieved - event.requested_finish) / new_duration,
        "planned_error_pct": 100.0 * abs(achieved - event.new_finish)
        / (event.new_finish - action_start),
        "end_error_mm": 1000.0 * float(np.linalg.norm(
            _grip_after(sim, sim.log[-1][0])[1][-1] - base_end)),
        "core_velocity_jump_rad_s": event.report["velocity_jump"],
        "task_success": bool(result.success),
        "task_actual_s": float(result.actual_time),
        # steps the servo rate-limited from the switch to the re-timed action's end (the
        # re-timed reference); the rest of the run's are the other actions' own
        "rate_limited_steps_retimed": int(sum(row[3] for row in sim.log
                                              if event.t - 1e-9 <= row[0] <= ended.t + 1e-9)),
        **_command_metrics(sim, event.t),
    }


def _switch_cases(reproducer, durations, *, part: str, task, deadline_s: float, cases) -> list:
    """Each case ``(label fields, at, step)`` run with both methods, plus the unswitched run."""
    base_sim, _, base_result, _ = _executor_case(reproducer, durations, task=task,
                                                 deadline_s=deadline_s, at=None, method="latent")
    base_end = _grip_after(base_sim, base_sim.log[-1][0])[1][-1]
    rows = []
    for fields, at, step in cases:
        paths = {}
        for method in METHODS:
            tic = time.perf_counter()
            sim, events, result, start = _executor_case(reproducer, durations, task=task,
                                                        deadline_s=deadline_s, at=at,
                                                        method=method)
            row = {"part": part, **fields, "method": method,
                   "wall_s": time.perf_counter() - tic}
            row.update(_switched_row(sim, events, result, start, step=step, base_end=base_end))
            if "error" not in row:
                paths[method] = _grip_after(sim, next(e for e in events
                                                      if e.kind == "retimed").t)
            rows.append(row)
        if len(paths) == 2:
            (t_a, p_a), (t_b, p_b) = paths["latent"], paths["stretch"]
            count = min(len(t_a), len(t_b))
            gap = 1000.0 * float(np.linalg.norm(p_a[:count] - p_b[:count], axis=1).max())
            for row in rows[-2:]:
                row["latent_vs_stretch_mm"] = gap
    base_limited = int(sum(row[3] for row in base_sim.log))
    for row in rows:
        row["unswitched_actual_s"] = base_result.actual_time
        row["unswitched_rate_limited_steps"] = base_limited
    return rows


def _deadline_part(reproducer, durations) -> list[dict]:
    """The task deadline cut by 30 % at 25 / 50 / 75 % of each action of an object task."""
    from imfo_runtime.execution import object_task

    task = object_task("cup_1", task_id="bench")
    cases = []
    for step, step_ in enumerate(task.steps):
        for switch in SWITCHES:
            cases.append(({"action": step_.kind, "switch": switch, "factor": DEADLINE_CUT},
                          (step, switch, lambda _now, _finish: DEADLINE_CUT * TASK_DEADLINE_S),
                          step))
    return _switch_cases(reproducer, durations, part="deadline", task=task,
                         deadline_s=TASK_DEADLINE_S, cases=cases)


def _remaining_part(reproducer, durations) -> list[dict]:
    """A one-action task whose remaining time is scaled by each factor mid-motion."""
    from imfo_runtime.execution import ActionStep, Task

    task = Task("bench", (ActionStep("reach", "cup_1"),))
    cases = []
    for switch in SWITCHES:
        for factor in FACTORS:
            move = (lambda f: (lambda now, finish: now + f * (finish - now)))(factor)
            cases.append(({"action": "reach", "switch": switch, "factor": factor},
                          (0, switch, move), 0))
    return _switch_cases(reproducer, durations, part="remaining", task=task, deadline_s=BASE_S,
                         cases=cases)


def _naive_stretch(spline, t_s: float, left: float, state, limits):
    """The plain stretch with no junction treatment: the old rest replayed ``c`` times as fast
    from the switch (c = old remaining / new remaining), sampled every 20 ms. Its figures are
    those of the cubic spline the player fits through it (2 ms grid), like the servo's feed."""
    from scipy.interpolate import make_interp_spline

    from imfo_runtime.execution import Remainder, RetimeReport

    end = float(spline.t[-1])
    c = (end - t_s) / left
    tau = np.linspace(0.0, left, max(int(np.ceil(left / 0.02)), 4) + 1)
    q = spline(np.minimum(t_s + c * tau, end))
    played = make_interp_spline(tau, q, k=3)
    grid = np.arange(0.0, left, 0.002)
    speed = float(np.max(np.abs(played.derivative(1)(grid)) / limits.speed_limit))
    accel = float(np.max(np.abs(played.derivative(2)(grid)) / limits.accel_limit))
    report = RetimeReport(
        feasible=speed <= limits.margin and accel <= limits.margin, requested_remaining=left,
        remaining=left, fastest_feasible_remaining=None, progress=float("nan"),
        shape_phase=float((t_s - spline.t[0]) / (end - spline.t[0])), blend_time=0.0,
        peak_speed_ratio=speed, peak_accel_ratio=accel,
        position_jump=float(np.abs(played(0.0) - state.q).max()),
        velocity_jump=float(np.abs(played.derivative(1)(0.0) - state.velocity).max()),
        start_offset=0.0, end_offset=0.0)
    return Remainder(tau, q, report)


def _core_part(model, reproducer) -> list[dict]:
    from scipy.interpolate import make_interp_spline

    from imfo_runtime.execution import ActionStep, JunctionState, RetimeLimits, retime_remainder
    from imfo_runtime.execution.retiming import progress_at, time_at_progress
    from imfo_runtime.robot import ARM_ACCEL_LIMIT, ARM_SPEED_LIMIT
    from imfo_runtime.robot.kinematics import grip_path

    limits = RetimeLimits(ARM_SPEED_LIMIT, ARM_ACCEL_LIMIT, 0.95)
    rows = []
    for kind in ("reach", "grasp", "place"):
        step = ActionStep(kind, "cup_1")
        old = reproducer(step, BASE_S)
        times, q = np.asarray(old.times, dtype=float), np.asarray(old.joints, dtype=float)
        spline = make_interp_spline(times, q, k=3)
        goal = grip_path(q[-1:])[0]
        for switch in SWITCHES:
            t_s = switch * times[-1]
            state = JunctionState(spline(t_s), spline.derivative(1)(t_s), spline.derivative(2)(t_s))
            for factor in FACTORS:
                left = factor * (times[-1] - t_s)
                new = reproducer(step, t_s + left)
                shape_t = np.asarray(new.times, dtype=float)
                shape_q = np.asarray(new.joints, dtype=float)
                # The model's own motion at the new speed from the point of equal progress.
                progress = progress_at(times, q, t_s, speed_limit=limits.speed_limit)
                entry = time_at_progress(shape_t, shape_q, progress, speed_limit=limits.speed_limit)
                truth_spline = make_interp_spline(shape_t, shape_q, k=3)
                for method in CORE_METHODS:
                    tic = time.perf_counter()
                    if method == "naive":
                        out = _naive_stretch(spline, t_s, left, state, limits)
                    else:
                        out = retime_remainder(
                            times, q, switch_time=t_s, state=state, remaining=left,
                            limits=limits, shape=(shape_t, shape_q) if method == "latent" else None)
                    wall = time.perf_counter() - tic
                    report = out.report
                    scale = (shape_t[-1] - entry) / report.remaining
                    # on an even grid: the rest's frames are denser over its blend window
                    grid = np.linspace(0.0, report.remaining, 200)
                    played = make_interp_spline(out.times, out.q, k=3)(grid)
                    truth = truth_spline(np.minimum(entry + scale * grid, shape_t[-1]))
                    gap = np.linalg.norm(grip_path(played) - grip_path(truth), axis=1)
                    rows.append({
                        "part": "core", "action": kind, "switch": switch, "factor": factor,
                        "method": method, "feasible": report.feasible,
                        "requested_remaining_s": report.requested_remaining,
                        "achieved_remaining_s": report.remaining,
                        "fastest_feasible_remaining_s": report.fastest_feasible_remaining,
                        "finish_error_pct": 100.0 * abs(report.remaining - left) / left,
                        "position_jump_rad": report.position_jump,
                        "velocity_jump_rad_s": report.velocity_jump,
                        "velocity_jump_pct_of_limit": 100.0 * report.velocity_jump
                        / float(np.min(ARM_SPEED_LIMIT)),
                        "peak_speed_ratio": report.peak_speed_ratio,
                        "peak_accel_ratio": report.peak_accel_ratio,
                        "end_error_mm": 1000.0 * float(np.linalg.norm(grip_path(out.q[-1:])[0]
                                                                       - goal)),
                        "shape_gap_rms_mm": 1000.0 * float(np.sqrt(np.mean(gap**2))),
                        "wall_ms": 1000.0 * wall,
                    })
    return rows


ROUND_OFF = 1e-9
PARTS = {"deadline": METHODS, "remaining": METHODS, "core": CORE_METHODS}


def _summary(rows: list[dict]) -> dict:
    """Worst cases per part and method (``finish_error_pct`` over the feasible cases: an
    infeasible one is measured against its fastest feasible finish, ``planned_error_pct``)."""
    out = {}
    for part, methods in PARTS.items():
        for method in methods:
            mine = [r for r in rows if r["part"] == part and r["method"] == method
                    and "error" not in r]
            feasible = [r for r in mine if r["feasible"]]
            cut = [r for r in feasible if r["factor"] == DEADLINE_CUT]
            entry = {
                "cases": len(mine), "infeasible": len(mine) - len(feasible),
                "no_retimed_event": sum(1 for r in rows if r["part"] == part
                                        and r["method"] == method and "error" in r),
                "max_position_jump_rad": max(r["position_jump_rad"] for r in mine),
                "max_velocity_jump_rad_s": max(r["velocity_jump_rad_s"] for r in mine),
                "max_velocity_jump_pct_of_limit": max(r["velocity_jump_pct_of_limit"] for r in mine),
                "max_peak_speed_ratio": max(r["peak_speed_ratio"] for r in mine),
                "max_peak_accel_ratio": max(r["peak_accel_ratio"] for r in mine),
                "max_finish_error_pct_feasible": max((r["finish_error_pct"] for r in feasible),
                                                     default=None),
                "max_finish_error_pct_cut_30": max((r["finish_error_pct"] for r in cut),
                                                   default=None),
                "max_end_error_mm": max(r["end_error_mm"] for r in mine),
            }
            if part != "core":
                entry["rate_limited_steps"] = sum(r["rate_limited_steps"] for r in mine)
                entry["rate_limited_steps_retimed"] = sum(r["rate_limited_steps_retimed"]
                                                          for r in mine)
                entry["unswitched_rate_limited_steps"] = mine[0]["unswitched_rate_limited_steps"]
                entry["max_planned_error_pct_infeasible"] = max(
                    (r["planned_error_pct"] for r in mine if not r["feasible"]), default=None)
                entry["tasks_failed"] = sum(1 for r in mine if not r["task_success"])
                entry["max_latent_vs_stretch_mm"] = max(r.get("latent_vs_stretch_mm", 0.0)
                                                        for r in mine)
            else:
                entry["mean_shape_gap_rms_mm"] = float(np.mean([r["shape_gap_rms_mm"]
                                                                for r in mine]))
            out[f"{part}/{method}"] = entry
    return out


def _targets_met(summary: dict) -> dict[str, bool]:
    """The issue's targets, per executor part and method (measured on the servo's commands;
    the servo's own clamp puts a command at a limit up to round-off, hence ``ROUND_OFF``)."""
    met = {}
    for part in ("deadline", "remaining"):
        for method in METHODS:
            s = summary[f"{part}/{method}"]
            met[f"{part}/{method}"] = bool(
                s["no_retimed_event"] == 0 and s["tasks_failed"] == 0
                and (s["max_finish_error_pct_feasible"] or 0.0) <= TARGETS["finish_error_pct"]
                and (s["max_planned_error_pct_infeasible"] or 0.0) <= TARGETS["finish_error_pct"]
                and s["max_peak_speed_ratio"] <= TARGETS["peak_ratio"] + ROUND_OFF
                and s["max_peak_accel_ratio"] <= TARGETS["peak_ratio"] + ROUND_OFF
                and s["max_velocity_jump_pct_of_limit"] <= TARGETS["velocity_jump_pct_of_limit"])
    return met


def _ratios(summary: dict) -> dict[str, dict[str, float | None]]:
    """Latent over stretch (and over naive in core) for the junction and limit figures."""
    keys = ("max_velocity_jump_rad_s", "max_peak_speed_ratio", "max_peak_accel_ratio")
    out = {}
    for part, methods in PARTS.items():
        for other in methods[1:]:
            a, b = summary[f"{part}/latent"], summary[f"{part}/{other}"]
            pair = {k: (a[k] / b[k] if b[k] else None) for k in keys}
            if part == "core":
                pair["mean_shape_gap_rms_mm"] = (a["mean_shape_gap_rms_mm"]
                                                 / b["mean_shape_gap_rms_mm"])
            out[f"{part}: latent/{other}"] = pair
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the three parts and print the JSON, then a table.

    Args:
        argv: command-line arguments (None: ``sys.argv``).

    Returns:
        0.
    """
    enable_float64()  # before any JAX array: the GPLVMs need float64
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None,
                        help="a trained model (default: train the small test model on "
                             "data/demos.npz)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the model's training")
    args = parser.parse_args(argv)

    from imfo_runtime.execution import latent_setup

    tic = time.perf_counter()
    model, demos = _model(args.model, args.seed)
    model_s = time.perf_counter() - tic
    reproducer, durations = latent_setup(model, demos)
    tic = time.perf_counter()
    rows = (_deadline_part(reproducer, durations) + _remaining_part(reproducer, durations)
            + _core_part(model, reproducer))
    run_s = time.perf_counter() - tic
    summary = _summary(rows)
    print(json.dumps({"task_deadline_s": TASK_DEADLINE_S, "deadline_cut": DEADLINE_CUT,
                      "base_s": BASE_S, "switches": SWITCHES, "factors": FACTORS,
                      "model": str(args.model or f"small, seed {args.seed}"),
                      "model_seconds": model_s, "run_seconds": run_s, "targets": TARGETS,
                      "targets_met": _targets_met(summary), "ratios": _ratios(summary),
                      "summary": summary, "rows": rows}, indent=2))
    header = (f"\n{'part/method':<19}{'infeas':>7}{'pos jump':>10}{'vel jump':>10}{'%lim':>7}"
              f"{'speed':>7}{'accel':>7}{'fin err%':>9}{'cut30 %':>8}{'end mm':>8}{'shape mm':>9}{'rl re/all/base':>17}")
    print(header)
    for name, s in summary.items():
        shape = s.get("mean_shape_gap_rms_mm", s.get("max_latent_vs_stretch_mm"))
        print(f"{name:<19}{s['infeasible']:>4}/{s['cases']:<2}{s['max_position_jump_rad']:>10.1e}"
              f"{s['max_velocity_jump_rad_s']:>10.1e}{s['max_velocity_jump_pct_of_limit']:>7.3f}"
              f"{s['max_peak_speed_ratio']:>7.2f}{s['max_peak_accel_ratio']:>7.2f}"
              f"{_fmt(s['max_finish_error_pct_feasible']):>9}{_fmt(s['max_finish_error_pct_cut_30']):>8}"
              f"{s['max_end_error_mm']:>8.2f}{shape:>9.1f}"
              + (f"{s['rate_limited_steps_retimed']:>7}/{s['rate_limited_steps']}"
                 f"/{s['unswitched_rate_limited_steps']}" if "rate_limited_steps" in s else ""))
    print("shape mm: deadline/remaining = max grip-path gap latent vs stretch after the switch; "
          "core = mean RMS gap to the model's motion at the new speed")
    print("rl re/all/base: servo steps rate-limited from the switch to the re-timed action's end "
          "/ in all runs / in the unswitched run (each run's other actions have their own)")
    print("targets met: " + ", ".join(f"{k} {v}" for k, v in _targets_met(summary).items()))
    return 0


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


if __name__ == "__main__":
    sys.exit(main())
