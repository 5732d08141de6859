"""Figure of the tray-filling scenario: commanded vs actual filling time per tray (PNG)."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from imfo_runtime.atomic import atomic_write_bytes

__all__ = ["plot_scenario", "scenario_figure", "scenario_figure_bytes", "tray_failure_words"]


def tray_failure_words(tray: dict[str, Any]) -> str:
    """Why a tray did not count within 5 %, in words ("" when it did).

    Args:
        tray: one tray of a scenario report's ``to_dict()`` (``within_5pct``, ``knocked``,
            ``objects``, ``relative_difference``, ``failure``).
    """
    if tray.get("within_5pct", True):
        return ""
    why = []
    for name in tray.get("knocked", []):
        why.append(f"{name} knocked")
    for name, outcome in sorted(tray.get("objects", {}).items()):
        if not outcome.get("on_slot", True) and name not in tray.get("knocked", []):
            why.append(f"{name} {100 * outcome['slot_distance']:.0f} cm off its slot"
                       if outcome["slot_distance"] > 0.03 else f"{name} not upright on the tray")
    if abs(tray["relative_difference"]) > 0.05:
        why.append(f"{'late' if tray['relative_difference'] > 0 else 'early'} "
                   f"{100 * tray['relative_difference']:+.1f} %")
    if not why and tray.get("failure"):
        why.append(str(tray["failure"]).split(":", 1)[0])
    return "FAILED: " + ", ".join(why or ["not within 5 %"])


def scenario_figure_bytes(report: Any) -> bytes:
    """PNG bytes of :func:`scenario_figure`."""
    import matplotlib.pyplot as plt

    fig = scenario_figure(report)
    buffer = io.BytesIO()
    # No timestamps in the metadata: same report, same bytes.
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def scenario_figure(report: Any) -> Any:
    """The figure: top, commanded and actual time per tray, each failed tray labelled in words
    (:func:`tray_failure_words`); bottom, the relative difference.

    Args:
        report: a :class:`imfo_runtime.execution.ScenarioReport` (or its ``to_dict()``).

    Returns:
        The matplotlib ``Figure`` (the caller closes it).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    data = report.to_dict() if hasattr(report, "to_dict") else report
    trays = data["trays"]
    reps = np.arange(1, len(trays) + 1)
    commanded = np.array([t["commanded"] for t in trays])
    actual = np.array([t["actual"] for t in trays])
    requested = np.array([t["requested"] for t in trays])
    diff = 100.0 * np.array([t["relative_difference"] for t in trays])
    retries = [t["grasp_retries"] for t in trays]

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True,
                                      gridspec_kw={"height_ratios": [2, 1]})
    width = 0.38
    top.bar(reps - width / 2, commanded, width, label="commanded (deadline)", color="#4c72b0")
    top.bar(reps + width / 2, actual, width, label="actual", color="#dd8452")
    top.plot(reps, requested, "k.", label="customer gap (requested)")
    for rep, count in zip(reps, retries, strict=True):
        if count:
            top.annotate(f"{count} retr" + ("y" if count == 1 else "ies"), (rep, actual[rep - 1]),
                         textcoords="offset points", xytext=(0, 4), ha="center", fontsize=7)
    for rep, tray in zip(reps, trays, strict=True):
        words = tray_failure_words(tray)
        if words:
            top.text(rep, 0.5 * max(actual[rep - 1], commanded[rep - 1]), words, rotation=90,
                     ha="center", va="center", fontsize=7, color="#b03a2e", fontweight="bold")
    top.set_ylabel("tray filling time (s)")
    top.set_title(f"Tray filling: seed {data.get('seed')}, {data['within_5pct']}/{data['reps']} "
                  f"within 5 %, {data['within_10pct']}/{data['reps']} within 10 % (paper 17/20)")
    low = min(commanded.min(), actual.min()) if len(trays) else 0.0
    high = max(commanded.max(), actual.max(), requested.max()) if len(trays) else 1.0
    top.set_ylim(max(0.0, 0.8 * low), 1.12 * high)
    top.legend(loc="upper center", ncol=3, fontsize=8)
    bottom.axhspan(-10, 10, color="#f2d7d5", label="10 %")
    bottom.axhspan(-5, 5, color="#d5f5e3", label="5 %")
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.plot(reps, diff, "o-", color="#333333", ms=4)
    span = max(12.0, float(np.max(np.abs(diff))) * 1.2 if len(trays) else 12.0)
    bottom.set_ylim(-span, span)
    bottom.set_ylabel("actual vs commanded (%)")
    bottom.set_xlabel("repetition")
    bottom.set_xticks(reps)
    bottom.legend(loc="upper right", fontsize=7)
    failed = [t for t in trays if tray_failure_words(t)]
    if failed:
        fig.text(0.5, 0.005, f"{len(failed)} of {len(trays)} trays failed: " + "; ".join(
            f"tray {t['rep']}: {tray_failure_words(t)[len('FAILED: '):]}" for t in failed[:4])
            + (" ..." if len(failed) > 4 else ""), ha="center", va="bottom", fontsize=7,
            color="#b03a2e")
    fig.tight_layout(rect=(0.0, 0.03 if failed else 0.0, 1.0, 1.0))
    return fig


def plot_scenario(report: Any, path: str | os.PathLike[str]) -> Path:
    """Write the scenario figure to ``path`` (PNG, atomically) and return the path."""
    return atomic_write_bytes(path, scenario_figure_bytes(report))
