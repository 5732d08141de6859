"""A figure shown at its own pixel size: never stretched, never scrolled, a placeholder until drawn.

`ipywidgets.Image` stretches to whatever its box gives it (an HBox row as tall as the Meshcat
view beside it made a 240 px plot 420 px tall) and shows a broken-image icon while empty. A
`PlotView` fixes its width and height to the figure's pixels and, until the first drawing, shows
a grey box of that size with a line saying what will appear there. Under the box, once drawn,
links download the figure as PNG and SVG (`workbench.downloads`).
"""

from __future__ import annotations

import html

import ipywidgets as widgets
from matplotlib.figure import Figure

from workbench._plots import new_figure, png_bytes
from workbench.downloads import figure_links

__all__ = ["LEGEND_FONT", "PlotView"]

# Legend and tick labels at this size stay readable at dpi 100 (6-7 pt were not).
LEGEND_FONT = 9


class PlotView:
    """A matplotlib figure of a fixed size in pixels, or its placeholder.

    Args:
        width: width in pixels.
        height: height in pixels.
        placeholder: the line shown until the first `draw` (and after `clear`).
        dpi: figure resolution (pixels per inch).
        name: a CSS class ``imfo-plot-NAME`` on the box (pages and browser tests find it so),
            and the downloaded files' name.
    """

    def __init__(self, *, width: int, height: int, placeholder: str, dpi: int = 100,
                 name: str = "") -> None:
        if width < 50 or height < 50:
            raise ValueError(f"plot size: {width} x {height} px is below 50 x 50")
        self.width, self.height, self.dpi = int(width), int(height), int(dpi)
        self.figure: Figure = new_figure(width=width / dpi, height=height / dpi, dpi=dpi)
        size = {"width": f"{self.width}px", "height": f"{self.height}px"}
        # margin 0: ipywidgets gives every widget a 2 px margin, which overflowed the box
        self.image = widgets.Image(format="png", layout=widgets.Layout(
            **size, object_fit="none", flex="0 0 auto", margin="0"))
        self.note = widgets.HTML(layout=widgets.Layout(**size, flex="0 0 auto", margin="0"))
        # The box is the figure's size and never grows (align_self: rows do not stretch it).
        self.box = widgets.Box([self.note], layout=widgets.Layout(
            **size, flex="0 0 auto", align_self="flex-start", overflow="hidden"))
        self.box.add_class("imfo-plot")
        if name:
            self.box.add_class(f"imfo-plot-{name}")
        self.name = name or "figure"
        self.downloads = widgets.HTML(value="", layout=widgets.Layout(margin="0"))
        self.downloads.add_class("imfo-downloads")
        self.widget = widgets.VBox([self.box, self.downloads], layout=widgets.Layout(
            flex="0 0 auto", align_self="flex-start", width=f"{self.width}px"))
        self.drawn = False
        self.clear(placeholder)

    @property
    def value(self) -> bytes:
        """The PNG shown (empty while the placeholder is)."""
        return bytes(self.image.value) if self.drawn else b""

    def clear(self, placeholder: str) -> None:
        """Show the placeholder line instead of a figure."""
        self.drawn = False
        self.placeholder = placeholder
        self.note.value = (
            f"<div class='imfo-plot-placeholder' style='box-sizing:border-box;width:100%;"
            f"height:100%;display:flex;align-items:center;justify-content:center;"
            f"border:1px dashed #bbb;color:#777;background:#f7f7f7;text-align:center;"
            f"padding:8px'>{html.escape(placeholder)}</div>")
        self.box.children = (self.note,)
        self.downloads.value = ""

    def draw(self, *, links: bool = True) -> bytes:
        """Render `figure` at its own size and show it; returns the PNG.

        Args:
            links: also renew the PNG / SVG download links (False for live redraws, which
                come several times a second: the SVG costs as much as the PNG).
        """
        png = png_bytes(self.figure)
        self.image.value = png
        if not self.drawn:
            self.drawn = True
            self.box.children = (self.image,)
        if links:
            self.downloads.value = figure_links(self.figure, name=self.name, png=png)
        return png
