"""A "stale" badge: shown over a view whose inputs changed after it was computed, until the
view is computed again."""

from __future__ import annotations

import html

import ipywidgets as widgets

__all__ = ["StaleBadge"]

_STYLE = ("display:inline-block;padding:2px 8px;border-radius:4px;background:#fff4e0;"
          "color:#7a4d00;border:1px solid #e69500;font-weight:bold")


class StaleBadge:
    """A badge naming what changed since a view was computed; empty while the view is current.

    Args:
        view: what the badge is about, in words (e.g. ``the results below``).
    """

    def __init__(self, view: str) -> None:
        self.view = view
        self.reason = ""
        self.widget = widgets.HTML(value="")
        self.widget.add_class("imfo-stale")

    @property
    def stale(self) -> bool:
        """True while the badge is shown."""
        return bool(self.reason)

    def mark(self, reason: str) -> None:
        """Show the badge: ``reason`` says what changed and what recomputes the view."""
        self.reason = str(reason)
        self.widget.value = (f"<span class='imfo-stale-badge' style='{_STYLE}'>stale</span> "
                             f"<span>{html.escape(self.view)}: {html.escape(self.reason)}</span>")

    def clear(self) -> None:
        """The view was recomputed: remove the badge."""
        self.reason = ""
        self.widget.value = ""
