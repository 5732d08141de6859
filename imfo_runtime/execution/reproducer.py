"""Where the executor's joint trajectories come from: the learned latent model, behind a protocol.

The executor needs one thing of the learning side: "this action, of this kind on this object, at
exactly this duration". :class:`Reproducer` is that callable; :class:`LatentReproducer` (the
default) answers it as the paper's Section 3.3 does — the demonstrated human action of that kind
and object is time-modulated to the requested duration, projected to HLS, mapped to RLS and
unfolded to RAS by :func:`imfo_runtime.learning.reproduction.reproduce`. Tests may pass any other
callable.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError, TooFastError
from imfo_runtime.execution.task import ActionStep

__all__ = [
    "LatentReproducer",
    "ReproducedAction",
    "Reproducer",
    "as_reproduced_action",
]


@dataclass(frozen=True)
class ReproducedAction:
    """A reproduced action: joint trajectory with its timing and (if any) latent paths."""

    times: Float[np.ndarray, " T"]
    joints: Float[np.ndarray, "T 6"]
    grasp: Float[np.ndarray, " T"]
    hls: Float[np.ndarray, "T 2"]
    rls: Float[np.ndarray, "T 2"]
    variance: Float[np.ndarray, " T"]
    requested_duration: float
    achieved_duration: float


class Reproducer(Protocol):
    """A callable giving the joint trajectory of ``step`` lasting ``duration`` seconds.

    Optional methods the executor uses when present: ``fastest_duration(step)`` (seconds; the
    planner's ``min_duration``) and ``reference_joints(step)`` ((T, 6) demonstrated joints; the
    feasibility floors of :mod:`imfo_runtime.execution.feasibility`). A displaced tray scenario
    (``ScenarioConfig.displace`` > 0) also needs ``with_human_actions({(kind, object): Action})``:
    the same reproducer answering those steps from the given human actions.
    """

    def __call__(self, step: ActionStep, duration: float) -> Any:  # pragma: no cover - protocol
        ...


def as_reproduced_action(result: Any, *, requested: float) -> ReproducedAction:
    """Normalise what a reproducer returned (a learning ``Reproduction`` or alike) to plain arrays."""
    times = np.asarray(result.times, dtype=float)
    joints = np.asarray(result.joints, dtype=float)
    count = times.shape[0]
    empty2 = np.zeros((count, 2))

    def field(name: str, default: np.ndarray) -> np.ndarray:
        value = getattr(result, name, None)
        return default if value is None else np.asarray(value, dtype=float)

    achieved = getattr(result, "achieved_duration", None)
    return ReproducedAction(
        times=times,
        joints=joints,
        grasp=field("grasp", np.zeros(count)),
        hls=field("hls", empty2),
        rls=field("rls", empty2),
        variance=field("variance", np.zeros(count)),
        requested_duration=float(getattr(result, "requested_duration", None) or requested),
        achieved_duration=float(achieved if achieved is not None else times[-1] - times[0]),
    )


class LatentReproducer:
    """The default reproducer: the trained IMFO model reproducing the demonstrated actions.

    For each (kind, object) it keeps one demonstrated human action (the first of the preferred
    speed class, else any of that kind and object) and asks the model to reproduce it at the
    requested duration. A duration the JACO cannot physically do is answered at the fastest
    feasible one the model names (the executor reports requested vs achieved).

    Args:
        model: the trained IMFO model.
        demos: the demonstrations (their actions are the default human actions).
        reference_speed: the speed class preferred among the demonstrations of a (kind, object).
        human_actions: {(kind, object): Action} overriding the demonstrations' pick for those
            keys (e.g. human demonstrations toward objects placed somewhere new, see
            :mod:`imfo_runtime.execution.placement`); the others keep the demonstrations'.
        shaping: passed to :func:`imfo_runtime.learning.reproduction.reproduce` (and its
            fastest-duration search); None keeps that function's default.
    """

    def __init__(self, model: Any, demos: Any, *, reference_speed: str = "normal",
                 human_actions: Mapping[tuple[str, str], Any] | None = None,
                 shaping: str | None = None) -> None:
        self.model = model
        self.shaping = shaping
        self._fastest: dict[tuple[str, str], float] = {}
        self._actions: dict[tuple[str, str], Any] = {}
        self._shortest: dict[str, float] = {}
        for action in demos.actions:
            shortest = self._shortest.get(action.kind, float("inf"))
            self._shortest[action.kind] = min(shortest, float(action.duration))
            key = (action.kind, action.target)
            current = self._actions.get(key)
            if current is None or (current.speed != reference_speed and action.speed == reference_speed):
                self._actions[key] = action
        self._actions.update(_checked_actions(human_actions))

    @property
    def human_actions(self) -> dict[tuple[str, str], Any]:
        """The human action reproduced for each (kind, object) (a copy)."""
        return dict(self._actions)

    def with_human_actions(self, human_actions: Mapping[tuple[str, str], Any]) -> LatentReproducer:
        """A reproducer like this one whose human actions for the given keys are replaced.

        The model, the shaping and the kinds' shortest demonstrated durations are shared; the
        fastest durations already found are kept for the keys not replaced.
        """
        other = copy.copy(self)
        replaced = _checked_actions(human_actions)
        other._actions = {**self._actions, **replaced}
        other._fastest = {k: v for k, v in self._fastest.items() if k not in replaced}
        return other

    def _shaping(self) -> dict[str, str]:
        return {} if self.shaping is None else {"shaping": self.shaping}

    def reference_action(self, step: ActionStep) -> Any:
        """The demonstrated human action reproduced for ``step``."""
        try:
            return self._actions[(step.kind, step.target)]
        except KeyError:
            known = ", ".join(f"{k}/{t}" for k, t in sorted(self._actions))
            raise InputError(
                f"no demonstration of {step.kind!r} on {step.target!r}; demonstrated: {known}"
            ) from None

    def reference_joints(self, step: ActionStep) -> np.ndarray:
        """(T, 6) demonstrated JACO joints of ``step`` (for the executor's feasibility floors)."""
        return np.asarray(self.reference_action(step).ras[:, :6], dtype=float)

    def fastest_duration(self, step: ActionStep) -> float:
        """The fastest duration (s) the JACO can reproduce ``step`` at (cached per step).

        The executor hands it to the planner as ``min_duration``. The search
        (:func:`~imfo_runtime.learning.reproduction.fastest_feasible_duration`) starts at the
        shortest demonstrated duration of the kind and brackets from there; when no duration up
        to ``MAX_DURATION`` is feasible it is ``MAX_DURATION`` (a request there is refused).
        """
        key = (step.kind, step.target)
        if key not in self._fastest:
            # late import: keeps jax, optax off this module's import path
            from imfo_runtime.learning.reproduction import (
                MAX_DURATION,
                MIN_DURATION,
                fastest_feasible_duration,
            )

            start = max(float(MIN_DURATION), self._shortest.get(step.kind, float(MIN_DURATION)))
            fastest = fastest_feasible_duration(self.model, self.reference_action(step),
                                                start=start, **self._shaping())
            self._fastest[key] = float(MAX_DURATION if fastest is None else fastest)
        return self._fastest[key]

    def __call__(self, step: ActionStep, duration: float) -> Any:
        """Reproduce ``step`` at ``duration`` seconds (slower if the JACO cannot go that fast)."""
        # late import: keeps jax, optax off this module's import path
        from imfo_runtime.learning.reproduction import reproduce

        action = self.reference_action(step)
        try:
            return reproduce(self.model, action, duration=float(duration), **self._shaping())
        except TooFastError as exc:
            fastest = exc.fastest_s
            if fastest is None or fastest <= duration:
                raise
            # the search tested exactly this duration and found it within the limits
            return reproduce(self.model, action, duration=fastest, **self._shaping())


def _checked_actions(human_actions: Mapping[tuple[str, str], Any] | None
                     ) -> dict[tuple[str, str], Any]:
    """``human_actions`` as a dict, each key matching its action's kind and target."""
    out: dict[tuple[str, str], Any] = {}
    for key, action in (human_actions or {}).items():
        kind, target = key
        if (getattr(action, "kind", kind), getattr(action, "target", target)) != (kind, target):
            raise InputError(f"human_actions: the action for {kind}/{target} is a "
                             f"{action.kind}/{action.target}")
        out[(str(kind), str(target))] = action
    return out
