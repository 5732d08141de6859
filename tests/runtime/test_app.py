"""The assembled runtime in-process, watched and commanded from other processes and sessions."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _fixtures_runtime import (
    REPO,
    free_port,
    run_listener,
    runtime_cli,
    send_command,
    subprocess_env,
    wait_matching,
    wait_until,
)

from imfo_runtime.runtime import BusError, Client, Runtime, RuntimeConfig
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import MAX_PAYLOAD_BYTES, ErrorReport, JacoState, StatusReport
from imfo_runtime.runtime.robot_node import CONTROL_SWITCH_INTERVAL_S

KEYS = KeySpace()


@pytest.mark.parametrize("rate", [100.0, 500.0])
async def test_states_reach_a_subscriber_process_at_the_control_rate(runtime_endpoint, start_runtime, rate):
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",), rate_hz=rate)
    count = int(rate * 1.5)
    lines = await run_listener(runtime_endpoint, KEYS.state, count=count)
    states = [line["message"] for line in lines]
    assert len(states) == count and {line["key"] for line in lines} == {KEYS.state}
    seqs = np.array([s["seq"] for s in states])
    steps = np.diff(seqs)
    # States are published with CongestionControl.DROP (runtime.outbox): on a loaded machine
    # (CI, 2 cores) Zenoh's TX task starved for 16 batches (32 ms at 500 Hz) drops one, by
    # design. So: in order, never twice, sim_time one control period per seq step, and at
    # most 1 % lost.
    assert (steps >= 1).all(), "a state came twice or out of order"
    lost = int(seqs[-1] - seqs[0] + 1 - count)
    assert lost <= count // 100, (f"{lost} of {count} states lost (the runtime counted "
                                  f"{runtime.hub.dropped} dropped): more than congestion explains")
    sim_times = np.array([s["sim_time"] for s in states])
    assert np.allclose(np.diff(sim_times), steps / rate)
    span = states[-1]["wall_time"] - states[0]["wall_time"]
    assert span == pytest.approx((seqs[-1] - seqs[0]) / rate, rel=0.1)
    received = np.array([line["received"] for line in lines])
    assert (received[-1] - received[0]) == pytest.approx((seqs[-1] - seqs[0]) / rate, rel=0.15)
    first = states[0]
    assert first["type"] == "jaco_state" and first["schema_version"] == 1
    assert len(first["q"]) == 6 and len(first["qd"]) == 6 and len(first["fingers"]) == 3
    assert len(first["grip_pos"]) == 3 and first["tracking"] is False


def _docs_example() -> str:
    text = (REPO / "docs" / "messages.md").read_text()
    section = text.split("## Reading the stream with plain Zenoh", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


async def test_the_plain_zenoh_example_in_the_docs_reads_the_stream(runtime_endpoint, start_runtime, tmp_path):
    code = _docs_example()
    assert len(code.strip().splitlines()) <= 11 and "imfo_runtime" not in code
    assert "tcp/127.0.0.1:7447" in code
    script = tmp_path / "reader.py"
    script.write_text(code.replace("tcp/127.0.0.1:7447", runtime_endpoint))
    await start_runtime(runtime_endpoint, nodes=("robot",))
    process = await asyncio.create_subprocess_exec(
        sys.executable, str(script), stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE, cwd=tmp_path)
    out, err = await asyncio.wait_for(process.communicate(), 60)
    assert process.returncode == 0, err.decode()
    rows = [line.split(" ", 2) for line in out.decode().splitlines()]
    assert len(rows) == 100
    seqs = [int(seq) for seq, _, _ in rows]
    assert seqs == list(range(seqs[0], seqs[0] + 100))
    assert all(len(json.loads(q)) == 6 for _, _, q in rows)


async def test_decisions_trajectories_and_events_reach_another_process(runtime_endpoint, start_runtime):
    runtime = await start_runtime(runtime_endpoint, clock="fast")
    keys = (KEYS.decision, KEYS.trajectory, KEYS.event)
    listener = asyncio.ensure_future(run_listener(runtime_endpoint, *keys, count=20))
    await wait_until(lambda: runtime.hub.publisher("trajectory")._publisher.matching_status.matching,
                     timeout=30, what="the listener process")
    with Client(connect=runtime_endpoint) as client:
        outcome = client.send("start", {"object": "bowl", "deadline": 30, "task_id": "far"})
    assert outcome.ok
    lines = await listener
    by_key: dict[str, list[dict]] = {}
    for line in lines:
        by_key.setdefault(line["key"], []).append(line["message"])
    assert [d["kind"] for d in by_key[KEYS.decision]] == ["reach", "grasp", "place"]
    assert all(d["task_id"] == "far" and d["deadline"] == 30.0 for d in by_key[KEYS.decision])
    trajectories = by_key[KEYS.trajectory]
    assert [t["target"] for t in trajectories] == ["bowl"] * 3
    assert all(np.asarray(t["joints"]).shape == (len(t["times"]), 6) for t in trajectories)
    events = [e["event"] for e in by_key[KEYS.event]]
    assert events[0] == "task_start" and events[-1] == "task_done"
    assert events.count("action_end") == 3 and events.count("track_finished") == 3


def _malformed_payloads(count: int) -> list[tuple[str, bytes]]:
    garbage = bytes(range(256)) * (3 * MAX_PAYLOAD_BYTES // 256)  # 6 MiB of binary garbage
    cases = [
        ("start", b"not json"),
        ("start", b'{"schema_version": 7}'),
        ("deadline", b'{"schema_version": 1, "deadline": "tomorrow"}'),
        ("deadline", b'{"schema_version": 1, "deadline": -5}'),
        ("speed", b'{"schema_version": 1, "speed_scale": 3}'),
        ("goto", b'{"schema_version": 1, "q": [0, 0, 0, 0, 0, 0]}'),  # outside joint_2/3 limits
        ("goto", b'{"schema_version": 1, "q": [1e9, 0, 0, 0, 0, 0]}'),
        ("track", b'{"schema_version": 1, "track_id": "x", "times": [0], "q": []}'),
        ("launch", b'{"schema_version": 1}'),
        ("stop", b'{"schema_version": 1, "extra": true}'),
    ]
    payloads = [cases[i % len(cases)] for i in range(count - 3)]
    payloads += [("start", garbage), ("track", b"[" * (MAX_PAYLOAD_BYTES + 10)), ("goto", garbage[:4096])]
    return payloads


async def test_ten_thousand_malformed_commands_are_answered_and_a_good_one_still_works(
        runtime_endpoint, start_runtime, zenoh_peer, collect_messages):
    runtime = await start_runtime(runtime_endpoint, clock="fast")
    session = zenoh_peer(runtime_endpoint)
    errors, events = collect_messages(session, KEYS.error), collect_messages(session, KEYS.event)
    await wait_matching(session, KEYS.command("start"))
    payloads = _malformed_payloads(10_000)
    steps_before = runtime.nodes[0].steps
    for verb, payload in payloads:
        send_command(session, f"{KEYS.base}/cmd/{verb}", payload)
    await wait_until(lambda: len(errors.raw) >= 10_000, timeout=60, what="10,000 error answers")
    reports = errors.of(ErrorReport)
    assert len(reports) == 10_000 and runtime.hub.errors == 10_000
    assert sorted(r.count for r in reports) == list(range(1, 10_001))
    assert all("\n" not in r.error for r in reports)
    assert {r.key.rsplit("/", 1)[1] for r in reports} == {"start", "deadline", "speed", "goto",
                                                          "track", "launch", "stop"}
    big = [r for r in reports if r.payload_bytes > MAX_PAYLOAD_BYTES]
    assert len(big) == 2 and all("exceeds the limit" in r.error for r in big)
    assert runtime.nodes[0].steps > steps_before  # the control loop kept running
    send_command(session, KEYS.command("start"), b'{"schema_version": 1, "task_id": "good"}')
    await wait_until(lambda: events.events("action_start"), timeout=20, what="the good task")
    assert events.events("task_start")[0].task_id == "good"
    assert len(errors.of(ErrorReport)) == 10_000


async def test_a_subscriber_killed_mid_stream_does_not_disturb_the_runtime(
        runtime_endpoint, start_runtime, zenoh_peer, collect_messages):
    runtime = await start_runtime(runtime_endpoint, nodes=("robot",))
    process = await asyncio.create_subprocess_exec(
        *runtime_cli("listen", KEYS.state, "--json", "--connect", runtime_endpoint),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL, env=subprocess_env())
    for _ in range(20):  # it is mid-stream
        assert await asyncio.wait_for(process.stdout.readline(), 30)
    states = collect_messages(zenoh_peer(runtime_endpoint), KEYS.state)
    await wait_until(lambda: len(states.of(JacoState)) >= 20, what="states here")
    process.kill()
    await process.wait()
    killed_at, steps_before = time.time(), runtime.nodes[0].steps
    await asyncio.sleep(1.0)
    after = [s for s in states.of(JacoState) if s.wall_time > killed_at]
    seqs = [s.seq for s in states.of(JacoState)]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "states were lost"
    assert len(after) >= 90  # 100 Hz carried on
    assert runtime.failure is None and runtime.nodes[0].steps - steps_before >= 90


async def test_a_second_runtime_on_the_same_port_gets_a_one_line_error(runtime_endpoint, start_runtime):
    await start_runtime(runtime_endpoint, nodes=("robot",))
    second = Runtime(RuntimeConfig(nodes=("planner",), listen=(runtime_endpoint,), unsigned=True))
    with pytest.raises(BusError, match="address already in use") as info:
        await second.start()
    assert "\n" not in str(info.value) and runtime_endpoint in str(info.value)


async def test_status_queryable_and_liveliness_tokens(runtime_endpoint, start_runtime):
    runtime = await start_runtime(runtime_endpoint, clock="fast")
    with Client(connect=runtime_endpoint) as client:
        await wait_until(lambda: len(client.alive_nodes()) == 3, what="three liveliness tokens")
        assert client.alive_nodes() == ["executor", "planner", "robot"]
        client.send("deadline", b"{}")  # refused: counted in status
        reports = {r.node: r for r in client.status()}
        assert set(reports) == {"robot", "planner", "executor"}
        assert all(isinstance(r, StatusReport) and r.clock == "fast" for r in reports.values())
        assert reports["robot"].detail["plant"]["substeps"] == 5
        assert reports["executor"].detail["reproducer"] == "world-posture-min-jerk"
        assert reports["planner"].errors == 1
        await runtime.stop()
        await wait_until(lambda: client.alive_nodes(timeout_s=0.5) == [], what="tokens withdrawn")


async def test_run_for_stops_after_simulated_seconds(runtime_endpoint):
    runtime = Runtime(RuntimeConfig(nodes=("robot",), listen=(runtime_endpoint,), clock="fast", run_for=2.0,
                                    unsigned=True))
    await runtime.start()
    await asyncio.wait_for(runtime.wait(), 30)
    await asyncio.sleep(0.1)  # a slow close: the loop still turns (a period a turn)
    await runtime.stop()
    assert 2.0 <= runtime.clock.sim_time < 2.2
    # Unpaced: never waited for the wall clock (a wall-time bound fails on a loaded machine).
    assert runtime.clock.paced_s == 0.0
    # no control step (no physics) past the end, however long the close takes: one per tick
    robot = next(node for node in runtime.nodes if node.name == "robot")
    assert robot.steps == round(runtime.clock.sim_time * runtime.clock.rate_hz)


async def test_the_realtime_clock_waits_for_the_wall_clock(runtime_endpoint):
    runtime = Runtime(RuntimeConfig(nodes=("robot",), listen=(runtime_endpoint,),
                                    clock="realtime", run_for=0.5, unsigned=True))
    await runtime.start()
    await asyncio.wait_for(runtime.wait(), 30)
    await runtime.stop()
    assert 0.5 <= runtime.clock.sim_time < 0.7
    assert runtime.clock.paced_s > 0.05  # it waits out what each 10 ms period leaves
    # the control loop's wake-ups wait at most this long for the GIL
    assert sys.getswitchinterval() <= CONTROL_SWITCH_INTERVAL_S


async def test_nodes_in_separate_processes_meet_over_zenoh(runtime_endpoint, start_runtime, zenoh_peer, collect_messages):
    robot = await asyncio.create_subprocess_exec(
        *runtime_cli("runtime", "--nodes", "robot", "--fast", "--listen", runtime_endpoint,
                     "--unsigned"),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE, env=subprocess_env())
    try:
        assert b"up on" in await asyncio.wait_for(robot.stderr.readline(), 60)
        local = f"tcp/127.0.0.1:{free_port()}"
        runtime = await start_runtime(local, nodes=("planner", "executor"), clock="fast",
                                      connect=(runtime_endpoint,))
        events = collect_messages(zenoh_peer(runtime_endpoint), KEYS.event)
        await wait_until(lambda: runtime.nodes[1]._latest_q is not None, timeout=20,
                         what="states from the robot process")
        with Client(connect=local) as client:
            assert client.send("start", {"object": "cup_1", "deadline": 25}).ok
        await wait_until(lambda: events.events("task_done"), timeout=60, what="task_done")
        assert len(events.events("track_finished")) == 3
        assert {e.node for e in events.events("track_finished")} == {"robot"}
        assert runtime.clock.sim_time > 20.0  # followed the remote robot's simulated time
    finally:
        robot.send_signal(signal.SIGTERM)
        assert await asyncio.wait_for(robot.wait(), 10) == 0


def _acl_files(tmp_path: Path, runtime_endpoint: str) -> dict[str, Path]:
    text = (REPO / "docs" / "messages.md").read_text()
    section = text.split("## Access control: only one user may send commands", 1)[1]
    acl = re.search(r"```json5\n(.*?)```", section, re.S).group(1)
    users = tmp_path / "users.txt"
    users.write_text("operator:op-secret\nviewer:view-secret\n")
    runtime = tmp_path / "runtime.json5"
    runtime.write_text(acl.replace("tcp/127.0.0.1:7447", runtime_endpoint)
                       .replace("/etc/imfo/users.txt", str(users)))
    files = {"runtime": runtime}
    for user, password in (("operator", "op-secret"), ("viewer", "view-secret")):
        files[user] = tmp_path / f"{user}.json5"
        client = {"mode": "peer", "connect": {"endpoints": [runtime_endpoint]},
                  "transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}
        files[user].write_text(json.dumps(client))  # JSON is JSON5
    return files


async def test_access_control_example_lets_only_the_operator_send_commands(tmp_path, collect_messages):
    runtime_endpoint = f"tcp/127.0.0.1:{free_port()}"
    files = _acl_files(tmp_path, runtime_endpoint)
    runtime = Runtime(RuntimeConfig(zenoh_config=files["runtime"], clock="fast"))
    await runtime.start()
    try:
        with Client(zenoh_config=files["viewer"]) as viewer, \
                Client(zenoh_config=files["operator"]) as operator:
            states = collect_messages(viewer.session, KEYS.state)
            events = collect_messages(viewer.session, KEYS.event)
            await wait_until(lambda: states.of(JacoState), what="states for the viewer")
            viewer.send("start", {"task_id": "from-viewer"})
            await asyncio.sleep(0.5)
            assert runtime.nodes[2].session is None and not events.events("task_start")
            assert operator.send("start", {"task_id": "from-operator"}).ok
            await wait_until(lambda: events.events("task_start"), what="the operator's task")
            assert events.events("task_start")[0].task_id == "from-operator"
    finally:
        await runtime.stop()


async def test_the_notebook_client_api_follows_states_and_sends_deadlines(runtime_endpoint, start_runtime):
    from imfo_runtime.errors import InputError
    from imfo_runtime.runtime import send_deadline, subscribe_states

    await start_runtime(runtime_endpoint, clock="fast")
    states: list[JacoState] = []
    handle = subscribe_states(states.append, connect=runtime_endpoint)
    try:
        await wait_until(lambda: len(states) >= 10, what="states through subscribe_states")
        assert all(isinstance(s, JacoState) and len(s.q) == 6 for s in states[:10])
        with pytest.raises(InputError, match="no task is running"):
            await asyncio.to_thread(send_deadline, 12.0, connect=runtime_endpoint)
        with pytest.raises(InputError, match="deadline -1"):
            send_deadline(-1.0, connect=runtime_endpoint)
    finally:
        handle.close()


@pytest.mark.slow
async def test_a_trained_latent_model_drives_the_executor(runtime_endpoint, start_runtime, zenoh_peer, collect_messages,
                                                          tmp_path):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.synth import generate_demos
    from imfo_runtime.learning.model import save_model, train_imfo
    from imfo_runtime.runtime.messages import LatentTrajectory
    from imfo_runtime.runtime.wiring import runner_from_model

    demos = generate_demos(seed=0, per_speed=3, frames=30)
    model = train_imfo(demos, seed=0, num_steps=30, num_inducing=20, inverse_samples=200,
                       inverse_heldout=50)
    demos_path, model_path = tmp_path / "demos.npz", tmp_path / "model.npz"
    save_demos(demos, demos_path)
    save_model(model, model_path)
    runner, info = runner_from_model(model_path=model_path, demos_path=demos_path,
                                     executor="builtin")
    assert info["reproducer"] == "imfo-latent"
    await start_runtime(runtime_endpoint, clock="fast", runner=runner, runner_info=info)
    seen = collect_messages(zenoh_peer(runtime_endpoint), KEYS.everything)
    start = await wait_matching(zenoh_peer(runtime_endpoint), KEYS.command("start"))
    start.put(b'{"schema_version": 1, "object": "cup_1", "deadline": 30}')
    await wait_until(lambda: seen.events("task_done"), timeout=300, what="task_done")
    trajectories = seen.of(LatentTrajectory)
    assert [t.kind for t in trajectories] == ["reach", "grasp", "place"]
    for trajectory in trajectories:
        assert trajectory.source == "imfo-latent"
        hls = np.asarray(trajectory.hls)
        assert hls.shape == (len(trajectory.times), 2) and np.ptp(hls, axis=0).max() > 0
        assert np.asarray(trajectory.rls).shape == hls.shape


def test_the_clock_stops_at_its_end_and_never_passes_it():
    """``run_for`` ends simulated time (``Clock.end``): a loaded machine's slow close used to
    let an unpaced robot loop simulate 0.6 s past ``--for 2``."""
    from imfo_runtime.runtime.clock import Clock

    clock = Clock(mode="fast", rate_hz=100.0, end=0.05)
    times = [clock.tick() for _ in range(20)]
    assert times[:5] == pytest.approx([0.01, 0.02, 0.03, 0.04, 0.05])
    assert times[5:] == [times[4]] * 15 and clock.at_end
    assert not Clock(mode="fast").at_end  # no end: never
    # a process without a robot follows the robot's time, and its end with it
    follower = Clock(mode="fast", end=0.05)
    follower.observe(0.04)
    assert not follower.at_end
    follower.observe(0.05)
    assert follower.at_end


async def test_a_clock_at_its_end_waits_a_period_a_turn_instead_of_spinning():
    from imfo_runtime.runtime.clock import Clock

    clock = Clock(mode="fast", rate_hz=20.0, end=0.05)
    clock.tick()
    started = time.monotonic()
    await clock.pace()  # at the end: a period (50 ms), not a bare yield
    assert time.monotonic() - started >= 0.045 and clock.paced_s == 0.0
    waited: list[float] = []
    assert not clock.block_until_due(lambda s: waited.append(s) or False)
    assert waited == [pytest.approx(0.05)]
