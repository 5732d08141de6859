"""Launch a runtime's nodes as separate processes that share a generated secret.

``imfo runtime --split robot/planner,executor`` starts one ``imfo runtime --nodes GROUP``
process per group: the first listens on the runtime's endpoint, the others connect to it. A
random secret (32 bytes, hex) is written 0600 into a private temporary folder (0700) and given
to every process with ``--secret-file``, so their internal traffic is signed and fresh without
anyone making a key; the folder is removed when the launch ends. SIGINT/SIGTERM are passed on
to the processes (each stops its task and withdraws its tokens); when one process exits, the
others are stopped.

Split processes started by hand need ``--secret-file FILE`` (the same file for each) or
``--unsigned``: :func:`require_secret` is the rule.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.keys import NODE_NAMES

__all__ = ["parse_split", "private_secret_file", "require_secret", "run_split", "split_commands"]

STOP_GRACE_S = 5.0


def parse_split(text: str) -> tuple[tuple[str, ...], ...]:
    """``"robot/planner,executor"`` -> ``(("robot",), ("planner", "executor"))``, checked.

    Raises:
        InputError: fewer than two groups, an empty group, an unknown node or one named twice.
    """
    groups = [tuple(n.strip() for n in part.split(",") if n.strip()) for part in text.split("/")]
    names = [n for group in groups for n in group]
    unknown = sorted(set(names) - set(NODE_NAMES))
    if len(groups) < 2 or not all(groups) or unknown or len(set(names)) != len(names):
        raise InputError(f"--split {text!r}: give two or more '/'-separated groups of distinct "
                         f"nodes among {','.join(NODE_NAMES)} (e.g. robot/planner,executor)")
    return tuple(tuple(n for n in NODE_NAMES if n in group) for group in groups)


def require_secret(nodes: Sequence[str], *, has_secret: bool, unsigned: bool) -> None:
    """Refuse a process that runs only some of the nodes without a secret, unless asked.

    Its internal traffic crosses the bus: unsigned, any peer could forge or replay it.

    Raises:
        InputError: a subset of the nodes, no secret, and ``unsigned`` not given.
    """
    if has_secret and unsigned:
        raise InputError("--unsigned cannot go with --secret-file: give one of them")
    if set(nodes) != set(NODE_NAMES) and not has_secret and not unsigned:
        raise InputError(
            f"--nodes {','.join(nodes)}: nodes in separate processes sign their internal "
            "traffic; give every process the same --secret-file FILE (>= 16 bytes), launch them "
            "together with --split, or pass --unsigned to accept unsigned traffic (any peer "
            "could then forge it)")


def private_secret_file(secret: bytes, *, prefix: str = "imfo-runtime-") -> Path:
    """Write ``secret`` into ``secret`` in a new private folder (0700, named ``prefix...``;
    file 0600, written whole then renamed); the caller removes the folder
    (``shutil.rmtree(path.parent)``). The fleet's launch uses it too."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    partial = folder / "secret.tmp"
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(secret + b"\n")
    os.replace(partial, folder / "secret")
    return folder / "secret"


def split_commands(groups: Sequence[Sequence[str]], *, endpoint: str, secret_file: Path,
                   passthrough: Sequence[str] = ()) -> list[list[str]]:
    """The ``imfo runtime`` command line of each group's process.

    Args:
        groups: the node groups (:func:`parse_split`).
        endpoint: the first group's listen endpoint; the others connect to it.
        secret_file: the shared secret's file.
        passthrough: further ``imfo runtime`` arguments every process gets (clock, rate, ...).
    """
    base = [sys.executable, "-c", "from imfo_runtime.cli import main; main()", "runtime"]
    out = []
    for index, group in enumerate(groups):
        where = ["--listen", endpoint] if index == 0 else ["--connect", endpoint]
        out.append([*base, "--nodes", ",".join(group), *where, "--secret-file", str(secret_file),
                    *passthrough])
    return out


def run_split(groups: Sequence[Sequence[str]], *, endpoint: str,
              passthrough: Sequence[str] = ()) -> int:
    """Run the groups as processes sharing a generated secret until one exits or a signal.

    Returns:
        The first exit status other than 0 among the processes, else 0.
    """
    secret_file = private_secret_file(secrets.token_hex(32).encode())
    processes: list[subprocess.Popen[bytes]] = []
    stopping = False

    def stop(signum: int, frame: object) -> None:  # noqa: ARG001
        nonlocal stopping
        stopping = True

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for command in split_commands(groups, endpoint=endpoint, secret_file=secret_file,
                                      passthrough=passthrough):
            processes.append(subprocess.Popen(command))
        while not stopping and all(p.poll() is None for p in processes):
            time.sleep(0.05)
    finally:
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        with contextlib.suppress(OSError):
            shutil.rmtree(secret_file.parent)
    codes = [p.returncode for p in processes]
    return next((c for c in codes if c not in (0, None)), 0)
