"""Plots drawn at their own pixel size, with a placeholder (never a broken image) until drawn."""

from __future__ import annotations

import io

import pytest
from PIL import Image

from workbench.plot_view import PlotView


def test_a_placeholder_stands_where_the_figure_will_come():
    view = PlotView(width=480, height=300, placeholder="the latent spaces appear here")
    assert not view.drawn and view.value == b""
    # the empty Image widget (a broken-image icon in a browser) is not on screen
    assert view.image not in view.box.children
    assert "the latent spaces appear here" in view.note.value


def test_the_png_has_exactly_the_box_size_and_the_box_cannot_stretch():
    view = PlotView(width=480, height=300, placeholder="soon")
    view.figure.subplots(1, 1).plot([0, 1], [1, 0])
    png = view.draw()
    assert Image.open(io.BytesIO(png)).size == (480, 300)
    assert view.box.children == (view.image,)
    for layout in (view.image.layout, view.box.layout):
        assert (layout.width, layout.height) == ("480px", "300px")
    assert view.image.layout.object_fit == "none" and view.box.layout.overflow == "hidden"
    assert view.image.layout.margin == view.note.layout.margin == "0"  # no 2 px overflow
    assert view.box.layout.align_self == "flex-start"  # a taller row does not stretch it
    view.clear("run 2 started")
    assert not view.drawn and view.image not in view.box.children


def test_a_tiny_plot_is_refused():
    with pytest.raises(ValueError, match="plot size: 20 x 300 px is below 50 x 50"):
        PlotView(width=20, height=300, placeholder="x")
