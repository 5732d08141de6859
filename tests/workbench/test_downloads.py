"""Take results away: every figure downloads as PNG and SVG, every table as CSV and JSON, the
files inside the links themselves (issue 29)."""

from __future__ import annotations

import base64
import csv
import io
import json
import re
import xml.etree.ElementTree as ET

from PIL import Image

from workbench.downloads import data_link, figure_links, table_csv, table_json, table_links
from workbench.plot_view import PlotView

_LINK = re.compile(r"download='([^']+)' href='data:([^;]+);base64,([^']+)'")


def links(html_text: str) -> dict[str, tuple[str, bytes]]:
    """Every download link in ``html_text``: file name -> (media type, bytes)."""
    return {name: (mime, base64.b64decode(data)) for name, mime, data in _LINK.findall(html_text)}


def test_a_link_carries_its_file_and_name():
    found = links(data_link(b"\x00\x01abc", filename="x.bin", mime="application/x", label="x"))
    assert found == {"x.bin": ("application/x", b"\x00\x01abc")}


def test_a_drawn_figure_downloads_as_a_valid_png_and_svg_of_its_size():
    view = PlotView(width=300, height=200, placeholder="soon", name="loss")
    assert view.downloads.value == ""  # nothing to take away before a drawing
    view.figure.subplots(1, 1).plot([0, 1, 2], [2, 0, 1], label="a line")
    png = view.draw()
    found = links(view.downloads.value)
    assert sorted(found) == ["loss.png", "loss.svg"]
    assert found["loss.png"] == ("image/png", png)
    assert Image.open(io.BytesIO(found["loss.png"][1])).size == (300, 200)
    mime, svg = found["loss.svg"]
    root = ET.fromstring(svg)
    assert mime == "image/svg+xml" and root.tag.endswith("svg") and root.get("width") == "216pt"
    view.clear("run 2")
    assert view.downloads.value == ""
    view.draw(links=False)  # a live redraw leaves the links alone
    assert view.downloads.value == ""


def test_figure_links_render_the_png_when_not_given():
    view = PlotView(width=120, height=80, placeholder="x")
    found = links(figure_links(view.figure, name="a b/c"))
    assert sorted(found) == ["a_b_c.png", "a_b_c.svg"]
    assert found["a_b_c.png"][1][:8] == b"\x89PNG\r\n\x1a\n"


def test_tables_download_as_csv_and_json_with_every_column():
    rows = [{"tray": 1, "actual_s": 31.25, "note": "late, by 2 s"},
            {"tray": 2, "actual_s": float("nan"), "extra": True}]
    parsed = list(csv.DictReader(io.StringIO(table_csv(rows))))
    assert parsed == [{"tray": "1", "actual_s": "31.25", "note": "late, by 2 s", "extra": ""},
                      {"tray": "2", "actual_s": "", "note": "", "extra": "True"}]
    assert json.loads(table_json(rows)) == [{"tray": 1, "actual_s": 31.25, "note": "late, by 2 s"},
                                            {"tray": 2, "actual_s": None, "extra": True}]
    found = links(table_links(rows, name="trays"))
    assert sorted(found) == ["trays.csv", "trays.json"]
    assert found["trays.csv"] == ("text/csv", table_csv(rows).encode())
    assert json.loads(found["trays.json"][1])[0]["tray"] == 1


def test_disturbances_are_shown_in_words():
    from workbench.scenario import disturbance_words

    assert disturbance_words(["object_handed_late 2.1 s", "action_runs_long x1.2"]) == \
        "object handed over late 2.1 s; action ran slow x1.2"
    assert disturbance_words(["something_new_here"]) == "something new here"
    assert disturbance_words([]) == ""


def test_labeller_table_downloads_its_labels(small_demos):
    from workbench.labeller import SpeedLabeller

    labeller = SpeedLabeller(small_demos)
    found = links(labeller.table_downloads.value)
    rows = list(csv.DictReader(io.StringIO(found["speed_labels.csv"][1].decode())))
    assert len(rows) == len(small_demos)
    assert {r["id"]: r["label"] for r in rows} == {str(k): v for k, v in labeller.labels.items()}
    assert sorted(links(labeller.histogram_view.downloads.value)) == ["histogram.png",
                                                                       "histogram.svg"]
