"""`imfo listen` follows the runtime's liveliness: a SIGKILLed runtime is reported, and
``--exit-on-drop`` ends the listener with status 3."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import threading
import time
from typing import IO

from _fixtures_runtime import free_port, runtime_cli, subprocess_env

from imfo_runtime.runtime.listen import EXIT_RUNTIME_GONE, LivelinessChange, format_liveliness

NODES = ("executor", "planner", "robot")


def test_liveliness_lines_name_the_node_pretty_and_as_json():
    gone = LivelinessChange(key="imfo/jaco1/alive/robot", alive=False, wall_time=12.5)
    assert format_liveliness(gone, as_json=False) == (
        "imfo/jaco1/alive/robot  liveliness DROPPED  node robot is gone "
        "(runtime stopped or its process died)")
    assert json.loads(format_liveliness(gone, as_json=True)) == {
        "key": "imfo/jaco1/alive/robot", "received": 12.5, "liveliness": "dropped"}
    back = LivelinessChange(key="imfo/jaco1/alive/planner", alive=True, wall_time=13.0)
    assert format_liveliness(back, as_json=False).endswith("liveliness alive  node planner is back")
    assert json.loads(format_liveliness(back, as_json=True))["liveliness"] == "alive"


class _Lines:
    """The lines of a subprocess stream, read on a thread so a test can wait with a timeout."""

    def __init__(self, stream: IO[str]) -> None:
        self.seen: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream: IO[str]) -> None:
        for line in stream:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)  # end of stream

    def all(self, *, timeout: float) -> list[str]:
        """Every line up to the end of the stream."""
        self.wait_for(lambda lines: lines and lines[-1] is None, timeout=timeout, what="the end")
        return self.seen[:-1]

    def wait_for(self, predicate, *, timeout: float, what: str) -> list[str]:
        ends = time.monotonic() + timeout
        while not predicate(self.seen):
            try:
                self.seen.append(self._queue.get(timeout=max(0.0, ends - time.monotonic())))
            except queue.Empty:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}; "
                                     f"lines so far: {self.seen}") from None
        return self.seen


def _listener(endpoint: str, *args: str) -> tuple[subprocess.Popen, _Lines, _Lines]:
    process = subprocess.Popen(runtime_cli("listen", "imfo/jaco1/task/event", "--connect", endpoint,
                                           *args),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=subprocess_env())
    return process, _Lines(process.stdout), _Lines(process.stderr)


def _alive_lines(lines: list[str]) -> set[str]:
    return {line.split()[2].rsplit("/", 1)[-1] for line in lines
            if line.startswith("imfo listen: imfo/jaco1/alive/") and line.endswith(" alive")}


def test_a_killed_runtime_is_reported_and_exit_on_drop_exits_with_status_3():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    runtime = subprocess.Popen(runtime_cli("runtime", "--listen", endpoint), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, env=subprocess_env())
    listeners = []
    try:
        assert "up on" in runtime.stderr.readline()
        exiting, exiting_out, exiting_err = _listener(endpoint, "--exit-on-drop")
        staying, staying_out, staying_err = _listener(endpoint, "--json")
        listeners = [exiting, staying]
        for err in (exiting_err, staying_err):
            err.wait_for(lambda lines: _alive_lines(lines) == set(NODES), timeout=20,
                         what="the three nodes alive")
        killed = time.monotonic()
        runtime.kill()  # SIGKILL: no clean shutdown, the tokens just vanish
        runtime.wait(5)
        assert exiting.wait(5) == EXIT_RUNTIME_GONE
        took = time.monotonic() - killed
        assert took < 3.0, f"the listener took {took:.2f} s to notice"
        dropped = [line for line in exiting_out.all(timeout=2) if "liveliness DROPPED" in line]
        assert {line.split()[0].rsplit("/", 1)[-1] for line in dropped} == set(NODES)
        last = exiting_err.all(timeout=2)[-1]
        assert last.startswith("imfo listen: liveliness of ") and "at imfo/jaco1 dropped" in last
        assert last.endswith("exiting with status 3 (--exit-on-drop)")
        # Without --exit-on-drop the listener reports the drop (as JSON) and keeps listening.
        staying_out.wait_for(lambda lines: len(lines) >= 3, timeout=3, what="three JSON drops")
        records = [json.loads(line) for line in staying_out.seen]
        assert {(r["key"], r["liveliness"]) for r in records} == {
            (f"imfo/jaco1/alive/{node}", "dropped") for node in NODES}
        assert staying.poll() is None
        staying.send_signal(signal.SIGTERM)
        assert staying.wait(5) == 0
    finally:
        for process in (runtime, *listeners):
            if process.poll() is None:
                process.kill()
                process.wait(5)
