"""Recording a live runtime to MCAP, reading it back, and replaying it (issue 28, point 1).

One 5 s runtime (all three nodes, realtime at 100 Hz, a task started) is recorded twice: by a
recorder in a session of its own (as ``imfo record`` does) and in-process
(``RuntimeConfig.observers``, as ``imfo runtime --record`` does), while a plain Zenoh subscriber
in another session sees the same traffic; the tests of this module read those recordings.
"""

from __future__ import annotations

import asyncio
import io
import json
import signal
import subprocess
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, NamedTuple

import jsonschema
import mujoco
import numpy as np
import pytest
from _fixtures_runtime import REPO, free_port, runtime_cli, subprocess_env, wait_until
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pool, json_format, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader

from imfo_runtime.cli import main
from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import build_jaco_model
from imfo_runtime.runtime import BusConfig, Runtime, RuntimeConfig, open_session
from imfo_runtime.runtime.foxglove_view import FOXGLOVE_TOPICS, JOINTS_SCHEMA
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.message_schemas import (
    PUBLISHED_TYPES,
    json_schema,
    key_type,
    message_stamp_ns,
)
from imfo_runtime.runtime.messages import COMMAND_TYPES
from imfo_runtime.runtime.recording import METADATA_NAME, McapSink, Recorder
from imfo_runtime.runtime.replay import MAX_SPEED, check_speed, load_replay, replay

KEYS = KeySpace()
RUN_S = 5.0


class Recorded(NamedTuple):
    """The recordings of one run and what a plain subscriber saw of the same run."""

    path: Path
    """Recorded by a session of its own (``imfo record``)."""
    in_process: Path
    """Recorded on the runtime's session (``imfo runtime --record``)."""
    plain: list[tuple[str, bytes]]
    """(key, payload) in arrival order."""
    summary: Any


def _record_run(folder: Path) -> Recorded:
    path, in_process = folder / "run.mcap", folder / "in_process.mcap"
    plain: list[tuple[str, bytes]] = []
    recorders: list[Recorder] = []

    def start_recording(session: Any, keys: KeySpace) -> Recorder:
        recorder = Recorder(session=session, sink=McapSink(in_process),
                            key_exprs=(keys.everything,))
        recorders.append(recorder)
        return recorder

    async def run() -> None:
        # The plain subscriber and the recorder listen and the runtime connects to them: their
        # subscriptions are known to the runtime before the first state goes out.
        plain_endpoint = f"tcp/127.0.0.1:{free_port()}"
        recorder_endpoint = f"tcp/127.0.0.1:{free_port()}"
        subscriber_session = open_session(BusConfig(listen=(plain_endpoint,), connect=()))
        subscriber = subscriber_session.declare_subscriber(
            KEYS.everything, lambda s: plain.append((str(s.key_expr), s.payload.to_bytes())))
        recorder_session = open_session(BusConfig(listen=(recorder_endpoint,), connect=()))
        recorder = Recorder(session=recorder_session, sink=McapSink(path),
                            key_exprs=(KEYS.everything,))
        runtime = Runtime(RuntimeConfig(listen=(f"tcp/127.0.0.1:{free_port()}",),
                                        connect=(plain_endpoint, recorder_endpoint),
                                        run_for=RUN_S, observers=(start_recording,)))
        try:
            await runtime.start()
            await wait_until(lambda: any(k == KEYS.state for k, _ in plain), timeout=20,
                             what="the first state at the plain subscriber")
            publisher = subscriber_session.declare_publisher(KEYS.command("start"))
            await wait_until(lambda: publisher.matching_status.matching, timeout=20,
                             what="the runtime's command subscriber")
            publisher.put(json.dumps({"schema_version": 1, "object": "cup_1", "deadline": 30,
                                      "task_id": "rec"}))
            await runtime.wait()
        finally:
            await runtime.stop()
        settled = -1
        while settled != len(plain):  # the last samples still on their way
            settled = len(plain)
            await asyncio.sleep(0.3)
        subscriber.undeclare()
        subscriber_session.close()
        summaries.append(recorder.close())
        recorder_session.close()

    summaries: list[Any] = []
    asyncio.run(run())
    recorders[0].close()
    return Recorded(path=path, in_process=in_process, plain=plain, summary=summaries[0])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    return _record_run(tmp_path_factory.mktemp("recording"))


def _read(path: Path) -> tuple[Any, list[tuple[Any, Any, Any]]]:
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        rows = list(reader.iter_messages(log_time_order=False))
    return summary, rows


def _bus_rows(rows: list[tuple[Any, Any, Any]]) -> dict[str, list[Any]]:
    by_key: dict[str, list[Any]] = defaultdict(list)
    for _, channel, message in rows:
        if channel.metadata.get("imfo.source") == "bus":
            by_key[channel.topic].append(message)
    return by_key


@pytest.mark.parametrize("which", ["path", "in_process"])
def test_every_recorded_message_decodes_against_its_registered_schema(recorded, which):
    summary, rows = _read(getattr(recorded, which))
    checked = 0
    validators: dict[int, jsonschema.protocols.Validator] = {}
    for schema, channel, message in rows:
        if channel.metadata.get("imfo.source") != "bus":
            continue
        assert schema is not None and schema.encoding == "jsonschema", channel.topic
        assert channel.message_encoding == "json" and channel.metadata["imfo.valid"] == "true"
        if schema.id not in validators:
            document = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(document)
            validators[schema.id] = jsonschema.Draft202012Validator(document)
        validators[schema.id].validate(json.loads(message.data))
        assert schema.name == key_type(channel.topic).kind.__name__
        checked += 1
    assert checked >= RUN_S * 100 * 0.95
    names = {schema.name for schema in summary.schemas.values()}
    assert {"JacoState", "Decision", "TaskEvent", "LatentTrajectory", "StartTask"} <= names
    # the runtime's schema version is in the file's metadata; the file is chunked and indexed
    with open(recorded.path, "rb") as stream:
        metadata = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert metadata[METADATA_NAME]["schema_version"] == "1"
    assert summary.chunk_indexes and summary.statistics.message_count == len(rows)


def test_counts_and_stamps_equal_what_a_plain_subscriber_saw_and_no_state_is_lost(recorded):
    _, rows = _read(recorded.path)
    by_key = _bus_rows(rows)
    plain: dict[str, list[bytes]] = defaultdict(list)
    for key, payload in recorded.plain:
        plain[key].append(payload)
    assert set(by_key) == set(plain)
    for key, payloads in plain.items():
        recorded_payloads = [bytes(m.data) for m in by_key[key]]
        assert recorded_payloads == payloads, key  # same messages, same order, same count
        stamps = [round(json.loads(p)["wall_time"] * 1e9) if "wall_time" in json.loads(p) else None
                  for p in payloads]
        for message, stamp in zip(by_key[key], stamps, strict=True):
            if stamp is not None:
                assert message.log_time == stamp, key
            assert message.publish_time >= message.log_time or stamp is None
    seqs = [json.loads(p)["seq"] for p in plain[KEYS.state]]
    assert seqs == list(range(len(seqs))), "a state was lost"
    assert RUN_S * 100 <= len(seqs) < RUN_S * 100 + 50  # run_for is simulated time, then the stop
    assert recorded.summary.received == recorded.summary.written == sum(map(len, plain.values()))
    for key in (KEYS.decision, KEYS.event, KEYS.trajectory, KEYS.command("start"),
                KEYS.command("track")):
        assert plain[key], f"nothing on {key}: the run did not exercise it"


def test_the_in_process_recording_has_all_but_the_tracks_sent_only_to_other_processes(recorded):
    by_key = _bus_rows(_read(recorded.in_process)[1])
    plain: dict[str, list[bytes]] = defaultdict(list)
    for key, payload in recorded.plain:
        plain[key].append(payload)
    # the executor hands cmd/track to its robot in-process and puts it for other sessions only
    assert set(plain) - set(by_key) == {KEYS.command("track")}
    for key, messages in by_key.items():
        assert [bytes(m.data) for m in messages] == plain[key], key


def test_the_recording_replays_in_order_at_its_recorded_spacing(recorded):
    entries = load_replay(recorded.path)
    assert entries and not any("/cmd/" in e.key for e in entries)
    commands = sum(1 for key, _ in recorded.plain if "/cmd/" in key)
    assert commands >= 2  # cmd/start and the executor's cmd/track
    assert len(load_replay(recorded.path, include_commands=True)) == len(entries) + commands
    logs = np.array([e.log_time_ns for e in entries])
    assert np.all(np.diff(logs) >= 0)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    source = open_session(BusConfig(listen=(endpoint,), connect=()))
    sink = open_session(BusConfig(listen=(), connect=(endpoint,)))
    got: list[tuple[str, bytes, int]] = []
    subscriber = sink.declare_subscriber(
        KEYS.everything, lambda s: got.append((str(s.key_expr), s.payload.to_bytes(),
                                               time.monotonic_ns())))
    try:
        report = replay(entries, session=source, speed=1.0, match_timeout_s=10.0)
        ends = time.monotonic() + 10
        while len(got) < len(entries) and time.monotonic() < ends:
            time.sleep(0.02)
    finally:
        subscriber.undeclare()
        sink.close()
        source.close()
    assert report.matched
    assert [(k, p) for k, p, _ in got] == [(e.key, e.payload) for e in entries]
    expected = (logs - logs[0]) / 1e6  # ms
    # at the subscriber: schedule error plus the loopback latency, from the first put
    received_error = np.abs((np.array([t for _, _, t in got]) - report.sent_ns[0]) / 1e6 - expected)
    sent_error = _schedule_error_ms(entries, report, 1.0)
    print(f"replay of {len(entries)} messages at 1x: send error median "
          f"{np.median(sent_error):.3f} ms, p90 {np.percentile(sent_error, 90):.3f}, p95 "
          f"{np.percentile(sent_error, 95):.3f}, p99 {np.percentile(sent_error, 99):.3f}, max "
          f"{sent_error.max():.3f} ms; at the subscriber median {np.median(received_error):.3f} "
          f"ms, p90 {np.percentile(received_error, 90):.3f} ms")
    assert np.median(received_error) < 5.0
    _assert_on_schedule(entries, sent_error, speed=1.0)


def _schedule_error_ms(entries: Any, report: Any, speed: float) -> np.ndarray:
    """|time of each put after the first - recorded spacing / speed|, ms."""
    logs = np.array([e.log_time_ns for e in entries])
    sent = np.array(report.sent_ns)
    return np.abs((sent - sent[0]) - (logs - logs[0]) / speed) / 1e6


def _assert_on_schedule(entries: Any, errors: np.ndarray, *, speed: float) -> None:
    """The median below 1 ms and the 90th percentile below 5 ms (not the worst: on a shared
    2-core machine under two test workers any one sleep can be woken several ms late). A run
    that misses is retried on the first 200 messages, twice at most, so a burst of load on the
    machine does not fail it; a wrong schedule (no waits, drift, the wrong speed) fails every
    attempt."""
    tries = [errors]
    while not (np.median(tries[-1]) < 1.0 and np.percentile(tries[-1], 90) < 5.0):
        if len(tries) == 3:
            raise AssertionError("replay off schedule in 3 tries: " + "; ".join(
                f"median {np.median(e):.2f} ms, p90 {np.percentile(e, 90):.2f} ms" for e in tries))
        session = open_session(BusConfig(listen=(), connect=()))
        try:
            report = replay(entries[:200], session=session, speed=speed, match_timeout_s=0.0,
                            announce=io.StringIO())
        finally:
            session.close()
        tries.append(_schedule_error_ms(entries[:200], report, speed))


def test_replay_faster_divides_the_spacing(recorded):
    entries = load_replay(recorded.path)[:200]
    session = open_session(BusConfig(listen=(), connect=()))
    try:
        report = replay(entries, session=session, speed=4.0, match_timeout_s=0.0,
                        announce=io.StringIO())
    finally:
        session.close()
    assert not report.matched and len(report.sent_ns) == len(entries)
    logs = np.array([e.log_time_ns for e in entries])
    took = (report.sent_ns[-1] - report.sent_ns[0]) / 1e9
    assert took < (logs[-1] - logs[0]) / 1e9 / 2  # well under the 1x duration
    _assert_on_schedule(entries, _schedule_error_ms(entries, report, 4.0), speed=4.0)


def test_speed_boundaries():
    assert check_speed(MAX_SPEED) == MAX_SPEED and check_speed(1e-6) == 1e-6
    for bad in (0.0, -1.0, MAX_SPEED * (1 + 1e-9), float("nan"), float("inf")):
        with pytest.raises(InputError, match="--speed"):
            check_speed(bad)


def test_the_state_frames_are_the_forward_kinematics_of_the_recorded_angles(recorded):
    summary, rows = _read(recorded.path)
    by_topic: dict[str, list[Any]] = defaultdict(list)
    schemas: dict[str, Any] = {}
    for schema, channel, message in rows:
        by_topic[channel.topic].append(message)
        schemas[channel.topic] = (schema, channel)
    base = KEYS.base
    states = [json.loads(m.data) for m in by_topic[KEYS.state]]
    for name, proto in (("transforms", "foxglove.FrameTransforms"), ("scene", "foxglove.SceneUpdate"),
                        ("log", "foxglove.Log")):
        schema, channel = schemas[f"{base}/foxglove/{name}"]
        assert schema.name == proto and schema.encoding == "protobuf"
        assert channel.message_encoding == "protobuf"
        files = FileDescriptorSet.FromString(schema.data).file
        assert f"foxglove/{proto.split('.')[1]}.proto" in {f.name for f in files}
        # the file's own schema decodes its messages as Foxglove's published protobufs do
        pool = descriptor_pool.DescriptorPool()
        for file in files:
            pool.Add(file)
        own = message_factory.GetMessageClass(pool.FindMessageTypeByName(proto))
        reference = {"transforms": FrameTransforms, "scene": SceneUpdate, "log": Log}[name]
        for message in by_topic[f"{base}/foxglove/{name}"][:: 100]:
            assert (json_format.MessageToDict(own.FromString(message.data))
                    == json_format.MessageToDict(reference.FromString(message.data)))
    transforms = [FrameTransforms.FromString(m.data) for m in by_topic[f"{base}/foxglove/transforms"]]
    assert len(transforms) == len(states)
    model = build_jaco_model(scene=False)
    data = mujoco.MjData(model)
    hand = model.body("hand/hand").id
    moved = 0
    for state, frames, message in zip(states[::50], transforms[::50],
                                      by_topic[f"{base}/foxglove/transforms"][::50], strict=True):
        data.qpos[:6], data.qpos[6:9] = state["q"], state["fingers"]
        mujoco.mj_kinematics(model, data)
        frame = {t.child_frame_id: t for t in frames.transforms}[f"{state['robot_id']}/hand/hand"]
        assert frame.parent_frame_id == state["robot_id"]
        got = [frame.translation.x, frame.translation.y, frame.translation.z]
        assert got == pytest.approx(data.xpos[hand].tolist(), abs=1e-12)
        assert message.log_time == round(state["wall_time"] * 1e9)
        moved += not np.allclose(state["q"], states[0]["q"])
    assert moved, "the arm never moved: the task did not run"
    objects = states[-1]["objects"]
    last = {t.child_frame_id: t for t in transforms[-1].transforms}
    assert set(objects) == {"cup_1", "cup_2", "bowl"}
    for name, pose in objects.items():
        frame = last[f"{KEYS.robot_id}/{name}"]
        assert [frame.translation.x, frame.translation.y, frame.translation.z] == pose[:3]
        assert [frame.rotation.w, frame.rotation.x, frame.rotation.y, frame.rotation.z] == pose[3:]
    scene = SceneUpdate.FromString(by_topic[f"{base}/foxglove/scene"][-1].data)
    arm = [e for e in scene.entities if e.id == f"{KEYS.robot_id}/arm"]
    assert len(arm) == 1 and len(arm[0].lines[0].points) == 8
    joints_schema, _ = schemas[f"{base}/foxglove/joints"]
    validator = jsonschema.Draft202012Validator(json.loads(joints_schema.data))
    for state, message in zip(states, by_topic[f"{base}/foxglove/joints"], strict=True):
        joints = json.loads(message.data)
        validator.validate(joints)
        assert [joints["q"][f"joint_{i}"] for i in range(1, 7)] == state["q"]
    logs = [Log.FromString(m.data) for m in by_topic[f"{base}/foxglove/log"]]
    decisions = [json.loads(m.data) for m in by_topic[KEYS.decision]]
    events = [json.loads(m.data) for m in by_topic[KEYS.event]]
    assert len(logs) == len(decisions) + len(events) + len(by_topic.get(KEYS.error, []))
    assert any(f"{decisions[0]['kind']} {decisions[0]['target']}" in log.message for log in logs)
    assert {log.name for log in logs} >= {f"{KEYS.robot_id}/planner"}


def _state_payload(seq: int, wall_time: float) -> bytes:
    return json.dumps({"type": "jaco_state", "schema_version": 1, "robot_id": "jaco1",
                       "node": "robot", "seq": seq, "sim_time": seq / 100, "wall_time": wall_time,
                       "q": [4.8, 2.9, 1.0, 4.2, 1.4, 1.3], "qd": [0.0] * 6,
                       "q_target": [4.8, 2.9, 1.0, 4.2, 1.4, 1.3], "fingers": [0.2] * 3,
                       "grip_pos": [0.2, -0.25, 0.5], "tracking": False}).encode()


def test_the_file_appears_only_when_closed_and_an_abort_leaves_the_old_one(tmp_path):
    target = tmp_path / "run.mcap"
    target.write_bytes(b"old recording")
    sink = McapSink(target)
    sink.write(KEYS.state, _state_payload(0, 1000.0), 1_000_000_000_000)
    assert target.read_bytes() == b"old recording"
    sink.close()
    _, rows = _read(target)
    assert [c.topic for _, c, _ in rows][0] == KEYS.state
    second = McapSink(target)
    second.write(KEYS.state, _state_payload(1, 1000.01), 1_000_010_000_000)
    second.abort()
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
    assert len(_read(target)[1]) == len(rows)


def test_bad_payloads_and_unknown_keys_are_kept_without_a_schema(tmp_path):
    sink = McapSink(tmp_path / "bad.mcap")
    sink.write(KEYS.state, b"not json", 5)
    sink.write(KEYS.state, b'{"type": "jaco_state", "q": "nope"}', 6)
    sink.write(f"{KEYS.base}/something/new", b'{"x": 1}', 7)
    sink.write(KEYS.state, _state_payload(0, 1.0), 1_000_000_000)
    sink.close()
    _, rows = _read(tmp_path / "bad.mcap")
    invalid = [(c.topic, bytes(m.data)) for s, c, m in rows if c.metadata.get("imfo.valid") == "false"]
    assert invalid == [(KEYS.state, b"not json"), (KEYS.state, b'{"type": "jaco_state", "q": "nope"}'),
                       (f"{KEYS.base}/something/new", b'{"x": 1}')]
    assert all(s is None for s, c, _ in rows if c.metadata.get("imfo.valid") == "false")
    valid = [c for s, c, _ in rows if c.metadata.get("imfo.valid") == "true"]
    assert len(valid) == 1 and valid[0].topic == KEYS.state
    assert message_stamp_ns(b'{"wall_time": -1}') is None and message_stamp_ns(b"[]") is None
    assert message_stamp_ns(b'{"wall_time": 1.5}') == 1_500_000_000


class _FailingSink:
    def __init__(self) -> None:
        self.written: list[tuple[str, bytes, int]] = []
        self.closed = False

    def write(self, key: str, payload: bytes, stamp_ns: int) -> None:
        if payload == b"boom":
            raise OSError("disk hiccup")
        self.written.append((key, payload, stamp_ns))

    def close(self) -> None:
        self.closed = True


def test_a_recorder_survives_a_failing_write_and_takes_any_sink(capsys):
    session = open_session(BusConfig(listen=(), connect=()))
    sink = _FailingSink()
    try:
        recorder = Recorder(session=session, sink=sink, key_exprs=(KEYS.everything,))
        for payload in (b"boom", _state_payload(0, 2.0), b"{}"):
            session.put(KEYS.state, payload)
        ends = time.monotonic() + 5
        while recorder.received < 3 and time.monotonic() < ends:
            time.sleep(0.01)
        summary = recorder.close()
    finally:
        session.close()
    assert summary.received == 3 and summary.written == 2 and summary.failed == 1
    assert sink.closed and [s for _, _, s in sink.written][0] == 2_000_000_000
    assert sink.written[1][2] > 1.7e18  # no wall_time: stamped when received
    assert "disk hiccup" in capsys.readouterr().err


def _one_line_exit_2(capsys, argv: list[str], needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_bad_arguments_exit_2_with_one_line(capsys, tmp_path):
    recording = tmp_path / "r.mcap"
    sink = McapSink(recording)
    sink.write(KEYS.state, _state_payload(0, 1.0), 1_000_000_000)
    sink.close()
    for speed in ("0", "-2", "nan", "inf", "1001"):
        _one_line_exit_2(capsys, ["replay", str(recording), "--speed", speed], "--speed")
    _one_line_exit_2(capsys, ["replay", str(tmp_path / "missing.mcap")], "missing.mcap")
    (tmp_path / "notes.txt").write_text("not an mcap file")
    _one_line_exit_2(capsys, ["replay", str(tmp_path / "notes.txt")], "not a readable MCAP file")
    _one_line_exit_2(capsys, ["record", "--out", str(tmp_path / "x.mcap"), "--duration", "0"],
                     "--duration")
    _one_line_exit_2(capsys, ["record", "--out", str(tmp_path)], "is a folder")
    assert not (tmp_path / "x.mcap").exists()


def test_imfo_record_stops_after_its_duration_and_writes_a_complete_file(tmp_path, capsys):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    source = open_session(BusConfig(listen=(endpoint,), connect=()))
    out = tmp_path / "cli.mcap"
    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.is_set():
            source.put(KEYS.state, _state_payload(seq, time.time()))
            seq += 1
            time.sleep(0.01)

    thread = threading.Thread(target=publish)
    thread.start()
    try:
        started = time.monotonic()
        assert main(["record", "--connect", endpoint, "--out", str(out), "--duration", "1"]) == 0
        took = time.monotonic() - started
    finally:
        stop.set()
        thread.join()
        source.close()
    assert 1.0 <= took < 10.0
    _, rows = _read(out)
    seqs = [json.loads(m.data)["seq"] for _, c, m in rows if c.topic == KEYS.state]
    assert len(seqs) > 20 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert f"{len(rows) // 4} messages written" in capsys.readouterr().err


def test_the_docs_list_every_channel_schema_and_field():
    text = (REPO / "docs" / "recording.md").read_text()
    rows = {line.split("|")[1].strip(): line for line in text.splitlines()
            if line.startswith("| `<base>/")}
    header = {"schema_version", "robot_id", "node", "seq", "sim_time", "wall_time"}
    kinds = {**PUBLISHED_TYPES, **{f"cmd/{verb}": kind for verb, kind in COMMAND_TYPES.items()}}
    for tail, kind in kinds.items():
        row = rows[f"`<base>/{tail}`"]
        assert f"`{kind.__name__}`" in row, tail
        for field in json_schema(kind)["properties"]:
            assert f"`{field}`" in row or (field in header and "header fields" in row), (tail, field)
    for name in FOXGLOVE_TOPICS:
        assert f"`<base>/foxglove/{name}`" in rows
    joints = rows["`<base>/foxglove/joints`"]
    for field, spec in JOINTS_SCHEMA["properties"].items():
        names = [f"{field}.{sub}" for sub in spec.get("properties", {})] or [field]
        assert f"`{names[0]}`" in joints and f"`{field}" in joints, field


def test_imfo_record_ends_cleanly_on_sigterm(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    source = open_session(BusConfig(listen=(endpoint,), connect=()))
    out = tmp_path / "term.mcap"
    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.is_set():
            source.put(KEYS.state, _state_payload(seq, time.time()))
            seq += 1
            time.sleep(0.01)

    thread = threading.Thread(target=publish)
    thread.start()
    process = subprocess.Popen(runtime_cli("record", "--connect", endpoint, "--out", str(out),
                                           "--no-foxglove"),
                               stderr=subprocess.PIPE, text=True, env=subprocess_env())
    try:
        assert "recording" in process.stderr.readline()
        time.sleep(0.5)
        assert not out.exists()  # still being written under a temporary name
        process.send_signal(signal.SIGTERM)
        rest = process.communicate(timeout=30)[1]
    finally:
        stop.set()
        thread.join()
        source.close()
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, rest
    _, rows = _read(out)
    seqs = [json.loads(m.data)["seq"] for _, c, m in rows if c.topic == KEYS.state]
    assert len(seqs) > 10 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert {c.metadata["imfo.source"] for _, c, _ in rows} == {"bus"}  # --no-foxglove
    assert f"{len(rows)} messages written" in rest
    assert [p.name for p in tmp_path.iterdir()] == ["term.mcap"]


def test_imfo_replay_republishes_a_recording(tmp_path, capsys):
    recording = tmp_path / "small.mcap"
    sink = McapSink(recording)
    payloads = [_state_payload(seq, 100.0 + seq * 0.01) for seq in range(30)]
    for payload in payloads:
        sink.write(KEYS.state, payload, message_stamp_ns(payload))
    sink.write(KEYS.command("stop"), b'{"schema_version": 1}', round(100.05 * 1e9))
    sink.close()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    listener = open_session(BusConfig(listen=(endpoint,), connect=()))
    got: list[tuple[str, bytes]] = []
    subscriber = listener.declare_subscriber(
        KEYS.everything, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    try:
        started = time.monotonic()
        assert main(["replay", str(recording), "--connect", endpoint, "--speed", "2"]) == 0
        took = time.monotonic() - started
        ends = time.monotonic() + 5
        while len(got) < len(payloads) and time.monotonic() < ends:
            time.sleep(0.01)
    finally:
        subscriber.undeclare()
        listener.close()
    assert got == [(KEYS.state, payload) for payload in payloads]  # no cmd/stop without --commands
    assert took >= 0.29 / 2
    assert "30 of 30 messages replayed at 2x" in capsys.readouterr().err


def test_imfo_runtime_record_and_foxglove_flags_run_with_the_runtime(tmp_path, capsys):
    out = tmp_path / "cli_runtime.mcap"
    status = main(["runtime", "--nodes", "robot", "--fast", "--for", "0.5", "--listen",
                   f"tcp/127.0.0.1:{free_port()}", "--record", str(out), "--foxglove",
                   "127.0.0.1:0"])
    assert status == 0
    err = capsys.readouterr().err
    assert "Foxglove view on ws://127.0.0.1:" in err and f"to {out}" in err
    summary, rows = _read(out)
    seqs = [json.loads(m.data)["seq"] for _, c, m in rows if c.topic == KEYS.state]
    assert len(seqs) >= 50 and seqs == list(range(len(seqs)))  # from the first state on
    assert {c.topic for c in summary.channels.values()} >= {f"{KEYS.base}/foxglove/transforms"}
