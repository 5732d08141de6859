"""Shared learning fixtures: one small IMFO model trained once per session on the shipped demos.

Cheap on purpose (the default layout, "auto": a sparse sector-layout GPLVM on these
demonstrations, 300 steps and 100 inducing points, a small INV_Tr sample): ~15 s on two quiet
cores, most of it compiling the trainer. ``small_joint_model`` is the same with layout "joint"
(the default before issue 30), for the tests of joint-specific behaviour. Other areas (execution, runtime, notebooks) reuse
``small_imfo_model`` / ``small_imfo_model_path``; the accuracy figures of a fully trained model
come from ``imfo evaluate``, not from this fixture.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SMALL_MODEL_KWARGS = {"seed": 0, "trainer": "sparse", "num_steps": 300, "num_inducing": 100,
                      "inverse_samples": 300, "inverse_heldout": 100}
"""Training arguments of the session model (train_imfo keywords). 300 steps, the sector layout's
own default: at 150 its G_T(HLS) decodes 47.5 mm from the truth on the check cases (the
``robot_decoding`` check allows 40), at 300 32.0 mm (seed 0)."""
JOINT_MODEL_KWARGS = {**SMALL_MODEL_KWARGS, "num_steps": 150, "rls_latent": "joint"}
"""The joint session model's (the session model before issue 30 made sector the default)."""

DEMOS_PATH = Path(__file__).resolve().parents[1] / "data" / "demos.npz"


@pytest.fixture(scope="session")
def learning_demos():
    """The shipped demonstration set (data/demos.npz, seed 0)."""
    from imfo_runtime.demos.io import load_demos

    return load_demos(DEMOS_PATH)


MODEL_CACHE_ENV = "IMFO_TEST_MODEL_CACHE"
"""A file path: the session model is loaded from it when it exists, else trained and saved there.
Unset in `make test`; `make mutation` sets it, since every mutant runs its tests in a fresh
pytest session and would otherwise retrain the model (~15 s) per mutant."""


@pytest.fixture(scope="session")
def small_imfo_model(learning_demos):
    """A small trained :class:`~imfo_runtime.learning.model.IMFOModel` (session-scoped)."""
    import os

    from imfo_runtime.learning.model import load_model, save_model, train_imfo

    cache = os.environ.get(MODEL_CACHE_ENV)
    if cache and Path(cache).is_file():
        return load_model(cache)
    model = train_imfo(learning_demos, **SMALL_MODEL_KWARGS)
    if cache:
        save_model(model, cache)
    return model


@pytest.fixture(scope="session")
def small_imfo_model_path(small_imfo_model, tmp_path_factory) -> Path:
    """The session model saved to a file (``imfo evaluate --model`` / ``load_model``)."""
    from imfo_runtime.learning.model import save_model

    return save_model(small_imfo_model, tmp_path_factory.mktemp("imfo_model") / "model.npz")


@pytest.fixture(scope="session")
def small_joint_model(learning_demos):
    """The small model of layout "joint", :data:`JOINT_MODEL_KWARGS` (session-scoped)."""
    from imfo_runtime.learning.model import train_imfo

    return train_imfo(learning_demos, **JOINT_MODEL_KWARGS)


@pytest.fixture(scope="session")
def small_joint_model_path(small_joint_model, tmp_path_factory) -> Path:
    """``small_joint_model`` saved to a file."""
    from imfo_runtime.learning.model import save_model

    return save_model(small_joint_model, tmp_path_factory.mktemp("imfo_joint") / "model.npz")


def refused_train(tmp_path: Path, *args: str) -> str:
    """Run ``imfo train`` on the shipped demos with ``args``; assert it exits 2 with one line and
    writes no model; return that line."""
    out = tmp_path / "m.npz"
    result = subprocess.run([sys.executable, "-c", "import sys; from imfo_runtime.cli import main;"
                             " sys.exit(main())", "train", "--demos", str(DEMOS_PATH),
                             "--out", str(out), *args],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert not out.exists()
    return lines[0]
