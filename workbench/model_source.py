"""Where a notebook's model comes from, on screen: notebook 02's saved file, or a fit right here.

Notebooks 04 and 05 need a trained model. When 02 has saved one it is loaded (a second); when
not, one is trained with the same small settings (about half a minute) and saved for the next
notebook. Either way the user sees which, and a training shows its stages as 02 does
(`ProgressPanel`): the fit counted in steps, INV_Tr and G_T timed, then the save.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

import ipywidgets as widgets

from imfo_runtime.demos.fingerprint import demos_fingerprint
from imfo_runtime.demos.schema import DemoSet
from workbench.progress import ProgressPanel, Stage
from workbench.trainer import TrainSettings, fit_stages

__all__ = ["ModelSource"]


class ModelSource:
    """Load the model at ``path``, or train one on ``demos`` and save it there, with progress.

    Args:
        path: the model file (notebook 02 writes ``out/workbench/model.npz``).
        demos: the demonstrations to train on when there is no file.
        settings: the training settings for that case.
        train_fn: the training function (default `train_imfo`); load_fn, save_fn likewise.
    """

    def __init__(self, path: str | os.PathLike[str], demos: Any, *,
                 settings: TrainSettings | None = None, train_fn: Any = None,
                 load_fn: Any = None, save_fn: Any = None) -> None:
        self.path = Path(path)
        self.demos = demos
        self.settings = settings or TrainSettings()
        self._train_fn, self._load_fn, self._save_fn = train_fn, load_fn, save_fn
        self.origin = ""  # "loaded" | "trained"
        self.model: Any = None
        self.panel = ProgressPanel()
        self.status = widgets.HTML(value=f"model: {html.escape(str(self.path))}")
        self.widget = widgets.VBox([self.status, self.panel.widget])
        self.widget.add_class("imfo-model-source")

    def load(self) -> Any:
        """The model (loaded, or trained and saved); the widget says which and how long."""
        if self.path.exists():
            return self._load()
        return self._train()

    def _load(self) -> Any:
        load_fn = self._load_fn
        if load_fn is None:
            from imfo_runtime.learning.model import load_model as load_fn
        self.panel.begin([Stage("load", f"loading {self.path.name} (saved by notebook 02)")])
        self.panel.start("load")
        self.status.value = f"loading the model notebook 02 saved: {html.escape(str(self.path))}"
        try:
            self.model = load_fn(self.path)
        except Exception:
            self.panel.end("load", "failed")
            self.panel.finish(bar_style="danger")
            raise
        self.panel.end("load")
        self.panel.finish(bar_style="success")
        self.origin = "loaded"
        self.status.value = f"model loaded from {html.escape(str(self.path))} (notebook 02's)"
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
                f"from {kept.path or 'memory'}) than these ({given[:12]}): delete the file to "
                "train on these")

    def _train(self) -> Any:
        train_fn, save_fn = self._train_fn, self._save_fn
        if train_fn is None:
            from imfo_runtime.learning.model import train_imfo as train_fn
        if save_fn is None:
            from imfo_runtime.learning.model import save_model as save_fn
        frames = sum(int(a.frames) for a in self.demos.actions)
        fits = fit_stages(self.settings, frames)
        self.panel.begin([*fits, Stage("inverse", "INV_Tr, G_T and the inverse map's check"),
                          Stage("save", f"saving {self.path.name} for the next notebooks")])
        self.panel.start(fits[0].key, note="the first chunk includes JAX compiling")
        self.status.value = (f"no model from notebook 02 at {html.escape(str(self.path))}: "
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
            if self.panel.status_of("inverse").status != "done":
                self.panel.end("inverse")
            self.panel.start("save")
            save_fn(self.model, self.path)
            self.panel.end("save")
        except Exception:
            self.panel.finish(bar_style="danger")
            raise
        self.panel.finish(bar_style="success")
        self.origin = "trained"
        self.status.value = (f"trained here and saved to {html.escape(str(self.path))} "
                             "(run notebook 02 to choose the settings)")
        return self.model
