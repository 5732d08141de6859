"""A message line inside a widget: bad input is shown there, never as a traceback."""

from __future__ import annotations

import contextlib
import html
from collections.abc import Iterator

import ipywidgets as widgets

__all__ = ["MessageArea"]

_STYLES = {
    "error": "color:#a40000;background:#fdecea;border-left:4px solid #a40000",
    "warning": "color:#7a4d00;background:#fff4e0;border-left:4px solid #e69500",
    "info": "color:#0b4f6c;background:#e8f4fa;border-left:4px solid #0b7fab",
}


class MessageArea:
    """One line of feedback under a widget (error / warning / info), empty when all is well."""

    def __init__(self) -> None:
        self.widget = widgets.HTML(value="")
        self.text = ""
        self.level = ""

    def show(self, text: str, *, level: str = "error") -> None:
        """Show ``text`` (its first line) styled by ``level``."""
        if level not in _STYLES:
            raise ValueError(f"level: {level!r} is not one of {sorted(_STYLES)}")
        first_line = str(text).strip().splitlines()[0] if str(text).strip() else ""
        self.text, self.level = first_line, level
        self.widget.value = (f'<div class="imfo-message imfo-{level}" style="padding:4px 8px;'
                             f'{_STYLES[level]}">{html.escape(first_line)}</div>')

    def clear(self) -> None:
        """Remove the message."""
        self.text, self.level = "", ""
        self.widget.value = ""

    @contextlib.contextmanager
    def catching(self, *errors: type[BaseException]) -> Iterator[None]:
        """Show errors of the given types (default ValueError) instead of raising them."""
        caught: tuple[type[BaseException], ...] = errors or (ValueError,)
        try:
            yield
        except caught as exc:
            self.show(f"{exc}")
