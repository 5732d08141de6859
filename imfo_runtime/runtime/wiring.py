"""What the runtime plugs into its nodes: the planner's durations and the executor's reproducer.

- Planner: fuzzy durations from a demo file's durations (``--demos``), else nominal ones.
- Executor: with an IMFO model (``--model`` + ``--demos``) actions are reproduced through the
  latent spaces (``imfo_runtime.execution.reproducer.LatentReproducer``: HAS -> HLS -> RLS ->
  RAS at the planner's duration), the start moved onto the arm's actual pose; without one, the
  built-in posture reproduction (no latent paths).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.planner_node import PlanFunction, demo_duration_table, timing_planner
from imfo_runtime.runtime.tasks import PlannedTaskRunner, PostureReproducer, Reproduction

__all__ = ["LatentModelReproducer", "planner_from_demos", "runner_from_model"]

_FINGER_SCHEDULE = {"reach": (0.15, 0.15), "grasp": (0.15, 1.0), "place": (1.0, 0.15)}


def planner_from_demos(demos_path: Path | None) -> tuple[PlanFunction, dict[str, Any]]:
    """The planner's decision function and its description for status replies."""
    if demos_path is None:
        return timing_planner(), {"durations": "nominal (paper's demonstrator: ~5 / 10 / 16 s)"}
    table = demo_duration_table(demos_path)
    return timing_planner(table), {"durations": f"from demonstrations {demos_path}",
                                   "kinds": list(table.kinds)}


class LatentModelReproducer:
    """Reproduce an action through a trained IMFO model (execution's ``LatentReproducer``).

    Args:
        model: a trained ``IMFOModel``.
        demos: the ``DemoSet`` whose human actions are reproduced.
    """

    source = "imfo-latent"

    def __init__(self, model: Any, demos: Any) -> None:
        from imfo_runtime.execution.reproducer import LatentReproducer

        self._reproducer = LatentReproducer(model, demos)

    def __call__(self, kind: str, target: str, duration: float, q_start: np.ndarray) -> Reproduction:
        from imfo_runtime.execution.reproducer import as_reproduced_action
        from imfo_runtime.execution.retarget import blend_endpoints
        from imfo_runtime.execution.task import ActionStep
        from imfo_runtime.robot.jaco import CONTINUOUS_JOINTS
        from imfo_runtime.runtime.motion import minimum_jerk_profile

        result = as_reproduced_action(self._reproducer(ActionStep(kind, target), duration),
                                      requested=duration)
        continuous = np.zeros(6, dtype=bool)
        continuous[list(CONTINUOUS_JOINTS)] = True
        joints = blend_endpoints(result.times, result.joints, q_start=q_start, q_goal=None,
                                 continuous=continuous)
        times = result.times - result.times[0]
        start, end = _FINGER_SCHEDULE[kind]
        phase = minimum_jerk_profile(times / max(times[-1], 1e-9))
        return {
            "times": times,
            "joints": joints,
            "fingers": start + phase * (end - start),
            "grasp": result.grasp,
            "hls": result.hls,
            "rls": result.rls,
            "variance": result.variance,
            "requested_duration": result.requested_duration,
            "achieved_duration": result.achieved_duration,
            "source": self.source,
        }


def runner_from_model(*, model_path: Path | None, demos_path: Path | None
                      ) -> tuple[PlannedTaskRunner, dict[str, Any]]:
    """The executor's task runner and its description for status replies.

    Raises:
        InputError: a model without ``--demos`` (the human actions to reproduce come from them).
    """
    if model_path is None:
        return (PlannedTaskRunner(reproducer=PostureReproducer()),
                {"runner": "PlannedTaskRunner", "reproducer": PostureReproducer.source,
                 "model": None})
    if demos_path is None:
        raise InputError(f"--model {model_path}: also give --demos (the demonstrated actions "
                         "the model reproduces)")
    from imfo_runtime.demos.io import load_demos
    from imfo_runtime.learning import load_model

    model = load_model(model_path)
    demos = load_demos(demos_path)
    info = {"runner": "PlannedTaskRunner", "reproducer": LatentModelReproducer.source,
            "model": str(model_path), "demos": str(demos_path)}
    return PlannedTaskRunner(reproducer=LatentModelReproducer(model, demos)), info
