"""Sparse GPLVM at large N (issue 17): bucketed, masked bound; psi-statistics VJP; compile cache.

The large-data path is switched on below its real threshold (monkeypatched LARGE_DATA_FRAMES) so
that the cases stay small; the path is the same code.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from imfo_runtime.learning.gplvm import fit as fitting
from imfo_runtime.learning.gplvm import fit_gplvm, trainers
from imfo_runtime.learning.gplvm import model as model_module
from imfo_runtime.learning.gplvm.kernel import init_kernel_params
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    padded_targets,
    sparse_negative_bound,
)
from imfo_runtime.learning.gplvm.toydata import toy_has_matrix

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _data(frames: int, seed: int = 0) -> np.ndarray:
    rows = toy_has_matrix(seed=seed, actions_per_speed=2, frames=60)  # 360 rows
    return rows[np.round(np.linspace(0, rows.shape[0] - 1, frames)).astype(int)]


def _params(count: int, seed: int = 0, inducing: int = 20) -> tuple[GPLVMParams, np.ndarray]:
    data = _data(count, seed)
    data = (data - data.mean(0)) / data.std(0).clip(1e-12)
    rng = np.random.default_rng(seed)
    latent = fitting.pca_latent(data, 2) + 0.05 * rng.normal(size=(count, 2))
    kernel = init_kernel_params(2, lengthscale=0.7, noise_variance=0.05)
    chosen = rng.choice(count, inducing, replace=False)
    return GPLVMParams(jnp.asarray(latent), kernel, jnp.asarray(latent[chosen])), data


def _padded(params: GPLVMParams, size: int, fill: float) -> GPLVMParams:
    latent = np.full((size, 2), fill)
    latent[: params.latent.shape[0]] = np.asarray(params.latent)
    return params._replace(latent=jnp.asarray(latent))


def test_bucket_sizes_pad_at_most_an_eighth_and_leave_small_data_alone():
    assert fitting.trainer_bucket_size(3000) == 3000  # the default data keep their own shape
    assert fitting.trainer_bucket_size(fitting.LARGE_DATA_FRAMES - 1) == fitting.LARGE_DATA_FRAMES - 1
    assert fitting.trainer_bucket_size(8192) == 8192
    assert fitting.trainer_bucket_size(8193) == 9216
    assert fitting.trainer_bucket_size(30000) == 30720
    sizes = [fitting.trainer_bucket_size(n) for n in range(8192, 40000, 37)]
    counts = list(range(8192, 40000, 37))
    assert all(n <= s <= 1.125 * n for n, s in zip(counts, sizes, strict=True))
    assert all(a <= b for a, b in zip(sizes, sizes[1:], strict=False))
    assert len(set(fitting.trainer_bucket_size(n) for n in range(16385, 32769))) == 8


def test_padded_rows_add_exactly_nothing_to_the_bound_or_its_gradient():
    params, data = _params(200)
    value_and_grad = jax.jit(jax.value_and_grad(sparse_negative_bound))
    plain = value_and_grad(params, jnp.asarray(data))
    unpadded = value_and_grad(params, padded_targets(data, 200))
    for fill in (0.0, 0.3, 1e3):  # wherever the padded latents are, they are masked out
        value, grad = value_and_grad(
            _padded(params, 256, fill), padded_targets(data, 256)
        )
        assert float(value) == pytest.approx(float(unpadded[0]), rel=1e-12)
        assert np.all(np.asarray(grad.latent[200:]) == 0.0)
        real = grad._replace(latent=grad.latent[:200])
        flat, flat_unpadded = ravel_pytree(real)[0], ravel_pytree(unpadded[1])[0]
        np.testing.assert_allclose(flat, flat_unpadded, rtol=1e-9, atol=1e-9 * np.abs(flat).max())
    # the psi-statistics VJP gives autodiff's numbers (the original graph, plain targets)
    assert float(unpadded[0]) == pytest.approx(float(plain[0]), rel=1e-12)
    flat_plain = ravel_pytree(plain[1])[0]
    np.testing.assert_allclose(
        ravel_pytree(unpadded[1])[0], flat_plain, rtol=1e-8, atol=1e-9 * np.abs(flat_plain).max()
    )


def test_psi_statistics_gradient_matches_finite_differences():
    params, data = _params(40, inducing=8)
    targets = padded_targets(data, 48)
    padded = _padded(params, 48, 0.5)
    flat, unravel = ravel_pytree(padded)

    @jax.jit
    def objective(vector):
        return sparse_negative_bound(unravel(vector), targets)

    gradient = np.asarray(jax.grad(objective)(flat))
    rng = np.random.default_rng(1)
    for _ in range(4):
        direction = rng.normal(size=flat.shape)
        step = 1e-6
        numeric = (float(objective(flat + step * direction))
                   - float(objective(flat - step * direction))) / (2 * step)
        assert gradient @ direction == pytest.approx(numeric, rel=1e-5, abs=1e-6)


def test_a_padded_fit_follows_the_unpadded_one(monkeypatch):
    data = _data(300)
    monkeypatch.setattr(fitting, "LARGE_DATA_FRAMES", 256)
    padded = fit_gplvm(data, num_steps=25, num_inducing=20, seed=0)  # 300 -> 320 rows
    monkeypatch.setattr(fitting, "BUCKET_STEPS", 256)  # grain 1: the same path, no padding
    assert fitting.trainer_bucket_size(300) == 300
    unpadded = fit_gplvm(data, num_steps=25, num_inducing=20, seed=0)
    np.testing.assert_allclose(padded.loss_history, unpadded.loss_history, rtol=1e-9)
    assert padded.final_loss == pytest.approx(unpadded.final_loss, rel=1e-9)
    assert padded.model.latent.shape == (300, 2) and padded.model.data.shape == (300, 11)
    np.testing.assert_allclose(padded.model.latent, unpadded.model.latent, atol=1e-7)
    np.testing.assert_allclose(padded.model.decode_weights, unpadded.model.decode_weights,
                               rtol=1e-6, atol=1e-8)
    # the model decodes and evaluates like any other: the final loss is its own bound
    from imfo_runtime.learning.gplvm import gplvm_nll

    assert padded.final_loss == pytest.approx(gplvm_nll(padded.model), rel=1e-9)


def test_two_sizes_in_one_bucket_compile_once(monkeypatch):
    monkeypatch.setattr(fitting, "LARGE_DATA_FRAMES", 256)
    jitted = (trainers._optax_chunk, fitting._sparse_value, model_module._build_factors)

    def compiled() -> list[int]:
        return [function._cache_size() for function in jitted]

    fit_gplvm(_data(300), num_steps=25, num_inducing=20, seed=0)  # bucket 320
    first = compiled()
    fit_gplvm(_data(310), num_steps=25, num_inducing=20, seed=0)  # bucket 320 too
    assert compiled() == first
    fit_gplvm(_data(340), num_steps=25, num_inducing=20, seed=0)  # bucket 352: new programs
    assert compiled() == [count + 1 for count in first]


_CACHE_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    hits = []
    jax.monitoring.register_event_listener(
        lambda name, **_: hits.append(name) if name.endswith("cache_hits") else None)
    from imfo_runtime.learning.gplvm import fit_gplvm
    from imfo_runtime.learning.gplvm.toydata import toy_has_matrix
    loss = None
    if sys.argv[1] == "fit":
        loss = fit_gplvm(toy_has_matrix(seed=0, actions_per_speed=1, frames=60), num_steps=25,
                         num_inducing=10, seed=0).final_loss
    print(json.dumps({"dir": jax.config.jax_compilation_cache_dir, "hits": len(hits),
                      "loss": loss}))
    """
)


def _run_cache_script(env_update: dict[str, str], *, fit: bool = True) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("IMFO_JAX_CACHE", "JAX_COMPILATION_CACHE", "JAX_ENABLE_COMP"))}
    env.update(env_update)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    command = [sys.executable, "-c", _CACHE_SCRIPT, "fit" if fit else "import"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=180,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # two fresh processes with a fit each: ~12 s quiet, 25 s at load 5
def test_compilation_cache_is_written_and_reused_by_a_new_process(tmp_path):
    cache = tmp_path / "jax-cache"
    first = _run_cache_script({"IMFO_JAX_CACHE_DIR": str(cache)})
    assert first["dir"] == str(cache) and first["hits"] == 0
    written = sorted(path.name for path in cache.iterdir())
    assert any(name.startswith("jit__optax_chunk") for name in written), written
    second = _run_cache_script({"IMFO_JAX_CACHE_DIR": str(cache)})
    assert second["hits"] >= 1
    assert second["loss"] == first["loss"]  # the cached program computes the same numbers


def test_compilation_cache_is_switched_on_at_import(tmp_path):
    on = _run_cache_script({"IMFO_JAX_CACHE_DIR": str(tmp_path / "used")}, fit=False)
    assert on["dir"] == str(tmp_path / "used") and (tmp_path / "used").is_dir()


@pytest.fixture()
def restored_jax_cache_config():
    """Put this process's cache settings back after a test reconfigures them."""
    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")
    saved = {name: getattr(jax.config, name) for name in names}
    yield
    for name, value in saved.items():
        jax.config.update(name, value)


@pytest.mark.usefixtures("restored_jax_cache_config")
def test_configure_compilation_cache_opt_out_and_directories(monkeypatch, tmp_path):
    from imfo_runtime.learning.gplvm import configure_compilation_cache

    monkeypatch.setenv("IMFO_JAX_CACHE_DIR", str(tmp_path / "ours"))
    for value in ("0", "off", "False", "no"):
        monkeypatch.setenv("IMFO_JAX_CACHE", value)
        assert configure_compilation_cache() is None
    assert not (tmp_path / "ours").exists()
    monkeypatch.delenv("IMFO_JAX_CACHE")
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "theirs"))
    assert configure_compilation_cache() == str(tmp_path / "theirs")  # the user's choice kept
    assert not (tmp_path / "ours").exists()
    jax.config.update("jax_compilation_cache_dir", None)
    assert configure_compilation_cache() == str(tmp_path / "ours")
    assert (tmp_path / "ours").is_dir()
    assert jax.config.jax_persistent_cache_min_compile_time_secs == pytest.approx(0.2)


def test_default_cache_dir_is_the_users_cache_not_the_repository(monkeypatch, tmp_path):
    from imfo_runtime.learning.gplvm import default_cache_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "imfo" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    path = default_cache_dir()
    assert not str(path.resolve()).startswith(os.path.realpath(ROOT))
