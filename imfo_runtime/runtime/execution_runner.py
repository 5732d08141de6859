"""A task runner over ``imfo_runtime.execution``'s time-informed executor.

The executor (``execution.executor.task_events``) runs one task on its own simulated work cell
(``TraySim``: grasp checks, objects carried to the tray) and yields plain events; it never
publishes. This runner drives that generator in a worker thread and:

- publishes its events through the session (``decision`` -> ``planner/decision``, ``latent`` ->
  ``latent/trajectory``, the rest -> ``task/event``); the decisions are the executor's own
  planner calls (``timing.plan_next_action`` on the same fuzzy durations);
- keeps the executor's simulated time in step with the runtime clock (its pacer waits until the
  robot node's clock has reached the same task time), so ``--realtime`` and ``--fast`` hold;
- mirrors the executed arm onto the robot node: each executor state (every 0.1 s) becomes a
  one-frame streamed ``cmd/track`` (one track id, ``stream: true``) that the robot node follows
  silently, so ``jaco/state`` shows the task at the control rate; a last non-stream frame ends it;
- passes the live deadline (``cmd/deadline``) and forced speed (``cmd/speed``) through views the
  executor reads before every action and polls during each motion (every 0.1 s of simulated
  time): a change re-times the rest of the running action at once (``execution.retiming``); its
  ``retimed`` event goes out on ``task/event``, the re-made decision on ``planner/decision``
  and the new latent path on ``latent/trajectory``; ``cmd/stop`` ends the generator at its next
  event.
"""

from __future__ import annotations

import asyncio
import threading
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from imfo_runtime.runtime.messages import StartTask
from imfo_runtime.runtime.planner_node import nominal_duration_table
from imfo_runtime.runtime.records import record_dict
from imfo_runtime.runtime.tasks import TaskSession

__all__ = ["ExecutionTaskRunner", "StraightReproducer"]

MIRROR_LEAD_S = 0.3
PACER_PATIENCE_S = 2.0


class StraightReproducer:
    """Reproduction without a latent model for the executor: a minimum-jerk joint path.

    The executor fits both ends onto the scene (the arm's pose, IK at the object), so a
    constant reference becomes a straight joint-space move; latent fields stay empty.
    """

    source = "posture-min-jerk"

    def __call__(self, step: Any, duration: float) -> Any:
        # late import: keeps mujoco, scipy off this module's import path
        from imfo_runtime.robot.jaco import HOME_Q

        frames = 100
        return SimpleNamespace(times=np.linspace(0.0, float(duration), frames),
                               joints=np.tile(HOME_Q, (frames, 1)), grasp=np.zeros(0),
                               hls=np.zeros((frames, 0)), rls=np.zeros((frames, 0)),
                               variance=np.zeros(0), requested_duration=float(duration),
                               achieved_duration=float(duration))


class _LiveDeadline:
    """The executor's ``Deadline`` interface over the session's live deadline."""

    def __init__(self, session: TaskSession) -> None:
        self._session = session

    @property
    def value(self) -> float:
        return float(self._session.deadline)

    def set(self, seconds: float) -> None:  # the runtime owns the deadline (cmd/deadline)
        raise RuntimeError("the runtime's deadline is moved with cmd/deadline")


class _LiveSpeed:
    """The executor's speed view (``SpeedView``) over the session's ``cmd/speed`` values.

    The forced class is the session's ``speed``; the joint-speed scale is its ``speed_scale``
    when the session keeps one (else 1: the robot node alone scales its limits).
    """

    def __init__(self, session: TaskSession) -> None:
        self._session = session

    @property
    def speed(self) -> str | None:
        return self._session.speed

    @property
    def speed_scale(self) -> float:
        return float(getattr(self._session, "speed_scale", 1.0))


class _LockstepPacer:
    """Blocks the executor until the runtime clock has reached the executor's task time."""

    def __init__(self, session: TaskSession, stop: threading.Event) -> None:
        self._session = session
        self._stop = stop
        self._origin: float | None = None

    def __call__(self, sim_time: float) -> None:
        if self._origin is None:
            self._origin = sim_time
        wanted = sim_time - self._origin
        last, patience = self._session.elapsed(), time.monotonic() + PACER_PATIENCE_S
        while self._session.elapsed() < wanted and not self._stop.is_set():
            now = self._session.elapsed()
            if now > last:
                last, patience = now, time.monotonic() + PACER_PATIENCE_S
            elif time.monotonic() > patience:  # no clock (no robot node): run unpaced
                return
            time.sleep(0.0005)


class _Stopped(Exception):
    pass


class ExecutionTaskRunner:
    """Runs ``cmd/start`` tasks with ``imfo_runtime.execution``'s executor.

    Args:
        reproducer: ``(ActionStep, duration) -> reproduction``; default :class:`StraightReproducer`
            (no latent model); the latent one is ``execution.LatentReproducer(model, demos)``.
        durations: a ``timing.DurationTable``; default the planner node's nominal table.
        source: what latent trajectories say they come from.
        executor_config: an ``execution.ExecutorConfig`` (None: its defaults).
    """

    def __init__(self, *, reproducer: Any | None = None, durations: Any | None = None,
                 source: str | None = None, executor_config: Any | None = None) -> None:

        self.reproducer = reproducer if reproducer is not None else StraightReproducer()
        self.durations = durations if durations is not None else nominal_duration_table()
        self.source = source or getattr(self.reproducer, "source", "imfo-latent")
        self.executor_config = executor_config
        self.events = 0

    async def run_task(self, request: StartTask, session: TaskSession) -> None:
        """Run the executor's task in a thread; publish, pace and mirror as it goes."""
        loop = asyncio.get_running_loop()
        stop = threading.Event()
        mirror_id = f"{session.task_id}-arm"
        last_state: list[dict[str, Any]] = []

        def deliver(event: Any) -> None:
            record = record_dict(event)
            if record.get("kind") == "jaco_state":
                last_state[:] = [record]
                self._mirror(session, mirror_id, record, stream=True)
                return
            if record.get("kind") == "latent":
                record.setdefault("source", self.source)
            self.events += 1
            session.emit(record)

        def work() -> None:
            # late import: keeps mujoco, scipy off this module's import path
            from imfo_runtime.execution import ExecutorConfig, TraySim, object_task, task_events

            task = object_task(request.object, task_id=session.task_id)
            events = task_events(task, reproducer=self.reproducer, durations=self.durations,
                                 sim=TraySim(), deadline=_LiveDeadline(session),  # type: ignore[arg-type]
                                 config=self.executor_config or ExecutorConfig(),
                                 pacer=_LockstepPacer(session, stop), speed=_LiveSpeed(session))
            try:
                for event in events:
                    if stop.is_set():
                        raise _Stopped
                    loop.call_soon_threadsafe(deliver, event)
            finally:
                events.close()

        try:
            await asyncio.to_thread(work)
        except _Stopped:
            return
        except asyncio.CancelledError:
            stop.set()
            raise
        await asyncio.sleep(0)  # let the last events queued by the worker go out first
        if last_state:  # end the mirror stream: the robot node reports one track_finished
            self._mirror(session, mirror_id, last_state[0], stream=False)

    @staticmethod
    def _mirror(session: TaskSession, track_id: str, record: dict[str, Any], *,
                stream: bool) -> None:
        """A one-frame track the robot node follows; stream updates replace it silently."""
        fingers = record.get("fingers") or [0.15]
        q = np.asarray(record["q"], dtype=np.float64)
        session.send_track(track_id=track_id, times=np.array([MIRROR_LEAD_S]), q=q[None, :],
                           fingers=np.array([float(np.mean(fingers))]), stream=stream)
