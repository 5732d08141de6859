"""Figure of the demonstrations: every hand (wrist-centre) path, coloured by speed class.

Colours follow the paper's Fig. 5: normal magenta, low cyan, high yellow (a darker gold so it
shows on white). Matplotlib's Agg backend (no display needed); written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

from imfo_runtime.atomic import atomic_path

__all__ = ["SPEED_COLOURS", "plot_hand_paths"]

SPEED_COLOURS: dict[str, str] = {"low": "#00a6c8", "normal": "#d000c8", "high": "#d4a000"}


def plot_hand_paths(demos, *, path: str | os.PathLike[str], title: str | None = None) -> Path:
    """Draw the hand paths of a :class:`~imfo_runtime.demos.schema.DemoSet` as a PNG.

    Two panels: a 3D view and the top view (x-y) of the robot frame, each path marked at its
    start (circle) and end (cross), plus the scene objects' positions and the tray slots (+).

    Args:
        demos: the demonstrations.
        path: the PNG file to write.
        title: figure title (default: counts per speed).

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.robot.scene import SCENE_OBJECTS, TRAY_SLOTS

    figure = Figure(figsize=(11, 5), dpi=110)
    view3d = figure.add_subplot(1, 2, 1, projection="3d")
    top = figure.add_subplot(1, 2, 2)
    counts = {speed: 0 for speed in SPEED_COLOURS}
    for action in demos:
        colour = SPEED_COLOURS.get(action.speed, "grey")
        counts[action.speed] = counts.get(action.speed, 0) + 1
        hand = action.hand_path
        view3d.plot(hand[:, 0], hand[:, 1], hand[:, 2], color=colour, lw=1.2, alpha=0.85)
        top.plot(hand[:, 0], hand[:, 1], color=colour, lw=1.2, alpha=0.85)
        top.plot(hand[0, 0], hand[0, 1], "o", color=colour, ms=3)
        top.plot(hand[-1, 0], hand[-1, 1], "x", color=colour, ms=4)
    for name, item in SCENE_OBJECTS.items():
        if name == "table":
            continue
        x, y, z = item.position
        top.plot(x, y, "s", color="0.35", ms=6, mfc="none")
        top.annotate(name, (x, y), textcoords="offset points", xytext=(4, -10), fontsize=8,
                     color="0.3")
        view3d.scatter([x], [y], [z], color="0.35", marker="s", s=18)
    for slot in TRAY_SLOTS.values():
        top.plot(slot[0], slot[1], "+", color="0.55", ms=7)
    view3d.set_xlabel("x (m)")
    view3d.set_ylabel("y (m)")
    view3d.set_zlabel("z (m)")
    view3d.set_title("hand paths (robot frame)")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(True, lw=0.3)
    top.set_title("top view")
    handles = [Line2D([0], [0], color=c, lw=2, label=f"{s} ({counts.get(s, 0)})")
               for s, c in SPEED_COLOURS.items()]
    top.legend(handles=handles, loc="best", fontsize=8)
    figure.suptitle(title or f"{len(demos)} demonstrated hand paths, coloured by speed")
    figure.tight_layout()
    target = Path(path)
    with atomic_path(target, suffix=".png") as tmp:
        figure.savefig(tmp, format="png", metadata={"Software": None})
    return target
