"""The one-home formulas (imfo_runtime.formulas, timing.fuzzy, gplvm.padding) and the float64 switch."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imfo_runtime.formulas import minimum_jerk_phase, minimum_jerk_rates, wrap_angle
from imfo_runtime.learning.gplvm.fit import trainer_bucket_size
from imfo_runtime.learning.gplvm.inference import batch_bucket_size
from imfo_runtime.learning.gplvm.padding import bucket_size, pad_rows
from imfo_runtime.precision import float64_enabled, require_float64
from imfo_runtime.timing.fuzzy import Trapezoid, trapezoid_gmir, trapezoid_membership

ROOT = Path(__file__).resolve().parents[1]


def test_wrap_angle_lands_in_minus_pi_to_pi_with_pi_going_to_minus_pi():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3.0 * math.pi / 2.0) == pytest.approx(-math.pi / 2.0)
    angles = np.linspace(-20.0, 20.0, 401)
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)


def test_minimum_jerk_phase_ends_and_midpoint_and_clipping():
    tau = np.array([-0.5, 0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(minimum_jerk_phase(tau), [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-15)
    # 10 t^3 - 15 t^4 + 6 t^5 at t = 0.25
    assert minimum_jerk_phase(np.array([0.25]))[0] == pytest.approx(10 / 64 - 15 / 256 + 6 / 1024)


def test_minimum_jerk_rates_are_the_phases_derivatives_and_zero_outside():
    tau = np.linspace(0.0, 1.0, 2001)
    velocity, acceleration = minimum_jerk_rates(tau)
    inner = slice(1, -1)  # central differences (np.gradient is one-sided at the ends)
    np.testing.assert_allclose(velocity[inner], np.gradient(minimum_jerk_phase(tau), tau)[inner],
                               atol=2e-5)
    np.testing.assert_allclose(acceleration[inner], np.gradient(velocity, tau)[inner], atol=5e-3)
    assert velocity[1000] == pytest.approx(1.875) and acceleration[1000] == pytest.approx(0.0)
    # the steepest acceleration, at tau = 1/2 -+ sqrt(3)/6: 10 sqrt(3) / 3
    assert acceleration.max() == pytest.approx(10.0 * math.sqrt(3.0) / 3.0, rel=1e-5)
    outside_v, outside_a = minimum_jerk_rates(np.array([-0.5, 0.0, 1.0, 1.5]))
    assert np.all(outside_v == 0.0) and np.all(outside_a == 0.0)


def test_trapezoid_gmir_and_membership_are_the_methods_numbers():
    trap = Trapezoid(1.0, 2.0, 4.0, 7.0, 0.5)
    assert trap.gmir() == trapezoid_gmir(1.0, 2.0, 4.0, 7.0) == (1.0 + 4.0 + 8.0 + 7.0) / 6.0
    for t in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.5, 7.0, 7.5):
        assert trap.membership(t) == trapezoid_membership(1.0, 2.0, 4.0, 7.0, 0.5, t)
    assert trapezoid_membership(1.0, 1.0, 2.0, 3.0, 1.0, 1.0) == 1.0  # a vertical edge is the top


def test_the_two_bucket_rules_are_one_function_with_parameters():
    # the decoder's rule: 8, 16, then four per octave
    assert [batch_bucket_size(n) for n in (1, 8, 9, 16, 17, 20, 21, 33)] == [8, 8, 16, 16, 20, 20, 24, 40]
    assert batch_bucket_size(100) == bucket_size(100, per_octave=4, smallest=8) == 112
    # the trainer's rule: exact below the threshold, eight per octave from it
    assert trainer_bucket_size(8191) == 8191 and trainer_bucket_size(8193) == 9216
    assert bucket_size(8193, per_octave=8, exact_below=8192) == 9216
    assert bucket_size(8191, per_octave=8, exact_below=8192) == 8191


def test_pad_rows_repeats_the_first_row():
    rows = np.arange(6.0).reshape(3, 2)
    padded = pad_rows(rows, 5)
    assert padded.shape == (5, 2)
    np.testing.assert_array_equal(padded[3:], [[0.0, 1.0], [0.0, 1.0]])
    assert pad_rows(rows, 3) is rows  # already the size: no copy


def test_the_session_runs_in_float64():
    assert float64_enabled()
    require_float64("test")  # no error once the entry point (conftest) switched it on


def test_importing_the_learning_package_switches_nothing():
    """No import side effect: a fresh process that imports learning is still float32 and the
    GPLVM refuses to fit until enable_float64() is called."""
    code = (
        "import numpy as np, jax\n"
        "import imfo_runtime.learning as learning\n"
        "from imfo_runtime.learning.gplvm import fit_gplvm\n"
        "assert not jax.config.jax_enable_x64\n"
        "try:\n"
        "    fit_gplvm(np.zeros((4, 2)))\n"
        "except RuntimeError as exc:\n"
        "    assert 'enable_float64' in str(exc)\n"
        "else:\n"
        "    raise SystemExit('fit ran in float32')\n"
        "import imfo_runtime\n"
        "imfo_runtime.enable_float64()\n"
        "assert jax.config.jax_enable_x64\n"
        "print('ok')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    env.pop("JAX_ENABLE_X64", None)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                            cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "ok"
