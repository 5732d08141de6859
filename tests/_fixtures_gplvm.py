"""Shared GPLVM fixtures: small HAS-shaped data (300 x 11) and models fitted once per session.

Fits reuse one data shape so the jitted trainer chunks compile once per session.
"""

from __future__ import annotations

import numpy as np
import pytest

SMALL_STEPS = 100


@pytest.fixture(scope="session")
def gplvm_data() -> np.ndarray:
    """300 frames: two actions per speed group, 50 frames each, two grasp ids."""
    from imfo_runtime.learning.gplvm.toydata import toy_has_matrix

    return toy_has_matrix(seed=3, actions_per_speed=2, frames=50)


@pytest.fixture(scope="session")
def sparse_fit(gplvm_data):
    from imfo_runtime.learning.gplvm import fit_gplvm

    return fit_gplvm(gplvm_data, trainer="sparse", num_steps=SMALL_STEPS, num_inducing=30, seed=0)


@pytest.fixture(scope="session")
def exact_fit(gplvm_data, sparse_fit):
    from imfo_runtime.learning.gplvm import fit_gplvm

    return fit_gplvm(gplvm_data, trainer="exact", num_steps=20, init_model=sparse_fit.model)
