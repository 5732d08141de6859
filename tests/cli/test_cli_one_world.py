"""The README's runtime commands as separate processes (issue 25's done-when): the cup that
``jaco/state`` publishes goes to its tray slot, and one put out of reach fails in words."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from _fixtures_runtime import free_port, runtime_cli, subprocess_env

from imfo_runtime.execution.outcome import SLOT_TOLERANCE, UPRIGHT_TILT, tilt_of
from imfo_runtime.robot.scene import TRAY_SLOTS


def _imfo(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(runtime_cli(*args), capture_output=True, text=True, timeout=timeout,
                          env=subprocess_env())


def _task_through_the_cli(clock: str, *, out_of_reach: bool) -> list[dict]:
    """``imfo runtime`` + ``imfo listen --json`` + ``imfo send``; the listener's messages."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    runtime = subprocess.Popen(runtime_cli("runtime", "--listen", endpoint, clock),
                               stderr=subprocess.PIPE, text=True, env=subprocess_env())
    listener = None
    try:
        line = runtime.stderr.readline()
        assert "up on" in line, line + runtime.stderr.read()
        listener = subprocess.Popen(
            runtime_cli("listen", "--json", "imfo/jaco1/jaco/state", "imfo/jaco1/task/event",
                        "--connect", endpoint),
            stdout=subprocess.PIPE, text=True, env=subprocess_env())
        # The listener's subscription is in place before the task starts: its first state is
        # out (a fixed sleep was too short for its start-up on a loaded machine).
        first = listener.stdout.readline()
        assert first, "imfo listen ended before its first state"
        if out_of_reach:
            placed = _imfo("send", "object", "--object", "cup_2", "--at", "0.75", "-0.75",
                           "--connect", endpoint)
            assert placed.returncode == 0, placed.stderr
        sent = _imfo("send", "start", "--object", "cup_2", "--deadline", "25",
                     "--connect", endpoint)
        assert sent.returncode == 0, sent.stderr
        lines: list[dict] = [json.loads(first)]
        ends = time.monotonic() + 120
        while time.monotonic() < ends:
            raw = listener.stdout.readline()
            if not raw:
                break
            record = json.loads(raw)
            lines.append(record)
            message = record["message"]
            if message.get("event") == "world_returned":
                break
        return lines
    finally:
        if listener is not None:
            listener.kill()
            listener.wait(10)
        runtime.send_signal(signal.SIGTERM)
        runtime.wait(10)


def _states_and_done(lines: list[dict]) -> tuple[list[dict], dict]:
    messages = [line["message"] for line in lines]
    states = [m for m in messages if m.get("type") == "jaco_state"]
    done = [m for m in messages if m.get("event") == "task_done"]
    assert done, [m.get("event") for m in messages if m.get("type") == "task_event"]
    return states, done[0]["detail"]


def _check_on_slot(lines: list[dict]) -> None:
    states, done = _states_and_done(lines)
    assert done["success"] is True
    final = np.asarray(states[-1]["objects"]["cup_2"])
    assert np.linalg.norm(final[:2] - TRAY_SLOTS["cup_2"][:2]) <= SLOT_TOLERANCE
    assert tilt_of(final[3:]) <= UPRIGHT_TILT
    lifted = [s for s in states if s["objects"]["cup_2"][2] > 0.03]
    assert len(lifted) > 50  # the published cup travelled in the hand, not only its end pose


def test_the_readme_commands_fast_put_the_published_cup_on_its_slot():
    _check_on_slot(_task_through_the_cli("--fast", out_of_reach=False))


def test_a_cup_sent_out_of_reach_ends_the_task_with_grasp_missed():
    states, done = _states_and_done(_task_through_the_cli("--fast", out_of_reach=True))
    assert done["success"] is False and done["reason"] == "grasp_missed"
    assert np.allclose(states[-1]["objects"]["cup_2"][:2], (0.75, -0.75), atol=0.005)


@pytest.mark.slow
def test_the_readme_commands_in_real_time_put_the_published_cup_on_its_slot():
    _check_on_slot(_task_through_the_cli("--realtime", out_of_reach=False))
