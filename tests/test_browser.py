"""Real browser: JupyterLab + headless Chromium run each workbench notebook as a person would.

Run All, then the clicks a person makes, with the page (not the kernel) checked: the loss curve
is drawn while the fit runs and the bar starts empty (02); a second Train clears the last run's
Table I at once and Stop says what the model is (02); "send deadline" says "sending..." and then
the outcome (03); Meshcat draws the scene, 2x playback keeps time and "move the cup" answers a
typed move (04); the tray replay carries the objects from the table to the tray and a second Run
clears the first run's chart, table and replay (05). Plots are shown at their own pixel size.

Issue 29: each notebook is looked at in a 1280x800 and a 1920x1080 window, with nothing
overflowing its box and no sideways scroll (measured from the DOM; `_overflows`), and every
figure's PNG / SVG and every table's CSV / JSON download link is a valid file (one is also
saved through the browser's own download). The model picker lists 02's three models (the
stopped one under a name of its own) and loads two; the second (02's third Train) stays current
and every notebook's header names it (01 runs after 02 for that). A changed setting (02) and a typed move (04) show a
stale badge that goes with the recompute, and the moved cup is at its moved spot in Meshcat's
own scene (its three.js node) after reproduce and during the replay. The checks that were the
notebooks' last cells run as one more cell (tests/test_notebooks.py's CHECKS).

Slow (run by `make test-all`, whose `browser-deps` step installs Debian's chromium). Playwright
drives the system chromium (never `playwright install`). All Jupyter / IPython / Chromium state
lives in a temporary directory; the notebooks run on a copy of notebooks/ and data/, in order,
so 04 and 05 load the model 02 saved. Screenshots go to the state directory (or to
$IMFO_BROWSER_SHOTS when set).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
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
from typing import Any, NamedTuple

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(480)]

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
  window.jupyterapp.commands.execute('notebook:run-all-cells'); return true; }""".replace(
    "FIND_PANEL", _PANEL)

# Reads the notebook model (not the DOM): the first error output, or the "ok: ..." line that
# the checking cell prints last.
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

# What the trainer shows now: the loss plot (drawn, its size), a running fit stage, the bar.
_TRAINER_NOW = """() => {
  const root = document.querySelector('.imfo-trainer');
  if (!root) return null;
  const img = root.querySelector('.imfo-plot-loss img');
  const running = [...root.querySelectorAll('.imfo-stage-running')].map(e => e.textContent);
  const bar = root.querySelector('.progress-bar');
  return {loss: Boolean(img && img.complete && img.naturalWidth > 0),
          fitRunning: running.some(t => t.includes('GPLVM fit')),
          running: running,
          bar: bar ? parseFloat(bar.style.width || '0') : null,
          table: root.querySelectorAll('.imfo-table1').length,
          latentPlaceholder: root.querySelectorAll('.imfo-plot-latent .imfo-plot-placeholder').length,
          status: root.textContent};
}"""

# Every drawn plot: its PNG's own size against the size it is drawn at, and scrollbars.
_PLOT_SIZES = """() => [...document.querySelectorAll('.imfo-plot')].map(box => {
  const img = box.querySelector('img'), r = img && img.getBoundingClientRect();
  return {drawn: Boolean(img && img.naturalWidth > 0),
          natural: img ? [img.naturalWidth, img.naturalHeight] : null,
          shown: r ? [Math.round(r.width), Math.round(r.height)] : null,
          scrolls: box.scrollHeight > box.clientHeight + 1 || box.scrollWidth > box.clientWidth + 1};
})"""

# Broken images in the outputs (an <img> that finished loading with no picture).
_BROKEN_IMAGES = """() => [...document.querySelectorAll('.jp-OutputArea-output img')]
  .filter(i => i.complete && i.naturalWidth === 0).length"""


class Lab(NamedTuple):
    base: str
    token: str
    browser: Any
    shots: Path
    root: Path  # the lab's copy of the repository (its notebooks/out/ is what users get)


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
    settings = state / "lab_settings"
    # Every cell rendered (JupyterLab's default windowing leaves off-screen cells out of the DOM).
    tracker = settings / "@jupyterlab" / "notebook-extension" / "tracker.jupyterlab-settings"
    tracker.parent.mkdir(parents=True, exist_ok=True)
    tracker.write_text(json.dumps({"windowingMode": "none"}))
    news = settings / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
    news.parent.mkdir(parents=True, exist_ok=True)
    news.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    env.update({"MUJOCO_GL": env.get("MUJOCO_GL", "egl"),
                "JAX_PLATFORMS": env.get("JAX_PLATFORMS", "cpu"),
                "JUPYTERLAB_SETTINGS_DIR": str(settings),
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
               f"--ServerApp.root_dir={root}", "--LabApp.news_url=",
               "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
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


def _note(lab: Lab, key: str, value: Any) -> None:
    """Keep a measured figure in figures.json beside the screenshots."""
    path = lab.shots / "figures.json"
    figures = json.loads(path.read_text()) if path.exists() else {}
    figures[key] = value
    path.write_text(json.dumps(figures, indent=1))


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Iterator[Lab]:
    """One JupyterLab (on a copy of notebooks/ and data/) and one Chromium for all the tests."""
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is missing: run `make browser-deps`"
    import nbformat
    from playwright.sync_api import sync_playwright
    from test_notebooks import CHECKS, add_checks, copy_workbench

    tmp = tmp_path_factory.mktemp("browser")
    root = tmp / "lab"
    copy_workbench(root)
    for name in CHECKS:  # the checks run as the notebook's last cell, as in test_notebooks
        path = root / "notebooks" / name
        book = nbformat.read(path, as_version=4)
        add_checks(book, name)
        nbformat.write(book, path)
    from fleet.test_fleet_notebook import add_checks as add_fleet_checks

    path = root / "notebooks" / "07_fleet.ipynb"  # its checks are its own test file's
    book = nbformat.read(path, as_version=4)
    add_fleet_checks(book)
    nbformat.write(book, path)
    state = tmp / "state"
    state.mkdir()
    shots = Path(os.environ.get("IMFO_BROWSER_SHOTS") or state / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    with jupyter_lab(root, state) as (base, token), sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                             headless=True)
        try:
            yield Lab(base, token, browser, shots, root)
        finally:
            browser.close()


@contextlib.contextmanager
def notebook(lab: Lab, name: str) -> Iterator[Any]:
    """A page with ``name`` open in a workspace of its own (no other panel restored), its kernel
    idle and Run All started; the kernel is shut down afterwards."""
    page = lab.browser.new_page(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    workspace = name.split("_")[0]
    try:
        page.goto(f"{lab.base}/lab/workspaces/w{workspace}/tree/notebooks/{name}"
                  f"?token={lab.token}")
        page.wait_for_function("() => window.jupyterapp !== undefined", timeout=90_000)
        page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=90_000)
        page.wait_for_function(_KERNEL_IDLE, arg=name, timeout=120_000)
        page.evaluate(_RUN_ALL, name)
        yield page
    finally:
        page.close()
        _shutdown_kernels(lab.base, lab.token)


def _outcome(page: Any, name: str, timeout_s: float = 360) -> dict[str, Any]:
    outcome = page.wait_for_function(_NOTEBOOK_OUTCOME, arg=name,
                                     timeout=timeout_s * 1000).json_value()
    assert outcome["error"] is None, f"{name}: a cell raised {outcome['error']}"
    assert outcome["ok"].startswith("ok:"), outcome
    return outcome


def _check_plot_sizes(page: Any) -> None:
    plots = page.evaluate(_PLOT_SIZES)
    drawn = [p for p in plots if p["drawn"]]
    assert drawn, "no plot drawn"
    for plot in drawn:
        assert plot["natural"] == plot["shown"], f"a plot is stretched: {plot}"
        assert not plot["scrolls"], f"a plot box scrolls: {plot}"
    assert page.evaluate(_BROKEN_IMAGES) == 0, "a broken image is on the page"
    assert page.get_by_text("Error displaying widget").count() == 0


# Every widget part in the outputs that overflows its own box (content wider than the box, not a
# box meant to scroll), reaches past the output area's right edge, or a button / label whose
# text is cut; and whether the notebook scrolls sideways.
_OVERFLOWS = """() => {
  const out = [];
  const name = el => (el.className && el.className.baseVal === undefined ? el.className : '')
    .toString().split(' ').filter(c => c.startsWith('widget-') || c.startsWith('imfo-'))
    .slice(0, 3).join('.') + ':' + (el.textContent || '').trim().slice(0, 30);
  for (const area of document.querySelectorAll('.jp-OutputArea-output')) {
    const edge = area.getBoundingClientRect().right;
    for (const el of area.querySelectorAll('.jupyter-widgets, .widget-label, button, .imfo-downloads, table')) {
      const style = getComputedStyle(el), r = el.getBoundingClientRect();
      if (r.width === 0 || style.visibility === 'hidden') continue;
      const scrolls = ['auto', 'scroll'].includes(style.overflowX);
      if (!scrolls && el.scrollWidth > el.clientWidth + 2 && el.tagName !== 'svg')
        out.push({what: name(el), why: 'content ' + el.scrollWidth + ' px in a ' + el.clientWidth + ' px box'});
      if (r.right > edge + 2)
        out.push({what: name(el), why: 'right edge ' + Math.round(r.right) + ' past the output at ' + Math.round(edge)});
    }
  }
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-WindowedPanel-outer')
    || document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook');
  const sideways = panel ? panel.scrollWidth > panel.clientWidth + 2 : null;
  return {overflows: out, sideways: sideways};
}"""


def _check_layout(lab: Lab, page: Any, stem: str) -> None:
    """At 1280x800 and 1920x1080: no sideways scroll, nothing overflows (screenshots kept)."""
    for width, height in ((1280, 800), (1920, 1080)):
        page.set_viewport_size({"width": width, "height": height})
        time.sleep(1.0)
        found = page.evaluate(_OVERFLOWS)
        page.screenshot(path=lab.shots / f"{stem}_{width}x{height}.png", full_page=False)
        _note(lab, f"{stem} overflows at {width}x{height}", found)
        assert found["sideways"] is False, f"{stem} scrolls sideways at {width}x{height}"
        assert found["overflows"] == [], f"{stem} at {width}x{height}: {found['overflows'][:5]}"
    page.set_viewport_size({"width": 1280, "height": 800})


def _check_downloads(lab: Lab, page: Any, stem: str) -> int:
    """Every download link on the page holds a valid file of its kind; one is also saved by
    the browser. Returns how many links there were."""
    import base64
    import csv
    import xml.etree.ElementTree as ET

    from PIL import Image

    links = page.evaluate("() => [...document.querySelectorAll('a.imfo-download')]"
                          ".map(a => [a.getAttribute('download'), a.getAttribute('href')])")
    assert links, f"{stem}: no download link"
    for filename, href in links:
        data = base64.b64decode(href.split(",", 1)[1])
        suffix = filename.rsplit(".", 1)[-1]
        if suffix == "png":
            assert Image.open(io.BytesIO(data)).size[0] >= 50, filename
        elif suffix == "svg":
            assert ET.fromstring(data).tag.endswith("svg"), filename
        elif suffix == "csv":
            rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
            assert len(rows) >= 2 and all(len(r) == len(rows[0]) for r in rows), filename
        elif suffix == "json":
            assert isinstance(json.loads(data), list) and json.loads(data), filename
        else:
            raise AssertionError(f"{stem}: unexpected download {filename}")
    first = page.locator("a.imfo-download").first
    first.scroll_into_view_if_needed()
    with page.expect_download() as info:
        first.click()
    saved = Path(info.value.path()).read_bytes()
    assert saved == base64.b64decode(links[0][1].split(",", 1)[1])
    _note(lab, f"{stem} download links", len(links))
    return len(links)


# 02's first Train saves the first model; its third Train (160 steps) the second, which 02's
# picker loads last: every notebook after 02 names it in its header.
FIRST_MODEL = "model_sparse_150steps_seed0.npz"
SECOND_MODEL = "model_sparse_160steps_seed0.npz"


def _check_header(page: Any, stem: str) -> None:
    """The notebook's current-model header names the second model, loaded in 02's picker."""
    header = page.locator(".imfo-model-header").first
    header.wait_for(timeout=30_000)
    text = header.inner_text()
    assert text.startswith(f"model: {SECOND_MODEL}, trained "), f"{stem}: {text}"
    assert "160 steps" in text, f"{stem}: {text}"


def _type_into(page: Any, readout: Any, value: str) -> None:
    """Type ``value`` into a slider's readout box, as a person edits it, and press Enter."""
    readout.scroll_into_view_if_needed()
    readout.click()
    page.keyboard.press("Control+A")
    page.keyboard.type(value)
    page.keyboard.press("Enter")


def _button(scope: Any, text: str) -> Any:
    """The button whose own text is ``text`` (its icon, drawn by CSS, is not text)."""
    return scope.locator("button", has_text=re.compile(rf"^\s*{re.escape(text)}\s*$")).first


def _check_save_replay(lab: Lab, scope: Any, stem: str) -> None:
    """Press a replay's "save replay": the file it names under notebooks/out/ is a Meshcat page
    that carries its animation (it plays with no server)."""
    _button(scope, "save replay").click()
    note = scope.get_by_text(re.compile(r"saved \d+ frames \([\d.]+ s\) to "))
    note.wait_for(timeout=60_000)
    written = Path(re.search(r" to (\S+\.html)", note.inner_text()).group(1))
    path = written if written.is_absolute() else lab.root / "notebooks" / written
    page = path.read_text()
    _note(lab, f"{stem} save replay", f"{note.inner_text()} ({path.stat().st_size} bytes)")
    assert path.resolve().parent == (lab.root / "notebooks" / "out").resolve(), path
    import base64

    import umsgpack

    commands = [umsgpack.unpackb(base64.b64decode(data)) for data in re.findall(
        r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', page)]
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    frames = int(re.search(r"saved (\d+) frames", note.inner_text()).group(1))
    keys = animation["animations"][0]["clip"]["tracks"][0]["keys"]
    assert len(keys) == frames >= 2, (len(keys), frames)  # every saved frame keyed


def _readout(scope: Any, label: str) -> Any:
    return scope.locator(f".widget-slider:has(.widget-label:text-is('{label}')) .widget-readout")


def _meshcat_shot(lab: Lab, frame: Any, name: str) -> np.ndarray:
    frame.scroll_into_view_if_needed()
    png = frame.screenshot()
    (lab.shots / name).write_bytes(png)
    return _pixels(png)


def _scene_drawn(pixels: np.ndarray) -> tuple[float, float]:
    """Shares of the view covered by the table (brown) and the arm (near black)."""
    red, blue = pixels[..., 0], pixels[..., 2]
    return (float(np.mean((red > blue + 40) & (red > 80))),
            float(np.mean(pixels.max(axis=-1) < 60)))


def _wait_for_scene(lab: Lab, page: Any, frame: Any, name: str) -> np.ndarray:
    """The Meshcat view once the table and the arm are drawn in it."""
    page.frame_locator(".imfo-meshcat iframe").first.locator("canvas").wait_for(timeout=60_000)
    pixels = _meshcat_shot(lab, frame, name)
    for _attempt in range(30):
        table, arm = _scene_drawn(pixels)
        if table > 0.03 and arm > 0.002:
            break
        time.sleep(1.0)
        pixels = _meshcat_shot(lab, frame, name)
    table, arm = _scene_drawn(pixels)
    assert pixels.std() > 10.0 and table > 0.03 and arm > 0.002, (table, arm)
    return pixels


def test_02_loss_curve_live_and_no_stale_table(lab):
    name = "02_train_gplvm.ipynb"
    with notebook(lab, name) as page:
        seen_live = None
        first_bar = None
        start = time.monotonic()
        while time.monotonic() - start < 300:
            now = page.evaluate(_TRAINER_NOW)
            if now is not None and now["fitRunning"]:
                if first_bar is None and now["bar"] is not None:
                    first_bar = now["bar"]
                step = re.search(r"step (\d+)/(\d+)", now["status"])
                # a curve of several chunks, drawn while the fit still has steps to go
                if now["loss"] and step and 2 * int(step.group(1)) >= int(step.group(2)):
                    seen_live = now
                    (lab.shots / "02_loss_live.png").write_bytes(
                        page.locator(".imfo-plot-loss").screenshot())
                    page.locator(".imfo-trainer").screenshot(path=lab.shots / "02_live.png")
                    break
            if page.evaluate(_NOTEBOOK_OUTCOME, name) is not None:
                break
            time.sleep(0.2)
        assert seen_live is not None, "the loss curve was not drawn while the fit ran"
        # the bar's total is the whole training: while the fit (1 of 3 stages) runs it is < 1/3
        assert first_bar is not None and first_bar < 34.0, first_bar
        _note(lab, "02 bar at the first look while the fit ran [%]", first_bar)
        _note(lab, "02 live loss seen at", re.search(r"step \d+/\d+", seen_live["status"])[0])
        assert seen_live["latentPlaceholder"] == 1  # a placeholder, not a broken image
        live = _pixels((lab.shots / "02_loss_live.png").read_bytes())
        assert np.mean(live.max(axis=-1) < 200) > 0.002, "the live loss plot is blank"
        blue = (live[..., 2] > live[..., 0] + 60) & (live[..., 2] > 120)  # the curve's colour
        assert blue.sum() > 150, f"the live loss curve has {blue.sum()} px: not a curve"

        _outcome(page, name)
        trainer = page.locator(".imfo-trainer")
        assert trainer.locator(".imfo-table1").count() == 1
        _check_plot_sizes(page)
        assert "by construction" in trainer.locator(".imfo-table1").locator("..").inner_text()
        # Train saved the model at once; the line saying where is right under the button
        note = trainer.locator(".imfo-message", has_text="model saved to")
        saved_box, train_box = note.bounding_box(), _button(trainer, "Train").bounding_box()
        assert 0 < saved_box["y"] - train_box["y"] < 120, (saved_box, train_box)
        header = trainer.locator(".imfo-model-header")
        assert header.inner_text().startswith(f"model: {FIRST_MODEL}, trained ")
        _check_downloads(lab, page, "02")
        _check_layout(lab, page, "02")

        # A changed setting marks the results stale until the next Train.
        steps = trainer.locator(".widget-text:has(.widget-label:text-is('steps')) input")
        steps.fill("160")
        steps.press("Enter")
        trainer.locator(".imfo-stale-badge").wait_for(timeout=5_000)
        trainer.screenshot(path=lab.shots / "02_stale.png")

        # A second Train: the first run's Table I and latent plot go at once, and the badge.
        _button(trainer, "Train").click()
        page.wait_for_function("() => document.querySelectorAll('.imfo-table1').length === 0",
                               timeout=3_000)
        assert trainer.locator(".imfo-plot-latent .imfo-plot-placeholder").count() == 1
        _button(trainer, "Stop").click()
        message = trainer.locator(".imfo-message", has_text="stopped: the model")
        message.wait_for(timeout=120_000)
        text = message.inner_text()
        assert "stopped" in text and "steps" in text, text
        assert "complete" in text or re.search(r"\d+ of \d+ steps", text), text
        assert trainer.locator(".imfo-table1").count() == 0  # nothing stale under the banner
        assert trainer.locator(".imfo-stale-badge").count() == 0
        trainer.locator(".imfo-message", has_text="run 2's model saved to").wait_for(
            timeout=30_000)
        stopped_note = trainer.locator(".imfo-message", has_text="run 2's model saved to")
        assert "model_sparse_160steps_seed0_stopped" in stopped_note.inner_text()

        # A third Train runs to the end: the second model (160 steps), beside the stopped one.
        _button(trainer, "Train").click()
        trainer.locator(".imfo-message", has_text="run 3's model saved to").wait_for(
            timeout=300_000)
        trainer.locator(".widget-html", has_text="run 3: done").first.wait_for(timeout=120_000)

        # The picker lists the three models (the stopped one under a name of its own) and loads
        # the first and the second; the second stays current, and every notebook after this
        # one names it in its header.
        picker = trainer.locator(".imfo-model-picker select")
        _button(trainer, "refresh").click()
        options = picker.locator("option").all_inner_texts()
        assert len(options) == 3 and any(o.startswith(SECOND_MODEL) for o in options), options
        assert any(o.startswith("model_sparse_160steps_seed0_stopped") for o in options)
        for model_file in (FIRST_MODEL, SECOND_MODEL):
            picker.select_option(label=next(o for o in options if o.startswith(model_file)))
            _button(trainer, "Load").click()
            page.wait_for_function(
                "(name) => document.querySelector('.imfo-trainer .imfo-model-header')"
                ".textContent.startsWith('model: ' + name)", arg=model_file, timeout=30_000)
        trainer.locator(".imfo-model-picker").screenshot(path=lab.shots / "02_picker.png")
        _note(lab, "02 header after Load", trainer.locator(".imfo-model-header").inner_text())


def test_01_labels_and_calibration_fit_and_download(lab):
    name = "01_label_speeds.ipynb"
    with notebook(lab, name) as page:
        _outcome(page, name, timeout_s=240)
        _check_header(page, "01")
        _check_plot_sizes(page)
        _check_downloads(lab, page, "01")
        _check_layout(lab, page, "01")


def test_03_send_deadline_says_sending_then_the_outcome(lab):
    name = "03_fuzzy_deadlines.ipynb"
    with notebook(lab, name) as page:
        _outcome(page, name, timeout_s=180)
        _check_header(page, "03")
        _check_plot_sizes(page)
        tuner = page.locator(".imfo-deadlines").nth(1)
        _button(tuner, "send deadline to runtime").click()
        status = tuner.get_by_text(re.compile(r"sending deadline \d+\.\d s"))
        status.wait_for(timeout=2_000)
        # no runtime runs here: the answer is that it was not sent, and why
        tuner.get_by_text(re.compile(r"not sent \(\d+\.\d s\)")).wait_for(timeout=30_000)
        messages = " ".join(page.locator(".imfo-message").all_inner_texts())
        assert not re.search(r"\d\.\d{4,}", messages), messages  # numbers rounded
        # the deadline slider: a fraction of a second a pixel, not 12 -> 45 s in a small drag
        track = tuner.locator(".widget-slider:has(.widget-label:text-is('deadline')) .slider")
        handle = tuner.locator(".widget-slider:has(.widget-label:text-is('deadline')) "
                               "[aria-valuemax]")
        span = float(handle.get_attribute("aria-valuemax")) - float(
            handle.get_attribute("aria-valuemin"))
        per_px = span / track.bounding_box()["width"]
        _note(lab, "03 deadline slider [s per px]", round(per_px, 3))
        assert per_px < 0.3, per_px
        _check_downloads(lab, page, "03")
        _check_layout(lab, page, "03")


def test_04_meshcat_playback_and_move_the_cup(lab):
    name = "04_replay.ipynb"
    with notebook(lab, name) as page:
        outcome = _outcome(page, name)
        assert outcome["ok"].startswith("ok: t ="), outcome
        _check_header(page, "04")
        assert page.locator(".imfo-replay").count() == 4  # demo, reproduction, two move views
        assert page.locator(".imfo-move-figures").count() == 1
        _check_plot_sizes(page)
        frame = page.locator(".imfo-meshcat iframe").first
        _wait_for_scene(lab, page, frame, "04_demo.png")

        # Play the demonstration at 2x: the line under it gives the real rate, near 2x.
        viewer = page.locator(".imfo-replay").first
        _button(viewer, "play").click()
        rate = viewer.get_by_text(re.compile(r"2x asked: [\d.]+x real time"))
        rate.wait_for(timeout=20_000)
        time.sleep(2.0)
        text = viewer.get_by_text(re.compile(r"2x asked:")).inner_text()
        real = float(re.search(r"([\d.]+)x real time", text).group(1))
        _note(lab, "04 playback at 2x", text)
        assert real > 1.6, f"2x playback ran at {text}"

        # Move the cup: type a new x, press reproduce; the old figures go, the new ones come.
        mover = page.locator(".imfo-move-object")
        _type_into(page, _readout(mover, "move x [m]"), "-0.06")
        mover.locator(".imfo-stale-badge").wait_for(timeout=5_000)  # the old move's figures
        mover.screenshot(path=lab.shots / "04_move_stale.png")
        _button(mover, "reproduce").click()
        page.wait_for_function(
            "() => !document.querySelector('.imfo-move-figures')", timeout=5_000)
        figures = mover.locator(".imfo-move-figures")
        figures.wait_for(timeout=180_000)
        assert "moved by (-0.06, +0.04) m" in mover.inner_text()
        assert figures.locator("tr").count() == 3  # header, warp, baseline
        assert mover.locator(".imfo-stale-badge").count() == 0
        move_view = mover.locator(".imfo-meshcat iframe").first
        _wait_for_scene(lab, page, move_view, "04_move.png")

        # The cup is at its moved spot in Meshcat's own scene, after reproduce and mid-replay.
        from workbench.move_object import moved_pose

        expected = moved_pose("cup_1", -0.06, 0.04)[:3]
        scene = move_view.element_handle().content_frame()
        cup_at = ("() => { const p = viewer.scene_tree.find(['meshcat', 'imfo', 'bodies', "
                  "'cup_1']).object.position; return [p.x, p.y, p.z]; }")
        after = np.array(scene.evaluate(cup_at))
        _type_into(page, _readout(mover.locator(".imfo-replay").first, "frame"), "40")
        time.sleep(1.5)
        during = np.array(scene.evaluate(cup_at))
        _meshcat_shot(lab, move_view, "04_move_mid_replay.png")
        _note(lab, "04 cup in Meshcat after reproduce / mid-replay [m]",
              [after.round(4).tolist(), during.round(4).tolist()])
        np.testing.assert_allclose(after, expected, atol=1e-6)
        np.testing.assert_allclose(during, expected, atol=1e-6)
        _check_save_replay(lab, page.locator(".imfo-replay").first, "04")
        _check_downloads(lab, page, "04")
        _check_layout(lab, page, "04")


def _centroids(pixels: np.ndarray) -> dict[str, tuple[np.ndarray, int]]:
    """Centroid (x, y px) and pixel count of the bowl (orange) and of the white cup and labels."""
    red, green, blue = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    masks = {"bowl": (red > 190) & (green > 90) & (blue < 110),
             "cup and labels": pixels.min(axis=-1) > 215}
    out = {}
    for name, mask in masks.items():
        ys, xs = np.nonzero(mask)
        out[name] = (np.array([xs.mean(), ys.mean()]) if len(xs) else np.full(2, np.nan),
                     int(mask.sum()))
    return out


def test_05_tray_replay_moves_the_objects_and_a_second_run_clears(lab):
    name = "05_tray_scenario.ipynb"
    with notebook(lab, name) as page:
        counts: set[int] = set()
        start = time.monotonic()
        while time.monotonic() - start < 400:
            lines = page.locator(".imfo-scenario .imfo-stage").all_inner_texts()
            for line in lines:
                match = re.search(r"(\d+)/(\d+) actions", line)
                if match:
                    counts.add(int(match.group(1)))
            if page.evaluate(_NOTEBOOK_OUTCOME, name) is not None:
                break
            time.sleep(0.5)
        _outcome(page, name, timeout_s=60)
        # the bar counted actions one by one, not whole trays
        assert len([c for c in counts if 0 < c < 18 and c % 9]) >= 2, counts
        scenario = page.locator(".imfo-scenario")
        assert scenario.locator(".imfo-trays").count() == 1
        _check_plot_sizes(page)
        _check_header(page, "05")
        assert "_" not in scenario.locator(".imfo-trays").inner_text().split("disturbances")[-1]
        _check_downloads(lab, page, "05")
        _check_layout(lab, page, "05")

        replay = scenario.locator(".imfo-replay")
        frame = replay.locator(".imfo-meshcat iframe")
        _type_into(page, _readout(replay, "frame"), "0")
        time.sleep(1.5)
        first = _wait_for_scene(lab, page, frame, "05_first.png")
        last_frame = replay.locator(".widget-slider:has(.widget-label:text-is('frame'))")
        top = int(page.evaluate(
            "() => { const s = [...document.querySelectorAll('.imfo-scenario .imfo-replay "
            ".widget-slider')].find(e => e.textContent.includes('frame'));"
            " return parseInt(s.querySelector('[aria-valuemax]').getAttribute('aria-valuemax')); }"))
        assert top > 10 and last_frame.count() == 1
        _type_into(page, _readout(replay, "frame"), str(top))
        time.sleep(2.0)
        last = _meshcat_shot(lab, frame, "05_last.png")
        before, after = _centroids(first), _centroids(last)
        for thing, (start_px, count) in before.items():
            end_px, end_count = after[thing]
            assert count > 50 and end_count > 50, (thing, count, end_count)
            moved = float(np.linalg.norm(end_px - start_px))
            _note(lab, f"05 {thing} moved [px]", round(moved, 1))
            assert moved > 15.0, f"the {thing} moved {moved:.1f} px from the first to the last frame"

        # A second Run: the first run's table, chart and replay are gone at once.
        _button(scenario, "Run").click()
        page.wait_for_function(
            "() => !document.querySelector('.imfo-scenario .imfo-trays')"
            " && !document.querySelector('.imfo-scenario .imfo-replay')"
            " && document.querySelector('.imfo-scenario .imfo-plot-trays .imfo-plot-placeholder')",
            timeout=3_000)
        _button(scenario, "Stop").click()
        scenario.get_by_text(re.compile(r"stopped in tray 1")).wait_for(timeout=120_000)


def test_06_import_fits_and_downloads(lab):
    name = "06_import_recording.ipynb"
    with notebook(lab, name) as page:
        _outcome(page, name, timeout_s=420)
        _check_header(page, "06")
        # numbers rounded to what they mean: no 16 decimals anywhere in the widgets
        shown = " ".join(page.locator(".jp-OutputArea-output .jupyter-widgets").all_inner_texts())
        long = re.findall(r"\d\.\d{5,}", shown)
        assert not long, long[:5]
        _check_downloads(lab, page, "06")  # calibration and segmentation plots, import table
        _check_layout(lab, page, "06")

        # The Import button: raise the shoulder, the import table, model and replay are marked
        # stale; only Import recomputes them and the badge goes.
        panel = page.locator(".imfo-import-panel")
        assert panel.locator(".imfo-stale-badge").count() == 0
        no_badge = ("() => { const p = document.querySelector('.imfo-import-panel');"
                    " return p && !p.querySelector('.imfo-stale-badge'); }")
        # A hand label changed marks it stale; set back, the badge goes (nothing to recompute).
        kind = page.locator(".widget-dropdown:has(.widget-label:text-is('kind')) select").first
        kind.scroll_into_view_if_needed()
        was_kind = kind.input_value()
        kind.select_option("place" if was_kind != "place" else "reach")
        panel.locator(".imfo-stale-badge").wait_for(timeout=10_000)
        assert "hand labels changed since the import" in panel.inner_text()
        kind.select_option(was_kind)
        page.wait_for_function(no_badge, timeout=10_000)
        # The threshold (it re-segments) and then the shoulder: both named, one Import clears it.
        threshold = _readout(page, "threshold (x peak)").first
        was_threshold = float(threshold.inner_text())
        _type_into(page, threshold, f"{was_threshold + 0.02:.2f}")
        panel.locator(".imfo-stale-badge").wait_for(timeout=10_000)
        assert "threshold changed since the import" in panel.inner_text()
        # the box right of the "shoulder z [m]" slider (the checks left it at 0.45)
        box = page.locator(".widget-slider:has(.widget-label:text-is('shoulder z [m]'))").first \
            .locator("xpath=following-sibling::*[1]//input")
        box.scroll_into_view_if_needed()
        box.fill("0.5")
        box.press("Enter")
        page.wait_for_function(
            "() => /shoulder, threshold.* changed since the import/.test("
            "document.querySelector('.imfo-import-panel').textContent)",
            timeout=10_000)
        panel.screenshot(path=lab.shots / "06_import_stale.png")
        before = panel.locator("table.imfo-import").inner_text()
        _button(panel, "Import").click()
        page.wait_for_function(
            "() => { const p = document.querySelector('.imfo-import-panel');"
            " return p && !p.querySelector('.imfo-stale-badge')"
            " && /imported, trained and replayed in/.test(p.textContent); }", timeout=240_000)
        # run 1 was the notebook's, run 2 its checks' (after their own shoulder change)
        status = panel.get_by_text(re.compile(r"run \d+: imported, trained and replayed in"))
        _note(lab, "06 Import after the shoulder change", status.inner_text())
        assert status.inner_text().startswith("run 3: "), status.inner_text()
        assert panel.locator("table.imfo-import").count() == 1 and before
        panel.locator(".imfo-meshcat iframe").first.wait_for(timeout=30_000)
        panel.screenshot(path=lab.shots / "06_import_fresh.png")


def test_07_fleet_replay_scrubs_the_live_run(lab):
    name = "07_fleet.ipynb"
    with notebook(lab, name) as page:
        _outcome(page, name, timeout_s=420)
        _check_header(page, "07")
        _check_downloads(lab, page, "07")  # the timeline's PNG and SVG
        _check_layout(lab, page, "07")
        replay = page.locator(".imfo-fleet-replay")
        assert replay.count() == 1
        frame = replay.locator(".imfo-meshcat iframe")
        frame.scroll_into_view_if_needed()
        scene = frame.element_handle().content_frame()
        bowl_at = ("() => { const n = viewer.scene_tree.find(['meshcat', 'imfo_fleet', 'bodies', "
                   "'bowl']); return n.object.children.length ? [n.object.position.x, "
                   "n.object.position.y, n.object.position.z] : null; }")
        top = int(float(replay.locator(".widget-slider:has(.widget-label:text-is('frame')) "
                                       "[aria-valuemax]").get_attribute("aria-valuemax")))
        assert top >= 10, top
        seen = []
        for index in (0, top, 0):  # scrub to the start, the end and back
            _type_into(page, _readout(replay, "frame"), str(index))
            time.sleep(1.5)
            seen.append(scene.evaluate(bowl_at))
            _meshcat_shot(lab, frame, f"07_replay_frame{index}.png")
        _note(lab, "07 bowl in Meshcat at frames 0 / last / 0 [m]",
              [np.round(p, 3).tolist() for p in seen])
        assert all(p is not None for p in seen), "the bowl is not a drawn body of the scene"
        start, end, again = (np.array(p) for p in seen)
        assert np.linalg.norm(end - start) > 0.1, (start, end)  # carried to the tray
        np.testing.assert_allclose(again, start, atol=1e-6)  # scrubbed back: where it began
        text = replay.get_by_text(re.compile(r"t = 0\.0 s of \d+\.\d s")).inner_text()
        assert text.startswith("t = 0.0 s of ")
        replay.screenshot(path=lab.shots / "07_replay.png")
        _check_save_replay(lab, replay, "07")
