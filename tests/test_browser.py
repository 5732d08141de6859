"""Real browser: JupyterLab + headless Chromium run a notebook; widgets and Meshcat must render.

Slow (run by `make test-all`, whose `browser-deps` step installs Debian's chromium). Playwright
drives the system chromium (never `playwright install`). All Jupyter / IPython / Chromium state
lives in a temporary directory, and the notebooks run on a copy of notebooks/ and data/.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420)]

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


# The notebook panel showing ``name`` (JupyterLab may restore other panels around it).
_PANEL = """(name) => {
  for (const w of window.jupyterapp.shell.widgets('main')) {
    if (w.context && w.context.path.endsWith(name)) return w;
  }
  return null;
}"""

# True once that panel's kernel is idle.
_KERNEL_IDLE = """(name) => { const w = (FIND_PANEL)(name);
  const k = w && w.sessionContext.session && w.sessionContext.session.kernel;
  return Boolean(k && k.status === 'idle'); }""".replace("FIND_PANEL", _PANEL)

# Activates that panel and starts run-all-cells, without awaiting it (it never settles).
_RUN_ALL = """(name) => { const w = (FIND_PANEL)(name);
  window.jupyterapp.shell.activateById(w.id);
  window.jupyterapp.commands.execute('notebook:run-all-cells'); return true; }""".replace("FIND_PANEL", _PANEL)

# Reads the notebook model (not the DOM: JupyterLab does not render cells off screen): the first
# error output, or the "ok: ..." line that the checking cell prints last.
_NOTEBOOK_OUTCOME = """(name) => {
  const cells = (FIND_PANEL)(name).content.model.cells;
  let error = null, ok = null;
  for (let i = 0; i < cells.length; i++) {
    const cell = cells.get(i);
    if (cell.type !== 'code') continue;
    for (let j = 0; j < cell.outputs.length; j++) {
      const out = cell.outputs.get(j).toJSON();
      if (out.output_type === 'error') error = error || (out.ename + ': ' + out.evalue);
      const text = Array.isArray(out.text) ? out.text.join('') : String(out.text || '');
      if (out.output_type === 'stream' && text.startsWith('ok:')) ok = text;
    }
  }
  return (error || ok) ? {error: error, ok: ok} : null;
}""".replace("FIND_PANEL", _PANEL)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _isolated_env(state: Path) -> dict[str, str]:
    env = dict(os.environ)
    for name in ("XDG_CONFIG_HOME", "XDG_CACHE_HOME", "XDG_DATA_HOME", "XDG_RUNTIME_DIR",
                 "JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "IPYTHONDIR", "HOME"):
        path = state / name.lower()
        path.mkdir(parents=True, exist_ok=True)
        env[name] = str(path)
    os.chmod(state / "xdg_runtime_dir", 0o700)
    env.update({"MUJOCO_GL": env.get("MUJOCO_GL", "egl"),
                "JAX_PLATFORMS": env.get("JAX_PLATFORMS", "cpu"),
                "JUPYTERLAB_SETTINGS_DIR": str(state / "lab_settings"),
                "JUPYTERLAB_WORKSPACES_DIR": str(state / "lab_workspaces")})
    return env


def _get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=5) as response:
        return response.read()


@contextlib.contextmanager
def jupyter_lab(root: Path, state: Path) -> Iterator[tuple[str, str]]:
    """JupyterLab on 127.0.0.1 serving ``root``; yields (base URL, token)."""
    port, token = _free_port(), secrets.token_hex(16)
    command = [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1",
               f"--port={port}", "--ServerApp.port_retries=0",
               f"--IdentityProvider.token={token}", "--LabApp.expose_app_in_browser=True",
               f"--ServerApp.root_dir={root}", "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    if os.geteuid() == 0:
        command.append("--allow-root")
    env = _isolated_env(state)
    log = open(state / "jupyter.log", "wb")  # noqa: SIM115 - closed below
    server = subprocess.Popen(command, env=env, stdout=log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                json.loads(_get(f"{base}/api/status?token={token}"))
                break
            except (urllib.error.URLError, ConnectionError, json.JSONDecodeError):
                if server.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("JupyterLab did not start:\n"
                                       + (state / "jupyter.log").read_text()[-3000:]) from None
                time.sleep(0.5)
        yield base, token
    finally:
        _shutdown_kernels(base, token)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=10)
        log.close()


def _shutdown_kernels(base: str, token: str) -> None:
    """Ask the server to shut its kernels down cleanly (their Meshcat servers go with them)."""
    with contextlib.suppress(Exception):
        for kernel in json.loads(_get(f"{base}/api/kernels?token={token}")):
            request = urllib.request.Request(f"{base}/api/kernels/{kernel['id']}?token={token}",
                                             method="DELETE")
            urllib.request.urlopen(request, timeout=20).close()


def _scene_pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


def test_replay_notebook_renders_widgets_and_a_meshcat_scene_in_chromium(tmp_path):
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is missing: run `make browser-deps`"
    from playwright.sync_api import sync_playwright

    root = tmp_path / "lab"
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    shutil.copytree(ROOT / "data", root / "data")
    state = tmp_path / "state"
    with jupyter_lab(root, state) as (base, token), sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                             headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            name = "04_replay.ipynb"
            page.goto(f"{base}/lab/tree/notebooks/{name}?token={token}")
            page.wait_for_function("() => window.jupyterapp !== undefined", timeout=90_000)
            # The notebook panel is up and its kernel is idle before we run anything.
            page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=90_000)
            page.wait_for_function(_KERNEL_IDLE, arg=name, timeout=120_000)
            page.evaluate(_RUN_ALL, name)
            outcome = page.wait_for_function(_NOTEBOOK_OUTCOME, arg=name,
                                             timeout=300_000).json_value()
            assert outcome["error"] is None, f"a cell raised {outcome['error']}"
            assert outcome["ok"].startswith("ok: t ="), outcome

            # The widgets rendered as widgets (not as a "Loading widget..." placeholder).
            # Notebook 04 shows two replay viewers: a demonstration and a reproduction.
            assert page.locator(".widget-play").count() == 2
            assert page.locator(".widget-slider").count() >= 4
            assert page.locator(".widget-toggle-buttons").count() == 2
            assert page.locator(".jp-OutputArea-output img").count() >= 1  # the latent plot
            assert page.get_by_text("Error displaying widget").count() == 0

            # The Meshcat iframe draws the scene: the table (brown) and the arm (near black)
            # cover a good part of it, which the sky-blue empty viewer never has.
            frame = page.locator(".imfo-meshcat iframe").first
            frame.scroll_into_view_if_needed()
            page.frame_locator(".imfo-meshcat iframe").first.locator("canvas").wait_for(
                timeout=60_000)
            pixels = None
            table_share = arm_share = 0.0
            for _attempt in range(30):
                pixels = _scene_pixels(frame.screenshot())
                red, blue = pixels[..., 0], pixels[..., 2]
                table_share = float(np.mean((red > blue + 40) & (red > 80)))
                arm_share = float(np.mean(pixels.max(axis=-1) < 60))
                if table_share > 0.03 and arm_share > 0.002:
                    break
                time.sleep(1.0)
            (state / "meshcat.png").write_bytes(frame.screenshot())
            assert pixels is not None and pixels.std() > 10.0
            assert table_share > 0.03, f"table covers {table_share:.3%} of the view"
            assert arm_share > 0.002, f"arm covers {arm_share:.3%} of the view"
        finally:
            browser.close()
