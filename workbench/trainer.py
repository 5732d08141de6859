"""GPLVM trainer: pick the trainer and its settings, Train / Stop, live staged progress and loss
curve, then the latent spaces coloured by speed (the paper's Fig. 5) and Table I; save the model.

Training runs in a background thread: the cell returns at once and the kernel keeps answering
the widgets (Stop included) while JAX works. Every stage is on screen (`ProgressPanel`): the
GPLVM fit(s), counted in steps (their totals from `planned_steps` before the first step), then
INV_Tr and G_T, then Table I, each timed while it runs. A new run clears the last run's
results at once; Stop says what the model is (the steps done, or complete).

Given an output folder, the header names the current model (`ModelPicker`) and every training
that yields a model saves it there at once (atomic), named by what was trained, makes it the
current model for the other notebooks and says where, beside the Train button. A setting
changed after a run marks the results stale until the next Train; a setting the trainer refuses
is put back to its last accepted value, with the reason beside it.
"""

from __future__ import annotations

import inspect
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ipywidgets as widgets

from workbench._messages import MessageArea
from workbench.downloads import table_links
from workbench.latent_figures import LatentFiguresView
from workbench.model_files import model_file_name, record_training
from workbench.model_picker import ModelPicker
from workbench.plot_view import PlotView
from workbench.progress import ProgressPanel
from workbench.stale import StaleBadge
from workbench.train_settings import (
    LAYOUTS,
    NOTEBOOK_SETTINGS,
    SETTING_LABELS,
    TRAINERS,
    TrainSettings,
    fit_stages,
    training_stages,
)
from workbench.trainer_views import (
    SPEED_ORDER,
    draw_latents,
    draw_losses,
    table_html,
    table_rows,
)

__all__ = ["LAYOUTS", "NOTEBOOK_SETTINGS", "TRAINERS", "GPLVMTrainer", "TrainSettings",
           "fit_stages", "load_or_train_model"]

# The live loss plot costs ~50 ms a render; redraw it at most this often while training.
_PLOT_PERIOD_S = 0.3


class _Stopped(Exception):
    """Raised from the progress callback when a stop request was not honoured by the fit."""


def _check_demos(demos: Any) -> None:
    if demos is None or len(demos.actions) == 0:
        raise ValueError("demos: the set is empty; label or load demonstrations first")
    counts = {speed: sum(a.speed == speed for a in demos.actions) for speed in SPEED_ORDER}
    empty = [speed for speed, n in counts.items() if n == 0]
    if empty:
        raise ValueError(f"demos: no demonstrations labelled {', '.join(empty)} "
                         f"(counts {counts}); every speed class needs some")


def _screen_message(exc: ValueError) -> str:
    """A settings error with the setting named as on screen."""
    text = str(exc)
    field, sep, rest = text.partition(":")
    return f"{SETTING_LABELS[field]}:{rest}" if sep and field in SETTING_LABELS else text


class GPLVMTrainer:
    """Train the IMFO model from demonstrations with live feedback.

    Args:
        demos: the demonstrations (a `DemoSet`).
        settings: the starting values of the setting widgets.
        save_path: default file for "save model" (save as; default: the last autosaved file).
        out_dir: the output folder: each training's model is saved there and made current,
            and the header's picker lists its model files (None: no autosave, no header).
        demos_path: the file ``demos`` were read from, recorded in the model (its header
            names it; None: "demos in memory").
        train_fn: the training function (default `imfo_runtime.learning.model.train_imfo`).
        evaluate_fn: Table I (default `imfo_runtime.learning.evaluation.evaluate_model`).
    """

    def __init__(self, demos: Any, *, settings: TrainSettings | None = None,
                 save_path: str | os.PathLike[str] | None = None,
                 out_dir: str | os.PathLike[str] | None = None,
                 demos_path: str | os.PathLike[str] | None = None,
                 train_fn: Callable[..., Any] | None = None,
                 evaluate_fn: Callable[..., Any] | None = None) -> None:
        start = settings or TrainSettings()
        self.demos = demos
        self.model: Any = None
        self.trained_at: float | None = None  # when the model's training ended (epoch s)
        self.metrics: dict[str, Any] | None = None
        self.state = "idle"  # idle | training | done | stopped | failed
        self.losses: dict[str, list[tuple[int, float]]] = {}
        self.steps_done: dict[str, int] = {}
        self.stage_totals: dict[str, int] = {}
        self.runs = 0
        self.saved_to: list[Path] = []
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.demos_path = None if demos_path is None else str(demos_path)
        self.picker = None if self.out_dir is None else ModelPicker(self.out_dir)
        self.stale = StaleBadge("the results below")
        self.save_note = MessageArea()
        self._train_fn = train_fn
        self._evaluate_fn = evaluate_fn
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._stop_answered: set[str] = set()
        self._stop_shown = False  # the fit stages were ended on screen for this Stop
        self._settings: TrainSettings | None = None
        self._last_plot = 0.0
        self._final_losses = False
        self._redraw: threading.Timer | None = None
        self._lock = threading.Lock()
        self.message = MessageArea()

        style = {"description_width": "initial"}
        self.trainer = widgets.Dropdown(options=list(TRAINERS), value=start.trainer,
                                        description="trainer")
        self.rls_latent = widgets.Dropdown(options=list(LAYOUTS), value=start.rls_latent,
                                           description="latent layout", style=style)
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
            "trainer": self.trainer, "rls_latent": self.rls_latent, "num_steps": self.num_steps,
            "num_inducing": self.num_inducing, "seed": self.seed,
            "inverse_samples": self.inverse_samples, "inverse_heldout": self.inverse_heldout,
            "eval_perturbations": self.eval_perturbations, "eval_seed": self.eval_seed}
        self.train_button = widgets.Button(description="Train", icon="play",
                                           button_style="primary")
        self.stop_button = widgets.Button(description="Stop", icon="stop", disabled=True)
        self.progress_panel = ProgressPanel()
        self.status = widgets.HTML(value="idle")
        self.loss_view = PlotView(width=640, height=260,
                                  placeholder="the loss curve appears here while the fit runs",
                                  name="loss")
        # 820 px: the output area's width at 1280 px with JupyterLab's file browser open
        self.latent_view = PlotView(width=820, height=360,
                                    placeholder="the latent spaces (Fig. 5) appear here when "
                                                "the fit ends", name="latent")
        self.latent_figures = LatentFiguresView()
        self.table = widgets.HTML(value="")
        self.table_downloads = widgets.HTML(value="")
        self.save_path = widgets.Text(value="" if save_path is None else str(save_path),
                                      description="model file",
                                      layout=widgets.Layout(width="420px"), style=style)
        self.save_button = widgets.Button(description="save as", icon="save", disabled=True,
                                          layout=widgets.Layout(width="auto", min_width="100px"))
        wrap = widgets.Layout(flex_flow="row wrap", align_items="center")
        self.widget = widgets.VBox([
            *([self.picker.widget] if self.picker is not None else []),
            widgets.HBox([widgets.VBox([self.trainer, self.rls_latent, self.num_steps,
                                        self.num_inducing, self.seed]),
                          widgets.VBox([self.inverse_samples, self.inverse_heldout,
                                        self.eval_perturbations, self.eval_seed])],
                         layout=widgets.Layout(flex_flow="row wrap")),
            widgets.HBox([self.train_button, self.stop_button, self.status], layout=wrap),
            self.save_note.widget,
            widgets.HBox([self.save_path, self.save_button], layout=wrap),
            self.stale.widget,
            self.progress_panel.widget,
            self.message.widget,
            self.loss_view.widget,
            self.latent_view.widget,
            self.latent_figures.widget,
            self.table,
            self.table_downloads,
        ])
        self.widget.add_class("imfo-trainer")
        self.train_button.on_click(lambda _b: self.train())
        self.stop_button.on_click(lambda _b: self.stop())
        self.save_button.on_click(lambda _b: self.save())
        self._accepted = {name: w.value for name, w in self.settings_widgets.items()}
        for name, w in self.settings_widgets.items():
            w.observe(lambda change, name=name: self._setting_changed(name, change), "value")

    @property
    def progress(self) -> widgets.IntProgress:
        """The bar over every stage (its total is the whole training from the start)."""
        return self.progress_panel.bar

    @property
    def loss_plot(self) -> widgets.Image:
        """The loss curve's image widget."""
        return self.loss_view.image

    @property
    def latent_plot(self) -> widgets.Image:
        """The latent spaces' image widget."""
        return self.latent_view.image

    # -- controls ----------------------------------------------------------------------------

    def _setting_changed(self, name: str, change: dict[str, Any]) -> None:
        """Accept a setting the trainer takes, else put back the last accepted one; mark the
        last run's results stale while the settings differ from the ones it ran with."""
        try:
            self.settings()
        except ValueError as exc:
            self.message.show(f"{_screen_message(exc)} (put back to {self._accepted[name]})")
            self.settings_widgets[name].value = self._accepted[name]
            return
        self._accepted[name] = change["new"]
        ran = self._settings
        if ran is None or self.state == "training":
            return
        changed = [f"{SETTING_LABELS.get(key, key)} {getattr(ran, key)} -> {value}"
                   for key, value in self._accepted.items() if getattr(ran, key) != value]
        if changed:
            self.stale.mark(f"run {self.runs} used other settings ({'; '.join(changed)}): "
                            "press Train to recompute")
        else:
            self.stale.clear()

    def settings(self) -> TrainSettings:
        """The settings the widgets hold now (validated)."""
        return TrainSettings(**{name: w.value for name, w in self.settings_widgets.items()})

    def train(self, *, background: bool = True) -> bool:
        """Start training (in a thread unless ``background`` is False).

        The last run's plots, Table I and message are cleared at once.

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
            self.message.show(_screen_message(exc))
            return False
        frames = sum(int(a.frames) for a in self.demos.actions)
        stages = training_stages(settings, frames, self.demos)
        self.runs += 1
        self.message.clear()
        self.stale.clear()
        self.save_note.clear()
        self._stop.clear()
        self._stop_answered.clear()
        self._stop_shown = False
        self._settings = settings
        self.losses = {s.key: [] for s in stages if s.total is not None}
        self.stage_totals = {s.key: int(s.total) for s in stages if s.total is not None}
        self.steps_done = dict.fromkeys(self.stage_totals, 0)
        self.model, self.metrics = None, None
        self.latent_figures.set_model(None)  # what it measured is the old model's
        self._final_losses = False
        self.state = "training"
        started = time.strftime("%H:%M:%S")
        self.table.value = ""
        self.table_downloads.value = ""
        self.loss_view.clear(f"run {self.runs} (seed {settings.seed}, started {started}): the "
                             "loss curve appears after the first chunk of steps")
        self.latent_view.clear(f"run {self.runs}: the latent spaces (Fig. 5) appear when the "
                               "fit ends")
        self.progress_panel.begin(stages)
        self.progress_panel.start(stages[0].key, note="the first chunk includes JAX compiling")
        self.status.value = (f"run {self.runs}: training ({settings.trainer}, "
                             f"{settings.num_steps} steps, layout {settings.rls_latent})")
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
        """Ask a running training to stop: a fit that polls `_stop_probe` (train_imfo's) ends
        within ~20 ms at its last reported chunk; another fit after its current chunk."""
        if self.state != "training":
            return
        panel = self.progress_panel
        if self._fit_complete() and panel.status_of("inverse").status == "running":
            self.status.value = "stopping: the fit is complete; INV_Tr ends first, Table I is skipped"
        elif self._stage_running("evaluation"):
            self.status.value = ("stopping: Table I cannot be interrupted part-way; "
                                 "the model is complete")
        else:
            self.status.value = "stopping after the current chunk of steps..."
        # set last: the fit's probe then says where it stopped, after the line above
        self._stop.set()

    def wait(self, timeout: float | None = None) -> str:
        """Block until a background training ends (for scripts and tests); returns the state."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        return self.state

    def _stage_running(self, key: str) -> bool:
        try:
            return self.progress_panel.status_of(key).status == "running"
        except ValueError:
            return False

    def _fit_complete(self) -> bool:
        return all(self.steps_done[k] >= total for k, total in self.stage_totals.items())

    # -- the work (background thread) --------------------------------------------------------

    def _stop_probe(self) -> bool:
        """Whether Stop was pressed (the fit asks while a chunk computes: `run_chunks`); the
        first True ends the fit stage(s) on screen at the steps reported so far, which are the
        steps the model keeps (the chunk in flight is dropped)."""
        if not self._stop.is_set():
            return False
        if not self._stop_shown:
            self._stop_shown = True
            panel = self.progress_panel
            for key, total in self.stage_totals.items():
                if self._stage_running(key):
                    done = self.steps_done[key]
                    self.status.value = (f"stopped at step {done} of {total} ({key}); "
                                         "finishing the model from it (INV_Tr, G_T)...")
                    panel.end(key, "done" if done >= total else "stopped",
                              note="" if done >= total else f"stopped at step {done}")
            if not self._stage_running("inverse"):
                panel.start("inverse")  # fit stages not begun are skipped
        return True

    def _progress(self, stage: str, steps: int, total: int, loss: float) -> bool:
        panel = self.progress_panel
        if stage not in self.stage_totals:  # a stage the plan did not foresee: count it anyway
            self.stage_totals[stage] = int(total)
            self.steps_done[stage] = 0
            self.losses[stage] = []
        planned = panel.progress is not None and stage in [s.key for s in panel.progress.stages]
        if self._stop.is_set():
            if stage in self._stop_answered:
                raise _Stopped(stage)
            self._stop_answered.add(stage)
            self._record_chunk(stage, steps, loss)
            if planned:
                complete = steps >= self.stage_totals[stage]
                panel.advance(stage, int(steps))  # its count and "stopped at" agree
                panel.end(stage, "done" if complete else "stopped",
                          note="" if complete else f"stopped at step {steps}")
            if stage == list(self.stage_totals)[-1] and not self._stage_running("inverse"):
                panel.start("inverse")
            return True  # a fit that honours it stops after this chunk
        for key in self.stage_totals:  # fits run in order: earlier ones have ended
            if key == stage:
                break
            if self._stage_running(key):
                panel.end(key)
        self._record_chunk(stage, steps, loss)
        if planned:
            panel.advance(stage, int(steps), note=f"loss {loss:.4g}")
        self.status.value = f"{stage.upper()} GPLVM: step {steps}/{total}, loss {loss:.4g}"
        self._request_loss_draw(now=steps >= total)
        if steps >= total and self._fit_complete():
            if planned:
                panel.end(stage)
            panel.start("inverse")
            self.status.value = "fit done; fitting INV_Tr and G_T..."
        return False

    def _record_chunk(self, stage: str, steps: int, loss: float) -> None:
        self.losses.setdefault(stage, []).append((int(steps), float(loss)))
        self.steps_done[stage] = int(steps)

    def _stopped_note(self) -> str:
        if self._fit_complete():
            done = sum(self.steps_done.values())
            return f"the model is complete ({done} of {done} steps)"
        parts = [f"{self.steps_done[k]} of {t} steps ({k})" for k, t in self.stage_totals.items()]
        return (f"the model is from the steps done so far: {', '.join(parts)}; "
                "not a finished fit")

    def _run(self, settings: TrainSettings) -> None:
        train_fn = self._train_fn
        evaluate_fn = self._evaluate_fn
        panel = self.progress_panel
        try:
            if train_fn is None:
                from imfo_runtime.learning.model import train_imfo as train_fn
            extra: dict[str, Any] = {} if self.demos_path is None else {"source": self.demos_path}
            if _takes_keyword(train_fn, "stop_requested"):
                extra["stop_requested"] = self._stop_probe
            model = train_fn(self.demos, callback=self._progress, **settings.train_kwargs(),
                             **extra)
        except _Stopped:
            self._finish("stopped", "stopped: no model (the fit ended before a usable state)")
            return
        except Exception as exc:  # noqa: BLE001 - shown in the widget, never a traceback
            self._finish("failed", f"training failed: {_one_line(exc)}", level="error")
            return
        for key in self.stage_totals:
            if self._stage_running(key):
                panel.end(key, "done" if self.steps_done[key] >= self.stage_totals[key]
                          else "stopped")
        if panel.status_of("inverse").status in ("running", "pending"):
            panel.end("inverse")
        self.model, self.trained_at = model, time.time()
        self._autosave(model, settings)
        self._draw_losses(model=model)
        self._draw_latents(model)
        self.latent_figures.set_model(model)
        stopped = self._stop.is_set()
        if settings.eval_perturbations >= 2 and not stopped:
            panel.start("evaluation")
            self.status.value = f"Table I ({settings.eval_perturbations} perturbations)..."
            try:
                if evaluate_fn is None:
                    from imfo_runtime.learning.evaluation import evaluate_model as evaluate_fn
                self.metrics = evaluate_fn(model, seed=settings.eval_seed,
                                           M=settings.eval_perturbations)
                panel.end("evaluation")
                self._show_table(self.metrics, model)
            except Exception as exc:  # noqa: BLE001
                panel.end("evaluation", "failed")
                self._finish("done", f"trained, but Table I failed: {_one_line(exc)}",
                             level="warning")
                return
            if self._stop.is_set():
                self._finish("done", "Stop came during Table I, which cannot be interrupted: "
                                     "the model is complete and Table I is shown",
                             level="info")
                return
        if stopped:
            skipped = "; Table I skipped" if settings.eval_perturbations >= 2 else ""
            self._finish("stopped", f"stopped: {self._stopped_note()}{skipped}",
                         level="warning")
        else:
            self._finish("done", "")

    def _finish(self, state: str, text: str, *, level: str = "info") -> None:
        self.state = state
        self.train_button.disabled, self.stop_button.disabled = False, True
        self.save_button.disabled = self.model is None
        self.progress_panel.finish(
            bar_style={"done": "success", "stopped": "warning"}.get(state, "danger"))
        if self.model is None:
            self.latent_view.clear(f"run {self.runs} {state}: no model, no latent spaces")
            if not self.loss_view.drawn:
                self.loss_view.clear(f"run {self.runs} {state} before the first chunk of steps")
        report = getattr(self.model, "report", {}) or {}
        seconds = report.get("total_seconds")
        if seconds is None:
            seconds = (getattr(self.model, "timings", {}) or {}).get("total")
        self.status.value = (f"run {self.runs}: {state}"
                             + (f" (training {seconds:.1f} s)" if seconds is not None else ""))
        if text:
            self.message.show(text, level=level)

    # -- drawing -----------------------------------------------------------------------------

    def _draw_losses(self, *, model: Any = None) -> None:
        """The loss curve(s): live points after each chunk, every step once the fit ended."""
        with self._lock:
            if model is None and self._final_losses:
                return  # a late live redraw never covers the finished curve
            self._final_losses = model is not None
            draw_losses(self.loss_view.figure, keys=list(self.stage_totals) or ["joint"],
                        live=self.losses, totals=self.stage_totals, model=model)
            self.loss_view.draw(links=model is not None)  # live redraws: no download links
            self._last_plot = time.monotonic()

    def _request_loss_draw(self, *, now: bool) -> None:
        """Redraw the loss curve now, or once the redraw period has passed (never more often:
        a render costs ~50 ms; never later: the newest chunk is always drawn)."""
        wait = _PLOT_PERIOD_S - (time.monotonic() - self._last_plot)
        if now or wait <= 0:
            self._draw_losses()
            return
        with self._lock:
            if self._redraw is not None and self._redraw.is_alive():
                return
            self._redraw = threading.Timer(wait, self._draw_losses)
            self._redraw.daemon = True
            self._redraw.start()

    def _draw_latents(self, model: Any) -> None:
        with self._lock:
            draw_latents(self.latent_view.figure, model)
            self.latent_view.draw()

    def _show_table(self, record: dict[str, Any], model: Any = None) -> None:
        settings = self._settings
        stamp = (f"run {self.runs}, seed {settings.seed if settings else '?'}, eval seed "
                 f"{settings.eval_seed if settings else '?'}, finished {time.strftime('%H:%M:%S')}")
        self.table.value = table_html(record, model=model, stamp=stamp)
        self.table_downloads.value = table_links(table_rows(record), name=f"table_I_run{self.runs}")

    # -- saving ------------------------------------------------------------------------------

    def _autosave(self, model: Any, settings: TrainSettings) -> None:
        """Save a new model to the output folder at once and make it the current one."""
        if self.out_dir is None or self.picker is None:
            return
        report = getattr(model, "report", None) or {}
        steps = int(report.get("num_steps", settings.num_steps))
        stopped = self._stop.is_set() and not self._fit_complete()
        target = self.out_dir / model_file_name(
            trainer=settings.trainer, steps=steps, seed=settings.seed,
            stopped_at=sum(self.steps_done.values()) if stopped else None)
        try:
            written = self.save(target)
        except Exception as exc:  # noqa: BLE001 - shown beside the button, the run goes on
            self.save_note.show(f"save: {_one_line(exc)}")
            return
        if written is not None:
            self.save_path.value = str(written)
            self.picker.use(model, written)

    def save(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Save the trained model (atomic, via `save_model`); None if nothing was written.

        The outcome is shown beside the Train button (``save_note``).
        """
        target = str(path) if path is not None else self.save_path.value.strip()
        if self.model is None:
            self.save_note.show("save: no trained model yet (press Train)")
            self.message.show("save: no trained model yet (press Train)")
            return None
        if not target:
            self.save_note.show("save: no file given (type a path in the model file box)")
            self.message.show("save: no file given (type a path in the model file box)")
            return None
        from imfo_runtime.learning.model import save_model

        try:
            written = Path(save_model(self.model, target))
            if self.trained_at is not None:  # the file holds no clock time: same seed, same bytes
                record_training(written, trained_at=self.trained_at)
        except (ValueError, OSError) as exc:
            self.save_note.show(f"save: {_one_line(exc)}")
            return None
        self.saved_to.append(written)
        self.save_note.show(f"run {self.runs}'s model saved to {written}", level="info")
        return written


def _takes_keyword(function: Callable[..., Any], name: str) -> bool:
    """Whether ``function`` has a parameter ``name`` (a stand-in trainer may not)."""
    try:
        return name in inspect.signature(function).parameters
    except (TypeError, ValueError):
        return False


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def load_or_train_model(path: str | os.PathLike[str], demos: Any, *,
                        settings: TrainSettings | None = None,
                        callback: Callable[[str, int, int, float], Any] | None = None) -> Any:
    """The model saved at ``path`` if there is one, else a model trained on ``demos`` and saved
    there (notebooks after 02 reuse 02's model this way).

    Args:
        callback: passed to `train_imfo` when a model is trained (its progress).
    """
    from imfo_runtime.learning.model import load_model, save_model, train_imfo

    target = Path(path)
    if target.exists():
        return load_model(target)
    chosen = settings or TrainSettings()
    model = train_imfo(demos, callback=callback, **chosen.train_kwargs())
    save_model(model, target)
    return model
