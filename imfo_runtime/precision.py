"""JAX's float64 switch, thrown explicitly by each entry point rather than as an import side effect.

The exact GPLVM's Cholesky of an N x N covariance with a small noise variance needs float64, and
the switch must hold before any JAX array is made. Each entry point calls :func:`enable_float64`
first thing: the ``imfo`` CLI (``cli.main``), the runtime (``runtime.app.run_runtime``),
``workbench`` (the notebooks' widgets), ``tests/conftest.py`` and the bench scripts that train.
The GPLVM code checks it (:func:`require_float64`) where a model is fitted or loaded, so a new
entry point that forgets the call fails at once with a message saying what to do, instead of
running silently in float32.
"""

from __future__ import annotations

import os
import sys

__all__ = ["enable_float64", "float64_enabled", "require_float64"]


def enable_float64() -> None:
    """Switch JAX to float64 (``jax_enable_x64``) for this process; idempotent.

    Loads nothing: when JAX is not imported yet, the switch is JAX's own ``JAX_ENABLE_X64``
    environment variable, which JAX reads when it is first imported (so an entry point that
    never needs JAX, e.g. a runtime without a model, does not pay ~1-10 s to import it, and
    the processes it starts inherit the switch); once JAX is imported, its config is updated.
    """
    jax = sys.modules.get("jax")
    if jax is None:
        os.environ["JAX_ENABLE_X64"] = "1"
    else:
        jax.config.update("jax_enable_x64", True)


def float64_enabled() -> bool:
    """Whether JAX computes (or, once imported, will compute) in float64 in this process."""
    jax = sys.modules.get("jax")
    if jax is None:
        return os.environ.get("JAX_ENABLE_X64", "").strip().lower() in ("1", "true", "yes", "on")
    return bool(jax.config.jax_enable_x64)


def require_float64(where: str) -> None:
    """Raise unless :func:`enable_float64` has run (the GPLVMs' numbers need float64).

    Args:
        where: what needs it, for the message (e.g. ``"fit_gplvm"``).

    Raises:
        RuntimeError: JAX is still in float32.
    """
    if not float64_enabled():
        raise RuntimeError(
            f"{where}: JAX is in float32; call imfo_runtime.enable_float64() at the entry point "
            "before any JAX array is made (the exact GPLVM's Cholesky needs float64)"
        )
