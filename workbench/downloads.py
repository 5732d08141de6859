"""Take results away: download links for a figure (PNG, SVG) and a table (CSV, JSON).

Each link carries its file in a ``data:`` URI with a ``download`` name, so the browser saves it
with no round trip to the kernel and no file left behind; the links are plain HTML, shown in an
`ipywidgets.HTML`.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure

__all__ = ["data_link", "figure_links", "table_csv", "table_json", "table_links"]

_LINK_STYLE = ("display:inline-block;margin:2px 6px 2px 0;padding:1px 8px;border:1px solid "
               "#0b7fab;border-radius:3px;color:#0b4f6c;text-decoration:none;font-size:12px")


def _safe_name(name: str) -> str:
    cleaned = re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("._")
    return cleaned or "result"


def data_link(data: bytes, *, filename: str, mime: str, label: str) -> str:
    """An ``<a download>`` whose target is ``data`` itself (a base64 ``data:`` URI).

    Args:
        data: the file's bytes.
        filename: the name the browser saves it as.
        mime: its media type (e.g. ``image/png``).
        label: the link's text.

    Returns:
        The HTML of the link (class ``imfo-download``).
    """
    encoded = base64.b64encode(data).decode("ascii")
    return (f"<a class='imfo-download' style='{_LINK_STYLE}' download='{html.escape(filename)}' "
            f"href='data:{mime};base64,{encoded}'>&#8681; {html.escape(label)}</a>")


def figure_links(figure: Figure, *, name: str, png: bytes | None = None) -> str:
    """PNG and SVG download links for ``figure``.

    Args:
        figure: the matplotlib figure.
        name: the files' stem (``name.png``, ``name.svg``).
        png: the PNG already rendered (rendered here when None).

    Returns:
        The HTML of both links.
    """
    stem = _safe_name(name)
    if png is None:
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
        png = buffer.getvalue()
    svg = io.BytesIO()
    figure.savefig(svg, format="svg")
    return (data_link(png, filename=f"{stem}.png", mime="image/png", label="PNG")
            + data_link(svg.getvalue(), filename=f"{stem}.svg", mime="image/svg+xml",
                        label="SVG"))


def _cell(value: Any) -> Any:
    """A JSON-able cell: numpy scalars to Python, NaN/inf to None."""
    if hasattr(value, "item") and callable(value.item):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    return columns


def table_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows as CSV text: one header line (every key, in first-seen order), one line a row."""
    columns = _columns(rows)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({key: "" if _cell(row.get(key)) is None else _cell(row.get(key))
                         for key in columns})
    return buffer.getvalue()


def table_json(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows as a JSON array of objects (NaN and inf as null)."""
    return json.dumps([{str(k): _cell(v) for k, v in row.items()} for row in rows], indent=1)


def table_links(rows: Sequence[Mapping[str, Any]], *, name: str) -> str:
    """CSV and JSON download links for a table given as rows (one mapping per row).

    Args:
        rows: the table's rows, keyed by column name.
        name: the files' stem (``name.csv``, ``name.json``).

    Returns:
        The HTML of both links.
    """
    stem = _safe_name(name)
    return (data_link(table_csv(rows).encode("utf-8"), filename=f"{stem}.csv", mime="text/csv",
                      label="CSV")
            + data_link(table_json(rows).encode("utf-8"), filename=f"{stem}.json",
                        mime="application/json", label="JSON"))
