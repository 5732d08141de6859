"""Fault injection against the runtime (issue 26): malformed payloads, bursts, replays, kills and
slow readers, against the single-process runtime, the split runtime (robot, planner and executor
in three processes, signed) and the fleet; a JSON report and a short table of faults tried,
survived and messages lost.

Every fault runs against a live target with an independent Zenoh session of this process (the
*observer*) that counts the 100 Hz ``jaco/state`` stream: ``lost`` is the states missing from
its sequence while the fault ran, ``max_gap_ms`` the largest silence it saw. What "survived"
means per fault:

- ``none`` (a baseline row, not counted as a fault): the same window as the slow reader's with
  nothing injected — what the machine's load alone does to the stream and the control loop;
- ``malformed``: every payload of the corpus answered on ``error``, the stream without a gap over
  50 ms, the target still answering ``status``;
- ``burst``: 10k valid ``cmd/speed`` in 1 s (``--quick``: 2k): the target alive, the last speed in
  force, no control step late by more than 5 ms (``max_lateness_ms``: the robot's own clock,
  the largest lateness of the simulated seconds the burst spanned, from ``status/robot``'s
  ``lateness_by_second``);
- ``replay``: 100 recorded messages (states, events, decisions; signed ones with their
  signatures) put again: the target alive and no task disturbed. Refusing replays (freshness
  counters) is another part of issue 26: ``refused`` says what the target dropped;
- ``slow_reader``: a subscriber process whose callback blocks ``--pause`` s (default 60; quick:
  2): the observer's stream without a gap over 50 ms, nothing lost, 0 late control steps;
- ``kill_*`` (split runtime): SIGKILL of the robot / planner / executor process mid-task: the task
  failed within 0.5 s (robot, planner) and the arm at rest within 1 s (planner, executor);
- fleet: ``malformed`` and ``replay`` on its assignment / progress keys, ``slow_reader``,
  ``kill_robot`` (SIGKILL of the second robot process): the tray still completes.

    python bench/faults.py [--quick] [--targets single,split,fleet] [--pause 60]
                           [--faults none,malformed,burst,replay,slow_reader,kill]
                           [--json-out FILE]

Prints one JSON object, then the table. ``--quick`` (used by ``tests/bench/test_bench_faults.py``)
runs a short corpus against the single-process runtime only unless ``--targets`` says more.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from imfo_runtime.atomic import atomic_write_text  # noqa: E402
from imfo_runtime.fleet.nodes.launch import free_ports  # noqa: E402
from imfo_runtime.runtime.keys import KeySpace  # noqa: E402

KEYS = KeySpace()
IMFO = [sys.executable, "-c", "from imfo_runtime.cli import main; main()"]
MAX_GAP_S = 0.050
MAX_LATENESS_S = 0.005
TARGETS = ("single", "split", "fleet")


def malformed_corpus(*, quick: bool) -> list[tuple[str, bytes]]:
    """(verb, payload) pairs every one of which the runtime must refuse with one error."""
    huge = b'{"schema_version": 1, "reason": "' + b"x" * (3 * 1024 * 1024) + b'"}'
    corpus = [
        ("start", b"not json"), ("start", b'{"schema_version":2,"schema_version":1}'),
        ("stop", b'{"schema_version":2,"schema_version":1}'),
        ("speed", b'{"schema_version": 1, "speed_scale": 1e-320}'),
        ("speed", b'{"schema_version": 1, "speed_scale": NaN}'),
        ("speed", b'{"schema_version": 1, "speed_scale": 4.5}'),
        ("speed", b'{"schema_version": 1, "speed": "warp"}'),
        ("deadline", b'{"schema_version": 1, "deadline": -1}'),
        ("goto", b'{"schema_version": 1, "q": [0, 0, 0, 0, 0, 0]}'),
        ("goto", b'{"schema_version": 1, "q": [1, 2, 3]}'),
        ("track", b'{"schema_version": 1, "track_id": "t", "times": [0, 0], "q": []}'),
        ("start", b'{"schema_version": 1, "object": "teapot"}'),
        ("start", b'{"schema_version": 1, "unknown_field": 1}'),
        ("start", b"[]"), ("start", b""), ("nonsense", b'{"schema_version": 1}'),
        ("stop", huge),
    ]
    return corpus[:8] if quick else corpus


class Observer:
    """An independent session counting states (arrival, seq, sim time) and keeping raw samples.

    It keeps three numbers per state and only the newest state's body (``last_state``), and
    freezes what the process holds at its start out of Python's garbage collector: a body kept
    per state made the collector's full passes stall this process 45-110 ms, 17 and 32 s into
    a 60 s window, which the stream figures read as the runtime's gaps (measured with the
    collector off: 12-15 ms, ``--targets single --pause 60`` on a quiet machine, issue 26).
    """

    def __init__(self, connect: str) -> None:
        from imfo_runtime.runtime.bus import BusConfig, open_session

        gc.freeze()
        self.session = open_session(BusConfig(listen=(), connect=(connect,)))
        self.lock = threading.Lock()
        self.states: list[tuple[float, int, float]] = []
        self.last_state: dict | None = None
        self.errors: list[dict] = []
        self.events: list[dict] = []
        self.raw: list[tuple[str, bytes, bytes | None]] = []
        self._subs = [self.session.declare_subscriber("imfo/**", self._on_sample)]

    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        attachment = None if sample.attachment is None else sample.attachment.to_bytes()
        try:
            body = json.loads(payload)
        except ValueError:
            body = None
        with self.lock:
            if len(self.raw) < 5000 and "/cmd/" not in key:
                self.raw.append((key, payload, attachment))
            if not isinstance(body, dict):
                return
            if key.endswith("/jaco/state"):
                self.states.append((time.monotonic(), int(body.get("seq", -1)),
                                    float(body.get("sim_time", float("nan")))))
                self.last_state = body
            elif key.endswith("/error"):
                self.errors.append(body)
            elif key.endswith("/task/event") or key.endswith("/fleet/event"):
                self.events.append(body)

    def mark(self) -> tuple[int, int, int]:
        with self.lock:
            return len(self.states), len(self.errors), len(self.events)

    def stream_since(self, mark: tuple[int, int, int]) -> dict[str, Any]:
        """Lost states and the largest gap since ``mark``."""
        with self.lock:
            window = self.states[mark[0]:]
            prior = max((row[1] for row in self.states[:mark[0]]), default=None)
        if len(window) < 2:
            return {"states": len(window), "lost": None, "max_gap_ms": None}
        # a state at or below the newest seq seen is a replay or duplicate, not the stream
        newest, stream = (-1 if prior is None else prior), []
        for row in window:
            if row[1] > newest:
                stream.append(row)
                newest = row[1]
        window = stream
        if len(window) < 2:
            return {"states": len(window), "lost": None, "max_gap_ms": None}
        seqs = [s for _, s, _ in window]
        gaps = [b - a for (a, _, _), (b, _, _) in zip(window, window[1:], strict=False)]
        lost = sum(max(0, b - a - 1) for a, b in zip(seqs, seqs[1:], strict=False))
        lost += 0 if prior is None else max(0, seqs[0] - prior - 1)
        worst = max(range(len(gaps)), key=gaps.__getitem__)
        # when in the window the worst gap began tells a fault's own effect from its end's
        return {"states": len(window), "lost": lost, "max_gap_ms": round(1000 * gaps[worst], 1),
                "max_gap_at_s": round(window[worst][0] - window[0][0], 2),
                "gaps_over_limit": sum(1 for gap in gaps if gap > MAX_GAP_S)}

    def events_since(self, mark: tuple[int, int, int], name: str) -> list[dict]:
        with self.lock:
            return [e for e in self.events[mark[2]:] if e.get("event") == name]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def _put(session: Any, key: str, payload: bytes, attachment: bytes | None = None) -> None:
    import zenoh

    session.put(key, payload, encoding="application/json", attachment=attachment,
                congestion_control=zenoh.CongestionControl.BLOCK)


def _wait(predicate: Callable[[], bool], timeout: float) -> bool:
    ends = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > ends:
            return False
        time.sleep(0.01)
    return True


def _status(connect: str, node: str) -> dict[str, Any] | None:
    from imfo_runtime.runtime.client import Client

    with Client(connect=connect) as client:
        # a fresh client meets the split runtime's other processes a moment after it connects
        for report in client.status(timeout_s=2.0, nodes=(node,)):
            if report.node == node:
                return {"detail": report.detail, "errors": report.errors,
                        "dropped": report.dropped}
    return None


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MUJOCO_GL", "egl")
    return env


# --- faults against a runtime (single or split) ----------------------------------------------

def fault_malformed(observer: Observer, connect: str, *, quick: bool) -> dict[str, Any]:
    corpus = malformed_corpus(quick=quick)
    mark = observer.mark()
    for verb, payload in corpus:
        _put(observer.session, f"{KEYS.base}/cmd/{verb}", payload)  # unknown verbs too
        time.sleep(0.02)
    answered = _wait(lambda: observer.mark()[1] - mark[1] >= len(corpus), 10.0)
    stream = observer.stream_since(mark)
    alive = _status(connect, "robot") is not None
    return {"fault": "malformed", "tried": len(corpus),
            "answered": observer.mark()[1] - mark[1],
            "survived": bool(answered and alive and stream["max_gap_ms"] is not None
                             and stream["max_gap_ms"] <= 1000 * MAX_GAP_S), **stream}


def fault_burst(observer: Observer, connect: str, *, quick: bool) -> dict[str, Any]:
    import zenoh

    count = 2_000 if quick else 10_000
    before = _status(connect, "robot")
    mark = observer.mark()
    publisher = observer.session.declare_publisher(
        KEYS.command("speed"), encoding="application/json",
        congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
    started = time.monotonic()
    for index in range(count):
        scale = 0.77 if index == count - 1 else 0.5 + 0.01 * (index % 50)
        publisher.put(f'{{"schema_version": 1, "speed_scale": {scale}}}')
        if index % 100 == 99:
            time.sleep(max(0.0, started + (index + 1) / count - time.monotonic()))
    publisher.undeclare()
    took = time.monotonic() - started
    final = None
    if _wait(lambda: (_status(connect, "robot") or {}).get("detail", {}).get("speed_scale") == 0.77,
             10.0):
        final = _status(connect, "robot")
    _put(observer.session, KEYS.command("speed"), b'{"schema_version": 1, "speed_scale": 1.0}')
    stream = observer.stream_since(mark)
    late = lateness = None
    with observer.lock:
        sims = [sim for _, _, sim in observer.states[mark[0]:]]
    if before and final and sims:
        late = final["detail"]["late_steps"] - before["detail"]["late_steps"]
        seconds = [row[1] for row in final["detail"]["lateness_by_second"]
                   if int(sims[0]) <= row[0] <= int(sims[-1])]
        lateness = max(seconds) if seconds else None
    return {"fault": "burst", "tried": count, "sent_in_s": round(took, 3),
            "late_steps": late,
            "max_lateness_ms": None if lateness is None else round(1000 * lateness, 1),
            "survived": bool(final is not None and lateness is not None
                             and lateness <= MAX_LATENESS_S), **stream}


def fault_replay(observer: Observer, connect: str, *, quick: bool) -> dict[str, Any]:
    with observer.lock:
        recorded = [r for r in observer.raw if r[0].endswith(("/jaco/state", "/task/event",
                                                               "/planner/decision"))][:100]
    before = _status(connect, "executor")
    mark = observer.mark()
    for key, payload, attachment in recorded:
        _put(observer.session, key, payload, attachment)
        time.sleep(0.005)
    time.sleep(0.5)
    after = _status(connect, "executor")
    stream = observer.stream_since(mark)
    refused = None
    if before and after:
        refused = after["detail"].get("refused_internal", 0) - before["detail"].get(
            "refused_internal", 0)
    disturbed = observer.events_since(mark, "task_failed") + observer.events_since(
        mark, "robot_restarted")
    return {"fault": "replay", "tried": len(recorded), "refused": refused,
            "signed": sum(1 for r in recorded if r[2] is not None),
            "disturbed": sorted({e.get("event", "?") for e in disturbed}) or None,
            "survived": bool(after is not None and not disturbed), **stream}


def fault_slow_reader(observer: Observer, connect: str, *, pause: float) -> dict[str, Any]:
    before = _status(connect, "robot")
    reader = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "_slow_reader",
                               connect, "imfo/**", str(pause)], stdout=subprocess.PIPE,
                              env=_env(), text=True)
    assert reader.stdout is not None
    ready = reader.stdout.readline().strip() == "ready"
    paused = ready and reader.stdout.readline().strip() == "paused"
    mark = observer.mark()
    time.sleep(pause)
    # the window runs on past the pause: the reader's backlog drains when it resumes
    try:
        reader.wait(timeout=30)
    except subprocess.TimeoutExpired:
        reader.kill()
        reader.wait()
    time.sleep(1.0)
    stream = observer.stream_since(mark)
    after = _status(connect, "robot")
    late = None if not (before and after) else (after["detail"]["late_steps"]
                                                - before["detail"]["late_steps"])
    return {"fault": "slow_reader", "tried": 1, "pause_s": pause, "late_steps": late,
            "survived": bool(paused and late == 0 and stream["lost"] == 0
                             and stream["max_gap_ms"] is not None
                             and stream["max_gap_ms"] <= 1000 * MAX_GAP_S), **stream}


def fault_none(observer: Observer, connect: str, *, pause: float) -> dict[str, Any]:
    """The same window with no fault: what the machine's load alone does to the stream."""
    before = _status(connect, "robot")
    mark = observer.mark()
    time.sleep(pause)
    stream = observer.stream_since(mark)
    after = _status(connect, "robot")
    late = None if not (before and after) else (after["detail"]["late_steps"]
                                                - before["detail"]["late_steps"])
    return {"fault": "none", "tried": 0, "pause_s": pause, "late_steps": late,
            "survived": bool(late == 0 and stream["lost"] == 0
                             and stream["max_gap_ms"] is not None
                             and stream["max_gap_ms"] <= 1000 * MAX_GAP_S), **stream}


RUNTIME_FAULTS = ("none", "malformed", "burst", "replay", "slow_reader")
"""The faults run against a live runtime (single or split), in this order; ``kill`` (split
only) restarts the split runtime once per victim."""
FAULTS = (*RUNTIME_FAULTS, "kill")


def runtime_faults(connect: str, *, quick: bool, pause: float,
                   faults: tuple[str, ...] = RUNTIME_FAULTS) -> list[dict[str, Any]]:
    observer = Observer(connect)
    runs: dict[str, Callable[[], dict[str, Any]]] = {
        "none": lambda: fault_none(observer, connect, pause=pause),
        "malformed": lambda: fault_malformed(observer, connect, quick=quick),
        "burst": lambda: fault_burst(observer, connect, quick=quick),
        "replay": lambda: fault_replay(observer, connect, quick=quick),
        "slow_reader": lambda: fault_slow_reader(observer, connect, pause=pause)}
    try:
        _wait(lambda: len(observer.states) > 100, 30.0)
        results = [runs[name]() for name in RUNTIME_FAULTS if name in faults]
    finally:
        observer.close()
    return results


def run_single(*, quick: bool, pause: float,
               faults: tuple[str, ...] = FAULTS) -> list[dict[str, Any]]:
    """The faults against one runtime process (robot, planner and executor), apart from this one.

    Apart, because an observer in the runtime's own process (its GIL, zenoh's threads) made
    late steps of its own: 60 s with no fault at load ~2-3, 12 late steps and a 135.6 ms gap
    with the runtime in this process, 0 late steps with it in its own (``--targets single
    --pause 60``, issue 26).
    """
    endpoint = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    process = subprocess.Popen([*IMFO, "runtime", "--listen", endpoint],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env(),
                               text=True)
    try:
        assert process.stderr is not None
        line = process.stderr.readline()
        if "up on" not in line:
            raise RuntimeError(f"the runtime process did not start: {line.strip()}")
        threading.Thread(target=process.stderr.read, daemon=True).start()
        rows = runtime_faults(endpoint, quick=quick, pause=pause, faults=faults)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return [{"target": "single", **row} for row in rows]


class Split:
    """The runtime's three nodes in three signed processes on loopback."""

    def __init__(self, secret_file: Path) -> None:
        self.secret_file = secret_file
        names = ("robot", "planner", "executor")
        self.ports = dict(zip(names, free_ports(len(names)), strict=True))  # distinct
        self.processes: dict[str, subprocess.Popen] = {}

    def endpoint(self, name: str) -> str:
        return f"tcp/127.0.0.1:{self.ports[name]}"

    def start(self, name: str) -> None:
        args = [*IMFO, "runtime", "--nodes", name, "--listen", self.endpoint(name),
                "--secret-file", str(self.secret_file)]
        for other in ("robot", "planner", "executor"):
            if other != name:
                args += ["--connect", self.endpoint(other)]
        process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   env=_env(), text=True)
        assert process.stderr is not None
        # A peer's "joined" line may come before the process's own "up on" line.
        seen = []
        for line in iter(process.stderr.readline, ""):
            seen.append(line.strip())
            if "up on" in line:
                break
        else:
            raise RuntimeError(f"{name} process did not start: {' | '.join(seen[-3:])}")
        threading.Thread(target=process.stderr.read, daemon=True).start()
        self.processes[name] = process

    def start_all(self) -> None:
        for name in ("robot", "planner", "executor"):
            self.start(name)

    def kill(self, name: str) -> float:
        self.processes[name].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        self.processes[name].wait()
        return killed

    def close(self) -> None:
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in self.processes.values():
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _start_task(observer: Observer, connect: str, task_id: str) -> bool:
    from imfo_runtime.runtime.client import Client

    with Client(connect=connect) as client:
        if not _wait(lambda: set(client.alive_nodes(timeout_s=0.5)) >= {"robot", "planner",
                                                                          "executor"}, 60.0):
            return False
        time.sleep(0.5)
        if not client.send("start", {"object": "cup_1", "deadline": 25, "task_id": task_id}).ok:
            return False
    return _wait(lambda: bool(observer.last_state and observer.last_state.get("tracking")), 60.0)


def _at_rest(observer: Observer) -> bool:
    with observer.lock:
        last = observer.last_state
    return bool(last) and not last.get("tracking") and max(abs(v) for v in last["qd"]) < 1e-2


def fault_kill(split: Split, victim: str) -> dict[str, Any]:
    """SIGKILL ``victim`` mid-task in a fresh split runtime."""
    split.start_all()
    connect = split.endpoint("robot") if victim != "robot" else split.endpoint("executor")
    observer = Observer(connect)
    record: dict[str, Any] = {"fault": f"kill_{victim}", "tried": 1}
    try:
        if not _start_task(observer, connect, f"k-{victim}"):
            return {**record, "survived": False, "error": "no task in motion"}
        time.sleep(0.5)
        mark = observer.mark()
        killed = split.kill(victim)
        if victim in ("robot", "planner"):
            failed = _wait(lambda: bool(observer.events_since(mark, "task_failed")), 5.0)
            record["task_failed_after_s"] = (round(time.monotonic() - killed, 3) if failed
                                             else None)
        if victim in ("planner", "executor"):
            rest = _wait(lambda: _at_rest(observer), 5.0)
            record["at_rest_after_s"] = round(time.monotonic() - killed, 3) if rest else None
        record["survived"] = bool(
            (record.get("task_failed_after_s") is not None or victim == "executor")
            and (record.get("task_failed_after_s") or 0.0) <= 0.5
            and (victim == "robot" or (record.get("at_rest_after_s") is not None
                                       and record["at_rest_after_s"] <= 1.0)))
        record.update(observer.stream_since(mark) if victim != "robot" else {})
    finally:
        observer.close()
        split.close()
        split.processes.clear()
    return record


def run_split(*, quick: bool, pause: float,
              faults: tuple[str, ...] = FAULTS) -> list[dict[str, Any]]:
    """The faults against the split runtime, then one kill of each process (fresh each time)."""
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        secret = Path(tmp) / "secret"
        secret.write_text(os.urandom(24).hex())
        if set(faults) & set(RUNTIME_FAULTS):
            split = Split(secret)
            try:
                split.start_all()
                rows = runtime_faults(split.endpoint("robot"), quick=quick, pause=pause,
                                      faults=faults)
            finally:
                split.close()
                split.processes.clear()
        for victim in ("robot", "planner", "executor") if "kill" in faults else ():
            rows.append(fault_kill(Split(secret), victim))
    return [{"target": "split", **row} for row in rows]


# --- the fleet -------------------------------------------------------------------------------

def run_fleet(*, quick: bool, pause: float,
              faults: tuple[str, ...] = FAULTS) -> list[dict[str, Any]]:
    """Faults against a fleet of two robot processes filling a tray (each a fresh tray)."""
    from imfo_runtime.fleet.nodes.launch import FleetLaunch, robot_names
    from imfo_runtime.fleet.nodes.state import FleetTaskSpec

    rows: list[dict[str, Any]] = []
    wanted = {"malformed": "malformed", "replay": "replay", "slow_reader": "slow_reader",
              "kill": "kill_robot"}
    for fault in [row for name, row in wanted.items() if name in faults]:
        spec = FleetTaskSpec.build(deadline=45.0, robots=robot_names(2), time_scale=5.0)
        first, second = spec.robots[0], spec.robots[1]
        record: dict[str, Any] = {"target": "fleet", "fault": fault}
        with FleetLaunch(spec, processes=True) as launch:
            started = launch.wait_event("task_started", timeout=60.0)
            if started is None:
                rows.append({**record, "tried": 0, "survived": False, "error": "no tray"})
                continue
            observer = Observer(f"tcp/127.0.0.1:{launch.members[spec.robots[0]].port}")
            refused_before = launch.refused
            try:
                time.sleep(3.0)  # mid-tray, with fleet traffic recorded for the replay
                if fault == "malformed":
                    corpus = [(launch.keys.assignment(first), b"not json"),
                              (launch.keys.assignment(second), b'{"a":1,"a":2}'),
                              (launch.keys.progress(first), b"[]"),
                              (launch.keys.progress(second), b'{"schema_version": 99}')]
                    for key, payload in corpus:
                        _put(observer.session, key, payload)
                    record["tried"] = len(corpus)
                elif fault == "replay":
                    with observer.lock:
                        recorded = [r for r in observer.raw if "/fleet/" in r[0]][:100]
                    for key, payload, attachment in recorded:
                        _put(observer.session, key, payload, attachment)
                        time.sleep(0.005)
                    record["tried"] = len(recorded)
                elif fault == "slow_reader":
                    reader = subprocess.Popen(
                        [sys.executable, str(Path(__file__).resolve()), "_slow_reader",
                         f"tcp/127.0.0.1:{launch.members[spec.robots[0]].port}", "imfo/**",
                         str(pause)], stdout=subprocess.DEVNULL, env=_env())
                    record["tried"] = 1
                else:
                    launch.kill(second)
                    record["tried"] = 1
                finished = launch.wait_event("task_finished",
                                             timeout=4.0 * spec.deadline / spec.time_scale + 30.0)
                if fault == "slow_reader":
                    reader.kill()
                    reader.wait()
                placed = (finished[2]["detail"]["placed"] if finished else [])
                record.update(survived=bool(finished) and set(placed) == set(spec.objects),
                              refused=launch.refused - refused_before, lost=None,
                              max_gap_ms=None)
            finally:
                observer.close()
        rows.append(record)
    return rows


# --- report ----------------------------------------------------------------------------------

def table(rows: list[dict[str, Any]]) -> str:
    """The faults tried, survived and messages lost, one line each."""
    lines = [f"{'target':<8} {'fault':<13} {'tried':>6} {'survived':>9} {'lost':>6} "
             f"{'max gap ms':>11}  notes"]
    for row in rows:
        notes = ", ".join(f"{k} {row[k]}" for k in ("late_steps", "max_gap_at_s",
                                                    "gaps_over_limit", "max_lateness_ms", "refused",
                                                    "disturbed",
                                                    "task_failed_after_s", "at_rest_after_s",
                                                    "error") if row.get(k) is not None)
        lines.append(f"{row['target']:<8} {row['fault']:<13} {row.get('tried', 0):>6} "
                     f"{'yes' if row.get('survived') else 'NO':>9} "
                     f"{'-' if row.get('lost') is None else row['lost']:>6} "
                     f"{'-' if row.get('max_gap_ms') is None else row['max_gap_ms']:>11}  {notes}")
    faults = [row for row in rows if row["fault"] != "none"]
    survived = sum(1 for row in faults if row.get("survived"))
    lines.append(f"{survived} of {len(faults)} faults survived (rows 'none': no fault, the "
                 "load's own effect)")
    return "\n".join(lines)


def slow_reader_main(endpoint: str, key_expr: str, pause: float) -> None:
    """A subscriber whose callback blocks ``pause`` s at its first sample (the slow reader)."""
    from imfo_runtime.runtime.bus import BusConfig, open_session

    session = open_session(BusConfig(listen=(), connect=(endpoint,)))
    first = threading.Event()

    def on_sample(sample: Any) -> None:
        if not first.is_set():
            first.set()
            print("paused", flush=True)
            time.sleep(pause)

    subscriber = session.declare_subscriber(key_expr, on_sample)
    print("ready", flush=True)
    first.wait()
    time.sleep(pause + 0.5)
    subscriber.undeclare()
    session.close()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["_slow_reader"]:
        slow_reader_main(argv[1], argv[2], float(argv[3]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="a short corpus, 2 s slow reader, single-process target only")
    parser.add_argument("--targets", default=None, help="comma list of single,split,fleet")
    parser.add_argument("--faults", default=None,
                        help=f"comma list of {','.join(FAULTS)} (default: all)")
    parser.add_argument("--pause", type=float, default=None, help="slow reader pause (s)")
    parser.add_argument("--json-out", type=Path, default=None)
    args = parser.parse_args(argv)
    targets = (args.targets or ("single" if args.quick else ",".join(TARGETS))).split(",")
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:
        print(f"bench/faults.py: --targets {unknown[0]!r}: give some of {','.join(TARGETS)}",
              file=sys.stderr)
        return 2
    faults = tuple((args.faults or ",".join(FAULTS)).split(","))
    unknown = [f for f in faults if f not in FAULTS]
    if unknown:
        print(f"bench/faults.py: --faults {unknown[0]!r}: give some of {','.join(FAULTS)}",
              file=sys.stderr)
        return 2
    pause = args.pause if args.pause is not None else (2.0 if args.quick else 60.0)
    if not pause > 0:
        print(f"bench/faults.py: --pause {pause!r}: give seconds > 0", file=sys.stderr)
        return 2
    runners = {"single": run_single, "split": run_split, "fleet": run_fleet}
    rows: list[dict[str, Any]] = []
    for target in targets:
        rows += runners[target](quick=args.quick, pause=pause, faults=faults)
    tried = [row for row in rows if row["fault"] != "none"]
    report = {"quick": args.quick, "pause_s": pause, "faults": rows,
              "survived": sum(1 for row in tried if row.get("survived")), "tried": len(tried)}
    text = json.dumps(report, indent=2)
    print(text)
    print(table(rows))
    if args.json_out is not None:
        atomic_write_text(args.json_out, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
