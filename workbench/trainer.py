"""GPLVM trainer: pick the trainer and its settings, Train / Stop, a live progress bar and loss
curve, then the latent spaces coloured by speed (the paper's Fig. 5) and Table I; save the model.

Training runs in a background thread: the cell returns at once and the kernel keeps answering
the widgets (Stop included) while JAX works; the progress callback updates the widgets.
"""

from __future__ import annotations

import html
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ipywidgets as widgets
import numpy as np

from workbench._messages import MessageArea
from workbench._plots import SPEED_COLOURS, new_figure, png_bytes

__all__ = ["NOTEBOOK_SETTINGS", "TRAINERS", "GPLVMTrainer", "TrainSettings", "load_or_train_model"]

TRAINERS = ("sparse", "exact", "algorithm1")
_SPEED_ORDER = ("low", "normal", "high")
_SPEED_KEYS = {"low": "L", "normal": "N", "high": "H"}
_METRICS = ("E_HLS", "E_RLS", "E_EF", "E_t")
# The live loss plot costs ~50 ms a render; redraw it at most this often while training.
_PLOT_PERIOD_S = 0.3


class TrainSettings:
    """Validated training settings (keyword-only; what `train_imfo` and `evaluate_model` take)."""

    def __init__(self, *, trainer: str = "sparse", num_steps: int = 300, num_inducing: int = 100,
                 seed: int = 0, inverse_samples: int = 2000, inverse_heldout: int = 500,
                 eval_perturbations: int = 10, eval_seed: int = 1) -> None:
        if trainer not in TRAINERS:
            raise ValueError(f"trainer: {trainer!r} is not one of {', '.join(TRAINERS)}")
        for name, value, low in (("num_steps", num_steps, 1), ("num_inducing", num_inducing, 2),
                                 ("inverse_samples", inverse_samples, 10),
                                 ("inverse_heldout", inverse_heldout, 2),
                                 ("eval_perturbations", eval_perturbations, 0)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name}: value {value!r} is not an integer >= {low}")
        if eval_perturbations == 1:
            raise ValueError("eval_perturbations: value 1 is not 0 (skip Table I) or >= 2")
        self.trainer, self.num_steps, self.num_inducing = trainer, int(num_steps), int(num_inducing)
        self.seed, self.inverse_samples = int(seed), int(inverse_samples)
        self.inverse_heldout, self.eval_perturbations = int(inverse_heldout), int(eval_perturbations)
        self.eval_seed = int(eval_seed)

    def train_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for `train_imfo`."""
        return {"seed": self.seed, "trainer": self.trainer, "num_steps": self.num_steps,
                "num_inducing": self.num_inducing, "inverse_samples": self.inverse_samples,
                "inverse_heldout": self.inverse_heldout}


# Small settings for the notebooks (02 trains with them, 04 and 05 reuse or retrain that model):
# about a minute on two cores. The paper's figures want more steps, inducing points and M = 50.
# 100 inducing points, not fewer: with the duration column, 40-60 points gave models whose
# reproductions missed the tray scenario's grasps (measured with 150-300 steps).
NOTEBOOK_SETTINGS = TrainSettings(trainer="sparse", num_steps=150, num_inducing=100,
                                  inverse_samples=500, inverse_heldout=100, eval_perturbations=2)


class _Stopped(Exception):
    """Raised from the progress callback when a stop request was not honoured by the fit."""


def _check_demos(demos: Any) -> None:
    if demos is None or len(demos.actions) == 0:
        raise ValueError("demos: the set is empty; label or load demonstrations first")
    counts = {speed: sum(a.speed == speed for a in demos.actions) for speed in _SPEED_ORDER}
    empty = [speed for speed, n in counts.items() if n == 0]
    if empty:
        raise ValueError(f"demos: no demonstrations labelled {', '.join(empty)} "
                         f"(counts {counts}); every speed class needs some")


class GPLVMTrainer:
    """Train the IMFO model from demonstrations with live feedback.

    Args:
        demos: the demonstrations (a `DemoSet`).
        settings: the starting values of the setting widgets.
        save_path: default file for "save model".
        train_fn: the training function (default `imfo_runtime.learning.model.train_imfo`).
        evaluate_fn: Table I (default `imfo_runtime.learning.evaluation.evaluate_model`).
    """

    def __init__(self, demos: Any, *, settings: TrainSettings | None = None,
                 save_path: str | os.PathLike[str] | None = None,
                 train_fn: Callable[..., Any] | None = None,
                 evaluate_fn: Callable[..., Any] | None = None) -> None:
        start = settings or TrainSettings()
        self.demos = demos
        self.model: Any = None
        self.metrics: dict[str, Any] | None = None
        self.state = "idle"  # idle | training | done | stopped | failed
        self.losses: dict[str, list[tuple[int, float]]] = {"hls": [], "rls": []}
        self.saved_to: list[Path] = []
        self._train_fn = train_fn
        self._evaluate_fn = evaluate_fn
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._stop_answered: set[str] = set()
        self._last_plot = 0.0
        self._lock = threading.Lock()
        self.message = MessageArea()

        style = {"description_width": "initial"}
        self.trainer = widgets.Dropdown(options=list(TRAINERS), value=start.trainer,
                                        description="trainer")
        self.num_steps = widgets.BoundedIntText(value=start.num_steps, min=1, max=100_000,
                                                description="steps", style=style)
        self.num_inducing = widgets.BoundedIntText(value=start.num_inducing, min=2, max=5000,
                                                   description="inducing points", style=style)
        self.seed = widgets.IntText(value=start.seed, description="seed")
        self.inverse_samples = widgets.BoundedIntText(value=start.inverse_samples, min=10,
                                                      max=100_000, description="INV samples",
                                                      style=style)
        self.inverse_heldout = widgets.BoundedIntText(value=start.inverse_heldout, min=2,
                                                      max=100_000, description="INV held out",
                                                      style=style)
        self.eval_perturbations = widgets.BoundedIntText(
            value=start.eval_perturbations, min=0, max=1000, description="Table I: M", style=style)
        self.eval_seed = widgets.IntText(value=start.eval_seed, description="eval seed")
        self.settings_widgets = {
            "trainer": self.trainer, "num_steps": self.num_steps,
            "num_inducing": self.num_inducing, "seed": self.seed,
            "inverse_samples": self.inverse_samples, "inverse_heldout": self.inverse_heldout,
            "eval_perturbations": self.eval_perturbations, "eval_seed": self.eval_seed}
        self.train_button = widgets.Button(description="Train", icon="play",
                                           button_style="primary")
        self.stop_button = widgets.Button(description="Stop", icon="stop", disabled=True)
        self.progress = widgets.IntProgress(value=0, min=0, max=1, description="progress")
        self.status = widgets.HTML(value="idle")
        self.loss_plot = widgets.Image(format="png", layout=widgets.Layout(width="560px"))
        self.latent_plot = widgets.Image(format="png", layout=widgets.Layout(width="720px"))
        self.table = widgets.HTML(value="")
        self.save_path = widgets.Text(value="" if save_path is None else str(save_path),
                                      description="model file",
                                      layout=widgets.Layout(width="420px"), style=style)
        self.save_button = widgets.Button(description="save model", icon="save", disabled=True)
        self.widget = widgets.VBox([
            widgets.HBox([widgets.VBox([self.trainer, self.num_steps, self.num_inducing,
                                        self.seed]),
                          widgets.VBox([self.inverse_samples, self.inverse_heldout,
                                        self.eval_perturbations, self.eval_seed])]),
            widgets.HBox([self.train_button, self.stop_button, self.progress, self.status]),
            self.message.widget,
            self.loss_plot,
            self.latent_plot,
            self.table,
            widgets.HBox([self.save_path, self.save_button]),
        ])
        self._loss_figure = new_figure(width=7.0, height=2.6)
        self._latent_figure = new_figure(width=9.0, height=3.8)
        self.train_button.on_click(lambda _b: self.train())
        self.stop_button.on_click(lambda _b: self.stop())
        self.save_button.on_click(lambda _b: self.save())

    # -- controls ----------------------------------------------------------------------------

    def settings(self) -> TrainSettings:
        """The settings the widgets hold now (validated)."""
        return TrainSettings(**{name: w.value for name, w in self.settings_widgets.items()})

    def train(self, *, background: bool = True) -> bool:
        """Start training (in a thread unless ``background`` is False).

        Returns:
            True if training started; False if it did not (the reason is in the message).
        """
        if self.state == "training":
            self.message.show("already training: press Stop first", level="warning")
            return False
        try:
            settings = self.settings()
            _check_demos(self.demos)
        except ValueError as exc:
            self.message.show(str(exc))
            return False
        self.message.clear()
        self._stop.clear()
        self._stop_answered.clear()
        self.losses = {"hls": [], "rls": []}
        self.model, self.metrics = None, None
        self.state = "training"
        self.progress.max, self.progress.value = 2 * settings.num_steps, 0
        self.progress.bar_style = "info"
        self.status.value = f"training ({settings.trainer}, {settings.num_steps} steps per GPLVM)"
        self.train_button.disabled, self.stop_button.disabled = True, False
        self.save_button.disabled = True
        if background:
            self._thread = threading.Thread(target=self._run, args=(settings,),
                                            name="imfo-trainer", daemon=True)
            self._thread.start()
        else:
            self._run(settings)
        return True

    def stop(self) -> None:
        """Ask a running training to stop after its current chunk."""
        if self.state == "training":
            self._stop.set()
            self.status.value = "stopping..."

    def wait(self, timeout: float | None = None) -> str:
        """Block until a background training ends (for scripts and tests); returns the state."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        return self.state

    # -- the work (background thread) --------------------------------------------------------

    def _progress(self, stage: str, steps: int, total: int, loss: float) -> bool:
        if self._stop.is_set():
            if stage in self._stop_answered:
                raise _Stopped(stage)
            self._stop_answered.add(stage)
            return True  # a fit that honours it stops after this chunk
        self.losses.setdefault(stage, []).append((int(steps), float(loss)))
        offset = 0 if stage == "hls" else total
        self.progress.value = min(self.progress.max, offset + int(steps))
        self.status.value = f"{stage.upper()} GPLVM: step {steps}/{total}, loss {loss:.4g}"
        if time.monotonic() - self._last_plot >= _PLOT_PERIOD_S:
            self._draw_losses()
        return False

    def _run(self, settings: TrainSettings) -> None:
        train_fn = self._train_fn
        evaluate_fn = self._evaluate_fn
        try:
            if train_fn is None:
                from imfo_runtime.learning.model import train_imfo as train_fn
            model = train_fn(self.demos, callback=self._progress, **settings.train_kwargs())
        except _Stopped:
            self._finish("stopped", "stopped: no model (the fit ended before a usable state)")
            return
        except Exception as exc:  # noqa: BLE001 - shown in the widget, never a traceback
            self._finish("failed", f"training failed: {_one_line(exc)}", level="error")
            return
        self.model = model
        self._draw_losses(model=model)
        self._draw_latents(model)
        stopped = self._stop.is_set()
        if settings.eval_perturbations >= 2 and not stopped:
            self.status.value = f"Table I ({settings.eval_perturbations} perturbations)..."
            try:
                if evaluate_fn is None:
                    from imfo_runtime.learning.evaluation import evaluate_model as evaluate_fn
                self.metrics = evaluate_fn(model, seed=settings.eval_seed,
                                           M=settings.eval_perturbations)
                self._show_table(self.metrics)
            except Exception as exc:  # noqa: BLE001
                self._finish("done", f"trained, but Table I failed: {_one_line(exc)}",
                             level="warning")
                return
        if stopped:
            self._finish("stopped", "stopped early: the model is from the steps done so far",
                         level="warning")
        else:
            self._finish("done", "")

    def _finish(self, state: str, text: str, *, level: str = "info") -> None:
        self.state = state
        self.train_button.disabled, self.stop_button.disabled = False, True
        self.save_button.disabled = self.model is None
        self.progress.bar_style = {"done": "success", "stopped": "warning"}.get(state, "danger")
        if state == "done":
            self.progress.value = self.progress.max
        report = getattr(self.model, "report", {}) or {}
        seconds = report.get("total_seconds")
        self.status.value = state + (f" in {seconds:.1f} s" if seconds is not None else "")
        if text:
            self.message.show(text, level=level)

    # -- drawing -----------------------------------------------------------------------------

    def _draw_losses(self, *, model: Any = None) -> None:
        with self._lock:
            fig = self._loss_figure
            fig.clear()
            axes = fig.subplots(1, 2)
            for axis, stage in zip(axes, ("hls", "rls"), strict=True):
                history = None if model is None else getattr(model, f"{stage}_loss_history", None)
                if history is not None and len(history):
                    axis.plot(np.arange(1, len(history) + 1), np.asarray(history), lw=1.2)
                elif self.losses.get(stage):
                    steps, values = zip(*self.losses[stage], strict=True)
                    axis.plot(steps, values, "o-", lw=1.2, ms=3)
                axis.set_title(f"{stage.upper()} GPLVM loss")
                axis.set_xlabel("step")
            fig.tight_layout()
            self.loss_plot.value = png_bytes(fig)
            self._last_plot = time.monotonic()

    def _draw_latents(self, model: Any) -> None:
        speeds = np.asarray(model.train_speeds)
        ids = np.asarray(model.train_action_ids)
        with self._lock:
            fig = self._latent_figure
            fig.clear()
            for axis, (name, latent) in zip(fig.subplots(1, 2), (("HLS", model.hls),
                                                               ("RLS", model.rls)), strict=True):
                latent = np.asarray(latent)
                for speed in _SPEED_ORDER:
                    mask = speeds == speed
                    axis.scatter(latent[mask, 0], latent[mask, 1], s=5, alpha=0.6,
                                 color=SPEED_COLOURS[speed], label=speed)
                    first = ids[mask][:1]  # one trajectory per speed, drawn as a line
                    if len(first):
                        path = latent[ids == first[0]]
                        axis.plot(path[:, 0], path[:, 1], "-", color=SPEED_COLOURS[speed], lw=1.5)
                axis.set_title(name)
                axis.set_xlabel("x1")
                axis.set_ylabel("x2")
                axis.legend(fontsize=7, markerscale=2)
            fig.tight_layout()
            self.latent_plot.value = png_bytes(fig)

    def _show_table(self, record: dict[str, Any]) -> None:
        try:
            from imfo_runtime.learning.metrics import PAPER_TABLE_I
        except ImportError:
            PAPER_TABLE_I = {}
        pad = "style='padding:2px 12px;text-align:right'"
        head = "".join(f"<th {pad}>{k}</th>" for k in ("metric", "L", "N", "H", "paper L / N / H"))
        rows = []
        for metric in _METRICS:
            cells = []
            for speed in _SPEED_ORDER:
                entry = record[metric][_SPEED_KEYS[speed]]
                cells.append(f"<td {pad}>{entry['mean']:.2f} &plusmn; {entry['std']:.2f}</td>")
            paper = PAPER_TABLE_I.get(metric, {})
            paper_text = " / ".join(f"{paper[k]['mean']:.1f}" for k in ("L", "N", "H")
                                    if k in paper)
            rows.append(f"<tr><td {pad}>{html.escape(metric)}</td>{''.join(cells)}"
                        f"<td {pad}>{paper_text}</td></tr>")
        accuracy = record.get("speed_accuracy")
        tail = ("" if accuracy is None else
                f"<p>speed accuracy (k-NN on HLS): <b>{100 * accuracy:.1f} %</b></p>")
        # the paper measured its training actions with normalisers it does not state
        caveat = ("<p><i>The paper's column is for orientation only: its Table I was measured "
                  "on its training actions with undisclosed normalisers; ours are Eqs. 2-5 on "
                  "held-out actions (docs/metrics.md). The numbers are not comparable.</i></p>")
        self.table.value = (f"<b>Table I</b> (values in %, mean &plusmn; std)"
                            f"<table class='imfo-table1'><tr>{head}</tr>{''.join(rows)}</table>"
                            f"{tail}{caveat}")

    # -- saving ------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Save the trained model (atomic, via `save_model`); None if nothing was written."""
        target = str(path) if path is not None else self.save_path.value.strip()
        if self.model is None:
            self.message.show("save: no trained model yet (press Train)")
            return None
        if not target:
            self.message.show("save: no file given (type a path in the model file box)")
            return None
        from imfo_runtime.learning.model import save_model

        try:
            written = Path(save_model(self.model, target))
        except (ValueError, OSError) as exc:
            self.message.show(f"save: {_one_line(exc)}")
            return None
        self.saved_to.append(written)
        self.message.show(f"saved the model to {written}", level="info")
        return written


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def load_or_train_model(path: str | os.PathLike[str], demos: Any, *,
                        settings: TrainSettings | None = None) -> Any:
    """The model saved at ``path`` if there is one, else a model trained on ``demos`` and saved
    there (notebooks after 02 reuse 02's model this way)."""
    from imfo_runtime.learning.model import load_model, save_model, train_imfo

    target = Path(path)
    if target.exists():
        return load_model(target)
    chosen = settings or TrainSettings()
    model = train_imfo(demos, **chosen.train_kwargs())
    save_model(model, target)
    return model
