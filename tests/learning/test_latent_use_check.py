"""``latent_use`` (imfo evaluate --check): a shuffled model's loss counts only when it is both a
share (20 %) and a size (0.5 mm); a share of a round-off-sized figure is no loss."""

from __future__ import annotations

import pytest

from imfo_runtime.learning.evaluation.checks import (
    LATENT_USE_LOSS,
    LATENT_USE_MIN_MM,
    latent_use_check,
)


def _rows(method: str, **paths: float) -> list[dict]:
    return [{"method": method, "set": name, "displacement_m": 0.0, "duration_s": None,
             "path_rms_mm": value} for name, value in paths.items()]


def test_a_share_of_a_round_off_sized_figure_is_no_loss():
    # +20 % of 0.02 mm: the share is there, the size is not
    check = latent_use_check(_rows("decoder", same=0.02), _rows("decoder", same=0.024),
                             method="decoder")
    assert not check["passed"] and check["gating"]
    assert f"no cell rose by {LATENT_USE_MIN_MM:g} mm" in check["detail"]


@pytest.mark.parametrize(("ours", "shuffled", "passed"), [
    (2.0, 2.0 + LATENT_USE_MIN_MM, True),            # +25 %, the size at its limit
    (2.0, 2.0 + LATENT_USE_MIN_MM - 1e-6, False),    # a hair under the size
    (10.0, 10.0 * (1 + LATENT_USE_LOSS) + 1e-6, True),   # 2 mm more, a hair over the share
    (10.0, 10.0 * (1 + LATENT_USE_LOSS) - 1e-6, False),  # a hair under the share
])
def test_the_loss_must_reach_both_the_share_and_the_size(ours, shuffled, passed):
    check = latent_use_check(_rows("decoder", same=ours), _rows("decoder", same=shuffled),
                             method="decoder")
    assert check["passed"] is passed, check["detail"]


def test_the_counted_cell_is_reported_not_a_larger_share_of_a_tiny_one():
    ours = _rows("warp", same=0.01, displaced=4.0)
    shuffled = _rows("warp", same=0.05, displaced=5.5)   # +400 % of 0.01 mm; +38 % and 1.5 mm
    check = latent_use_check(ours, shuffled, method="warp")
    assert check["passed"] and not check["gating"]
    assert "displaced: 4.00 -> 5.50 mm" in check["detail"] and "+38 %" in check["detail"]
