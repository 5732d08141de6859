"""The paper's Fig. 5: HLS and RLS side by side, training points coloured by speed.

Colours as in the paper (normal magenta, low cyan, high a darker yellow), a few training
actions drawn as trajectories (thin black), and optionally reproduced actions (their HLS path
and its RLS image, thick, with a start marker). Matplotlib's Agg backend; written atomically.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from imfo_runtime.atomic import atomic_write_bytes
from imfo_runtime.figures_demos import SPEED_COLOURS

__all__ = ["plot_latent_spaces"]


def _figures_text(figures: dict[str, Any], space: str) -> str:
    """The panel's measured figures in three short lines."""
    silhouette = figures["silhouette"][space]
    train, held = figures["training_steps"][space], figures["heldout_steps"][space]
    lines = [f"silhouette: speed {silhouette['speed']:+.2f}, kind {silhouette['kind']:+.2f}, "
             f"object {silhouette['object']:+.2f}",
             f"max step / median: training {train['max']:.1f}, held-out {held['max']:.1f}"]
    if space == "hls":
        recognition = figures["recognition"]
        lines.append(f"speed from {recognition['prefix']:.0%} prefix: latent "
                     f"{recognition['latent']:.2f}, raw wrist+t {recognition['raw_knn_wrist_time']:.2f}")
    return "\n".join(lines)


def plot_latent_spaces(model: Any, *, path: str | os.PathLike[str],
                       trajectories: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
                       training_actions: int = 3, title: str | None = None,
                       figures: dict[str, Any] | None = None) -> Path:
    """Write Fig. 5 (HLS | RLS, points by speed, trajectories) as a PNG.

    Args:
        model: the trained :class:`~imfo_runtime.learning.model.IMFOModel`.
        path: the PNG file to write.
        trajectories: extra (label, hls (T, 2), rls (T, 2)) paths, e.g. reproductions.
        training_actions: how many training actions (one per speed, in turn) to draw as lines.
        title: figure title.
        figures: the model's measured figures (``evaluation.latent_space_figures``): each
            panel then states its silhouettes and largest step over the median step.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    figure = Figure(figsize=(11, 5), dpi=110)
    panels = [figure.add_subplot(1, 2, 1), figure.add_subplot(1, 2, 2)]
    spaces = [np.asarray(model.hls)[:, :2], np.asarray(model.rls)[:, :2]]
    speeds = np.asarray(model.train_speeds)
    ids = np.asarray(model.train_action_ids)
    chosen: list[int] = []
    for speed in ("low", "normal", "high") * max(1, training_actions):
        candidates = [int(i) for i in np.unique(ids[speeds == speed]) if int(i) not in chosen]
        if candidates and len(chosen) < training_actions:
            chosen.append(candidates[len(chosen) % len(candidates)])
    for panel, points, name in zip(panels, spaces, ("HLS (human latent space)",
                                                    "RLS (robot latent space)"), strict=True):
        for speed, colour in SPEED_COLOURS.items():
            mask = speeds == speed
            panel.scatter(points[mask, 0], points[mask, 1], s=5, color=colour, alpha=0.55,
                          linewidths=0, label=speed)
        for action in chosen:
            path_points = points[ids == action]
            panel.plot(path_points[:, 0], path_points[:, 1], color="black", lw=0.8, alpha=0.8)
        panel.set_title(name)
        panel.set_xlabel("x1")
        panel.set_ylabel("x2")
        panel.set_aspect("equal", adjustable="datalim")
        if figures is not None:
            panel.text(0.01, 0.01, _figures_text(figures, "hls" if panel is panels[0] else "rls"),
                       transform=panel.transAxes, fontsize=7, va="bottom", ha="left",
                       bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0})
    styles = ["-", "--", ":", "-."]
    for index, (label, hls, rls) in enumerate(trajectories):
        for panel, values in zip(panels, (hls, rls), strict=True):
            values = np.asarray(values)[:, :2]
            panel.plot(values[:, 0], values[:, 1], styles[index % 4], color="0.15", lw=2.0,
                       label=label if panel is panels[0] else None)
            panel.plot(values[0, 0], values[0, 1], "o", color="0.15", ms=4)
    handles = [Line2D([], [], marker="o", ls="", color=c, label=s) for s, c in SPEED_COLOURS.items()]
    handles.append(Line2D([], [], color="black", lw=0.8, label="training actions"))
    handles += [Line2D([], [], ls=styles[i % 4], color="0.15", lw=2.0, label=label)
                for i, (label, _, _) in enumerate(trajectories)]
    panels[1].legend(handles=handles, loc="best", fontsize=8)
    reflected = " (G_T reflected)" if getattr(model.association, "reflected", False) else ""
    figure.suptitle(title or f"Latent spaces by speed{reflected}")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return atomic_write_bytes(path, buffer.getvalue())
