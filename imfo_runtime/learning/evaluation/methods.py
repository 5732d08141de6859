"""Reproduction methods by name, as the generalisation protocol runs them.

Every method answers the same request — the test's human action (HAS, with its kind, object and
grasp id, as the demonstrations are labelled) and a requested duration — from the same
information: the trained model and/or the training demonstrations. None sees the test action's
robot trajectory (the ground truth). The harness, not the method, applies one feasibility rule
to all of them (:func:`run_method`): a trajectory beyond the JACO's joint speed or acceleration
limits (:func:`~imfo_runtime.learning.reproduction.within_limits`, the rule ``reproduce()`` refuses
by) is a refusal, and the fastest feasible duration is searched by asking the method again at
other durations with the one search every caller uses
(:func:`~imfo_runtime.duration_search.fastest_feasible`: bracketed, then bisected to 0.01 s).

Methods (:data:`METHOD_NAMES`):

- ``warp``, ``blend``, ``decoder``: ours, :func:`~imfo_runtime.learning.reproduction.reproduce`
  with that shaping (``warp`` is the default of ``reproduce()``);
- ``replay``, ``retarget``, ``dmp``, ``promp``: the baselines of
  :mod:`imfo_runtime.learning.evaluation.baselines`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from imfo_runtime.duration_search import fastest_feasible
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import baselines, pair_baselines
from imfo_runtime.learning.evaluation.method_types import (
    Method,
    MethodRequest,
    MethodResult,
    Trajectory,
)
from imfo_runtime.learning.reproduction import (
    MAX_DURATION,
    duration_scale,
    peak_accel_ratio,
    peak_speed_ratio,
    reproduce,
    within_limits,
)

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import DemoSet
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "DEFAULT_METHOD",
    "METHOD_NAMES",
    "MethodRequest",
    "MethodResult",
    "Trajectory",
    "check_method_names",
    "make_method",
    "run_method",
]

METHOD_NAMES = ("correspond", "warp", "blend", "decoder", "replay", "retarget", "dmp", "promp",
                "residual_linear", "direct_gp")
"""Every method the protocol knows, ours first."""
DEFAULT_METHOD = "correspond"
"""The method ``reproduce()`` uses by default (the rows' ``default`` flag)."""




def check_method_names(names: object) -> tuple[str, ...]:
    """The method names as a tuple, each one of :data:`METHOD_NAMES`.

    Raises:
        InputError: a name that is not a method, or no name at all.
    """
    values = tuple(names) if isinstance(names, list | tuple) else (names,)
    if not values:
        raise InputError(f"methods: value [] is empty; allowed {', '.join(METHOD_NAMES)}")
    for name in values:
        if name not in METHOD_NAMES:
            raise InputError(f"methods: value {name!r} is not one of {', '.join(METHOD_NAMES)}")
    return values


def _ours(model: IMFOModel, shaping: str) -> Method:
    def method(request: MethodRequest) -> Trajectory:
        result = reproduce(model, request.has, duration=request.duration, check_speed=False,
                           shaping=shaping)  # type: ignore[arg-type]  # checked: make_method
        return Trajectory(result.times, result.joints)

    return method


def make_method(name: str, *, model: IMFOModel | None, train_demos: DemoSet) -> Method:
    """The method called ``name``, built from the model and/or the training demonstrations.

    Args:
        name: one of :data:`METHOD_NAMES`.
        model: the trained model (needed by ``warp``, ``blend`` and ``decoder``).
        train_demos: the model's training demonstrations (the baselines learn from these).

    Returns:
        A callable: :class:`MethodRequest` -> :class:`Trajectory` (no feasibility rule yet).
    """
    check_method_names(name)
    if name in ("correspond", "warp", "blend", "decoder"):
        if model is None:
            raise InputError(f"methods: {name!r} needs a model")
        return _ours(model, name)
    factory = {"replay": baselines.replay_method, "retarget": baselines.retarget_method,
               "dmp": baselines.dmp_method, "promp": baselines.promp_method,
               "residual_linear": pair_baselines.residual_linear_method,
               "direct_gp": pair_baselines.direct_gp_method}[name]
    return factory(train_demos)


def _arrays(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(trajectory.times, dtype=np.float64),
            np.asarray(trajectory.joints, dtype=np.float64))


def run_method(method: Method, request: MethodRequest) -> MethodResult:
    """Ask ``method`` for ``request`` and apply the protocol's feasibility rule (module docstring).

    A refused request's ``fastest_feasible_s`` is the shortest duration above the requested one
    (0.01 s grid) at which the method's trajectory keeps the limits: asked at it, the method is
    accepted; asked 0.01 s faster, refused.
    """
    try:
        trajectory = method(request)
    except InputError as exc:
        return MethodResult(None, True, None, math.nan, str(exc))
    times, joints = _arrays(trajectory)
    first_ratio = peak_speed_ratio(times, joints)[0]
    if within_limits(times, joints):
        return MethodResult(trajectory, False, None, first_ratio)
    factor = duration_scale(first_ratio, peak_accel_ratio(times, joints)[0])

    def feasible(duration: float) -> bool:
        try:
            return within_limits(*_arrays(method(request._replace(duration=duration))))
        except InputError:
            return False

    requested = float(request.duration)
    fastest = fastest_feasible(feasible, guess=requested * factor, lower=requested,
                               upper=max(requested, MAX_DURATION))
    return MethodResult(trajectory, True, fastest, first_ratio)

