"""Secure by default (issue 26): a runtime process that runs only some of the nodes needs a
shared secret or ``--unsigned``; ``imfo runtime --split`` starts the groups with a secret made
for the run, so their internal traffic is signed and unsigned traffic refused; fleet members
need ``--secret-file`` or ``--unsigned``. Before, such processes took unsigned traffic after a
one-line warning."""

from __future__ import annotations

import json
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import zenoh
from _fixtures_runtime import free_port, runtime_cli, subprocess_env

from imfo_runtime.cli import main
from imfo_runtime.runtime.bus import BusConfig, open_session
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import decode_message

KEYS = KeySpace()
REFUSAL = ("imfo: error: --nodes {nodes}: nodes in separate processes sign their internal "
           "traffic; give every process the same --secret-file FILE (>= 16 bytes), launch them "
           "together with --split, or pass --unsigned to accept unsigned traffic (any peer could "
           "then forge it)")


def test_a_split_process_without_a_secret_is_refused_in_one_line(capsys):
    for nodes in ("robot", "planner,executor", "executor"):
        assert main(["runtime", "--nodes", nodes, "--for", "1"]) == 2
        assert capsys.readouterr().err.strip() == REFUSAL.format(nodes=nodes)
    assert main(["runtime", "--nodes", "robot", "--unsigned", "--secret-file", "x"]) == 2
    assert capsys.readouterr().err.strip() == ("imfo: error: --unsigned cannot go with "
                                               "--secret-file: give one of them")


def test_split_groups_are_checked(capsys):
    for groups in ("robot", "robot/", "robot/robot", "robot/arm", "robot,planner"):
        assert main(["runtime", "--split", groups]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"imfo: error: --split {groups!r}: give two or more '/'-separated "
                              "groups of distinct nodes"), err
    assert main(["runtime", "--split", "robot/executor", "--secret-file", "k"]) == 2
    assert "--split cannot go with --secret-file" in capsys.readouterr().err


def test_unsigned_is_taken_only_when_asked_for():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen(runtime_cli("runtime", "--nodes", "planner,executor", "--fast",
                                           "--listen", endpoint, "--unsigned"),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               env=subprocess_env())
    try:
        assert "up on" in process.stderr.readline()
        warning = process.stderr.readline()
        assert warning.startswith("imfo runtime: warning: messages from the robot node(s) in "
                                  "other processes are accepted unsigned")
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(10) == 0


def _status(session: zenoh.Session, node: str) -> dict | None:
    for reply in session.get(KEYS.status(node), timeout=2.0):
        if reply.ok is not None:
            return decode_message(reply.ok.payload.to_bytes()).detail
    return None


def test_split_launch_shares_a_generated_secret_and_refuses_unsigned_states():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    before = set(Path(tempfile.gettempdir()).glob("imfo-runtime-*"))
    launch = subprocess.Popen(runtime_cli("runtime", "--split", "robot/planner,executor",
                                          "--listen", endpoint),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              env=subprocess_env())
    session = open_session(BusConfig(listen=(), connect=(endpoint,)))
    sealed: list[dict] = []
    try:
        session.declare_subscriber(KEYS.state, lambda s: sealed.append(
            json.loads(s.attachment.to_bytes()[32:]) if s.attachment is not None else {}))
        executor = None
        until = time.monotonic() + 60
        while time.monotonic() < until:
            executor = _status(session, "executor")
            if executor and executor["freshness"].get("senders", {}).get("robot"):
                break
            time.sleep(0.2)
        assert executor is not None, launch.stderr.read() if launch.poll() is not None else ""
        assert executor["freshness"]["signed"] is True
        robot_session = executor["freshness"]["senders"]["robot"]
        # every state on the bus carries the robot's seal, of the session the executor took
        assert sealed and all(seal.get("sender") == "robot" for seal in sealed)
        assert {seal["session"] for seal in sealed} == {robot_session}
        # an outsider's unsigned state is refused (counted), not taken
        forged = json.dumps({"type": "jaco_state"}).encode()
        refused = executor["refused_internal"]
        for _ in range(5):
            session.put(KEYS.state, forged)
        time.sleep(0.3)
        assert _status(session, "executor")["refused_internal"] >= refused + 5
    finally:
        session.close()
        launch.send_signal(signal.SIGTERM)
        code = launch.wait(20)
    assert code == 0, launch.stderr.read()
    assert set(Path(tempfile.gettempdir()).glob("imfo-runtime-*")) <= before  # secret removed
