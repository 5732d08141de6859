"""`imfo router` (zenoh's router mode) between real processes on loopback: the config it builds,
states and commands through it, the access-control example enforced by it, and TLS.

The process tests run the example files of docs/zenoh/ (ports and paths replaced) and the
certificate commands of docs/zenoh-router.md, so the documentation is what is tested.
"""

from __future__ import annotations

import asyncio
import json
import re
import shutil
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest
from _fixtures_runtime import REPO, Collector, free_port, runtime_cli, subprocess_env, wait_until

from imfo_runtime.cli import main
from imfo_runtime.errors import InputError
from imfo_runtime.runtime import BusError, Client
from imfo_runtime.runtime.bus import non_loopback_endpoints
from imfo_runtime.runtime.keys import KeySpace
from imfo_runtime.runtime.messages import JacoState, TaskEvent, encode
from imfo_runtime.runtime.router import (
    DEFAULT_ROUTER_ENDPOINT,
    RouterConfig,
    open_router,
    router_listen_endpoints,
    router_zenoh_config,
)

KEYS = KeySpace()
ZENOH_DOCS = REPO / "docs" / "zenoh"
DOC_TCP = "tcp/127.0.0.1:7447"
DOC_TLS = "tls/127.0.0.1:7448"


def _get(config: Any, key: str) -> Any:
    return json.loads(config.get_json(key))


def _docs_config(tmp_path: Path, name: str, *, out: str | None = None, **replace: str) -> Path:
    """A copy of ``docs/zenoh/<name>`` in ``tmp_path`` (as ``out``), each key of ``replace``
    (text that must be in the file) replaced by its value."""
    text = (ZENOH_DOCS / name).read_text()
    for old, new in replace.items():
        assert old in text, f"{old!r} is not in docs/zenoh/{name}"
        text = text.replace(old, new)
    path = tmp_path / (out or name)
    path.write_text(text)
    return path


# ---- the router's config (no processes) ---------------------------------------------------------

def test_the_default_router_listens_on_loopback_with_scouting_and_shared_memory_off():
    config = router_zenoh_config(RouterConfig())
    assert _get(config, "mode") == "router"
    assert _get(config, "listen/endpoints") == [DEFAULT_ROUTER_ENDPOINT]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "transport/shared_memory/enabled") is False
    assert _get(config, "access_control/enabled") is False


def test_a_file_cannot_turn_scouting_or_shared_memory_on_and_its_listen_is_kept(tmp_path):
    path = tmp_path / "r.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:7999"] },'
                    ' scouting: { multicast: { enabled: true } },'
                    ' transport: { shared_memory: { enabled: true } } }')
    config = router_zenoh_config(RouterConfig(config_file=path))
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7999"]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "transport/shared_memory/enabled") is False
    config = router_zenoh_config(RouterConfig(config_file=path, listen=("tcp/127.0.0.1:7001",)))
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7001"]  # --listen wins


def test_a_router_files_remote_endpoint_is_refused_without_allow_remote(tmp_path):
    path = tmp_path / "wide.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    with pytest.raises(InputError, match=r"^zenoh config '.*wide\.json5' listen/endpoints: "
                                         r"endpoint tcp/0\.0\.0\.0:7447 is not loopback"):
        router_zenoh_config(RouterConfig(config_file=path))
    allowed = router_zenoh_config(RouterConfig(config_file=path, allow_remote=True))
    assert _get(allowed, "listen/endpoints") == ["tcp/0.0.0.0:7447"]


def test_a_file_without_listen_gets_loopback_not_zenohs_every_interface_default(tmp_path):
    path = tmp_path / "r.json5"
    path.write_text("{ mode: 'router' }")
    assert _get(router_zenoh_config(RouterConfig(config_file=path)), "listen/endpoints") == [
        DEFAULT_ROUTER_ENDPOINT]
    assert router_listen_endpoints(listen=None, file_listen={"router": ["tcp/[::]:7447"]}) == (
        DEFAULT_ROUTER_ENDPOINT,)
    assert router_listen_endpoints(listen=None, file_listen={"router": ["tcp/127.0.0.1:9"]}) == (
        "tcp/127.0.0.1:9",)


@pytest.mark.parametrize("name", ["router.json5", "router-acl.json5", "router-tls.json5"])
def test_the_documented_router_files_load_as_routers_on_loopback(name):
    config = router_zenoh_config(RouterConfig(config_file=ZENOH_DOCS / name))
    assert _get(config, "mode") == "router"
    assert non_loopback_endpoints(_get(config, "listen/endpoints")) == ()
    assert _get(config, "access_control/enabled") is (name != "router.json5")


@pytest.mark.parametrize("name", ["client.json5", "client-acl.json5", "client-tls.json5"])
def test_a_client_file_is_refused_by_the_router(name):
    with pytest.raises(BusError, match=rf"{re.escape(name)}'?: mode 'client' is not 'router'"):
        router_zenoh_config(RouterConfig(config_file=ZENOH_DOCS / name))


def test_malformed_or_empty_listen_endpoints_are_refused():
    with pytest.raises(BusError, match=r"router listen endpoint '127.0.0.1:7447' must look like tcp/"):
        router_zenoh_config(RouterConfig(listen=("127.0.0.1:7447",)))
    with pytest.raises(BusError, match=r"router listen endpoints are empty"):
        router_listen_endpoints(listen=(), file_listen=None)


def test_the_cli_refuses_a_missing_config_with_one_line_and_status_2(tmp_path, capsys):
    assert main(["router", "--config", str(tmp_path / "nope.json5")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.json5' does not exist" in err


def test_the_cli_router_warns_for_an_endpoint_other_machines_reach(monkeypatch, capsys):
    from imfo_runtime.runtime import router as router_module

    def refuse(router: RouterConfig) -> Any:  # stop before binding anything but the loopback
        raise BusError("not opened in this test")

    monkeypatch.setattr(router_module, "open_router", refuse)
    assert main(["router", "--listen", "tcp/0.0.0.0:7447"]) == 2  # refused before anything
    assert capsys.readouterr().err.strip() == (
        "imfo: error: --listen: endpoint tcp/0.0.0.0:7447 is not loopback (other machines could "
        "connect); give --allow-remote to listen there, or use tcp/127.0.0.1:PORT")
    assert main(["router", "--listen", "tcp/0.0.0.0:7447", "--allow-remote"]) == 2
    err = capsys.readouterr().err
    assert "imfo router: warning: tcp/0.0.0.0:7447 is reachable from other machines" in err
    assert main(["router", "--listen", "tcp/127.0.0.1:7447"]) == 2
    assert "warning" not in capsys.readouterr().err


def test_a_second_router_on_a_taken_port_gets_a_one_line_error():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    first = open_router(RouterConfig(listen=(endpoint,)))
    try:
        with pytest.raises(BusError, match=rf"cannot listen on {endpoint}: address already in use"):
            open_router(RouterConfig(listen=(endpoint,)))
    finally:
        first.close()


def test_two_linked_routers_carry_a_put_from_a_client_of_one_to_a_client_of_the_other():
    first, second = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    router_a = open_router(RouterConfig(listen=(first,)))
    router_b = open_router(RouterConfig(listen=(second,), connect=(first,)))
    try:
        with _client(first) as publisher, _client(second) as subscriber:
            got = Collector(subscriber.session, "imfo/jaco1/**")
            publisher_handle = publisher.session.declare_publisher("imfo/jaco1/probe")
            asyncio.run(wait_until(lambda: publisher_handle.matching_status.matching, timeout=10,
                                   what="the subscriber behind the second router"))
            publisher_handle.put(b'"across"')
            asyncio.run(wait_until(lambda: got.raw, timeout=5, what="the put"))
            assert got.raw == [("imfo/jaco1/probe", b'"across"')]
    finally:
        router_b.close()
        router_a.close()


def _client(endpoint: str) -> Client:
    """A client-mode process-like session on ``endpoint`` (the documented client.json5)."""
    config = ZENOH_DOCS / "client.json5"
    return Client(connect=(endpoint,), zenoh_config=config)


# ---- real processes -----------------------------------------------------------------------------

class Processes:
    """Subprocesses started for one test; SIGTERM then SIGKILL for the ones left at the end."""

    def __init__(self) -> None:
        self.started: list[asyncio.subprocess.Process] = []

    async def start(self, argv: list[str], *, ready: bytes = b" up on ",
                    timeout: float = 60.0, cwd: Path = REPO) -> asyncio.subprocess.Process:
        """Start ``argv`` in ``cwd``; return once a stderr line holds ``ready``."""
        process = await asyncio.create_subprocess_exec(
            *argv, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
            env=subprocess_env(), cwd=cwd)
        self.started.append(process)
        seen: list[bytes] = []
        while True:
            line = await asyncio.wait_for(process.stderr.readline(), timeout)
            seen.append(line)
            if ready in line:
                return process
            if not line:
                raise AssertionError(f"{argv[3:]} ended before {ready!r}: {b''.join(seen).decode()}")

    async def stop(self, process: asyncio.subprocess.Process) -> tuple[int, str]:
        """SIGTERM ``process``; its exit status and the rest of its stderr."""
        process.send_signal(signal.SIGTERM)
        err = await asyncio.wait_for(process.stderr.read(), 15)
        return await asyncio.wait_for(process.wait(), 5), err.decode()

    async def close(self) -> None:
        for process in self.started:
            if process.returncode is None:
                process.send_signal(signal.SIGTERM)
                try:
                    await asyncio.wait_for(process.wait(), 10)
                except TimeoutError:
                    process.kill()
                    await process.wait()


@pytest.fixture
async def processes():
    started = Processes()
    yield started
    await started.close()


def _runtime(config: Path) -> list[str]:
    # 50 Hz realtime keeps two shared cores free enough for the other processes.
    return runtime_cli("runtime", "--rate", "50", "--zenoh-config", str(config))


async def test_states_and_commands_pass_through_the_router_between_processes(tmp_path, processes):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = await processes.start(runtime_cli("router", "--listen", endpoint))
    client_file = _docs_config(tmp_path, "client.json5", **{DOC_TCP: endpoint})
    await processes.start(_runtime(client_file))
    listener = await asyncio.create_subprocess_exec(
        *runtime_cli("listen", KEYS.state, "--json", "--count", "5", "--zenoh-config", str(client_file)),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=subprocess_env())
    with Client(zenoh_config=client_file) as watcher:
        events = Collector(watcher.session, KEYS.event)
        sender = await asyncio.create_subprocess_exec(
            *runtime_cli("send", "start", "--task-id", "via-router", "--zenoh-config",
                         str(client_file)),
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=subprocess_env())
        out, err = await asyncio.wait_for(sender.communicate(), 30)
        assert sender.returncode == 0, err.decode()
        assert out.decode().startswith("sent imfo/jaco1/cmd/start")
        await wait_until(lambda: events.events("task_start"), timeout=10, what="task_start")
        assert events.events("task_start")[0].task_id == "via-router"
    out, err = await asyncio.wait_for(listener.communicate(), 30)
    assert listener.returncode == 0, err.decode()
    states = [json.loads(line) for line in out.decode().splitlines()]
    assert len(states) == 5 and {s["message"]["type"] for s in states} == {"jaco_state"}
    assert {s["message"]["node"] for s in states} == {"robot"}
    status, err = await processes.stop(router)
    assert status == 0 and "imfo router: stopped" in err


def _forged_state() -> bytes:
    return encode(JacoState(robot_id="jaco1", node="robot", seq=0, sim_time=0.0, wall_time=0.0,
                            q=(9.0,) * 6, qd=(0.0,) * 6, q_target=(9.0,) * 6, fingers=(0.0,) * 3,
                            grip_pos=(0.0,) * 3, tracking=False, track_id="forged"))


def _forged_track_finished() -> bytes:
    return encode(TaskEvent(robot_id="jaco1", node="robot", seq=0, sim_time=0.0, wall_time=0.0,
                            event="track_finished", task_id="forged"))


def _forged(collector: Collector) -> list[tuple[str, bytes]]:
    return [(key, payload) for key, payload in collector.raw if b"forged" in payload]


async def _check_forgeries_stop_at_the_router(*, observer: Client, forgers: list[Client]) -> None:
    """Each forger puts a fake state and a fake ``track_finished``; the observer gets real states
    from the runtime process but none of the fakes, though each forger's own session saw its put."""
    seen = Collector(observer.session, KEYS.everything)
    await wait_until(lambda: any(isinstance(m, JacoState) for m in seen.messages), timeout=20,
                     what="the runtime's states at the observer")
    own = []
    for forger in forgers:
        own.append(Collector(forger.session, KEYS.everything))
        forger.session.put(KEYS.state, _forged_state(), encoding="application/json")
        forger.session.put(KEYS.event, _forged_track_finished(), encoding="application/json")
    await asyncio.sleep(1.0)
    for collector in own:  # the forgery was sent: the forger's own subscriber saw it
        assert {key for key, _ in _forged(collector)} == {KEYS.state, KEYS.event}
    assert _forged(seen) == []
    assert len(seen.of(JacoState)) > 10  # while real states kept coming through the router


async def test_router_access_control_lets_only_jaco1_publish_and_only_the_operator_command(
        tmp_path, processes):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    users = tmp_path / "users.txt"
    users.write_text("jaco1:jaco1-secret\noperator:op-secret\nviewer:view-secret\n")
    router_file = _docs_config(tmp_path, "router-acl.json5",
                               **{DOC_TCP: endpoint, "/etc/imfo/users.txt": str(users)})
    login = 'user: "operator", password: "op-secret"'

    def client_as(user: str, password: str) -> Path:
        return _docs_config(tmp_path, "client-acl.json5", out=f"{user}-{password}.json5",
                            **{DOC_TCP: endpoint, login: f'user: "{user}", password: "{password}"'})

    await processes.start(runtime_cli("router", "--config", str(router_file)))
    await processes.start(_runtime(client_as("jaco1", "jaco1-secret")))
    with Client(zenoh_config=client_as("viewer", "view-secret")) as viewer, \
            Client(zenoh_config=client_as("operator", "op-secret")) as operator, \
            Client(zenoh_config=client_as("viewer", "view-secret")) as observer:
        await _check_forgeries_stop_at_the_router(observer=observer, forgers=[viewer, operator])
        events = Collector(observer.session, KEYS.event)
        viewer.send("start", {"task_id": "from-viewer"})  # "sent", then denied at the router
        await asyncio.sleep(1.0)
        assert events.events("task_start") == []
        assert operator.send("start", {"task_id": "from-operator"}).ok
        await wait_until(lambda: events.events("task_start"), timeout=10, what="the operator's task")
        assert [e.task_id for e in events.events("task_start")] == ["from-operator"]
    with pytest.raises(BusError, match=r"cannot open the zenoh session: Unable to connect"):
        Client(zenoh_config=client_as("jaco1", "wrong-secret"))


def _certificates(tmp_path: Path) -> Path:
    """Run the certificate block of docs/zenoh-router.md in a fresh folder; return the folder."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is not installed")
    text = (REPO / "docs" / "zenoh-router.md").read_text()
    script = re.search(r"```bash\n(.*?)```", text.split("## TLS", 1)[1], re.S).group(1)
    folder = tmp_path / "tls"
    folder.mkdir()
    subprocess.run(["bash", "-c", script], cwd=folder, check=True, capture_output=True, timeout=60)
    return folder


async def test_tls_router_serves_certified_clients_and_refuses_plain_tcp_and_uncertified_ones(
        tmp_path, processes):
    certs = _certificates(tmp_path)
    port = free_port()
    paths = {"/etc/imfo/tls/": f"{certs}/", DOC_TLS: f"tls/127.0.0.1:{port}"}
    router_file = _docs_config(tmp_path, "router-tls.json5", **paths)

    def client_as(name: str) -> Path:
        return _docs_config(tmp_path, "client-tls.json5", out=f"{name}-tls.json5", **paths,
                            **{"/operator.": f"/{name}."})

    await processes.start(runtime_cli("router", "--config", str(router_file)))
    await processes.start(_runtime(client_as("jaco1")))
    with Client(zenoh_config=client_as("operator")) as operator, \
            Client(zenoh_config=client_as("viewer")) as viewer:
        await _check_forgeries_stop_at_the_router(observer=operator, forgers=[viewer])
        events = Collector(operator.session, KEYS.event)
        assert operator.send("start", {"task_id": "over-tls"}).ok
        await wait_until(lambda: events.events("task_start"), timeout=10, what="the task over TLS")
    plain = _docs_config(tmp_path, "client.json5", out="plain.json5",
                         **{DOC_TCP: f"tcp/127.0.0.1:{port}"})
    with pytest.raises(BusError, match=r"cannot open the zenoh session: Unable to connect"):
        Client(zenoh_config=plain)
    text = client_as("operator").read_text()
    no_certificate = tmp_path / "no-certificate.json5"
    no_certificate.write_text(re.sub(r"\n\s*(enable_mtls|connect_certificate|connect_private_key):.*",
                                     "", text))
    assert "connect_certificate" not in no_certificate.read_text()
    with pytest.raises(BusError, match=r"cannot open the zenoh session: Unable to connect"):
        Client(zenoh_config=no_certificate)


async def test_two_robots_on_one_router_keep_their_key_spaces_and_report_their_bases(
        tmp_path, processes):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    await processes.start(runtime_cli("router", "--listen", endpoint))
    client_file = _docs_config(tmp_path, "client.json5", **{DOC_TCP: endpoint})
    bases = {"jaco1": (0.0, 0.0, 0.0), "jaco2": (1.13, 0.0, -3.0)}
    for robot, base in bases.items():
        up = await processes.start(_runtime(client_file) + [
            "--robot", robot, "--base", ",".join(f"{v:g}" for v in base)])
        assert up.returncode is None
    with Client(zenoh_config=client_file, robot_id="jaco2") as second, \
            Client(zenoh_config=client_file) as first:
        states = Collector(first.session, "imfo/*/jaco/state")
        events = Collector(first.session, "imfo/*/task/event")
        await wait_until(lambda: {m.robot_id for m in states.of(JacoState)} == set(bases),
                         timeout=20, what="both robots' states")
        # Each robot publishes only under its own key space.
        assert all(key == f"imfo/{m.robot_id}/jaco/state"
                   for (key, _), m in zip(list(states.raw), list(states.messages), strict=False))
        assert second.send("start", {"task_id": "second-only"}).ok
        await wait_until(lambda: events.events("task_start"), timeout=10, what="task_start")
        await asyncio.sleep(0.5)
        starts = [(m.robot_id, m.task_id) for m in events.events("task_start")]
        assert starts == [("jaco2", "second-only")]
        for client, robot in ((first, "jaco1"), (second, "jaco2")):
            robot_status = [r for r in client.status() if r.node == "robot"]
            assert len(robot_status) == 1 and robot_status[0].robot_id == robot
            detail = robot_status[0].detail
            assert detail["robot_id"] == robot
            assert [detail["base"][axis] for axis in ("x", "y", "yaw")] == pytest.approx(bases[robot])
        assert first.alive_nodes() == second.alive_nodes() == ["executor", "planner", "robot"]


def _first_recipe() -> list[str]:
    """The lines of the first ``sh`` block of docs/zenoh-router.md's "Commands" section."""
    text = (REPO / "docs" / "zenoh-router.md").read_text()
    section = text.split("## Commands (one machine): access control and signing", 1)[1]
    return re.search(r"```sh\n(.*?)```", section, re.S).group(1).strip().splitlines()


async def test_the_first_recipe_acl_and_signing_runs_a_task(tmp_path, processes):
    """docs/zenoh-router.md's first recipe, line by line, in a fresh folder (its port made free):
    a router with access control, robot and planner/executor processes sharing a secret, a
    start from the operator; the executor takes the robot's signed states and begins the task."""
    import shlex

    port = free_port()
    shutil.copytree(ZENOH_DOCS, tmp_path / "docs" / "zenoh")
    for path in (tmp_path / "docs" / "zenoh").iterdir():
        path.write_text(path.read_text().replace(DOC_TCP, f"tcp/127.0.0.1:{port}"))
    lines = _first_recipe()
    prep = [line for line in lines if not line.startswith("imfo ")]
    subprocess.run(["bash", "-e", "-c", "\n".join(prep)], cwd=tmp_path, check=True)
    commands = [shlex.split(line.split("#", 1)[0]) for line in lines if line.startswith("imfo ")]
    assert [c[1] for c in commands] == ["router", "runtime", "runtime", "send"]
    for command in commands[:3]:
        ready = b"imfo router: up" if command[1] == "router" else b" up on "
        await processes.start(runtime_cli(*command[1:]), ready=ready, cwd=tmp_path)
    sender = subprocess.run(runtime_cli(*commands[3][1:], "--task-id", "recipe"), cwd=tmp_path,
                            capture_output=True, text=True, env=subprocess_env(), timeout=60)
    assert sender.returncode == 0, sender.stderr
    with Client(zenoh_config=tmp_path / "docs" / "zenoh" / "client-acl.json5") as operator:
        def executor() -> dict:
            reports = [r for r in operator.status() if r.node == "executor"]
            return reports[0].detail if reports else {}

        await wait_until(lambda: (executor().get("task") or {}).get("task_id") == "recipe"
                         or executor().get("tasks_done", 0) > 0, timeout=20, what="the task")
        detail = executor()
        assert detail["freshness"]["signed"] is True and detail["refused_internal"] == 0
        assert "robot" in detail["freshness"]["senders"]  # its own puts come back too
