"""Where a notebook's model comes from, on screen: the current model file, or a fit right here.

Notebooks 04, 05 and 07 need a trained model. The header (`ModelPicker`) names the one in use;
it is the output folder's *current* model (the last one trained in 02 or loaded anywhere),
loaded in about a second. When the folder holds none, one is trained with the same small
settings (about half a minute), saved there and made current for the next notebook. Either way
the user sees which, and a training shows its stages as 02 does (`ProgressPanel`): the fit
counted in steps, INV_Tr and G_T timed, then the save. Another file picked and loaded in the
header replaces the model (the cells below are re-run to use it).
"""

from __future__ import annotations

import html
import os
import time
from pathlib import Path
from typing import Any

import ipywidgets as widgets

from imfo_runtime.demos.fingerprint import demos_fingerprint
from imfo_runtime.demos.schema import DemoSet
from workbench.model_files import current_model, model_file_name, record_training
from workbench.model_picker import ModelPicker
from workbench.progress import ProgressPanel, Stage
from workbench.trainer import TrainSettings, fit_stages

__all__ = ["ModelSource"]


class ModelSource:
    """Load the current model of ``out_dir`` (or ``path``), or train one on ``demos`` and save it.

    Args:
        out_dir: the workbench's output folder (its current model is used; a training saves
            there).
        demos: the demonstrations to train on when there is no file.
        path: a model file to use instead of the folder's current one (trained and saved there
            when missing).
        settings: the training settings for that case.
        train_fn: the training function (default `train_imfo`); load_fn, save_fn likewise.
    """

    def __init__(self, out_dir: str | os.PathLike[str], demos: Any, *,
                 path: str | os.PathLike[str] | None = None,
                 settings: TrainSettings | None = None, train_fn: Any = None,
                 load_fn: Any = None, save_fn: Any = None) -> None:
        self.out_dir = Path(out_dir)
        self.demos = demos
        self.settings = settings or TrainSettings()
        self._given = None if path is None else Path(path)
        self._train_fn, self._load_fn, self._save_fn = train_fn, load_fn, save_fn
        self.origin = ""  # "loaded" | "trained" | "picked"
        self.model: Any = None
        self.picker = ModelPicker(self.out_dir, load_fn=self._loader())
        self.picker.on_load(self._picked)
        self.panel = ProgressPanel()
        self.status = widgets.HTML(value="")
        self.widget = widgets.VBox([self.picker.widget, self.status, self.panel.widget])
        self.widget.add_class("imfo-model-source")

    @property
    def path(self) -> Path:
        """The file the model is (or will be) read from or saved to."""
        if self.picker.path is not None:
            return self.picker.path
        if self._given is not None:
            return self._given
        found = current_model(self.out_dir)
        if found is not None:
            return found
        settings = self.settings
        return self.out_dir / model_file_name(trainer=settings.trainer,
                                              steps=settings.num_steps, seed=settings.seed)

    def _loader(self) -> Any:
        def load(path: Path) -> Any:
            load_fn = self._load_fn
            if load_fn is None:
                from imfo_runtime.learning.model import load_model as load_fn
            return load_fn(path)
        return load

    def _picked(self, model: Any, path: Path) -> None:
        self.model, self.origin = model, "picked"
        self.status.value = (f"loaded {html.escape(path.name)}: re-run the cells below to use "
                             "it")

    def load(self) -> Any:
        """The model (loaded, or trained and saved); the widget says which and how long."""
        if self.path.is_file():
            return self._load()
        return self._train()

    def _load(self) -> Any:
        path = self.path
        self.panel.begin([Stage("load", f"loading {path.name}")])
        self.panel.start("load")
        self.status.value = f"loading {html.escape(str(path))}"
        try:
            self.model = self._loader()(path)
        except Exception:
            self.panel.end("load", "failed")
            self.panel.finish(bar_style="danger")
            raise
        self.panel.end("load")
        self.panel.finish(bar_style="success")
        self.origin = "loaded"
        self.picker.use(self.model, path, make_current=False)
        self.status.value = f"model loaded from {html.escape(str(path))}"
        other = self._other_training_set()
        if other:
            self.status.value += f"; {html.escape(other)}"
        return self.model

    def _other_training_set(self) -> str:
        """A line when the loaded model was trained on other demonstrations than ``demos``."""
        kept = getattr(self.model, "training", None)
        if kept is None or not isinstance(self.demos, DemoSet):
            return ""
        given = demos_fingerprint(self.demos)
        if given == kept.fingerprint:
            return ""
        return (f"it was trained on other demonstrations (sha256 {kept.fingerprint[:12]}, "
                f"from {kept.path or 'memory'}) than these ({given[:12]}): train on these in "
                "notebook 02, or pick another file")

    def _train(self) -> Any:
        train_fn, save_fn = self._train_fn, self._save_fn
        if train_fn is None:
            from imfo_runtime.learning.model import train_imfo as train_fn
        if save_fn is None:
            from imfo_runtime.learning.model import save_model as save_fn
        path = self.path
        frames = sum(int(a.frames) for a in self.demos.actions)
        fits = fit_stages(self.settings, frames, self.demos)
        self.panel.begin([*fits, Stage("inverse", "INV_Tr, G_T and the inverse map's check"),
                          Stage("save", f"saving {path.name} for the next notebooks")])
        self.panel.start(fits[0].key, note="the first chunk includes JAX compiling")
        self.status.value = (f"no model file in {html.escape(str(self.out_dir))}: "
                             f"training one here ({self.settings.trainer}, "
                             f"{self.settings.num_steps} steps)")
        keys = [f.key for f in fits]

        def progress(stage: str, steps: int, total: int, loss: float) -> bool:
            if stage in keys:
                for key in keys[:keys.index(stage)]:
                    if self.panel.status_of(key).status == "running":
                        self.panel.end(key)
                self.panel.advance(stage, steps, note=f"loss {loss:.4g}")
                if stage == keys[-1] and steps >= total:
                    self.panel.end(stage)
                    self.panel.start("inverse")
            return False

        try:
            self.model = train_fn(self.demos, callback=progress, **self.settings.train_kwargs())
            trained_at = time.time()
            if self.panel.status_of("inverse").status != "done":
                self.panel.end("inverse")
            self.panel.start("save")
            save_fn(self.model, path)
            if path.is_file():  # the training time is kept beside the file, not in it
                record_training(path, trained_at=trained_at)
            self.panel.end("save")
        except Exception:
            self.panel.finish(bar_style="danger")
            raise
        self.panel.finish(bar_style="success")
        self.origin = "trained"
        self.picker.use(self.model, path)
        self.status.value = (f"trained here and saved to {html.escape(str(path))} "
                             "(run notebook 02 to choose the settings)")
        return self.model
