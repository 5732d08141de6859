"""`imfo run`: the main job, one pipeline of the other subcommands.

demonstrations (generate, validate, summary, hand-path figure) -> train the IMFO model ->
evaluate (Table I, Fig. 5, the generalisation protocol on a reduced grid) -> the tray-filling
scenario. Each stage is the same subcommand a user
would type, so the pipeline holds no logic of its own and its output matches theirs.
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

from imfo_runtime.cli import main
from imfo_runtime.errors import InputError

__all__ = ["FULL_REPS", "QUICK_REPS", "REDUCED_GRID", "pipeline_stages", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``imfo run`` to ``sub``."""
    run = sub.add_parser("run", help="the main job: demos -> train -> Table I -> tray scenario")
    run.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out/)")
    run.add_argument("--seed", type=int, default=0, help="seed of the demonstrations (default 0)")
    run.add_argument("--eval-seed", type=int, default=1,
                     help="seed of the novel evaluation actions (default 1)")
    run.add_argument("--reps", type=int, default=None,
                     help=f"tray fillings (default {QUICK_REPS}; {FULL_REPS} with --full)")
    run.add_argument("--full", action="store_true",
                     help=f"the full main job: {FULL_REPS} tray fillings (about 4 minutes more "
                          "on 2 cores)")
    run.add_argument("--steps", type=int, default=None, help="optimiser steps per GPLVM fit")
    run.add_argument("--stages", default="demos,train,evaluate,scenario",
                     help="comma-separated subset of demos,train,evaluate,scenario")
    run.add_argument("--sequential", action="store_true",
                     help="run the scenario after the evaluation, not beside it")
    run.set_defaults(handler=_run)


_STAGES = ("demos", "train", "evaluate", "scenario")
QUICK_REPS = 5
"""Tray fillings of the default main job (a newcomer's first result within ~3 minutes)."""
FULL_REPS = 20
"""Tray fillings of ``imfo run --full`` (the main job before issue 17; the README's figures)."""
REDUCED_GRID = ("--sets", "same", "displaced", "durations", "combined", "--displacements", "0.1",
                "--durations", "4", "16", "24", "--directions", "4")
"""The generalisation grid of the main job (bench/generalisation.py runs the full one)."""


def pipeline_stages(*, out: Path, seed: int, eval_seed: int, reps: int, steps: int | None,
                    stages: tuple[str, ...] = _STAGES) -> list[tuple[str, list[str]]]:
    """The ``imfo`` argument lists the main job runs, in order.

    Args:
        out: output folder.
        seed: seed of the generated demonstrations.
        eval_seed: seed of the novel actions and perturbations of the evaluation.
        reps: number of successful tray fillings.
        steps: optimiser steps per GPLVM fit (``None``: the trainer's default).
        stages: which stages to run.

    Returns:
        ``(stage name, argv)`` pairs.
    """
    unknown = [s for s in stages if s not in _STAGES]
    if unknown:

        raise InputError(f"--stages: value {unknown[0]!r}: allowed {', '.join(_STAGES)}")
    demos, model = out / "demos.npz", out / "model.npz"
    train = ["train", "--demos", str(demos), "--out", str(model), "--seed", str(seed)]
    if steps is not None:
        train += ["--steps", str(steps)]
    plan = {
        "demos": [["demos", "generate", "--seed", str(seed), "--out", str(demos),
                   "--figure", str(out / "hand_paths.png")],
                  ["demos", "info", str(demos)]],
        "train": [train],
        "evaluate": [["evaluate", "--model", str(model), "--seed", str(eval_seed),
                      "--figures", str(out / "figures"), "--train-demos", str(demos),
                      *REDUCED_GRID]],
        "scenario": [["scenario", "tray", "--reps", str(reps), "--seed", str(seed),
                      "--model", str(model), "--demos", str(demos),
                      "--plot", str(out / "tray_scenario.png")]],
    }
    return [(name, argv) for name in _STAGES if name in stages for argv in plan[name]]


def _run(args: argparse.Namespace) -> int:

    reps = args.reps if args.reps is not None else FULL_REPS if args.full else QUICK_REPS
    if reps < 1:

        raise InputError(f"--reps: value {reps}: need at least 1")
    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    if "scenario" in stages and args.reps is None and not args.full:
        print(f"imfo run: {reps} tray fillings (imfo run --full or --reps N for more; "
              f"--full runs {FULL_REPS})", flush=True)
    plan = pipeline_stages(out=args.out, seed=args.seed, eval_seed=args.eval_seed, reps=reps,
                           steps=args.steps, stages=stages)
    names = [name for name, _ in plan]
    # the evaluation keeps ~1.4 of 2 cores busy (GIL-bound IK and synthesis between its JAX
    # projections) and the scenario needs one: side by side they share the idle capacity
    beside_argv = (dict(plan)["scenario"] if not args.sequential and "evaluate" in names
                   and "scenario" in names else None)
    started = time.perf_counter()
    beside: _Beside | None = None
    for name, argv in plan:
        if name == "scenario" and beside is not None:
            status = beside.finish(started)
            if status != 0:
                return status
            continue
        print(f"\n== {name}: imfo {' '.join(argv)}", flush=True)
        if name == "evaluate" and beside_argv is not None:
            beside = _Beside("scenario", beside_argv)
        step_started = time.perf_counter()
        status = main(argv)
        now = time.perf_counter()
        if status != 0:
            print(f"imfo run: stage {name!r} failed with status {status} after "
                  f"{now - step_started:.1f} s")
            if beside is not None:
                beside.stop()
            return status
        # a line per stage with its own time: where a newcomer's wait goes
        print(f"== {name}: done in {now - step_started:.1f} s ({now - started:.1f} s so far)",
              flush=True)
    print(f"\nimfo run: done in {time.perf_counter() - started:.1f} s; outputs in {args.out}/")
    return 0


class _Beside:
    """A stage run in a child process next to the current one; its output is shown after."""

    def __init__(self, name: str, argv: list[str]) -> None:
        import subprocess
        import sys
        import tempfile

        self.name, self.argv = name, argv
        self.log = tempfile.TemporaryFile()
        self.started = time.perf_counter()
        print(f"   (beside it, in a second process: imfo {' '.join(argv)}; its output follows)",
              flush=True)
        self.process = subprocess.Popen(
            [sys.executable, "-c", "import sys; from imfo_runtime.cli import main; "
             "sys.exit(main(sys.argv[1:]))", *argv],
            stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.ended: float | None = None
        self.watcher = threading.Thread(target=self._watch, daemon=True)
        self.watcher.start()

    def _watch(self) -> None:
        self.process.wait()
        self.ended = time.perf_counter()  # its own time, even when it ends before evaluate

    def finish(self, pipeline_started: float) -> int:
        """Wait for the child, print its output and its stage line; its exit status."""
        import sys

        status = self.process.wait()
        self.watcher.join()
        ended = self.ended if self.ended is not None else time.perf_counter()
        self.log.seek(0)
        print(f"\n== {self.name}: imfo {' '.join(self.argv)}", flush=True)
        sys.stdout.write(self.log.read().decode("utf-8", "replace"))
        self.log.close()
        now = time.perf_counter()
        if status != 0:
            print(f"imfo run: stage {self.name!r} failed with status {status} after "
                  f"{ended - self.started:.1f} s")
            return status
        print(f"== {self.name}: done in {ended - self.started:.1f} s, beside evaluate "
              f"({now - pipeline_started:.1f} s so far)", flush=True)
        return 0

    def stop(self) -> None:
        """Stop the child (the stage it runs beside failed)."""
        self.process.terminate()
        self.process.wait()
        self.log.close()
