"""The checks of `make check` and of tests/conftest.py can fail: a planted mistake is caught.

mypy (run as `make check` runs it, with the [tool.mypy] of pyproject.toml) reports a wrongly typed
call of a core function, and the jaxtyping import hook (beartype) rejects arrays whose shapes do
not agree with a core function's annotation.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest
from jaxtyping import TypeCheckError

from imfo_runtime.learning.metrics import mahalanobis_squared
from imfo_runtime.timing import TimingError, Trapezoid

ROOT = Path(__file__).resolve().parent.parent
HOOKED = os.environ.get("IMFO_TYPECHECK", "1") != "0"


def _mypy(tmp_path: Path, source: str) -> tuple[str, int]:
    api = pytest.importorskip("mypy.api")
    # a new module name per snippet: mypy's cache trusts a file of the same size and mtime (in
    # whole seconds), so rewriting one file within a second could be read back from the cache
    snippet = tmp_path / f"planted_{hashlib.sha256(source.encode()).hexdigest()[:12]}.py"
    snippet.write_text(source)
    # the project's config and cache (make check has usually warmed it: ~1 s instead of ~15 s)
    stdout, stderr, status = api.run([
        "--config-file", str(ROOT / "pyproject.toml"),
        "--cache-dir", str(ROOT / ".mypy_cache"),
        "--no-error-summary", str(snippet),
    ])
    return stdout + stderr, status


def test_mypy_reports_a_wrongly_typed_call_of_a_core_function(tmp_path: Path) -> None:
    good = ("from imfo_runtime.timing.fuzzy import Trapezoid\n"
            "Trapezoid(1.0, 2.0, 3.0, 4.0)\n")
    output, status = _mypy(tmp_path, good)
    assert status == 0, output
    output, status = _mypy(tmp_path, good.replace("Trapezoid(1.0", 'Trapezoid("1"'))
    assert status == 1
    assert '.py:2: error: Argument 1 to "Trapezoid" has incompatible type "str"' in output
    assert "[arg-type]" in output


@pytest.mark.skipif(not HOOKED, reason="IMFO_TYPECHECK=0: the jaxtyping import hook is off")
def test_the_hook_rejects_arrays_whose_shapes_disagree() -> None:
    covariance = np.eye(3)
    assert mahalanobis_squared(np.ones((4, 3)), covariance).shape == (4,)
    # q is 2 in diff and 3 in the covariance: "... q" and "q q" must agree
    with pytest.raises(TypeCheckError, match="mahalanobis_squared"):
        mahalanobis_squared(np.ones((4, 2)), covariance)
    with pytest.raises(TypeCheckError, match="covariance"):
        mahalanobis_squared(np.ones((4, 3)), np.eye(3)[:2])


@pytest.mark.skipif(not HOOKED, reason="IMFO_TYPECHECK=0: the jaxtyping import hook is off")
def test_the_hook_checks_scalars_as_mypy_does_and_stands_aside_in_raises_blocks() -> None:
    assert Trapezoid(3, 6, 9, 10).q == 10.0  # an int where float is annotated, as PEP 484 allows
    with pytest.raises(TypeCheckError, match="parameter 'm'"):
        Trapezoid(0.0, "1", 2.0, 3.0)  # type: ignore[arg-type]
    # inside a block expecting the function's own error the check stands aside (conftest.py)
    with pytest.raises(TimingError, match="m"):
        Trapezoid(0.0, "1", 2.0, 3.0)  # type: ignore[arg-type]
