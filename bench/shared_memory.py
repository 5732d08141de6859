"""What Zenoh shared memory costs a receiver: RSS and /dev/shm with it on vs off, in one run.

A receiver process (``imfo runtime --nodes planner`` by default, or a plain subscriber session)
listens on a loopback port; client *processes* connect (``--parallel`` at a time), each sends
``--messages`` payloads of ``--payload-kb`` KB and leaves: ``--clients`` of them (default 100)
with shared memory off (the project's default: the receiver's RSS must stay flat, within 10 %),
then ``--clients-on`` (default 5) with it on (the "before" figure: each leaves its pool mapped). The receiver's RSS and the bytes of
``/dev/shm`` files it has mapped (``/proc/<pid>/maps``) are read before the first client and
after each one; ``/dev/shm``'s used bytes are read too (that tmpfs is shared with the rest of
the machine, so its delta is indicative). Both sides use the project's configuration
(``runtime.bus.zenoh_config``) with ``shared_memory`` off (the default) and on.

    python bench/shared_memory.py [--clients 100] [--clients-on 5] [--parallel 4]
                                  [--messages 10] [--payload-kb 100] [--interval-ms 25]
                                  [--receiver runtime|subscriber] [--json-out FILE]

Sends are paced (``--interval-ms``): Zenoh's shared memory starts lazily, in the background, and a
burst sent at once can be over before a client's pool is up (then nothing is mapped).

Prints one JSON object (``off``, ``on``, ``per_client_ratio``, ``flat_within_10pct``) and a
short table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
KEY = "imfo/jaco1/cmd/start"  # the runtime's gate refuses the payloads; it still receives them
SETTLE_S = 1.0
STEP_SETTLE_S = 0.2
FLAT_PCT = 10.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def rss_bytes(pid: int) -> int:
    """Resident set size of a process (``VmRSS``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


def shm_mapped_bytes(pid: int) -> int:
    """Bytes of ``/dev/shm`` files mapped into a process (each mapping range counted once)."""
    seen: set[tuple[int, int]] = set()
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        parts = line.split(maxsplit=5)
        if len(parts) == 6 and parts[5].startswith("/dev/shm/"):
            start, end = (int(x, 16) for x in parts[0].split("-"))
            seen.add((start, end))
    return sum(end - start for start, end in seen)


def dev_shm_used() -> int:
    """Used bytes of the ``/dev/shm`` tmpfs (machine-wide)."""
    return shutil.disk_usage("/dev/shm").used


def serve(endpoint: str, *, shared_memory: bool) -> None:
    """Receiver: a plain subscriber session on ``endpoint`` until stdin closes."""
    from imfo_runtime.runtime.bus import BusConfig, open_session

    session = open_session(BusConfig(listen=(endpoint,), connect=(), shared_memory=shared_memory))
    received = [0]
    subscriber = session.declare_subscriber(KEY, lambda sample: received.__setitem__(
        0, received[0] + len(sample.payload.to_bytes())))
    print("ready", flush=True)
    sys.stdin.read()
    subscriber.undeclare()
    session.close()


def send(endpoint: str, *, shared_memory: bool, messages: int, payload_kb: int,
         interval_s: float) -> None:
    """Client: connect, wait for the receiver, send ``messages`` payloads, leave."""
    import zenoh

    from imfo_runtime.runtime.bus import BusConfig, open_session

    session = open_session(BusConfig(listen=(), connect=(endpoint,), shared_memory=shared_memory))
    publisher = session.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK)
    ends = time.monotonic() + 10
    while not publisher.matching_status.matching:
        if time.monotonic() > ends:
            raise SystemExit("no receiver matched within 10 s")
        time.sleep(0.01)
    payload = os.urandom(payload_kb * 1024)
    for _ in range(messages):
        publisher.put(payload)
        time.sleep(interval_s)
    time.sleep(0.3)  # let the last payloads leave before the session closes
    publisher.undeclare()
    session.close()


def _start_receiver(kind: str, endpoint: str, *, shared_memory: bool) -> subprocess.Popen:
    if kind == "runtime":
        argv = [sys.executable, "-c", "from imfo_runtime.cli import main; main()", "runtime",
                "--nodes", "planner", "--fast", "--listen", endpoint, "--unsigned"]
        if shared_memory:
            argv.append("--shared-memory")
        process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True, env=_env())
        line = process.stderr.readline()
        ready = "up on" in line
    else:
        argv = [sys.executable, __file__, "--serve", endpoint]
        if shared_memory:
            argv.append("--shared-memory")
        process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True, env=_env())
        line = process.stdout.readline()
        ready = line.strip() == "ready"
    if not ready:
        process.kill()
        raise RuntimeError(f"receiver did not start: {line}{process.stderr.read()}")
    return process


def measure(*, receiver: str, shared_memory: bool, clients: int, parallel: int, messages: int,
            payload_kb: int, interval_ms: float) -> dict[str, Any]:
    """One receiver, ``clients`` sending processes (``parallel`` at a time); RSS and shm after
    each batch.

    Returns:
        RSS and mapped shared memory before the first client, after each batch, and their
        growth (MB, and RSS growth in % of the start).
    """
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    process = _start_receiver(receiver, endpoint, shared_memory=shared_memory)
    argv = [sys.executable, __file__, "--send", endpoint, "--messages", str(messages),
            "--payload-kb", str(payload_kb), "--interval-ms", str(interval_ms)]
    if shared_memory:
        argv.append("--shared-memory")
    try:
        time.sleep(SETTLE_S)
        rss = [rss_bytes(process.pid)]
        mapped = [shm_mapped_bytes(process.pid)]
        used = [dev_shm_used()]
        done = 0
        while done < clients:
            batch = [subprocess.Popen(argv, env=_env()) for _ in range(min(parallel, clients - done))]
            for client in batch:
                if client.wait(timeout=60) != 0:
                    raise RuntimeError(f"a client exited with status {client.returncode}")
            done += len(batch)
            time.sleep(SETTLE_S if done == clients else STEP_SETTLE_S)
            rss.append(rss_bytes(process.pid))
            mapped.append(shm_mapped_bytes(process.pid))
            used.append(dev_shm_used())
    finally:
        if process.poll() is None:
            if receiver == "runtime":
                process.terminate()
            else:
                process.stdin.close()
            process.wait(10)
    mb = 1024 * 1024
    return {
        "shared_memory": shared_memory,
        "clients": clients,
        "rss_mb": [round(value / mb, 1) for value in rss],
        "rss_start_mb": round(rss[0] / mb, 1),
        "rss_end_mb": round(rss[-1] / mb, 1),
        "rss_max_mb": round(max(rss) / mb, 1),
        "rss_growth_mb": round((rss[-1] - rss[0]) / mb, 1),
        "rss_growth_pct": round(100.0 * (rss[-1] - rss[0]) / rss[0], 1),
        "rss_growth_per_client_mb": round((rss[-1] - rss[0]) / mb / clients, 3),
        "shm_mapped_mb": round(mapped[-1] / mb, 1),
        "shm_mapped_per_client_mb": round((mapped[-1] - mapped[0]) / mb / clients, 2),
        "dev_shm_used_delta_mb": round((used[-1] - used[0]) / mb, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=100,
                        help="client processes with shared memory off (default 100)")
    parser.add_argument("--clients-on", type=int, default=5,
                        help="client processes with shared memory on (default 5; 0 skips)")
    parser.add_argument("--parallel", type=int, default=4, help="clients at a time (default 4)")
    parser.add_argument("--messages", type=int, default=10)
    parser.add_argument("--payload-kb", type=int, default=100)
    parser.add_argument("--interval-ms", type=float, default=25.0)
    parser.add_argument("--receiver", choices=("runtime", "subscriber"), default="runtime")
    parser.add_argument("--json-out", type=Path, default=None)
    parser.add_argument("--shared-memory", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--serve", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--send", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve, shared_memory=args.shared_memory)
        return
    if args.send:
        send(args.send, shared_memory=args.shared_memory, messages=args.messages,
             payload_kb=args.payload_kb, interval_s=args.interval_ms / 1000)
        return
    if args.clients < 1 or args.clients_on < 0 or args.parallel < 1 or args.messages < 1:
        parser.error("--clients >= 1, --clients-on >= 0, --parallel >= 1, --messages >= 1")
    common = {"receiver": args.receiver, "parallel": args.parallel, "messages": args.messages,
              "payload_kb": args.payload_kb, "interval_ms": args.interval_ms}
    runs = {"off": measure(shared_memory=False, clients=args.clients, **common)}
    if args.clients_on:
        runs["on"] = measure(shared_memory=True, clients=args.clients_on, **common)
    off = runs["off"]
    result: dict[str, Any] = {
        "bench": "shared_memory",
        **common,
        **runs,
        "flat_within_10pct": abs(off["rss_growth_pct"]) <= FLAT_PCT,
    }
    if "on" in runs:
        result["per_client_ratio"] = round(runs["on"]["rss_growth_per_client_mb"]
                                           / max(off["rss_growth_per_client_mb"], 0.001), 1)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json_out is not None:
        tmp = args.json_out.with_suffix(args.json_out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.json_out)
    print(f"\n{'shared memory':<14} {'clients':>7} {'RSS start MB':>13} {'RSS end MB':>11} "
          f"{'growth':>8} {'per client MB':>14} {'shm mapped MB':>14} {'/dev/shm delta MB':>18}")
    for name, run in runs.items():
        print(f"{name:<14} {run['clients']:>7d} {run['rss_start_mb']:>13.1f} {run['rss_end_mb']:>11.1f} "
              f"{run['rss_growth_pct']:>7.1f}% {run['rss_growth_per_client_mb']:>14.3f} "
              f"{run['shm_mapped_mb']:>14.1f} {run['dev_shm_used_delta_mb']:>18.1f}")
    print(f"off: RSS {'flat' if result['flat_within_10pct'] else 'NOT flat'} within {FLAT_PCT:g} % "
          f"over {args.clients} client processes x {args.messages} x {args.payload_kb} KB"
          + (f"; per-client growth on/off: {result['per_client_ratio']}x" if "on" in runs else ""))


if __name__ == "__main__":
    main()
