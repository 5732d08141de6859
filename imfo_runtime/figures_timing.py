"""Figures for fuzzy time: two trapezoids and their intersection (like the paper's Fig. 3).

Kept out of :mod:`imfo_runtime.timing` so that the timing package needs no matplotlib.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

from imfo_runtime.atomic import atomic_write_bytes
from imfo_runtime.timing import EMPTY, Trapezoid, gmir, intersect

__all__ = ["plot_intersection"]


def plot_intersection(a: Trapezoid, b: Trapezoid, *, path: str | os.PathLike[str],
                      labels: tuple[str, str] = ("A_B", "T_B"), title: str | None = None,
                      dpi: int = 120) -> Path:
    """Draw ``a``, ``b`` and ``min(mu_a, mu_b)`` (shaded, with its GMIR) to a PNG, atomically.

    Args:
        a, b: the two fuzzy numbers (e.g. available time and the action's duration).
        path: the PNG to write (parent folders are created).
        labels: legend names of ``a`` and ``b``.
        title: figure title (default: the intersection and its GMIR).
        dpi: resolution.

    Returns:
        The path written. The same inputs give the same bytes.
    """
    # A bare Figure renders with Agg without touching pyplot's global backend.
    from matplotlib.figure import Figure

    meet = intersect(a, b)
    fig = Figure(figsize=(6.4, 3.2), dpi=dpi)
    ax = fig.add_subplot()
    for trap, label, style in ((a, labels[0], "-"), (b, labels[1], "--")):
        ts, mus = zip(*trap.vertices(), strict=True)
        ax.plot(ts, mus, style, lw=1.8, label=f"{label} = {_quad(trap.as_tuple())}")
    if meet is EMPTY:
        caption = "intersection: empty"
    else:
        ts, mus = zip(*meet.vertices(), strict=True)
        ax.fill(ts, mus, alpha=0.3, color="tab:green", label="intersection")
        centre = gmir(meet)
        ax.axvline(centre, color="tab:green", lw=1.0)
        ax.annotate(f"GMIR {centre:.4g}", (centre, meet.height), textcoords="offset points",
                    xytext=(4, 4), fontsize=8)
        corners = meet.as_tuple() if isinstance(meet, Trapezoid) else meet.corners()
        caption = f"intersection {_quad(corners)}, height {meet.height:.3g}, GMIR {centre:.4g}"
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("time (s); negative = past")
    ax.set_ylabel("membership")
    ax.set_ylim(0.0, 1.4)
    ax.set_title(title or caption, fontsize=9)
    ax.legend(fontsize=7, loc="upper center", ncol=3, frameon=False)
    fig.tight_layout()
    buffer = io.BytesIO()
    # No "Software" stamp: the bytes then depend only on the inputs (and matplotlib).
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return atomic_write_bytes(path, buffer.getvalue())


def _quad(values: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in values) + ")"
