"""The runtime's Zenoh key space: every key lives under ``<prefix>/<robot_id>/``.

The layout is stable and documented in ``docs/messages.md``; the default prefix is ``imfo``.
"""

from __future__ import annotations

import re
from typing import NamedTuple

from imfo_runtime.errors import InputError

__all__ = [
    "COMMAND_VERBS",
    "DEFAULT_PREFIX",
    "DEFAULT_ROBOT_ID",
    "NODE_NAMES",
    "KeySpace",
    "make_key_space",
]

DEFAULT_PREFIX = "imfo"
DEFAULT_ROBOT_ID = "jaco1"
NODE_NAMES = ("robot", "planner", "executor")
COMMAND_VERBS = ("start", "stop", "deadline", "speed", "goto", "track", "object")

# One key chunk: no wildcards, no Zenoh reserved characters, no empty chunks.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


class KeySpace(NamedTuple):
    """The keys of one robot under one prefix (see ``docs/messages.md``)."""

    prefix: str = DEFAULT_PREFIX
    robot_id: str = DEFAULT_ROBOT_ID

    @property
    def base(self) -> str:
        """``<prefix>/<robot_id>``."""
        return f"{self.prefix}/{self.robot_id}"

    @property
    def everything(self) -> str:
        """Key expression matching every key of this robot."""
        return f"{self.base}/**"

    @property
    def state(self) -> str:
        """JACO state stream (robot node, control rate)."""
        return f"{self.base}/jaco/state"

    @property
    def decision(self) -> str:
        """Planner decisions (planner node)."""
        return f"{self.base}/planner/decision"

    @property
    def plan_request(self) -> str:
        """Requests for a decision (executor node -> planner node)."""
        return f"{self.base}/planner/request"

    @property
    def trajectory(self) -> str:
        """Latent trajectories, one per action (executor node)."""
        return f"{self.base}/latent/trajectory"

    @property
    def event(self) -> str:
        """Task and motion events (executor and robot nodes)."""
        return f"{self.base}/task/event"

    @property
    def heartbeat(self) -> str:
        """Signed heartbeats of every node of this robot (``Heartbeat``; its ``node`` says
        whose), one per node every ``HEARTBEAT_PERIOD_S``."""
        return f"{self.base}/heartbeat"

    @property
    def error(self) -> str:
        """Answers to malformed or refused input (any node)."""
        return f"{self.base}/error"

    def command(self, verb: str) -> str:
        """``<base>/cmd/<verb>``."""
        if verb not in COMMAND_VERBS:
            raise InputError(f"command verb {verb!r} is not one of {', '.join(COMMAND_VERBS)}")
        return f"{self.base}/cmd/{verb}"

    @property
    def commands(self) -> str:
        """Key expression matching every command key (also unknown verbs, to answer them)."""
        return f"{self.base}/cmd/**"

    def status(self, node: str) -> str:
        """Queryable with one node's status and model info."""
        return f"{self.base}/status/{node}"

    @property
    def status_all(self) -> str:
        """Selector for every node's status."""
        return f"{self.base}/status/**"

    def alive(self, node: str) -> str:
        """Liveliness token of one node."""
        return f"{self.base}/alive/{node}"

    @property
    def alive_all(self) -> str:
        """Liveliness key expression for every node."""
        return f"{self.base}/alive/*"

    def consumer(self, verb: str, node: str) -> str:
        """Liveliness token of a node that takes ``cmd/<verb>`` (declared by its process's
        command gate once its ``cmd/**`` subscriber is up)."""
        self.command(verb)  # the verb check
        return f"{self.base}/consumes/{verb}/{node}"

    def consumers(self, verb: str) -> str:
        """Liveliness key expression for every node that takes ``cmd/<verb>``."""
        self.command(verb)
        return f"{self.base}/consumes/{verb}/*"

    def verb_of(self, key: str) -> str | None:
        """The verb of a command key of this robot ("" for the bare ``cmd`` key, which is
        answered, not ignored), or None for any other key."""
        if key == f"{self.base}/cmd":
            return ""
        head = f"{self.base}/cmd/"
        return key[len(head):] if key.startswith(head) else None


def make_key_space(*, prefix: str = DEFAULT_PREFIX, robot_id: str = DEFAULT_ROBOT_ID) -> KeySpace:
    """Check ``prefix`` (one or more ``/``-separated chunks) and ``robot_id`` (one chunk).

    Raises:
        InputError: a chunk is empty or holds a wildcard or reserved character.
    """
    chunks = prefix.split("/")
    if not prefix or not all(_CHUNK.match(chunk) for chunk in chunks):
        raise InputError(f"prefix {prefix!r} must be '/'-separated chunks of letters, digits, '_', '-', '.'")
    if not _CHUNK.match(robot_id):
        raise InputError(f"robot id {robot_id!r} must be one chunk of letters, digits, '_', '-', '.'")
    return KeySpace(prefix=prefix, robot_id=robot_id)
