"""Fleet messages cannot be forged: a plain Zenoh client on loopback (scouting off) connects to
every fleet member and sends a robot's ``step_finished`` for every object, an empty assignment
with a later ``plan_seq``, the planner's ``task_finished`` and a fake robot (liveliness token and
status queryable). With the fleet's secret none of it has an effect: the tray fills at its
deadline, by the real robots, and the members count the refusals. Without a secret the same
forgery ends the tray at once (so the check can fail); a message signed with the secret is taken.

``pytest -q -s tests/fleet/test_fleet_signing.py`` prints the figures (one JSON line per check)."""

from __future__ import annotations

import json
import os
import stat
import threading
import time

import pytest
import zenoh

from imfo_runtime.fleet.nodes.launch import FleetLaunch
from imfo_runtime.fleet.nodes.messages import (
    FleetAssignment,
    FleetEvent,
    FleetProgress,
    FleetWire,
    RobotStatus,
    fleet_keys,
)
from imfo_runtime.fleet.nodes.state import FleetTaskSpec
from imfo_runtime.runtime.bus import is_signed_by, sign
from imfo_runtime.runtime.freshness import Sealer
from imfo_runtime.runtime.messages import encode

KEYS = fleet_keys()
FORGED_AT = 1.0  # tray time of the forged placements
ALL_KINDS = ("progress", "assignment", "event", "robot")


def _plain_session(*ports: int) -> zenoh.Session:
    """A bare Zenoh client, built without this project's helpers (what an attacker would run)."""
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{p}" for p in ports]))
    return zenoh.open(config)


class Forger:
    """Forges fleet traffic once the planner's ``task_started`` goes by.

    Args:
        launch: the fleet (its members' ports are dialled).
        kinds: which forgeries to send (:data:`ALL_KINDS`).
        secret: sign the forgeries with it (None: unsigned, what an outsider can do).
    """

    def __init__(self, launch: FleetLaunch, *, kinds=ALL_KINDS, secret: bytes | None = None):
        ports = [m.port for m in launch.members.values()] + [launch.observer_port]
        self.session = _plain_session(*ports)
        self.spec = launch.spec
        self.kinds = kinds
        self.secret = secret
        self.sealer = None if secret is None else Sealer(secret, sender="forger")
        self.sent: dict[str, int] = dict.fromkeys(ALL_KINDS, 0)
        self.done = threading.Event()
        self._held: list = []
        self._subscriber = self.session.declare_subscriber(KEYS.event, self._on_event)

    def _put(self, key: str, message, kind: str) -> None:
        payload = encode(message)
        attachment = None if self.sealer is None else self.sealer.attachment(key, payload)
        self.session.put(key, payload, encoding="application/json", attachment=attachment)
        self.sent[kind] += 1

    def _on_event(self, sample: zenoh.Sample) -> None:
        record = json.loads(sample.payload.to_bytes())
        if record.get("event") != "task_started" or self.done.is_set():
            return
        detail, spec = record["detail"], self.spec
        if "progress" in self.kinds:  # r1 "placed" everything at tray time 1 s
            for obj in spec.objects:
                self._put(KEYS.progress("r1"), FleetProgress(
                    robot="r1", event="step_finished", task_id=spec.task_id, plan_seq=1,
                    object=obj, kind="place", tray_time=FORGED_AT, start=FORGED_AT - 0.5,
                    ends_at=FORGED_AT, zone="tray", zone_release=FORGED_AT,
                    wall_time=time.time()), "progress")
        if "assignment" in self.kinds:  # r0: nothing left to do, in a later plan
            self._put(KEYS.assignment("r0"), FleetAssignment(
                task_id=spec.task_id, plan_seq=999, robot="r0",
                tray_start_wall=detail["tray_start_wall"], time_scale=detail["time_scale"],
                deadline=spec.deadline, objects=spec.objects, assignment={"r0": ()},
                placed={}, steps=(), sent_wall=time.time()), "assignment")
        if "event" in self.kinds:  # the tray "full", for whoever reads the planner's events
            self._put(KEYS.event, FleetEvent(
                event="task_finished", task_id=spec.task_id, plan_seq=1, tray_time=FORGED_AT,
                wall_time=time.time(), detail={"makespan": FORGED_AT, "within_5pct": True,
                                               "placed": {o: ["r9", FORGED_AT]
                                                          for o in spec.objects}}), "event")
        if "robot" in self.kinds:  # a robot r9 joins: token + an (unsigned) status reply
            self._held.append(self.session.declare_queryable(KEYS.robot_status("r9"),
                                                             self._on_status))
            self._held.append(self.session.liveliness().declare_token(KEYS.robot_alive("r9")))
            self.sent["robot"] += 1
        self.done.set()

    def _on_status(self, query: zenoh.Query) -> None:
        status = RobotStatus(robot="r9", floors={"*": {"reach": 0.1, "grasp": 0.1, "place": 0.1}},
                             assignment=None, done=(), current=None, wall_time=time.time())
        payload = encode(status)
        attachment = None if self.sealer is None else self.sealer.attachment(
            KEYS.robot_status("r9"), payload, reply_to=str(query.parameters.get("nonce")))
        query.reply(KEYS.robot_status("r9"), payload, encoding="application/json",
                    attachment=attachment)

    def close(self) -> None:
        for item in reversed(self._held):
            item.undeclare()
        self._subscriber.undeclare()
        self.session.close()


def _run(launch: FleetLaunch, forger_kinds, *, timeout: float, forger_secret=None):
    """Start the fleet with a forger attached; return (forger, the first task_finished record,
    the wall seconds from task_started to it)."""
    launch.start()
    forger = Forger(launch, kinds=forger_kinds, secret=forger_secret)
    try:
        started = launch.wait_event("task_started", timeout=30.0)
        assert started is not None, launch.logs()
        assert forger.done.wait(5.0), "the forger never saw task_started"
        finished = launch.wait_event("task_finished", timeout=timeout)
        assert finished is not None, launch.logs()
        return forger, finished[2], finished[0] - started[0]
    finally:
        forger.close()


def _assert_real_tray(launch: FleetLaunch, result: dict, wall: float) -> None:
    spec = launch.spec
    assert result["within_5pct"], result
    assert result["signed"] is True and result["makespan"] > 0.9 * spec.deadline
    assert {r for r, _ in result["placed"].values()} == {"r0", "r1"}, result["placed"]
    assert all(at > 2 * FORGED_AT for _, at in result["placed"].values())
    assert wall > 0.9 * spec.deadline / spec.time_scale  # the tray took its time
    assert launch.refused >= 1  # the observer dropped the forged task_finished
    events = [r for _, k, r in launch.events if k == KEYS.event]
    assert [r["event"] for r in events].count("task_finished") == 1
    started = next(r for r in events if r["event"] == "task_started")
    assert started["detail"]["robots"] == ["r0", "r1"]
    about_r9 = [r["event"] for r in events if r["detail"].get("robot") == "r9"]
    assert about_r9 == ["robot_refused"], about_r9  # the fake robot was not taken as a member


# -- fast: the in-process fleet (threads, each member on its own loopback session) -------------
def test_forgeries_are_ignored_by_a_signed_fleet():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    try:
        forger, finished, wall = _run(launch, ALL_KINDS, timeout=20.0)
        result = finished["detail"]
        _assert_real_tray(launch, result, wall)
        r0, r1 = launch.members["r0"].node, launch.members["r1"].node
        assert r0.assignment.plan_seq < 999 and r0.done  # the empty assignment had no effect
        # r0: the 3 forged places and the assignment; r1: the 3 places forged on its own key
        assert r0.wire.refused >= 4 and r1.wire.refused >= 3
        assert result["refused"] >= 4  # the planner: the 3 places and r9's status reply
        print(json.dumps({"check": "signed in-process", "deadline": spec.deadline,
                          "makespan": round(result["makespan"], 3),
                          "error_pct": round(result["error_pct"], 3), "forged_sent": forger.sent,
                          "refused": {"planner": result["refused"], "r0": r0.wire.refused,
                                      "r1": r1.wire.refused, "observer": launch.refused},
                          "wall_s": round(wall, 2)}))
    finally:
        launch.close()


def test_the_same_forgery_ends_an_unsigned_tray_at_once(capsys):
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False, unsigned=True)
    try:
        forger, finished, wall = _run(launch, ("progress",), timeout=20.0)
        result = finished["detail"]
        assert "warning: fleet messages from other processes are accepted unsigned" in \
            capsys.readouterr().err
        assert result["signed"] is False and result["refused"] == 0
        assert result["makespan"] == pytest.approx(FORGED_AT)  # "full" when the forger said so
        assert {r for r, _ in result["placed"].values()} == {"r1"}
        assert wall < 0.5 * spec.deadline / spec.time_scale
        with capsys.disabled():
            print(json.dumps({"check": "unsigned in-process", "deadline": spec.deadline,
                              "makespan": result["makespan"], "within_5pct":
                              result["within_5pct"], "forged_sent": forger.sent,
                              "wall_s": round(wall, 2)}))
    finally:
        launch.close()


def test_a_message_signed_with_the_secret_is_taken():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    try:
        forger, finished, _ = _run(launch, ("progress",), timeout=20.0,
                                   forger_secret=launch.secret)
        result = finished["detail"]
        assert result["signed"] is True and result["refused"] == 0
        assert result["makespan"] == pytest.approx(FORGED_AT)
        assert forger.sent["progress"] == 3
    finally:
        launch.close()


class Replayer:
    """Records r1's signed progress and the planner's events off the bus and, once r1 has
    finished its place, sends back that place's ``step_started`` (and ``task_started``) as
    they were, signature and all."""

    def __init__(self, launch: FleetLaunch) -> None:
        ports = [m.port for m in launch.members.values()] + [launch.observer_port]
        self.session = _plain_session(*ports)
        self.started: dict[str, tuple[bytes, bytes]] = {}
        self.replayed = 0
        self._subs = [self.session.declare_subscriber(KEYS.progress("r1"), self._on_progress),
                      self.session.declare_subscriber(KEYS.event, self._on_event)]

    @staticmethod
    def _copy(sample: zenoh.Sample) -> tuple[bytes, bytes]:
        return sample.payload.to_bytes(), sample.attachment.to_bytes()

    def _on_event(self, sample: zenoh.Sample) -> None:
        if json.loads(sample.payload.to_bytes()).get("event") == "task_started":
            self.started[KEYS.event] = self._copy(sample)

    def _on_progress(self, sample: zenoh.Sample) -> None:
        record = json.loads(sample.payload.to_bytes())
        if record.get("kind") != "place":
            return
        if record["event"] == "step_started":
            self.started[KEYS.progress("r1")] = self._copy(sample)
            return
        threading.Thread(target=self._replay, daemon=True).start()  # not on zenoh's thread

    def _replay(self) -> None:
        for _ in range(3):
            for key, (payload, attachment) in list(self.started.items()):
                self.session.put(key, payload, encoding="application/json",
                                 attachment=attachment)
                self.replayed += 1
            time.sleep(0.05)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def _replay_run(launch: FleetLaunch, timeout: float):
    launch.start()
    replayer = Replayer(launch)
    try:
        return replayer, launch.wait_event("task_finished", timeout=timeout)
    finally:
        replayer.close()


def test_a_replayed_signed_message_is_stale():
    """r1's zone step replayed after r1 left the zone would hold the zone for r1 for good,
    so r0 could never place cup_1; dropped as stale, the tray keeps its time."""
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    try:
        replayer, finished = _replay_run(launch, timeout=20.0)
        assert finished is not None, launch.logs()
        result = finished[2]["detail"]
        assert replayer.replayed >= 6
        assert result["within_5pct"] and result["placed"]["cup_2"][0] == "r1"
        assert result["placed"]["cup_1"][0] == "r0"  # r0 placed after r1, as planned
        assert result["placed"]["cup_1"][1] > result["placed"]["cup_2"][1]
        r0 = launch.members["r0"].node
        assert r0.wire.stale >= 3 and r0.wire.refused == 0
        assert result["stale"] >= 3 and launch.stale >= 3  # the planner and the observer too
        started = [r for _, k, r in launch.events if r.get("event") == "task_started"]
        assert len(started) == 1
        print(json.dumps({"check": "replay in-process", "makespan": round(result["makespan"], 3),
                          "error_pct": round(result["error_pct"], 3), "replayed": replayer.replayed,
                          "stale": {"planner": result["stale"], "r0": r0.wire.stale,
                                    "observer": launch.stale}}))
    finally:
        launch.close()


def test_without_the_freshness_check_the_replay_stalls_the_tray(monkeypatch):
    """The check above can fail: with replays taken, r0 waits for a zone r1 never frees."""
    monkeypatch.setattr(FleetWire, "admits",  # the signature only, as before the seals
                        lambda self, sample: is_signed_by(self.secret, sample))
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    try:
        replayer, finished = _replay_run(launch, timeout=2.5 * spec.deadline / spec.time_scale)
        assert replayer.replayed >= 6 and finished is None
        r0 = launch.members["r0"].node
        assert ("cup_1", "place") not in {(o, k) for o, k, _, _ in r0.done}
    finally:
        launch.close()


def test_wire_refuses_another_secret_and_counts():
    secret = b"s" * 32
    wire = FleetWire(None, secret)  # take() needs no session

    class Sample:
        def __init__(self, key, payload, attachment):
            self.key_expr, self.payload = key, zenoh.ZBytes(payload)
            self.attachment = None if attachment is None else zenoh.ZBytes(attachment)

    sealer = Sealer(secret, sender="r1")
    message = FleetProgress(robot="r1", event="ready", wall_time=time.time())
    payload, key = encode(message), KEYS.progress("r1")
    first = sealer.attachment(key, payload)
    assert wire.take(FleetProgress, Sample(key, payload, first)) == message
    assert wire.take(FleetProgress, Sample(key, payload, None)) is None
    assert wire.take(FleetProgress, Sample(key, payload, Sealer(b"t" * 32, sender="r1")
                                           .attachment(key, payload))) is None
    other = KEYS.progress("r0")  # a sealed message moved to another key
    assert wire.take(FleetProgress, Sample(other, payload, first)) is None
    # the bare HMAC of before the seals is refused: it proves nothing of when
    assert wire.take(FleetProgress, Sample(key, payload, sign(secret, key, payload))) is None
    assert wire.refused == 4 and wire.signed and wire.stale == 0
    # the same sealed message again is a replay; the next one is taken
    assert wire.take(FleetProgress, Sample(key, payload, first)) is None
    assert wire.take(FleetProgress, Sample(key, payload, sealer.attachment(key, payload))) \
        is not None
    assert wire.stale == 1 and wire.refused == 4
    assert FleetWire(None, None).take(FleetProgress, Sample(key, payload, None)) == message


@pytest.mark.parametrize("content", [None, b"", b"   \n", b"short"])
def test_bad_secret_file_is_one_line_and_exit_2(tmp_path, capsys, content):
    from imfo_runtime.cli.fleet import main as fleet_cli
    from imfo_runtime.fleet.nodes.planner_process import main as planner_main
    from imfo_runtime.fleet.nodes.robot_process import main as robot_main

    path = tmp_path / "secret"
    if content is not None:
        path.write_bytes(content)
    runs = [lambda: fleet_cli(["--robots", "2", "--processes", "--secret-file", str(path)]),
            lambda: robot_main(["--robot", "r0", "--port", "7", "--secret-file", str(path)]),
            lambda: planner_main(["--port", "7", "--robots", "r0", "--deadline", "30",
                                  "--secret-file", str(path)])]
    for run in runs:
        assert run() == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--secret-file" in err and str(path) in err, err
        assert ("cannot read it" if content is None else "at least 16") in err
    assert fleet_cli(["--unsigned", "--secret-file", str(path)]) == 2
    assert "--unsigned cannot go with --secret-file" in capsys.readouterr().err


# -- across processes -----------------------------------------------------------------------
def test_forgeries_are_ignored_across_processes_with_the_generated_secret():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=20.0)
    launch = FleetLaunch(spec, processes=True)
    folder = None
    try:
        forger, finished, wall = _run(launch, ALL_KINDS, timeout=25.0)
        result = finished["detail"]
        folder = launch._secret_dir
        mode = stat.S_IMODE(os.stat(folder / "secret").st_mode)
        assert mode == 0o600 and stat.S_IMODE(os.stat(folder).st_mode) == 0o700
        _assert_real_tray(launch, result, wall)
        assert result["refused"] >= 4
        # the robots' own counts, from their signed status replies
        wire = FleetWire(launch._observer, launch.secret)
        statuses = {status.robot: status for _, status in
                    wire.query(RobotStatus, KEYS.robot_status_all, timeout=2.0)}
        assert set(statuses) == {"r0", "r1"} and all(s.signed for s in statuses.values())
        assert statuses["r0"].refused >= 4 and statuses["r0"].assignment.plan_seq < 999
        print(json.dumps({"check": "signed processes", "deadline": spec.deadline,
                          "makespan": round(result["makespan"], 3),
                          "error_pct": round(result["error_pct"], 3), "forged_sent": forger.sent,
                          "refused": {"planner": result["refused"],
                                      **{r: s.refused for r, s in statuses.items()},
                                      "observer": launch.refused},
                          "wall_s": round(wall, 2)}))
    finally:
        launch.close()
    assert folder is not None and not folder.exists()  # the generated secret is gone
    assert all(m.process.poll() is not None for m in launch.members.values())


def test_members_need_a_secret_or_unsigned(capsys):
    from imfo_runtime.fleet.nodes.planner_process import main as planner_main
    from imfo_runtime.fleet.nodes.robot_process import main as robot_main

    refusal = ("error: --secret-file FILE is required (the fleet's shared secret, >= 16 bytes; "
               "`imfo fleet` makes one for its members), or --unsigned to send and take "
               "unsigned messages (any peer could forge them)")
    assert robot_main(["--robot", "r0", "--port", "7"]) == 2
    assert capsys.readouterr().err == f"fleet_robot: {refusal}\n"
    assert planner_main(["--port", "7", "--robots", "r0", "--deadline", "30"]) == 2
    assert capsys.readouterr().err == f"fleet_planner: {refusal}\n"
    assert robot_main(["--robot", "r0", "--port", "7", "--unsigned", "--secret-file", "f"]) == 2
    assert "--unsigned cannot go with --secret-file" in capsys.readouterr().err


def test_members_without_a_secret_say_so_in_one_line():
    import signal
    import subprocess
    import sys

    from imfo_runtime.fleet.nodes.launch import free_ports

    robot_port, planner_port = free_ports(2)
    robot = subprocess.Popen([sys.executable, "-m", "imfo_runtime.fleet.nodes.robot_process",
                              "--robot", "r0", "--port", str(robot_port), "--unsigned"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    planner = subprocess.run([sys.executable, "-m", "imfo_runtime.fleet.nodes.planner_process",
                              "--port", str(planner_port), "--robots", "r0", "--deadline", "30",
                              "--startup-timeout", "0.2", "--unsigned"], capture_output=True,
                             text=True, timeout=60)
    try:
        line = robot.stderr.readline()
    finally:
        robot.send_signal(signal.SIGTERM)
        out, err = robot.communicate(timeout=20)
    assert robot.returncode == 0 and "(unsigned)" in out
    assert line.startswith("fleet_robot r0: warning: fleet messages from other processes are "
                           "accepted unsigned") and err == ""
    assert planner.returncode == 1  # no robot came up
    assert planner.stderr.splitlines() == [
        "fleet_planner: warning: fleet messages from other processes are accepted unsigned: any "
        "peer on the bus could forge them; give every fleet process the same --secret-file"]
