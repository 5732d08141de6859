"""The fleet's presence and status checks cannot be replayed (issue 26): a dead robot's
liveliness token held by another peer no longer keeps it alive (its signed heartbeats stop,
``robot_lost`` follows), and a signed status reply recorded off the bus answers no later query
of the planner (each query carries a fresh nonce the reply must seal). Both failed before: the
token kept r1 "alive" (no ``robot_lost``, its objects never reassigned) and the replayed reply
made ``robot_joined(r1)``.

In-process fleets (threads, each member on its own loopback session), time scale 25: each test
takes a few seconds."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from imfo_runtime.fleet.nodes.launch import FleetLaunch
from imfo_runtime.fleet.nodes.messages import fleet_keys
from imfo_runtime.fleet.nodes.state import FleetTaskSpec

KEYS = fleet_keys()
REPLIES = 100


def _plain_session(*ports: int) -> zenoh.Session:
    """A bare Zenoh client (scouting off, loopback), built without this project's helpers."""
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{p}" for p in ports]))
    return zenoh.open(config)


def _attacker(launch: FleetLaunch) -> zenoh.Session:
    return _plain_session(*[m.port for m in launch.members.values()], launch.observer_port)


def _events(launch: FleetLaunch, robot: str) -> list[str]:
    return [r["event"] for _, k, r in launch.events
            if k == KEYS.event and r.get("detail", {}).get("robot") == robot]


def test_a_dead_robots_token_held_by_a_peer_does_not_keep_it_alive():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    attacker = None
    try:
        launch.start()
        started = launch.wait_event("task_started", timeout=30.0)
        assert started is not None, launch.logs()
        attacker = _attacker(launch)
        token = attacker.liveliness().declare_token(KEYS.robot_alive("r1"))  # noqa: F841
        time.sleep(0.2)  # the attacker's token is known before r1 dies
        killed = launch.kill("r1")
        lost = launch.wait_event("robot_lost", timeout=5.0)
        assert lost is not None, _events(launch, "r1")
        assert lost[2]["detail"]["robot"] == "r1"
        assert lost[2]["detail"]["reason"].startswith("no signed heartbeat for ")
        # noticed once the beats stopped: the timeout (1 s) plus the planner's loop, not never
        assert lost[0] - killed < 3.0, lost[0] - killed
        finished = launch.wait_event("task_finished", timeout=15.0)
        assert finished is not None, launch.logs()
        placed = finished[2]["detail"]["placed"]
        assert set(placed) == set(spec.objects)  # r0 took r1's objects over
        assert "robot_joined" not in _events(launch, "r1")
    finally:
        if attacker is not None:
            attacker.close()
        launch.close()


class ReplayedStatus:
    """Records one of r1's signed status replies (asking r1 itself) and later answers every
    query on r1's status key with it, ``REPLIES`` times, signature and all; holds r1's token."""

    def __init__(self, launch: FleetLaunch) -> None:
        self.session = _attacker(launch)
        self.recorded: tuple[bytes, bytes] | None = None
        self.answered = 0
        self._held: list = []

    def record(self) -> None:
        for reply in self.session.get(KEYS.robot_status("r1") + "?nonce=0123456789abcdef",
                                      timeout=2.0):
            if reply.ok is not None and reply.ok.attachment is not None:
                self.recorded = (reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes())
        assert self.recorded is not None, "r1 gave no signed status reply"

    def impersonate(self) -> None:
        self._held.append(self.session.declare_queryable(KEYS.robot_status("r1"), self._on_query))
        self._held.append(self.session.liveliness().declare_token(KEYS.robot_alive("r1")))

    def _on_query(self, query: zenoh.Query) -> None:
        payload, attachment = self.recorded
        for _ in range(REPLIES):
            query.reply(KEYS.robot_status("r1"), payload, encoding="application/json",
                        attachment=attachment)
        self.answered += 1

    def close(self) -> None:
        for item in reversed(self._held):
            item.undeclare()
        self.session.close()


def test_100_replayed_status_replies_are_dropped_and_the_fake_robot_refused():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0", "r1"), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    replay = None
    try:
        launch.start()
        assert launch.wait_event("task_started", timeout=30.0) is not None, launch.logs()
        replay = ReplayedStatus(launch)
        replay.record()
        launch.kill("r1")
        lost = launch.wait_event("robot_lost", timeout=5.0)
        assert lost is not None and lost[2]["detail"]["robot"] == "r1"
        after = len(launch.events)
        replay.impersonate()
        refused = launch.wait_event("robot_refused", timeout=5.0, after=after)
        assert refused is not None, _events(launch, "r1")
        assert refused[2]["detail"]["robot"] == "r1"
        assert replay.answered >= 1
        planner = launch.members["fleet"].node
        assert planner.wire.guard.counts["not_a_reply"] >= REPLIES * replay.answered
        finished = launch.wait_event("task_finished", timeout=15.0)
        assert finished is not None, launch.logs()
        result = finished[2]["detail"]
        assert result["stale"] >= REPLIES  # counted in the planner's result
        assert set(result["placed"]) == set(spec.objects)
        about_r1 = _events(launch, "r1")
        assert "robot_joined" not in about_r1[about_r1.index("robot_lost"):], about_r1
    finally:
        if replay is not None:
            replay.close()
        launch.close()


def test_status_replies_answer_the_querys_nonce_and_refuse_a_bad_one():
    spec = FleetTaskSpec.build(deadline=40.0, robots=("r0",), time_scale=25.0)
    launch = FleetLaunch(spec, processes=False)
    session = None
    try:
        launch.start()
        assert launch.wait_event("task_started", timeout=30.0) is not None, launch.logs()
        session = _attacker(launch)
        errors: list[dict] = []
        got = threading.Event()

        def on_error(sample: zenoh.Sample) -> None:
            errors.append(json.loads(sample.payload.to_bytes()))
            got.set()

        sub = session.declare_subscriber(KEYS.error("r0"), on_error)
        time.sleep(0.2)
        replies = list(session.get(KEYS.robot_status("r0") + "?nonce=XYZ", timeout=2.0))
        assert [r.ok for r in replies] == [None]
        text = replies[0].err.payload.to_bytes().decode()
        assert text == (f"fleet query {KEYS.robot_status('r0')}: nonce 'XYZ' must be 8 to 64 "
                        "lowercase hex digits")
        assert got.wait(3.0), "no ErrorReport on r0's error key"
        assert errors[0]["type"] == "error" and errors[0]["error"] == text
        assert errors[0]["key"] == KEYS.robot_status("r0") and errors[0]["count"] == 1
        # an outsider's put on the robot's assignment key: answered in one line, not taken
        got.clear()
        session.put(KEYS.assignment("r0"), b"{not json", encoding="application/json")
        assert got.wait(3.0), "no ErrorReport for the unsigned put"
        assert errors[1]["error"] == (f"fleet message on {KEYS.assignment('r0')}: not sealed "
                                      "with the fleet's secret (signed and fresh messages only); "
                                      "dropped")
        assert errors[1]["count"] == 2 and errors[1]["payload_bytes"] == 9
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        launch.close()


def test_a_malformed_sealed_message_is_answered_in_one_line_signed():
    from imfo_runtime.fleet.nodes.messages import FleetAssignment, FleetWire
    from imfo_runtime.runtime.freshness import Sealer, open_seal

    secret = b"m" * 32
    puts: list[tuple[str, bytes, bytes | None]] = []

    class Session:
        def put(self, key, payload, *, attachment=None, **_):
            puts.append((key, payload, attachment))

    class Sample:
        def __init__(self, key, payload, attachment):
            self.key_expr, self.payload = key, zenoh.ZBytes(payload)
            self.attachment = zenoh.ZBytes(attachment)

    wire = FleetWire(Session(), secret, member="r0")
    key, bad = KEYS.assignment("r0"), b'{"type": "fleet_assignment", "task_id": 5}'
    sealed = Sealer(secret, sender="fleet").attachment(key, bad)
    assert wire.take(FleetAssignment, Sample(key, bad, sealed)) is None
    assert wire.errors == 1 and len(puts) == 1
    error_key, payload, attachment = puts[0]
    report = json.loads(payload)
    assert error_key == KEYS.error("r0") and report["key"] == key
    assert report["error"].startswith("fleet message: ") and "\n" not in report["error"]
    assert open_seal(secret, error_key, payload, attachment) is not None  # vouched: it was sealed


def test_a_silent_robot_holds_no_zone_whatever_its_token():
    from imfo_runtime.fleet.nodes.messages import HEARTBEAT_TIMEOUT_S
    from imfo_runtime.fleet.nodes.robot_process import FleetRobot
    from imfo_runtime.runtime.bus import BusConfig, open_session

    session = open_session(BusConfig(listen=(), connect=()))
    robot = FleetRobot("r0", session, secret=b"z" * 32)
    try:
        robot.alive, robot.zone_use = {"r1"}, {"r1": (0.0, None)}  # r1 in the zone, token up
        assert robot._zone_free(1.0) is False  # no beat seen yet: it holds
        robot.beats["r1"] = time.monotonic() - 0.5 * HEARTBEAT_TIMEOUT_S
        assert robot._zone_free(1.0) is False  # beating
        robot.beats["r1"] = time.monotonic() - 1.5 * HEARTBEAT_TIMEOUT_S
        assert robot._zone_free(1.0) is True  # beats stopped: a held token keeps nothing
        robot.alive = set()
        robot.beats["r1"] = time.monotonic()
        assert robot._zone_free(1.0) is True  # no token: gone
    finally:
        robot.close()
        session.close()
