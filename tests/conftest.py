"""Shared test set-up: headless rendering, CPU JAX, and per-area fixture plugins."""

from __future__ import annotations

import os
import socket

import pytest
from hypothesis import settings

from imfo_runtime import enable_float64

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# The test session is an entry point: float64 before any test makes a JAX array.
enable_float64()

# Property tests: derandomised (same examples every run, as CI needs) and no per-example
# deadline (the 2-core CI machine is slow and shared).
settings.register_profile("imfo", derandomize=True, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "imfo"))

# Each area keeps its shared fixtures in its own module (tests/_fixtures_<area>.py).
pytest_plugins: list[str] = ["_fixtures_workbench", "_fixtures_runtime", "_fixtures_demos", "_fixtures_execution", "_fixtures_gplvm", "_fixtures_learning"]


@pytest.fixture
def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
