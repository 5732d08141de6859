"""The robot node: steps the robot's MuJoCo world at the control rate and publishes its state every
step (arm, fingers and the pose of each movable object of its scene).

The world (``runtime/plant.py``: arm, fingers, table, tray, objects) is the robot's only one. An
executor of the same process running a task borrows it (``runtime/world_lease.py``): while it
holds the world it steps it (the grasp, the carried cup) and this node publishes what it did;
motion commands are refused then. With ``--clock fast`` this node's clock waits for the world
(the runtime's time *is* the world's); in real time it keeps its pace and publishes the world as
the executor left it (frozen while the executor plans).

With no motion commanded the arm holds its pose (and the state still streams). ``cmd/goto`` and
``cmd/track`` give motions; ``cmd/stop`` holds where the target is; ``cmd/speed`` scales the
joint speed limit (never above it). Every target goes through :func:`motion.limit_target`.
The robot's base pose (``base``, part of the runtime's configuration) is reported by
``status/robot`` with the grip site in the world frame; states keep the robot's own frame.
Motion events (``track_*``) echo the ``command_id`` of the command that began the motion, which
is how the executor node matches them to the track it waits on.

Dead-man (``runtime/deadman.py``): with the executor in another process, the node watches its
liveliness token and its heartbeats (:meth:`RobotNode.note_executor_heartbeat`); when
the token goes or the heartbeats stop for more than 200 ms, the running motion ends
(``track_stopped``) and the arm brakes to rest within its speed and acceleration limits
(``deadman_hold`` event, then ``track_finished`` of ``deadman-hold``).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import os
import sys
import threading
import time
from typing import Any

import numpy as np

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.base_pose import BasePose
from imfo_runtime.runtime.commands import CommandGate
from imfo_runtime.runtime.deadman import (
    DEADMAN_TIMEOUT_S,
    ExecutorPresence,
    braking_path,
    heartbeat_seen,
    hold_due,
    silence,
    token_changed,
)
from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.messages import (
    Command,
    GoTo,
    JacoState,
    PlaceObject,
    SetSpeed,
    StopTask,
    Track,
)
from imfo_runtime.runtime.motion import Motion, goto_motion, limit_target, sample_motion
from imfo_runtime.runtime.plant import make_plant
from imfo_runtime.runtime.realtime import (
    CONTROL_PRIORITY,
    REALTIME_BEHIND_S,
    SchedulingPolicy,
    check_priority,
    leave_realtime_priority,
    take_realtime_priority,
)
from imfo_runtime.runtime.world_lease import WorldLease

__all__ = ["RobotNode"]

_FINISH_TOLERANCE = 1e-9
HOLD_TRACK_ID = "deadman-hold"
"""The ``track_id`` of the braking motion a dead-man hold runs (``track_finished`` at rest)."""
MAX_COMMANDS_PER_STEP = 8
"""Commands the control loop acts on between two steps; the rest wait for the next turn."""
LATENESS_SECONDS_KEPT = 30
CONTROL_SWITCH_INTERVAL_S = 0.001
"""The GIL switch interval a process with a robot node runs at (see :meth:`RobotNode.run`)."""
CONTROL_MIN_BLOCK_S = 50e-6
"""The real-time control thread blocks at least this long a step, even when behind."""
CONTROL_JOIN_S = 1.0
"""How long a stopping runtime waits for the control thread to end its step."""
# Zenoh sends on its own TX thread. Right after a state's put, the loop's next control step
# would compete with that thread for the CPU on a loaded machine (measured on 2 busy cores:
# p50 state latency 0.4 ms with a yield, 3.1 ms without, for 1 ms of work after each put).
_yield_cpu = getattr(os, "sched_yield", lambda: None)


class RobotNode:
    """Steps the simulated JACO and publishes ``jaco/state`` at the control rate.

    Args:
        hub: the process hub (its clock's rate is the control rate).
        gate: the process command gate.
        loop: the running event loop.
        base: where the arm's base stands in the world (None: at the origin).
        plant: ``"mujoco"`` (the world with its objects) or ``"kinematic"`` (no physics, for
            speed; states say so).
        control_priority: the real-time control thread's ``SCHED_FIFO`` priority (1..99;
            ``runtime/realtime.py``); None: time-shared.
    """

    name = "robot"
    verbs = ("stop", "speed", "goto", "track", "object")

    def __init__(self, *, hub: Hub, gate: CommandGate, loop: asyncio.AbstractEventLoop,
                 base: BasePose | None = None, plant: str = "mujoco",
                 control_priority: int | None = CONTROL_PRIORITY) -> None:

        self.hub = hub
        self.control_priority = check_priority(control_priority)
        self.scheduling = SchedulingPolicy("SCHED_OTHER", 0)
        """The control thread's scheduling once it runs (unpaced: the event loop's, default)."""
        self.control_thread_id: int | None = None
        """The control thread's native id (None: not started, or unpaced on the event loop)."""
        # The real-time loop steps in its own thread; the loop's callbacks (lending the world,
        # the dead-man's feeds, shutdown) change the same motion and target: one at a time.
        self._lock = threading.RLock()
        self.base = base if base is not None else BasePose()
        self.plant = make_plant(plant, rate_hz=hub.clock.rate_hz)
        self.world = WorldLease(self.plant)
        """The robot's world as lent to an executor of this process (``runtime/world_lease``)."""
        self._lease_origin = (0.0, 0.0)  # (clock, world) times when the world was lent
        self._world_moved: asyncio.Event | None = None
        self._loop = loop
        self._gate = gate
        self.commands = gate.add_route(node=self.name, verbs=self.verbs, loop=loop, check=self.check,
                                       polled=True)
        reading = self.plant.reading()
        self.target = reading.q.copy()
        self.finger_target = float(np.mean(reading.fingers))
        self.motion: Motion | None = None
        self._motion_command_id: str | None = None
        self._stream_origin: float | None = None
        self.speed_scale = 1.0
        self.steps = 0
        self.late_steps = 0
        self.commands_applied = 0
        self.max_lateness = 0.0
        """Largest delay (s) of a step's start behind its simulated due time, realtime clock:
        the loop's own measure of how late it runs (reset it to measure a window)."""
        self._lateness_by_second: collections.deque[list[float]] = collections.deque(
            maxlen=LATENESS_SECONDS_KEPT)
        self._goto_count = 0
        self.hub.publisher("state")
        self.hub.publisher("event")  # declared here: the control thread declares nothing
        # Dead-man: an executor in another process that dies or falls silent mid-motion must
        # not leave the arm moving (runtime/deadman.py). Fed by its liveliness token and by its
        # heartbeats (signed and fresh when the runtime has a secret: runtime/heartbeat.py).
        self.presence = ExecutorPresence()
        self._executor_remote = "executor" not in hub.nodes_in_process
        self._held = False
        self.holds = 0
        hub.watch_presence("executor", on_change=self._executor_token, loop=loop)
        if self._executor_remote:
            def on_heartbeat(message: Any) -> None:
                # the key carries every node's beats; the header's node says whose
                if getattr(message, "node", None) == "executor":
                    loop.call_soon_threadsafe(self.note_executor_heartbeat)

            hub.receive_internal("heartbeat", on_heartbeat, producer="executor")

    def _executor_token(self, present: bool) -> None:
        with self._lock:
            self.presence = token_changed(self.presence, present=present, now=time.monotonic())
            self._check_deadman()

    def note_executor_heartbeat(self) -> None:
        """The executor's heartbeat arrived (call on the loop): from the first one on, only
        heartbeats keep it alive, and more than ``DEADMAN_TIMEOUT_S`` without one holds the arm."""
        with self._lock:
            self.presence = heartbeat_seen(self.presence, now=time.monotonic())
            self._held = False

    def _check_deadman(self) -> None:
        if not self._executor_remote:
            return
        now = time.monotonic()
        if not hold_due(self.presence, now=now):
            self._held = False
            return
        if self._held:
            return
        self._held = True
        quiet = silence(self.presence, now=now)
        reason = ("dead-man: the executor node's liveliness dropped" if self.presence.token_lost
                  else f"dead-man: no executor heartbeat for {quiet:.3f} s "
                       f"(> {DEADMAN_TIMEOUT_S:g} s)")
        self._hold(reason)

    def _hold(self, reason: str) -> None:
        """End the running motion and brake the arm to rest within its limits."""
        motion = self.motion
        if motion is None or motion.track_id == HOLD_TRACK_ID:
            return
        self._end_motion("track_stopped", detail={"reason": reason})
        plant = self.plant
        path = braking_path(q=self.target, qd=plant.step_velocity,
                            accel_limit=plant.accel_limit, lower=plant.lower, upper=plant.upper,
                            period=plant.period)
        self.motion = Motion(track_id=HOLD_TRACK_ID, start=self.hub.clock.sim_time,
                             times=path.times, q=path.q, fingers=None)
        self._motion_command_id = None
        self.holds += 1
        self.hub.publish_event(node=self.name, event="deadman_hold", detail={
            "reason": reason, "track_id": motion.track_id, "at_rest_after": float(path.times[-1])})

    def check(self, command: Command) -> None:
        """Refuse joint targets outside the limits (runs on Zenoh's thread, before queueing)."""
        if isinstance(command, (StopTask, SetSpeed)):
            return  # nothing to check against this robot (the decoder checked the values)
        # late import: keeps mujoco, scipy off this module's import path
        from imfo_runtime.robot.jaco import check_arm_configuration

        if isinstance(command, GoTo):
            check_arm_configuration(np.asarray(command.q), field="cmd/goto q")
            if command.fingers is not None:
                self._check_fingers(np.asarray([command.fingers]), "cmd/goto fingers")
        elif isinstance(command, Track):
            check_arm_configuration(np.asarray(command.q), field="cmd/track q")
            if command.fingers:
                self._check_fingers(np.asarray(command.fingers), "cmd/track fingers")
        elif isinstance(command, PlaceObject) and command.object not in self.plant.object_qpos:
            raise InputError(f"cmd/object object: {command.object!r} is not in this robot's "
                             f"world (plant {self.plant.kind!r} has "
                             f"{sorted(self.plant.object_qpos) or 'no objects'})")
        # values first, then whether the arm is free: a bad command is told what is wrong
        holder = self.world.holder
        if holder is not None and isinstance(command, (GoTo, Track, PlaceObject)):
            verb = {GoTo: "goto", Track: "track", PlaceObject: "object"}[type(command)]
            raise InputError(f"cmd/{verb}: task {holder!r} is running the arm in the robot's "
                             "world; send cmd/stop first")

    def _check_fingers(self, values: np.ndarray, field: str) -> None:
        low, high = self.plant.finger_lower, self.plant.finger_upper
        bad = (values < low) | (values > high)
        if np.any(bad):
            index = int(np.argmax(bad))
            raise InputError(f"{field}: value {values[index]:.6g} at index {index} is outside "
                             f"[{low:.6g}, {high:.6g}] rad")

    async def run(self) -> None:
        """Control loop: commands, one limited servo step, pace, publish; forever.

        Real time: in its own thread (:meth:`_paced_loop`) at ``SCHED_FIFO`` priority where the
        OS allows it, so neither this process's event loop nor the other processes of the
        machine delay a step. Unpaced (``fast``): on the event loop, waiting for a lent world.
        """
        # Python hands the GIL to a waiting thread only every switch interval (5 ms by
        # default): with Zenoh's threads decoding a command burst, each wake-up of this loop
        # can wait that long for it, several times a step. 1 ms bounds each wait (split
        # runtime, 6 bursts of 10k cmd/speed each beside one job: 17 late steps at 5 ms, 3 at
        # 1 ms); the cost is more GIL hand-offs, process-wide.
        sys.setswitchinterval(min(sys.getswitchinterval(), CONTROL_SWITCH_INTERVAL_S))
        # The collector's full passes walk every tracked object, and the process's start-up
        # (MuJoCo, the model, JAX, imports) leaves ~160k of them: one pass took 150 ms here,
        # holding the GIL the control thread needs. Frozen, they are never walked again
        # (collected objects made since are; the frozen ones live as long as the process).
        gc.freeze()
        try:
            if self.hub.clock.mode == "realtime":
                await self._run_control_thread()
            else:
                await self._run_unpaced()
        finally:
            gc.unfreeze()  # a test process that ran this runtime collects its objects again

    async def _run_unpaced(self) -> None:
        clock = self.hub.clock
        clock.start()
        self._publish_state()
        while True:
            if clock.at_end:  # nothing left to simulate (Clock.end): no step, no physics
                await clock.pace()
                continue
            with self._lock:
                self._check_deadman()
                self._drain_commands()
            if self.world.holder is not None:
                await self._wait_for_world()
            with self._lock:
                self._control_step()
            clock.tick()
            await clock.pace()
            with self._lock:
                self._publish_state()

    async def _run_control_thread(self) -> None:
        """Run :meth:`_paced_loop` in its own thread until cancelled (it is stopped and joined
        then) or it fails (its error is raised here: the runtime stops with it)."""
        loop = asyncio.get_running_loop()
        ended: asyncio.Future[None] = loop.create_future()
        stop = threading.Event()

        def settle(error: BaseException | None) -> None:
            if ended.done():
                return
            if error is None:
                ended.set_result(None)
            else:
                ended.set_exception(error)

        def body() -> None:
            error: BaseException | None = None
            try:
                self._paced_loop(stop)
            except BaseException as exc:  # handed to the loop: a crash stops the runtime
                error = exc
            with contextlib.suppress(RuntimeError):  # the loop closed first
                loop.call_soon_threadsafe(settle, error)

        thread = threading.Thread(target=body, name=f"imfo-{self.name}-control", daemon=True)
        thread.start()
        try:
            await ended
        finally:
            stop.set()
            thread.join(timeout=CONTROL_JOIN_S)

    def _paced_loop(self, stop: threading.Event) -> None:
        """The real-time control loop, on its own thread until ``stop`` is set.

        The thread asks ``SCHED_FIFO`` for itself first (``runtime/realtime.py``; refused:
        time-shared, said once on the log and in ``status/robot``). It creates no thread (they
        would inherit its policy) and blocks every period, even when behind.
        """
        clock = self.hub.clock
        self.control_thread_id = threading.get_native_id()
        self.scheduling = take_realtime_priority(self.control_priority)
        if self.scheduling.refused is not None:
            self.hub.log(f"robot control loop runs time-shared: {self.scheduling.refused}")
        fifo = self.scheduling.policy == "SCHED_FIFO"
        period = clock.state.period
        clock.start()
        with self._lock:
            self._publish_state()
        while not stop.is_set():
            if clock.at_end:  # nothing left to simulate (Clock.end): no step, wait to be stopped
                if clock.block_until_due(stop.wait, at_least=CONTROL_MIN_BLOCK_S):
                    return
                continue
            with self._lock:
                self._check_deadman()
                self._drain_commands()
                self._control_step()
            clock.tick()
            behind = clock.wall_elapsed() - clock.sim_time
            if behind > period:
                self.late_steps += 1
            if fifo and behind > REALTIME_BEHIND_S:
                self.scheduling = leave_realtime_priority(
                    f"left SCHED_FIFO {behind:.2f} s behind its clock (a step's work outlasts "
                    "its period: run back to back at FIFO it would starve its core)")
                self.hub.log(f"robot control loop runs time-shared: {self.scheduling.refused}")
                fifo = False
            if clock.block_until_due(stop.wait, at_least=CONTROL_MIN_BLOCK_S):
                return
            self._note_lateness(clock.wall_elapsed() - clock.sim_time, clock.sim_time)
            with self._lock:
                self._publish_state()
            if not fifo and clock.wall_elapsed() < clock.sim_time + 0.5 * period:
                # On time: let Zenoh's TX thread send the state before the next step's work
                # (never when behind: the yield could hand the CPU to another process; a FIFO
                # thread's yield would only go to another FIFO thread).
                _yield_cpu()

    def lend_world(self, task_id: str) -> Any:
        """Lend the world to ``task_id``'s executor (on the loop): a running motion ends
        (``track_stopped``), and from now on the executor steps the world.

        Returns:
            The world (``execution.sim.TraySim``).

        Raises:
            InputError: a kinematic plant (no world) or the world is lent already.
        """
        with self._lock:
            world = self.world.acquire(task_id)
            self._end_motion("track_stopped", detail={"reason": f"task {task_id} took the arm"})
            self._lease_origin = (self.hub.clock.sim_time, float(world.time))
            self._world_moved = asyncio.Event()
            self.hub.publish_event(node=self.name, event="world_lent", task_id=task_id,
                                   detail={"world_time": float(world.time)})
        return world

    def world_stepped(self) -> None:
        """The executor took a new snapshot (call from its thread): wake a waiting loop."""
        self.world.take_snapshot()
        moved = self._world_moved
        if moved is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                self._loop.call_soon_threadsafe(moved.set)

    def return_world(self, task_id: str) -> None:
        """Take the world back from ``task_id`` (on the loop): the arm holds where it was left."""
        with self._lock:
            if self.world.holder != task_id:
                return
            self.world.release(task_id)
            self.target = self.plant.command_q
            self.finger_target = self.plant.command_fingers
            moved, self._world_moved = self._world_moved, None
            if moved is not None:
                moved.set()
            snapshot = self.world.snapshot
            self.hub.publish_event(node=self.name, event="world_returned", task_id=task_id,
                                   detail={"world_time": None if snapshot is None else snapshot.time})

    def world_lead(self) -> float:
        """How far (s) the lent world's latest snapshot is ahead of the runtime clock, both
        counted from the lending (any thread; 0 when the world is not lent)."""
        snapshot = self.world.snapshot
        if snapshot is None or self.world.holder is None:
            return 0.0
        clock0, world0 = self._lease_origin
        return (snapshot.time - world0) - (self.hub.clock.sim_time - clock0)

    async def _wait_for_world(self) -> None:
        """Fast clock: tick only once the world has run through the next period (the executor's
        pacer waits only while the world leads by more than that, so they never both wait)."""
        due = self.hub.clock.state.period - 1e-9
        while self.world.holder is not None and self.world_lead() < due:
            moved = self._world_moved
            if moved is None:
                return
            moved.clear()
            if self.world_lead() >= due or self.world.holder is None:
                return
            await moved.wait()

    def _note_lateness(self, lateness: float, sim_time: float) -> None:
        self.max_lateness = max(self.max_lateness, lateness)
        second = int(sim_time)
        recent = self._lateness_by_second
        if recent and recent[-1][0] == second:
            recent[-1][1] = max(recent[-1][1], lateness)
        else:
            recent.append([second, lateness])

    def _drain_commands(self) -> None:
        # Between steps, a bounded batch: a flood waits in the (bounded, latest-wins) queue
        # instead of delaying the next step. In the robot's own process cmd/speed comes from a
        # one-slot ring instead (commands.command_subscriptions): its newest enters the queue now.
        self._gate.poll_latest()
        batch = self.commands.take(MAX_COMMANDS_PER_STEP)
        for command in batch:
            self.apply(command)
        self.commands_applied += len(batch)

    def apply(self, command: Command) -> None:
        """Act on one checked command."""
        now = self.hub.clock.sim_time
        if isinstance(command, StopTask):
            self._end_motion("track_stopped", detail={"reason": command.reason})
        elif isinstance(command, SetSpeed):
            self.speed_scale = float(command.speed_scale)
        elif isinstance(command, GoTo):
            self._goto_count += 1
            motion = goto_motion(
                track_id=command.command_id or f"goto-{self._goto_count}", start=now,
                q_from=self.target, q_to=np.asarray(command.q),
                duration=command.duration, speed_limit=self._speed_limit(),
                fingers=command.fingers)
            self._begin(motion, command_id=command.command_id)
        elif isinstance(command, PlaceObject):
            self._place_object(command)
        elif isinstance(command, Track):
            fingers = np.asarray(command.fingers, dtype=np.float64) if command.fingers else None
            motion = Motion(track_id=command.track_id, start=now,
                            times=np.asarray(command.times, dtype=np.float64),
                            q=np.asarray(command.q, dtype=np.float64), fingers=fingers,
                            stream=command.stream)
            self._begin(motion, command_id=command.command_id)

    def _place_object(self, command: PlaceObject) -> None:
        if self.world.holder is not None:  # lent between the check and now
            self.hub.report_error(node=self.name, key=self.hub.keys.command("object"),
                                  error=f"cmd/object: task {self.world.holder!r} is running "
                                        "the arm in the robot's world; send cmd/stop first",
                                  command_id=command.command_id)
            return
        world = self.plant.world
        if world is None:  # refused by check(); a kinematic plant has no objects
            return
        before = world.object_position(command.object)
        world.place_object(command.object, x=command.x, y=command.y)
        self.hub.publish_event(node=self.name, event="object_placed", target=command.object,
                               detail={"from": before.tolist(), "to": [command.x, command.y],
                                       "command_id": command.command_id})

    def _speed_limit(self) -> np.ndarray:
        return self.plant.speed_limit * self.speed_scale

    def _begin(self, motion: Motion, *, command_id: str | None) -> None:
        current = self.motion
        if current is not None and current.track_id == motion.track_id and current.stream:
            # A stream update: same id, no events; the stream's first start is kept for the end.
            if self._stream_origin is None:
                self._stream_origin = current.start
            self.motion = motion
            self._motion_command_id = command_id
            return
        self._end_motion("track_replaced", detail={"by": motion.track_id})
        self.motion = motion
        self._motion_command_id = command_id
        self.hub.publish_event(node=self.name, event="track_started",
                               detail={"track_id": motion.track_id, "command_id": command_id,
                                       "frames": len(motion.times), "duration": motion.duration})

    def _end_motion(self, event: str, *, detail: dict[str, Any]) -> None:
        motion = self.motion
        if motion is None:
            return
        self.motion = None
        started = motion.start if self._stream_origin is None else self._stream_origin
        self._stream_origin = None
        reading = self.plant.reading()
        self.hub.publish_event(node=self.name, event=event, detail={
            "track_id": motion.track_id,
            "command_id": self._motion_command_id,
            "started": started,
            "elapsed": self.hub.clock.sim_time - started,
            "final_error": float(np.max(np.abs(reading.q - motion.q[-1]))),
            **detail,
        })

    async def shutdown(self, *, reason: str) -> None:
        """End a running motion with ``track_stopped`` (``reason``) before the runtime closes."""
        with self._lock:
            self._end_motion("track_stopped", detail={"reason": reason})

    def _control_step(self) -> None:
        plant = self.plant
        if self.world.holder is not None:
            # The executor steps the world now; this node only publishes it.
            self.steps += 1
            return
        desired = self.target
        finished = False
        if self.motion is not None:
            sample = sample_motion(self.motion, self.hub.clock.sim_time)
            desired = sample.q
            if sample.fingers is not None:
                self.finger_target = float(np.clip(sample.fingers, plant.finger_lower, plant.finger_upper))
            finished = sample.finished
        limited = limit_target(self.target, desired, dt=plant.period, lower=plant.lower,
                               upper=plant.upper, speed_limit=self._speed_limit())
        plant.step(self.target, limited.q, self.finger_target)
        self.target = limited.q
        self.steps += 1
        if finished and np.max(np.abs(self.target - desired)) <= _FINISH_TOLERANCE:
            self._end_motion("track_finished", detail={})

    def _publish_state(self) -> None:
        snapshot = self.world.snapshot
        if self.world.holder is not None and snapshot is not None:
            self.hub.publish("state", JacoState(
                **self.hub.header("state", node=self.name),
                q=tuple(snapshot.q.tolist()), qd=tuple(snapshot.qd.tolist()),
                q_target=tuple(snapshot.q_target.tolist()),
                fingers=tuple(snapshot.fingers.tolist()),
                grip_pos=tuple(snapshot.grip_pos.tolist()), tracking=True,
                track_id=self.world.holder, speed_scale=self.speed_scale,
                objects=snapshot.objects or None, plant=self.plant.kind))
            return
        reading = self.plant.reading()
        motion = self.motion
        message = JacoState(
            **self.hub.header("state", node=self.name),
            q=tuple(reading.q.tolist()),
            qd=tuple(reading.qd.tolist()),
            q_target=tuple(self.target.tolist()),
            fingers=tuple(reading.fingers.tolist()),
            grip_pos=tuple(reading.grip_pos.tolist()),
            tracking=motion is not None,
            track_id=None if motion is None else motion.track_id,
            speed_scale=self.speed_scale,
            objects=self.object_poses(),
            plant=self.plant.kind,
        )
        self.hub.publish("state", message)

    def object_poses(self) -> dict[str, tuple[float, ...]] | None:
        """Each movable object's pose in the plant now.

        Returns:
            name -> (x, y, z, qw, qx, qy, qz) in the plant's frame (the robot's own, like
            ``grip_pos``); None when the plant has no movable objects.
        """
        return self.plant.object_poses() or None

    def status_detail(self) -> dict[str, Any]:
        """Status and model info for ``status/robot``."""
        motion = self.motion  # one read: the control thread may end it meanwhile
        return {
            "steps": self.steps,
            "late_steps": self.late_steps,
            "deadman_holds": self.holds,
            "max_lateness_s": self.max_lateness,
            # [simulated second, largest step lateness in it (s)], the last few seconds: how
            # late the loop ran during a window, seen from another process
            "lateness_by_second": [list(row) for row in self._lateness_by_second],
            "commands_applied": self.commands_applied,
            # where the loop runs and how the OS schedules it (runtime/realtime.py)
            "control_loop": {"thread": "event loop" if self.control_thread_id is None else "own",
                             "thread_id": self.control_thread_id, **self.scheduling.as_dict()},
            "tracking": motion is not None,
            "track_id": None if motion is None else motion.track_id,
            "q_target": self.target.tolist(),
            "speed_scale": self.speed_scale,
            "robot_id": self.hub.keys.robot_id,
            "base": self.base.as_dict(),
            "grip_pos_world": self.base.to_world(self.plant.reading().grip_pos).tolist(),
            "plant": self.plant.info(),
            "world": {"lent_to": self.world.holder, "leases": self.world.leases},
        }
