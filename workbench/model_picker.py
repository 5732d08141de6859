"""The current-model header every notebook shows: which model, trained when, on what; a picker
of the model files in the output folder and a Load button.

The header names the model this notebook uses. When another notebook has made a different file
current since (a Train in 02, a Load elsewhere), the header says so, and **Load** switches.
"""

from __future__ import annotations

import html
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ipywidgets as widgets

from imfo_runtime.errors import InputError
from workbench._messages import MessageArea
from workbench.model_files import current_model, model_card, model_files, set_current_model

__all__ = ["ModelPicker"]


class ModelPicker:
    """A header line for the model in use, and a picker + Load button over ``out_dir``'s files.

    Args:
        out_dir: the workbench's output folder (under the notebooks' root, so JupyterLab's file
            browser shows it).
        load_fn: reads a model file (default ``imfo_runtime.learning.model.load_model``).
    """

    def __init__(self, out_dir: str | os.PathLike[str], *,
                 load_fn: Callable[[Path], Any] | None = None) -> None:
        self.out_dir = Path(out_dir)
        self._load_fn = load_fn
        self._listeners: list[Callable[[Any, Path], None]] = []
        self.model: Any = None
        self.path: Path | None = None  # the file this notebook's model came from
        self.message = MessageArea()
        self.header = widgets.HTML(value="")
        self.header.add_class("imfo-model-header")
        self.files = widgets.Dropdown(options=[], description="model file",
                                      style={"description_width": "initial"},
                                      layout=widgets.Layout(width="auto", min_width="320px"))
        self.load_button = widgets.Button(description="Load", icon="upload",
                                          tooltip="use the chosen model file in this notebook",
                                          layout=widgets.Layout(width="auto", min_width="90px"))
        self.refresh_button = widgets.Button(description="refresh", icon="refresh",
                                             tooltip="list the output folder's files again",
                                             layout=widgets.Layout(width="auto",
                                                                   min_width="100px"))
        self.widget = widgets.VBox([
            self.header,
            widgets.HBox([self.files, self.load_button, self.refresh_button],
                         layout=widgets.Layout(flex_flow="row wrap", align_items="center")),
            self.message.widget])
        self.widget.add_class("imfo-model-picker")
        self.load_button.on_click(lambda _b: self.load())
        self.refresh_button.on_click(lambda _b: self.refresh())
        self.refresh()

    def on_load(self, callback: Callable[[Any, Path], None]) -> None:
        """Call ``callback(model, path)`` after every successful Load."""
        self._listeners.append(callback)

    def refresh(self) -> None:
        """List the output folder's model files again (the current one chosen) and redraw the
        header."""
        files = model_files(self.out_dir)
        current = current_model(self.out_dir)
        options = [(self._option_label(p), str(p)) for p in files]
        chosen = self.files.value
        self.files.options = options
        values = [value for _label, value in options]
        if current is not None and str(current) in values:
            self.files.value = str(current)
        elif chosen in values:
            self.files.value = chosen
        self.load_button.disabled = not options
        self._show_header()

    def _option_label(self, path: Path) -> str:
        card = model_card(path)
        return card.line().removeprefix("model: ")

    def _show_header(self) -> None:
        current = current_model(self.out_dir)
        if self.path is None:
            if current is None:
                line = (f"model: none yet in {self.out_dir}: Train in notebook 02 saves one "
                        "here")
            else:
                line = f"{model_card(current).line()} (current; not loaded in this notebook yet)"
        else:
            try:
                line = model_card(self.path).line()
            except InputError as exc:
                line = f"model: {self.path.name} ({exc})"
            if current is not None and current.resolve() != self.path.resolve():
                line += (f" — the current model is now {current.name}: choose it and press "
                         "Load to use it")
        self.header.value = f"<b>{html.escape(line)}</b>"

    def header_line(self) -> str:
        """The header's text (without markup)."""
        return html.unescape(self.header.value.removeprefix("<b>").removesuffix("</b>"))

    def use(self, model: Any, path: str | os.PathLike[str], *, make_current: bool = True) -> None:
        """Show ``model`` (already in memory, read from or saved to ``path``) as this notebook's.

        Args:
            model: the model.
            path: its file.
            make_current: also make it the current model for the other notebooks (only a file
                inside the output folder can be).
        """
        self.model, self.path = model, Path(path)
        if make_current and self.path.resolve().parent == self.out_dir.resolve():
            set_current_model(self.out_dir, self.path)
        self.refresh()

    def load(self, path: str | os.PathLike[str] | None = None) -> Any:
        """Load ``path`` (default: the chosen file), make it current and tell the listeners.

        Returns:
            The model, or None when it could not be read (the reason is in the message).
        """
        chosen = path if path is not None else self.files.value
        if not chosen:
            self.message.show(f"model file: none in {self.out_dir} to load (Train in notebook "
                              "02 saves one)")
            return None
        load_fn = self._load_fn
        if load_fn is None:
            from imfo_runtime.learning.model import load_model as load_fn
        try:
            model = load_fn(Path(chosen))
        except (InputError, OSError, ValueError) as exc:
            self.message.show(f"model file: {exc}")
            return None
        self.message.clear()
        self.use(model, chosen)
        for callback in self._listeners:
            callback(model, Path(chosen))
        return model
