"""The workbench's only door to a running runtime: it calls the runtime's own client API.

Zenoh is never opened here; `imfo_runtime.runtime` owns the bus, the key space and the messages.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

__all__ = ["send_deadline", "subscribe_states"]


def _client() -> Any:
    try:
        return importlib.import_module("imfo_runtime.runtime.client")
    except ImportError as exc:
        raise RuntimeError(f"the runtime's client API is not available ({exc})") from None


def send_deadline(deadline: float, **connect: Any) -> Any:
    """Send ``cmd/deadline`` with ``deadline`` (s from task start) to a running runtime."""
    return _client().send_deadline(deadline, **connect)


def subscribe_states(callback: Callable[[Any], None], **connect: Any) -> Any:
    """Call ``callback`` with each `JacoState` a running runtime publishes; returns a handle."""
    return _client().subscribe_states(callback, **connect)
