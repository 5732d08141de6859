"""Fig. 5's claims measured on the trained model, as a table under notebook 02's latent plot.

The paper's Fig. 5 says two things of its latent spaces: the three speeds lie in "practically
non-overlapping clusters", and "the neighboring property of a 3D trajectory is maintained"
(continuous curves). `LatentFiguresView` measures both on a model with
`imfo_runtime.learning.evaluation.latent_space_figures` (issue 30): silhouettes by speed, kind and
object per space; the largest frame-to-frame step over the median step of the training and the
held-out projected trajectories; held-out speed recognition from a 30 % prefix beside the raw
wrist+time k-NN; the projection time. The rows say what each figure should be for the claim to
hold, so a table where the claim fails says so.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from typing import Any

import ipywidgets as widgets

from imfo_runtime.learning.evaluation import latent_space_figures
from workbench._messages import MessageArea
from workbench.downloads import table_links
from workbench.stale import StaleBadge

__all__ = ["CONTINUITY_LIMIT", "SPEED_SILHOUETTE_TARGET", "LatentFiguresView",
           "latent_figure_rows"]

SPEED_SILHOUETTE_TARGET = 0.5
"""Silhouette by speed at which the speeds count as separate sectors (issue 30's figure)."""
CONTINUITY_LIMIT = 5.0
"""Largest step over the median step at which a latent trajectory counts as unbroken."""


def latent_figure_rows(record: dict[str, Any]) -> list[dict[str, Any]]:
    """The table's rows of a `latent_space_figures` record, each with the claim it tests.

    Args:
        record: what `latent_space_figures` returned.

    Returns:
        One mapping per figure: ``figure``, ``HLS``, ``RLS`` (rounded to what they mean),
        ``holds when``, ``holds`` (True / False, judged on the unrounded figures; "" where a
        figure only describes).
    """
    rows: list[dict[str, Any]] = []
    silhouettes = record["silhouette"]
    for label, claim in (("speed", f">= {SPEED_SILHOUETTE_TARGET} (speeds in sectors)"),
                         ("kind", ""), ("object", ""), ("kind_object", "")):
        values = {space: float(silhouettes[space][label]) for space in ("hls", "rls")}
        rows.append({"figure": f"silhouette by {label.replace('_', ' and ')}",
                     "HLS": round(values["hls"], 3), "RLS": round(values["rls"], 3),
                     "holds when": claim,
                     "holds": (min(values.values()) >= SPEED_SILHOUETTE_TARGET) if claim
                     else ""})
    within, data = record.get("silhouette_within_speed"), record.get("silhouette_data")
    if within is not None and data is not None:  # records measured before these rows: without
        rows.append({"figure": "silhouette by kind and object within each speed",
                     "HLS": round(float(within["hls"]["kind_object"]), 3),
                     "RLS": round(float(within["rls"]["kind_object"]), 3),
                     "holds when": "", "holds": ""})
        rows.append({"figure": "the same, of the data rows themselves (HAS | RAS, no latent space)",
                     "HLS": round(float(data["has"]["kind_object_in_speed"]), 3),
                     "RLS": round(float(data["ras"]["kind_object_in_speed"]), 3),
                     "holds when": "", "holds": ""})
    for key, title in (("training_steps", "training"), ("heldout_steps", "held-out projected")):
        steps = record[key]
        worst = {space: float(steps[space]["max"]) for space in ("hls", "rls")}
        rows.append({"figure": f"largest step / median step, {title} (worst trajectory)",
                     "HLS": round(worst["hls"], 1), "RLS": round(worst["rls"], 1),
                     "holds when": f"<= {CONTINUITY_LIMIT:g} (unbroken curves)",
                     "holds": max(worst.values()) <= CONTINUITY_LIMIT})
        rows.append({"figure": f"{title} trajectories over {CONTINUITY_LIMIT:g}x",
                     "HLS": int(steps["hls"]["over_5"]), "RLS": int(steps["rls"]["over_5"]),
                     "holds when": "0", "holds": max(int(steps[s]["over_5"])
                                                     for s in ("hls", "rls")) == 0})
    recognition = record["recognition"]
    latent, raw = float(recognition["latent"]), float(recognition["raw_knn_wrist_time"])
    rows.append({"figure": f"speed recognised from a {recognition['prefix']:.0%} prefix "
                           f"({recognition['actions']} held-out actions)",
                 "HLS": round(latent, 3), "RLS": "",
                 "holds when": f"> the raw wrist+time k-NN's {raw:.3f}", "holds": latent > raw})
    rows.append({"figure": "projection, ms per 100 frames",
                 "HLS": round(float(record["project_ms_per_100_frames"]), 1), "RLS": "",
                 "holds when": "", "holds": ""})
    return rows


def _table_html(rows: list[dict[str, Any]], *, stamp: str) -> str:
    head = "".join(f"<th style='text-align:left;padding:2px 8px'>{html.escape(c)}</th>"
                   for c in ("figure", "HLS", "RLS", "holds when", ""))
    body = []
    for row in rows:
        mark = {True: "holds", False: "<b style='color:#b00'>fails</b>", "": ""}[row["holds"]]
        cells = [html.escape(str(row[c])) for c in ("figure", "HLS", "RLS", "holds when")]
        body.append("<tr>" + "".join(f"<td style='padding:2px 8px'>{c}</td>" for c in cells)
                    + f"<td style='padding:2px 8px'>{mark}</td></tr>")
    return (f"<div class='imfo-latent-figures'><b>Fig. 5's claims, measured</b> "
            f"<span style='color:#555'>({html.escape(stamp)})</span>"
            f"<table><tr>{head}</tr>{''.join(body)}</table></div>")


class LatentFiguresView:
    """A button that measures Fig. 5's claims on the current model and shows them as a table.

    Args:
        model: the trained model, or None until one is set (`set_model`).
        sets: held-out sets of 27 actions the held-out figures are measured on (>= 1).
        seed: seeds the held-out sets.
        measure: the measuring function (tests pass a stand-in); default
            `latent_space_figures`.
    """

    def __init__(self, model: Any = None, *, sets: int = 1, seed: int = 0,
                 measure: Callable[..., dict[str, Any]] = latent_space_figures) -> None:
        if isinstance(sets, bool) or not isinstance(sets, int) or sets < 1:
            raise ValueError(f"sets: value {sets!r} is not an integer >= 1")
        self.model, self.sets, self.seed = model, sets, seed
        self._measure = measure
        self.record: dict[str, Any] | None = None
        self.rows: list[dict[str, Any]] = []
        self.button = widgets.Button(description="measure the latent spaces", icon="ruler",
                                     tooltip="Fig. 5's claims: silhouettes, unbroken curves, "
                                             "speed from a prefix",
                                     layout=widgets.Layout(width="auto", min_width="220px"),
                                     disabled=model is None)
        self.status = widgets.HTML(value="" if model is not None else "train a model first")
        self.stale = StaleBadge("the latent-space figures")
        self.message = MessageArea()
        self.table = widgets.HTML(value="")
        self.downloads = widgets.HTML(value="")
        self.widget = widgets.VBox([
            widgets.HBox([self.button, self.status],
                         layout=widgets.Layout(flex_flow="row wrap", align_items="center")),
            self.stale.widget, self.message.widget, self.table, self.downloads])
        self.widget.add_class("imfo-latent-figures-view")
        self._thread: threading.Thread | None = None
        self.button.on_click(lambda _b: self.start())

    def set_model(self, model: Any) -> None:
        """A new model: what was measured is of the old one (stale until measured again)."""
        self.model = model
        self.button.disabled = model is None
        if self.record is not None:
            self.stale.mark("the model changed since they were measured: press measure")

    def start(self) -> None:
        """Measure in a thread (the kernel stays free); the button waits for it."""
        if self.model is None or (self._thread is not None and self._thread.is_alive()):
            return
        self.button.disabled = True
        self.status.value = f"measuring on {27 * self.sets} held-out actions (~5-15 s) …"
        self._thread = threading.Thread(target=self._run, name="latent-figures", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.measure()
        finally:
            self.button.disabled = self.model is None

    def measure(self) -> dict[str, Any] | None:
        """Measure the model's latent spaces now (this thread) and show the table.

        Returns:
            The `latent_space_figures` record, or None (the reason is in the message).
        """
        if self.model is None:
            self.message.show("model: none yet; train one first")
            return None
        started = time.perf_counter()
        try:
            record = self._measure(self.model, seed=self.seed, sets=self.sets)
        except ValueError as exc:  # InputError: a model without its training set, ...
            self.message.show(str(exc))
            self.status.value = ""
            return None
        self.record, self.rows = record, latent_figure_rows(record)
        failing = sum(1 for row in self.rows if row["holds"] is False)
        stamp = (f"{27 * self.sets} held-out actions, seed {self.seed}, "
                 f"{time.perf_counter() - started:.1f} s")
        self.table.value = _table_html(self.rows, stamp=stamp)
        self.downloads.value = table_links(self.rows, name="latent_space_figures")
        self.status.value = ("every claim holds" if not failing else
                             f"{failing} of {sum(1 for r in self.rows if r['holds'] != '')} "
                             "claims fail on this model")
        self.stale.clear()
        self.message.clear()
        return record
