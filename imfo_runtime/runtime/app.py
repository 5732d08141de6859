"""Assembly of a runtime process: session, hub, command gate, nodes, clock, signals.

In a notebook or a test: ``async with Runtime(RuntimeConfig(...)) as rt: ...`` (or
``await rt.start()`` / ``await rt.stop()``). From the command line: :func:`run_runtime`, which
runs until SIGINT/SIGTERM or ``run_for`` simulated seconds, then stops a running task (its
``task_stopped`` event, with the signal's name as ``reason``, goes out while the session is
still open), cancels the node tasks, withdraws the liveliness tokens, closes the session and
returns 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from imfo_runtime.errors import InputError
from imfo_runtime.precision import enable_float64
from imfo_runtime.runtime.bus import (
    DEFAULT_ENDPOINT,
    MIN_SECRET_BYTES,
    BusConfig,
    open_session,
)
from imfo_runtime.runtime.clock import Clock
from imfo_runtime.runtime.commands import CommandGate
from imfo_runtime.runtime.heartbeat import run_heartbeats
from imfo_runtime.runtime.hub import Hub
from imfo_runtime.runtime.keys import (
    DEFAULT_PREFIX,
    DEFAULT_ROBOT_ID,
    NODE_NAMES,
    KeySpace,
    make_key_space,
)
from imfo_runtime.runtime.nodes import BasePose, Node, build_nodes, parse_node_list
from imfo_runtime.runtime.planner_node import PlanFunction
from imfo_runtime.runtime.realtime import CONTROL_PRIORITY, check_priority
from imfo_runtime.runtime.tasks import TaskRunner

__all__ = ["Runtime", "RuntimeConfig", "check_signing", "resolve_bus", "run_runtime"]

STOP_GRACE_S = 0.5
FLUSH_S = 0.05  # lets Zenoh's TX task send the last events before the session closes


@dataclass(frozen=True)
class RuntimeConfig:
    """Everything one runtime process needs.

    Attributes:
        nodes: which nodes run here (any of robot, planner, executor).
        prefix, robot_id: the key space (``<prefix>/<robot_id>/...``).
        listen: endpoints to listen on; None: ``tcp/127.0.0.1:7447``, or an ephemeral loopback
            port when ``connect`` is given, or the config file's when one is given.
        connect: endpoints of other runtime processes to connect to.
        zenoh_config: a Zenoh JSON5 file passed through (router mode, TLS, access control).
        clock: ``"realtime"`` paces simulated time to the wall clock; ``"fast"`` does not.
        rate_hz: the robot's control (and state publishing) rate.
        run_for: stop after this many simulated seconds (None: until stopped).
        runner, runner_info: the executor's task runner and its description (None: built-in).
        plan, plan_info: the planner's decision function and its description (None: timing's).
        secret: the shared secret of this runtime's processes (``--secret-file``, >= 16
            bytes): every put is signed, and internal traffic from the other processes is
            accepted only when signed with it and fresh. None: unsigned (nodes in this process
            still take each other's messages in-process only) — refused for a process running
            only some of the nodes unless ``unsigned`` is set.
        unsigned: run some of the nodes here without a secret (``--unsigned``): their internal
            traffic crosses the bus unsigned and the other processes' is taken unsigned, so any
            peer could forge or replay it; asked for explicitly, never the default.
        shared_memory: turn Zenoh's shared-memory transport on (off by default; see
            ``BusConfig``).
        allow_remote: listen where other machines can connect (``--allow-remote``); without it
            such an endpoint, from ``listen`` or ``zenoh_config``, is refused.
        base: the robot's base pose in the shared world frame (``--base X,Y,YAW``), reported
            by ``status/robot``; None: at the origin.
        plant: the robot node's plant: ``"mujoco"`` (its world with the objects, which an
            executor of this process runs its tasks in) or ``"kinematic"`` (no physics, for
            speed; states say ``plant: "kinematic"``).
        control_priority: the ``SCHED_FIFO`` priority (1..99) of the robot's real-time control
            thread, taken where the OS allows it, else time-shared (``runtime/realtime.py``;
            ``status/robot`` says which); None: time-shared.
        observers: started on the session once it opens, before any node publishes
            (``--record``, ``--foxglove``): each is called with ``(session, keys)`` and returns
            an object whose ``close()`` is called before the session closes.
    """

    nodes: tuple[str, ...] = NODE_NAMES
    prefix: str = DEFAULT_PREFIX
    robot_id: str = DEFAULT_ROBOT_ID
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    clock: Literal["realtime", "fast"] = "realtime"
    rate_hz: float = 100.0
    run_for: float | None = None
    runner: TaskRunner | None = None
    runner_info: Mapping[str, Any] | None = None
    plan: PlanFunction | None = None
    plan_info: Mapping[str, Any] | None = None
    secret: bytes | None = None
    unsigned: bool = False
    shared_memory: bool = False
    allow_remote: bool = False
    base: BasePose | None = None
    plant: str = "mujoco"
    control_priority: int | None = CONTROL_PRIORITY
    observers: tuple[Callable[[Any, KeySpace], Any], ...] = ()


def check_signing(config: RuntimeConfig, *, nodes: tuple[str, ...]) -> None:
    """Refuse an unsigned process that runs only some of the nodes, unless ``unsigned`` is set
    (the library's own rule: ``imfo runtime`` checks the same before it loads anything).

    Args:
        config: the runtime configuration.
        nodes: the nodes of this process (checked names).

    Raises:
        InputError: a subset of the nodes with neither a secret nor ``unsigned``, both given,
            or a secret shorter than ``MIN_SECRET_BYTES``.
    """
    if config.secret is not None and config.unsigned:
        raise InputError("RuntimeConfig: secret and unsigned=True cannot go together: give one "
                         "of them")
    if config.secret is not None and len(config.secret) < MIN_SECRET_BYTES:
        raise InputError(f"RuntimeConfig secret: {len(config.secret)} bytes; give at least "
                         f"{MIN_SECRET_BYTES}")
    if set(nodes) != set(NODE_NAMES) and config.secret is None and not config.unsigned:
        raise InputError(
            f"RuntimeConfig nodes {','.join(nodes)!r}: nodes in separate processes sign their "
            "internal traffic; give secret= (the same for every process, >= "
            f"{MIN_SECRET_BYTES} bytes) or unsigned=True to accept unsigned traffic (any peer "
            "could then forge it)")


def resolve_bus(config: RuntimeConfig) -> BusConfig:
    """The bus settings of a runtime process (see :class:`RuntimeConfig` for the defaults)."""
    listen = config.listen
    if listen is None and config.zenoh_config is None:
        listen = ("tcp/127.0.0.1:0",) if config.connect else (DEFAULT_ENDPOINT,)
    connect = tuple(config.connect) if config.connect or config.zenoh_config is None else None
    return BusConfig(listen=listen, connect=connect, config_file=config.zenoh_config,
                     shared_memory=config.shared_memory, allow_remote=config.allow_remote)


class Runtime:
    """A running set of nodes in this process's event loop."""

    def __init__(self, config: RuntimeConfig) -> None:
        self.config = config
        self.keys = make_key_space(prefix=config.prefix, robot_id=config.robot_id)
        self.node_names = parse_node_list(config.nodes)
        check_signing(config, nodes=self.node_names)
        check_priority(config.control_priority, field="RuntimeConfig control_priority")
        if config.run_for is not None and not config.run_for > 0:
            raise InputError(f"run_for {config.run_for!r} s must be > 0")
        self.clock = Clock(mode=config.clock, rate_hz=config.rate_hz, end=config.run_for)
        self.session: Any = None
        self.hub: Hub | None = None
        self.gate: CommandGate | None = None
        self.nodes: list[Node] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._stop = asyncio.Event()
        self.stop_reason = "runtime stopped"
        self.failure: BaseException | None = None
        self._observing: list[Any] = []

    async def start(self) -> Runtime:
        """Open the session, build the nodes, declare tokens and queryables, start the tasks.

        Raises:
            BusError: the session could not open (e.g. the port is taken; one-line message).
        """
        loop = asyncio.get_running_loop()
        self.session = open_session(resolve_bus(self.config))
        try:
            for observer in self.config.observers:
                self._observing.append(observer(self.session, self.keys))
            self.hub = Hub(session=self.session, keys=self.keys, clock=self.clock,
                           nodes_in_process=self.node_names, secret=self.config.secret)
            self.gate = CommandGate(hub=self.hub, gate_node="+".join(self.node_names))
            self.nodes = build_nodes(names=self.node_names, hub=self.hub, gate=self.gate, loop=loop,
                                     runner=self.config.runner, runner_info=self.config.runner_info,
                                     plan=self.config.plan, plan_info=self.config.plan_info,
                                     base=self.config.base, plant=self.config.plant,
                                     control_priority=self.config.control_priority)
            self.gate.start()
            for node in self.nodes:
                self.hub.declare_status(node.name, node.status_detail)
                self.hub.declare_liveliness(node.name)
            if "robot" not in self.node_names:
                self.clock.start()
            for node in self.nodes:
                self._tasks.append(loop.create_task(self._guard(node), name=f"imfo-{node.name}"))
            self._tasks.append(loop.create_task(run_heartbeats(self.hub, nodes=self.node_names),
                                                name="imfo-heartbeat"))
            if self.config.run_for is not None:
                self._tasks.append(loop.create_task(self._stop_after(self.config.run_for)))
        except BaseException:
            self._close_bus()
            raise
        return self

    async def _guard(self, node: Node) -> None:
        try:
            await node.run()
        except asyncio.CancelledError:
            raise
        except BaseException as exc:  # a node crash ends the runtime with a message, not a hang
            self.failure = exc
            self._stop.set()

    async def _stop_after(self, sim_seconds: float) -> None:
        # Unpaced, simulated time runs far ahead of wall time: check once per event-loop turn
        # (each control step yields), not per 5 ms of wall time, or a loaded machine overshoots.
        poll = 0.0 if self.config.clock == "fast" else 0.005
        while not self.clock.at_end:  # the clock stops at run_for (Clock.end)
            await asyncio.sleep(poll)
        self.request_stop(reason=f"--for {sim_seconds:g} s reached")

    def request_stop(self, *, reason: str | None = None) -> None:
        """Ask :meth:`wait` to return (safe from a signal handler); ``reason`` is what a
        stopped task's ``task_stopped`` event says (e.g. ``"SIGTERM"``)."""
        if reason is not None and not self._stop.is_set():
            self.stop_reason = reason
        self._stop.set()

    @property
    def remote_producers(self) -> tuple[str, ...]:
        """Nodes this process takes internal traffic from that run elsewhere."""
        wanted = {"executor": ("robot", "planner"), "planner": ("executor",)}
        needed = {name for node in self.node_names for name in wanted.get(node, ())}
        return tuple(name for name in ("robot", "planner", "executor")
                     if name in needed and name not in self.node_names)

    async def wait(self) -> None:
        """Wait until stopped, ``run_for`` is reached, or a node fails."""
        await self._stop.wait()

    async def stop(self) -> None:
        """Stop a running task (``task_stopped`` with :attr:`stop_reason`), cancel the node
        tasks, withdraw liveliness, undeclare everything, close the session."""
        self._stop.set()
        if self.session is not None:
            # The executor first: its task ends as stopped, before the robot ends the motion.
            sent = self.hub.outbox.sent_reliable if self.hub is not None else 0
            for node in sorted(self.nodes, key=lambda n: n.name != "executor"):
                shutdown = getattr(node, "shutdown", None)
                if shutdown is not None:
                    with contextlib.suppress(Exception):
                        await asyncio.wait_for(shutdown(reason=self.stop_reason), STOP_GRACE_S)
            if self.hub is not None:
                # the last events leave from the outbox's thread: wait for them, then give
                # Zenoh's TX task a moment before the session closes
                if self.hub.outbox.unsent_reliable():
                    await asyncio.to_thread(self.hub.flush, timeout=STOP_GRACE_S)
                if self.hub.outbox.sent_reliable > sent:
                    await asyncio.sleep(FLUSH_S)
        for task in self._tasks:
            task.cancel()
        if self._tasks:
            await asyncio.wait(self._tasks, timeout=STOP_GRACE_S)
        self._tasks.clear()
        self._close_bus()

    def _close_bus(self) -> None:
        if self.gate is not None:
            self.gate.close()
        if self.hub is not None:
            self.hub.close()
        while self._observing:  # after the publishers went: they have seen everything
            self._observing.pop().close()
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()
        self.session = None

    async def __aenter__(self) -> Runtime:
        return await self.start()

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()


def run_runtime(config: RuntimeConfig, *, announce: Callable[[str], None] | None = None) -> int:
    """Run a runtime process until SIGINT/SIGTERM or ``run_for``; return the exit status.

    Args:
        config: the runtime configuration.
        announce: receives one line once the runtime is up (default: stderr).

    Returns:
        0 after a clean stop; 1 when a node failed.

    Raises:
        BusError: the session could not open (e.g. the port is taken).
    """
    enable_float64()  # before any JAX array: the model's GPLVMs need float64
    say = announce or (lambda line: print(line, file=sys.stderr, flush=True))

    async def main() -> int:
        runtime = Runtime(config)
        loop = asyncio.get_running_loop()
        await runtime.start()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(signum, lambda s=signum: runtime.request_stop(
                reason=signal.Signals(s).name))
        bus = resolve_bus(config)
        say(f"imfo runtime: {','.join(runtime.node_names)} up on "
            f"{','.join(bus.listen or ('(config file)',))} as {runtime.keys.base} "
            f"({config.clock}, {config.rate_hz:g} Hz"
            + (f", base x {config.base.x:g} m y {config.base.y:g} m yaw {config.base.yaw:.4g} rad"
               if config.base is not None and "robot" in runtime.node_names else "") + ")")
        if runtime.remote_producers and config.secret is None:
            say(f"imfo runtime: warning: messages from the {','.join(runtime.remote_producers)} "
                "node(s) in other processes are accepted unsigned: any peer could forge them; "
                "give every process the same --secret-file (or use access control)")
        try:
            await runtime.wait()
        finally:
            await runtime.stop()
            for signum in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(signum)
        if runtime.failure is not None:
            failure = runtime.failure
            print(f"imfo runtime: a node failed: {type(failure).__name__}: {failure}".splitlines()[0],
                  file=sys.stderr)
            return 1
        return 0

    return asyncio.run(main())
