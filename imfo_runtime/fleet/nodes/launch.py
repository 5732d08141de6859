"""Start a fleet (planner + N robots) as processes or in one process, watch it, stop it.

Every member gets a free loopback port, listens on it and connects to all the others' (a full
mesh: a member restarted later dials the others itself). The launcher's own observer session
does the same and records, with their arrival wall time, the planner's events and plans and the
robots' progress. ``processes=True`` runs each member as ``python -m
imfo_runtime.fleet.nodes.robot_process`` / ``fleet_planner``; ``processes=False`` runs the same
classes in threads of this process, each on its own session (``kill`` then closes that session
abruptly, as a crash would).

Signing: the members and the observer share one secret and sign every put and status reply
with it; they take fleet messages only when signed with it. The secret is the ``secret_file``'s,
or ``secret``, or else a random one made here (32 bytes, hex); process members read it from a
file: ``secret_file`` itself, or one written 0600 into a private temporary folder (0700) that
:meth:`close` removes. ``unsigned=True`` runs without one (a one-line warning; anyone on the
bus can then forge fleet messages).
"""

from __future__ import annotations

import contextlib
import json
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imfo_runtime.errors import InputError
from imfo_runtime.fleet.nodes.messages import (
    FLEET_ID,
    FleetWire,
    fleet_bus,
    fleet_keys,
    unsigned_warning,
)
from imfo_runtime.fleet.nodes.planner_process import FleetPlanner
from imfo_runtime.fleet.nodes.robot_process import PLANTS, FleetRobot, executor_setup
from imfo_runtime.fleet.nodes.state import FleetTaskSpec
from imfo_runtime.runtime.bus import MIN_SECRET_BYTES, open_session, read_secret
from imfo_runtime.runtime.keys import DEFAULT_PREFIX
from imfo_runtime.runtime.split_launch import private_secret_file

__all__ = ["FleetLaunch", "free_ports", "launch_tray", "robot_names"]


def free_ports(count: int) -> list[int]:
    """``count`` distinct loopback TCP ports free right now."""
    sockets, ports = [], []
    try:
        while len(ports) < count:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.bind(("127.0.0.1", 0))
            sockets.append(sock)
            ports.append(sock.getsockname()[1])
    finally:
        for sock in sockets:
            sock.close()
    return ports


def robot_names(count: int) -> tuple[str, ...]:
    """``r0 .. r<count-1>`` (the fleet scene's arm names).

    Raises:
        InputError: ``count`` not a whole number in [1, 8].
    """
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 8:
        raise InputError(f"fleet: robots value {count!r} is not a whole number in [1, 8]")
    return tuple(f"r{k}" for k in range(count))


@dataclass
class _Member:
    name: str
    port: int
    process: subprocess.Popen | None = None
    thread: threading.Thread | None = None
    stop: threading.Event | None = None
    session: Any = None
    node: Any = None
    log: list[str] = field(default_factory=list)


class FleetLaunch:
    """A fleet on loopback (module docstring). Use as a context manager; :meth:`close` stops it.

    Args:
        spec: the task (its ``robots`` are the robot members).
        processes: one OS process per member (else threads of this process).
        prefix: key prefix.
        startup_timeout: the planner's wait for the robots (wall s).
        secret_file: the fleet's shared secret in a file (``--secret-file``; read here, and by
            every process member).
        secret: the secret itself (when no ``secret_file``); neither: a random one.
        unsigned: no secret at all (``secret`` and ``secret_file`` must then be None).
        base_port: the members listen on ``tcp/127.0.0.1:base_port + i`` (robots in order,
            then the planner, then the observer) instead of on free ports found at start.
        plant: the robots' plant (``robot_process.PLANTS``): ``"mujoco"`` (each robot steps
            its own MuJoCo world) or ``"timed"``.
        model: a trained IMFO model file for the MuJoCo robots' executor (None: the
            minimum-jerk posture reproduction, ``robot_process.executor_setup``).

    Raises:
        InputError: a bad ``secret_file`` (missing, fewer than 16 bytes) or ``secret``, a
            secret given with ``unsigned``, or a ``base_port`` whose range leaves 1024-65535.
    """

    def __init__(self, spec: FleetTaskSpec, *, processes: bool = True,
                 prefix: str = DEFAULT_PREFIX, startup_timeout: float = 15.0,
                 secret_file: Path | None = None, secret: bytes | None = None,
                 unsigned: bool = False, base_port: int | None = None,
                 plant: str = "timed", model: Path | None = None) -> None:
        if plant not in PLANTS:
            raise InputError(f"fleet: plant {plant!r} is not one of {', '.join(PLANTS)}")
        if model is not None and (plant != "mujoco" or not Path(model).is_file()):
            raise InputError(f"fleet: model {str(model)!r}: give an existing model file, with "
                             "plant 'mujoco' (the timed plant reproduces nothing)")
        self.plant = plant
        self.model = None if model is None else Path(model).absolute()
        if unsigned and (secret is not None or secret_file is not None):
            raise InputError("fleet: unsigned cannot go with a secret or --secret-file")
        if secret_file is not None:
            secret = read_secret(Path(secret_file))
        elif secret is not None and (not isinstance(secret, bytes)
                                     or len(secret.strip()) < MIN_SECRET_BYTES
                                     or secret != secret.strip()):
            what = f"{len(secret)} bytes" if isinstance(secret, bytes) else type(secret).__name__
            raise InputError(f"fleet: secret value of {what}: give bytes, at least "
                             f"{MIN_SECRET_BYTES}, without surrounding whitespace")
        elif not unsigned:
            secret = secrets.token_hex(32).encode()
        self.secret: bytes | None = secret
        self.secret_file: Path | None = (None if secret_file is None
                                         else Path(secret_file).absolute())
        self._secret_dir: Path | None = None
        self._cleanup: weakref.finalize | None = None
        self.spec = spec
        self.processes = processes
        self.prefix = prefix
        self.keys = fleet_keys(prefix=prefix, robots=spec.robots)
        self.startup_timeout = startup_timeout
        count = len(spec.robots) + 2
        if base_port is None:
            ports = free_ports(count)
        elif (isinstance(base_port, bool) or not isinstance(base_port, int)
              or not 1024 <= base_port <= 65535 - count + 1):
            raise InputError(f"fleet: base port {base_port!r}: need a whole number in "
                             f"[1024, {65535 - count + 1}] (this fleet listens on {count} "
                             "consecutive ports from it)")
        else:
            ports = list(range(base_port, base_port + count))
        names = list(spec.robots) + [FLEET_ID]
        self.members = {n: _Member(n, p) for n, p in zip(names, ports, strict=False)}
        self.observer_port = ports[-1]
        self.events: list[tuple[float, str, dict]] = []
        self._lock = threading.Condition()
        self._observer = None
        self._wire: FleetWire | None = None
        self._subs: list = []

    @property
    def signed(self) -> bool:
        """The fleet signs its messages (``unsigned`` not asked)."""
        return self.secret is not None

    @property
    def refused(self) -> int:
        """Fleet messages the launcher's observer dropped for a missing or wrong signature."""
        return 0 if self._wire is None else self._wire.refused

    @property
    def stale(self) -> int:
        """Signed fleet messages the launcher's observer dropped as replays."""
        return 0 if self._wire is None else self._wire.stale

    def _member_secret_file(self) -> Path | None:
        """The file process members read the secret from (written on first use)."""
        if self.secret is None:
            return None
        if self.secret_file is not None:
            return self.secret_file
        if self._secret_dir is None:
            folder = private_secret_file(self.secret, prefix="imfo-fleet-").parent
            self._secret_dir = folder
            self._cleanup = weakref.finalize(self, shutil.rmtree, str(folder), True)
        return self._secret_dir / "secret"

    # -- members ----------------------------------------------------------------------------
    def _peers(self, name: str) -> tuple[int, ...]:
        return tuple(m.port for m in self.members.values() if m.name != name) + (
            self.observer_port,)

    def _command(self, name: str) -> list[str]:
        member = self.members[name]
        peers = [a for p in self._peers(name) for a in ("--peer", str(p))]
        if name == FLEET_ID:
            spec = self.spec
            command = [sys.executable, "-m", "imfo_runtime.fleet.nodes.planner_process",
                       "--port", str(member.port), *peers, "--robots", ",".join(spec.robots),
                       "--deadline", repr(spec.deadline), "--time-scale", repr(spec.time_scale),
                       "--task-id", spec.task_id, "--objects", ",".join(spec.objects),
                       "--handover", repr(spec.handover), "--prefix", self.prefix,
                       "--startup-timeout", repr(self.startup_timeout),
                       "--layout", spec.layout] + (["--ordered"] if spec.ordered else [])
        else:
            command = [sys.executable, "-m", "imfo_runtime.fleet.nodes.robot_process", "--robot", name,
                       "--port", str(member.port), *peers, "--prefix", self.prefix,
                       "--plant", self.plant, "--robots", ",".join(self.spec.robots),
                       "--layout", self.spec.layout]
            if self.model is not None:
                command += ["--model", str(self.model)]
        secret_file = self._member_secret_file()
        return command + (["--unsigned"] if secret_file is None
                          else ["--secret-file", str(secret_file)])

    def start_member(self, name: str) -> None:
        """Start (or restart) member ``name`` (a robot, or ``fleet`` for the planner)."""
        member = self.members[name]
        if self.processes:
            member.process = subprocess.Popen(self._command(name), stdout=subprocess.PIPE,
                                              stderr=subprocess.STDOUT, text=True)
            threading.Thread(target=_drain, args=(member.process, member.log),
                             daemon=True).start()
            return
        member.stop = threading.Event()
        member.session = open_session(fleet_bus(member.port, self._peers(name)))
        if name == FLEET_ID:
            member.node = FleetPlanner(self.spec, member.session, prefix=self.prefix,
                                       startup_timeout=self.startup_timeout, secret=self.secret)
        else:
            member.node = FleetRobot(
                name, member.session, prefix=self.prefix, secret=self.secret, plant=self.plant,
                robots=self.spec.robots, layout=self.spec.layout,
                setup=executor_setup(self.model) if self.plant == "mujoco" else None)
        member.thread = threading.Thread(target=_guarded, args=(member,), daemon=True,
                                         name=f"fleet-{name}")
        member.thread.start()

    def kill(self, name: str, sig: int = signal.SIGKILL) -> float:
        """Kill member ``name`` (SIGKILL by default; in-process: its session closed under it).
        Returns the wall time of the kill."""
        member = self.members[name]
        when = time.time()
        if self.processes:
            if member.process is not None and member.process.poll() is None:
                member.process.send_signal(sig)
                member.process.wait(timeout=10)
        elif member.stop is not None:
            member.stop.set()
            with contextlib.suppress(Exception):
                member.session.close()
            member.thread.join(timeout=10)
        return when

    def start(self) -> FleetLaunch:
        """The observer, the robots, then the planner (a one-line warning when unsigned)."""
        if self.secret is None:
            print(unsigned_warning("imfo fleet"), file=sys.stderr, flush=True)
        self._observer = open_session(fleet_bus(self.observer_port,
                                                tuple(m.port for m in self.members.values())))
        self._wire = FleetWire(self._observer, self.secret, member="fleet_observer",
                               prefix=self.prefix, answer=False)
        for key in (self.keys.event, self.keys.plan, self.keys.progress_all):
            self._subs.append(self._observer.declare_subscriber(key, self._on_sample))
        for name in self.spec.robots:
            self.start_member(name)
        self.start_member(FLEET_ID)
        return self

    def _on_sample(self, sample) -> None:
        if not self._wire.admits(sample):
            return
        try:
            record = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if not isinstance(record, dict):
            return
        with self._lock:
            self.events.append((time.time(), str(sample.key_expr), record))
            self._lock.notify_all()

    def wait_for(self, match: Callable[[str, dict], bool], *, timeout: float,
                 after: int = 0) -> tuple[float, str, dict] | None:
        """The first recorded (wall, key, record) from index ``after`` on that ``match``es."""
        until = time.time() + timeout
        with self._lock:
            index = after
            while True:
                while index < len(self.events):
                    if match(self.events[index][1], self.events[index][2]):
                        return self.events[index]
                    index += 1
                left = until - time.time()
                if left <= 0:
                    return None
                self._lock.wait(min(left, 0.1))

    def wait_event(self, event: str, *, timeout: float, after: int = 0):
        """The first planner event named ``event`` (from index ``after``)."""
        return self.wait_for(lambda key, r: key == self.keys.event and r.get("event") == event,
                             timeout=timeout, after=after)

    def logs(self) -> dict[str, str]:
        """Each process member's output so far (empty in-process)."""
        return {n: "".join(m.log)[-2000:] for n, m in self.members.items()}

    def close(self) -> None:
        """Stop every member (SIGTERM, then SIGKILL after 5 s) and the observer."""
        for member in self.members.values():
            if self.processes and member.process is not None and member.process.poll() is None:
                member.process.send_signal(signal.SIGTERM)
            elif not self.processes and member.stop is not None:
                member.stop.set()
        for member in self.members.values():
            if member.process is not None:
                try:
                    member.process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    member.process.kill()
                    member.process.wait(timeout=5)
            if member.thread is not None:
                member.thread.join(timeout=5)
                with contextlib.suppress(Exception):
                    member.node.close()
                    member.session.close()
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        if self._observer is not None:
            with contextlib.suppress(Exception):
                self._observer.close()
            self._observer = None
        if self._cleanup is not None:
            self._cleanup()  # the generated secret's folder
            self._cleanup, self._secret_dir = None, None

    def __enter__(self) -> FleetLaunch:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def launch_tray(spec: FleetTaskSpec, *, kills: Sequence[tuple[float, str]] = (),
                processes: bool = True, secret_file: Path | None = None,
                unsigned: bool = False, timeout: float = 120.0,
                base_port: int | None = None, plant: str = "timed",
                model: Path | None = None) -> dict[str, Any]:
    """Start a fleet for ``spec``, kill members on schedule, wait for the tray, stop the fleet.

    Args:
        spec: the task (robots, deadline, time scale).
        kills: (tray time s, member) in order: the member is killed then (``"fleet"``, the
            planner, is restarted at once).
        processes, secret_file, unsigned, base_port, plant, model: as :class:`FleetLaunch`'s.
        timeout: wall seconds to wait for the tray (the task's start: at most 60 of them; 120
            on MuJoCo, whose robots build their worlds and warm their reproducers up first).

    Returns:
        The planner's ``task_finished`` detail plus ``robots``, ``processes``, ``kills`` (member
        and the tray time it was killed at) and the observer's ``observer_refused`` and
        ``observer_stale`` counts.

    Raises:
        InputError: the planner did not start the task, or the tray was not full in time.
    """
    done = []
    startup = 90.0 if plant == "mujoco" else 15.0
    wait = min(timeout, startup + 30.0 if plant == "mujoco" else 60.0)
    with FleetLaunch(spec, processes=processes, secret_file=secret_file,
                     unsigned=unsigned, base_port=base_port, plant=plant, model=model,
                     startup_timeout=startup) as launch:
        started = launch.wait_event("task_started", timeout=wait)
        if started is None:
            raise InputError(f"fleet: the planner did not start the task within {wait:g} s")
        start_wall = started[2]["detail"]["tray_start_wall"]
        for at, name in kills:
            time.sleep(max(0.0, start_wall + at / spec.time_scale - time.time()))
            wall = launch.kill(name)
            if name == FLEET_ID:
                launch.start_member(FLEET_ID)
            done.append({"member": name, "tray_time": (wall - start_wall) * spec.time_scale})
        finished = launch.wait_event("task_finished", timeout=timeout)
        if finished is None:
            raise InputError(f"fleet: the tray was not full within --timeout {timeout:g} s")
        observer = {"observer_refused": launch.refused, "observer_stale": launch.stale}
    result = dict(finished[2]["detail"])
    result.update(robots=list(spec.robots), processes=bool(processes), kills=done, **observer)
    return result


def _drain(process: subprocess.Popen, log: list[str]) -> None:
    for line in process.stdout:
        log.append(line)


def _guarded(member: _Member) -> None:
    try:
        member.node.run(member.stop)
    except Exception as exc:  # a killed session surfaces as a zenoh error in the thread
        if not member.stop.is_set():
            member.log.append(f"{type(exc).__name__}: {exc}\n")
