"""Matplotlib figures rendered to PNG bytes for `ipywidgets.Image` (no pyplot, no global state)."""

from __future__ import annotations

import io

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["new_figure", "png_bytes", "SPEED_COLOURS"]

SPEED_COLOURS = {"low": "#1f77b4", "normal": "#2ca02c", "high": "#d62728"}


def new_figure(*, width: float = 7.0, height: float = 3.0, dpi: int = 80) -> Figure:
    """A figure with an Agg canvas attached (safe in threads, never shown by pyplot)."""
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Figure) -> bytes:
    """Render ``fig`` to PNG bytes."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
