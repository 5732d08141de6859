"""What the GPLVM trainer draws: the loss curve(s), the latent spaces by speed (Fig. 5), Table I.

Pure functions of the training's data and a matplotlib `Figure` (or HTML text); the widget in
`workbench.trainer` owns the figures and shows them.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Int
from matplotlib.figure import Figure

from workbench._plots import SPEED_COLOURS
from workbench.plot_view import LEGEND_FONT

__all__ = ["METRICS", "SPEED_ORDER", "draw_latents", "draw_losses", "table_cell", "table_html",
           "trajectory_lines"]

SPEED_ORDER = ("low", "normal", "high")
_SPEED_KEYS = {"low": "L", "normal": "N", "high": "H"}
METRICS = ("E_HLS", "E_RLS", "E_EF", "E_t")
SHARED_LAYOUTS = ("joint", "bc", "sector")
"""Layouts whose HLS and RLS are one latent space (a GPLVM over [HAS | RAS])."""
# The model's loss history of each fit stage ("joint" learns one space: its history is hls's).
_HISTORY = {"joint": "hls", "hls": "hls", "rls": "rls"}


def draw_losses(fig: Figure, *, keys: Sequence[str], live: Mapping[str, list[tuple[int, float]]],
                totals: Mapping[str, int], model: Any = None) -> None:
    """One loss axis per fit stage: the (step, loss) points reported after each chunk while it
    runs; with the finished ``model``, its every-step history with those points on it.

    Args:
        fig: the figure to draw into (cleared first).
        keys: the fit stages in order ("joint", or "hls" and "rls").
        live: per stage the (step, loss) pairs reported so far.
        totals: per stage its planned steps (the x axis spans them from the start).
        model: the trained model, once there is one.
    """
    fig.clear()
    axes = np.atleast_1d(fig.subplots(1, len(keys)))
    for axis, stage in zip(axes, keys, strict=True):
        name = _HISTORY.get(stage, stage)
        history = None if model is None else getattr(model, f"{name}_loss_history", None)
        points = live.get(stage) or []
        if history is not None and len(history):
            axis.plot(np.arange(1, len(history) + 1), np.asarray(history), lw=1.2,
                      label="every step")
            if points:
                steps, values = zip(*points, strict=True)
                axis.plot(steps, values, "o", ms=3, label="reported while running")
        elif points:
            steps, values = zip(*points, strict=True)
            axis.plot(steps, values, "o-", lw=1.2, ms=3, label="after each chunk")
        total = totals.get(stage)
        if total:
            axis.set_xlim(0, total)
        axis.set_title(f"{stage.upper()} GPLVM loss" + (" (HLS = RLS)" if stage == "joint" else ""),
                       fontsize=LEGEND_FONT + 1)
        axis.set_xlabel("step")
        axis.tick_params(labelsize=LEGEND_FONT)
        if axis.lines:  # right of the axes, never over the curve
            axis.legend(fontsize=LEGEND_FONT, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                        frameon=False)
    fig.tight_layout()


def trajectory_lines(latent: Float[np.ndarray, "N q"], action_ids: Int[np.ndarray, " N"],
                     mask: Bool[np.ndarray, " N"]) -> Float[np.ndarray, "M 2"]:
    """The latent trajectories of the frames in ``mask`` as one polyline, a NaN row between
    any two of them, so that no line is drawn from one action's last frame to the next's first.

    A trajectory is a run of consecutive frames of one action: the same id met again later
    (two sets merged with overlapping ids) starts a new one.

    Args:
        latent: (N, q) latent points in frame order (the first two columns are drawn).
        action_ids: (N,) the action of each frame.
        mask: (N,) the frames to draw.

    Returns:
        (M, 2) points with NaN rows as separators ((0, 2) when no frame is in ``mask``).
    """
    points = np.asarray(latent, dtype=np.float64)[:, :2]
    ids = np.asarray(action_ids)
    keep = np.asarray(mask, dtype=bool)
    index = np.flatnonzero(keep)
    if len(index) == 0:
        return np.zeros((0, 2))
    # a new trajectory wherever the action changes or frames of the mask are not adjacent
    breaks = np.flatnonzero((np.diff(index) != 1) | (ids[index[1:]] != ids[index[:-1]])) + 1
    pieces = np.split(index, breaks)
    gap = np.full((1, 2), np.nan)
    return np.concatenate([part for piece in pieces for part in (points[piece], gap)][:-1])


def draw_latents(fig: Figure, model: Any) -> None:
    """HLS and RLS side by side, points coloured by speed, every trajectory as a thin line
    (broken between trajectories: `trajectory_lines`)."""
    speeds = np.asarray(model.train_speeds)
    ids = np.asarray(model.train_action_ids)
    # one GPLVM over [HAS | RAS] (joint, and its sector / back-constrained forms): HLS = RLS
    shared = (getattr(model, "report", {}) or {}).get("rls_latent") in SHARED_LAYOUTS
    fig.clear()
    for axis, (name, latent) in zip(fig.subplots(1, 2), (("HLS", model.hls), ("RLS", model.rls)),
                                    strict=True):
        latent = np.asarray(latent)
        for speed in SPEED_ORDER:
            mask = speeds == speed
            axis.scatter(latent[mask, 0], latent[mask, 1], s=5, alpha=0.6,
                         color=SPEED_COLOURS[speed], label=speed)
            path = trajectory_lines(latent, ids, mask)
            if len(path):
                axis.plot(path[:, 0], path[:, 1], "-", color=SPEED_COLOURS[speed], lw=0.8,
                          alpha=0.7)
        axis.set_title(name + (" (shared: HLS = RLS)" if shared else ""), fontsize=LEGEND_FONT + 1)
        axis.set_xlabel("x1")
        axis.set_ylabel("x2")
        axis.tick_params(labelsize=LEGEND_FONT)
    # one legend for both, above them: never over the latent points
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=LEGEND_FONT, markerscale=2, loc="upper center",
               ncol=len(labels), frameon=False)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.9))


def table_cell(entry: Mapping[str, float] | None) -> str:
    """``mean ± std`` with two decimals, or two significant digits below 0.01 (never a bare
    0.00 for a figure that is not 0)."""
    if entry is None:
        return "&ndash;"
    mean, std = entry["mean"], entry["std"]
    if max(abs(mean), abs(std)) < 0.01 and (mean or std):
        return f"{mean:.2g} &plusmn; {std:.2g}"
    return f"{mean:.2f} &plusmn; {std:.2f}"


def table_rows(record: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Table I as rows for download: one per metric and speed (mean and std in %), then the
    speed accuracy."""
    rows: list[dict[str, Any]] = []
    for metric in METRICS:
        for speed in SPEED_ORDER:
            entry = record[metric][_SPEED_KEYS[speed]]
            rows.append({"metric": metric, "speed": speed, "mean_percent": entry["mean"],
                         "std_percent": entry["std"]})
    if record.get("speed_accuracy") is not None:
        rows.append({"metric": "speed_accuracy", "speed": "all",
                     "mean_percent": 100 * float(record["speed_accuracy"]), "std_percent": None})
    return rows


def table_html(record: Mapping[str, Any], *, model: Any = None, stamp: str = "") -> str:
    """Table I (values in %), speed accuracy, the notes a reader needs, and the run's stamp.

    Args:
        record: `evaluate_model`'s result.
        model: the model it measured (its latent layout decides the HLS = RLS note).
        stamp: which run it is (run number, seeds, time), shown under the table.
    """
    try:
        from imfo_runtime.learning.metrics import PAPER_TABLE_I
    except ImportError:
        PAPER_TABLE_I = {}
    pad = "style='padding:2px 12px;text-align:right'"
    head = "".join(f"<th {pad}>{k}</th>" for k in ("metric", "L", "N", "H", "paper L / N / H"))
    rows = []
    for metric in METRICS:
        cells = [f"<td {pad}>{table_cell(record[metric][_SPEED_KEYS[speed]])}</td>"
                 for speed in SPEED_ORDER]
        paper = PAPER_TABLE_I.get(metric, {})
        paper_text = " / ".join(f"{paper[k]['mean']:.1f}" for k in ("L", "N", "H") if k in paper)
        rows.append(f"<tr><td {pad}>{html.escape(metric)}</td>{''.join(cells)}"
                    f"<td {pad}>{paper_text}</td></tr>")
    accuracy = record.get("speed_accuracy")
    tail = ("" if accuracy is None else
            f"<p>speed accuracy (k-NN on HLS): <b>{100 * accuracy:.1f} %</b></p>")
    layout = (getattr(model, "report", {}) or {}).get("rls_latent")
    notes = ["<i>E_HLS and E_RLS measure how far the M perturbed copies of an action spread in "
             "the latent space, against the spread of its speed's training cluster (Eqs. 2-3): "
             "1 cm perturbations of the joint centres move them very little, so they are near "
             "0.</i>"]
    if layout in SHARED_LAYOUTS:
        notes.append("<i>HLS = RLS: this layout learns one latent space for human and "
                     f"robot (latent layout '{layout}'), so E_RLS equals E_HLS by "
                     "construction.</i>")
    # the paper measured its training actions with normalisers it does not state
    notes.append("<i>The paper's column is for orientation only: its Table I was measured on "
                 "its training actions with undisclosed normalisers; ours are Eqs. 2-5 on "
                 "held-out actions (docs/metrics.md). The numbers are not comparable.</i>")
    stamp_html = f"<p style='color:#666'>{html.escape(stamp)}</p>" if stamp else ""
    return (f"<b>Table I</b> (values in %, mean &plusmn; std)"
            f"<table class='imfo-table1'><tr>{head}</tr>{''.join(rows)}</table>"
            f"{tail}{''.join(f'<p>{n}</p>' for n in notes)}{stamp_html}")
