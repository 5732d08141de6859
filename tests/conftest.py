"""Shared test set-up: run-time shape checks, headless rendering, CPU JAX, fixture plugins."""

from __future__ import annotations

import os

# Run-time jaxtyping shape checks (issue 27): every function and dataclass of the functional core
# is wrapped in `jaxtyped(typechecker=beartype)` as it is imported, so a call whose arrays do not
# match its `Float[np.ndarray, "T 3"]`-style annotation (shape, dtype kind or array type) fails the
# test. The hook only sees modules imported after it, so it is installed here, before anything
# below (the fixture plugins of `pytest_plugins` included) imports imfo_runtime.
# IMFO_TYPECHECK=0 turns it off (to time its cost).
if os.environ.get("IMFO_TYPECHECK", "1") != "0":
    from jaxtyping import install_import_hook

    TYPECHECKED_PACKAGES = (
        "imfo_runtime.learning",
        "imfo_runtime.timing",
        "imfo_runtime.demos",
        "imfo_runtime.robot",
    )
    # _typecheck.typechecked: beartype with int accepted for float, as mypy does
    install_import_hook(list(TYPECHECKED_PACKAGES), "_typecheck.typechecked")

import socket  # noqa: E402
from typing import Any  # noqa: E402

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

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


if os.environ.get("IMFO_TYPECHECK", "1") != "0":
    from jaxtyping import TypeCheckError
    from jaxtyping import config as _jaxtyping_config

    _pytest_raises = pytest.raises

    class _UncheckedRaises:
        """``pytest.raises(...)`` with the run-time type checks off inside its block.

        A ``pytest.raises`` block feeds bad input on purpose, to test the function's own
        one-line error (``Trapezoid(0, "1", 2, 3)`` -> TimingError naming the field); the
        type check would pre-empt that error with its own, so it stands aside there, and only
        there (a block that expects ``TypeCheckError`` keeps the checks on).
        """

        def __init__(self, inner: Any) -> None:
            self._inner = inner
            self._previous = False

        def __enter__(self) -> Any:
            self._previous = _jaxtyping_config.jaxtyping_disable
            _jaxtyping_config.update("jaxtyping_disable", True)
            return self._inner.__enter__()

        def __exit__(self, *exc_info: Any) -> Any:
            try:
                return self._inner.__exit__(*exc_info)
            finally:
                _jaxtyping_config.update("jaxtyping_disable", self._previous)

        def __getattr__(self, name: str) -> Any:
            return getattr(self._inner, name)

    def _raises(expected: Any, *args: Any, **kwargs: Any) -> Any:
        wanted = expected if isinstance(expected, tuple) else (expected,)
        if any(isinstance(e, type) and issubclass(TypeCheckError, e) for e in wanted):
            return _pytest_raises(expected, *args, **kwargs)
        if args:  # the old call form, pytest.raises(E, func, *args): run func unchecked
            with _UncheckedRaises(_pytest_raises(expected, **kwargs)) as info:
                args[0](*args[1:])
            return info
        return _UncheckedRaises(_pytest_raises(expected, **kwargs))

    pytest.raises = _raises


@pytest.fixture
def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
