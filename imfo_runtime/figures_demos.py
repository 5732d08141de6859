"""Figure of the demonstrations: every hand (wrist-centre) path, coloured by speed class, each
labelled with its id, kind and target, and the JACO's grip paths against the table top.

Colours follow the paper's Fig. 5: normal magenta, low cyan, high yellow (a darker gold so it
shows on white). Matplotlib's Agg backend (no display needed); written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

from imfo_runtime.atomic import atomic_path

__all__ = ["MAX_LABELLED", "SPEED_COLOURS", "draw_hand_paths", "movement_label", "plot_hand_paths"]

SPEED_COLOURS: dict[str, str] = {"low": "#00a6c8", "normal": "#d000c8", "high": "#d4a000"}


MAX_LABELLED = 40
"""Up to this many actions, each path is labelled with its action id, kind and target."""


def movement_label(action) -> str:
    """The label drawn at an action's end: ``"7 reach cup_1"`` (id, kind, target)."""
    return f"{action.action_id} {action.kind} {action.target}"


def draw_hand_paths(demos, *, title: str | None = None):
    """The hand-path figure of :func:`plot_hand_paths` as a Matplotlib ``Figure`` (not saved).

    Three panels: a 3D view and the top view (x-y) of the hand paths in the robot frame, and a
    side view (y-z) of the JACO's grip paths (the hand less the retargeting offset) with the
    table top (z = 0) drawn and the space below it shaded, so a path through the table shows.
    Each path is marked at its start (circle) and end (cross) and, up to :data:`MAX_LABELLED`
    actions, labelled at its end with :func:`movement_label`; the scene objects' positions, the
    tray slots (+) and the table's outline (top view) are drawn.

    Args:
        demos: the demonstrations.
        title: figure title (default: counts per speed).

    Returns:
        The figure (axes: 3D, top, side).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.robot.human import hand_to_grip

    # late import: keeps mujoco, scipy off this module's import path
    from imfo_runtime.robot.scene import SCENE_OBJECTS, TABLE_TOP_Z, TRAY_SLOTS

    figure = Figure(figsize=(16, 5), dpi=110)
    view3d = figure.add_subplot(1, 3, 1, projection="3d")
    top = figure.add_subplot(1, 3, 2)
    side = figure.add_subplot(1, 3, 3)
    counts = {speed: 0 for speed in SPEED_COLOURS}
    label = len(demos) <= MAX_LABELLED
    lowest = TABLE_TOP_Z
    for action in demos:
        colour = SPEED_COLOURS.get(action.speed, "grey")
        counts[action.speed] = counts.get(action.speed, 0) + 1
        hand = action.hand_path
        grip = hand_to_grip(hand)
        lowest = min(lowest, float(grip[:, 2].min()))
        view3d.plot(hand[:, 0], hand[:, 1], hand[:, 2], color=colour, lw=1.2, alpha=0.85)
        top.plot(hand[:, 0], hand[:, 1], color=colour, lw=1.2, alpha=0.85)
        top.plot(hand[0, 0], hand[0, 1], "o", color=colour, ms=3)
        top.plot(hand[-1, 0], hand[-1, 1], "x", color=colour, ms=4)
        side.plot(grip[:, 1], grip[:, 2], color=colour, lw=1.2, alpha=0.85)
        side.plot(grip[-1, 1], grip[-1, 2], "x", color=colour, ms=4)
        if label:
            text = movement_label(action)
            top.annotate(text, (hand[-1, 0], hand[-1, 1]), textcoords="offset points",
                         xytext=(3, 3), fontsize=6, color=colour)
            side.annotate(text, (grip[-1, 1], grip[-1, 2]), textcoords="offset points",
                          xytext=(3, 3), fontsize=6, color=colour)
    table = SCENE_OBJECTS["table"]
    top.add_patch(Rectangle((table.position[0] - table.radius, table.position[1] - 0.55),
                            2 * table.radius, 1.1, fill=False, ls="--", lw=0.8, color="0.5",
                            label="table"))
    side.axhline(TABLE_TOP_Z, color="0.3", lw=1.0)
    side.axhspan(min(lowest, TABLE_TOP_Z) - 0.05, TABLE_TOP_Z, color="0.85", zorder=0)
    side.text(0.01, TABLE_TOP_Z, " table top", transform=side.get_yaxis_transform(),
              va="top", fontsize=8, color="0.3")
    for name, item in SCENE_OBJECTS.items():
        if name == "table":
            continue
        x, y, z = item.position
        top.plot(x, y, "s", color="0.35", ms=6, mfc="none")
        top.annotate(name, (x, y), textcoords="offset points", xytext=(4, -10), fontsize=8,
                     color="0.3")
        view3d.scatter([x], [y], [z], color="0.35", marker="s", s=18)
        side.add_patch(Rectangle((y - item.radius, TABLE_TOP_Z), 2 * item.radius, item.height,
                                 fill=False, lw=0.8, color="0.45"))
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
    top.set_title("top view (table outline dashed)")
    side.set_xlabel("y (m)")
    side.set_ylabel("z (m)")
    side.grid(True, lw=0.3)
    side.set_title("side view: the JACO's grip paths and the table top")
    handles = [Line2D([0], [0], color=c, lw=2, label=f"{s} ({counts.get(s, 0)})")
               for s, c in SPEED_COLOURS.items()]
    top.legend(handles=handles, loc="best", fontsize=8)
    figure.suptitle(title or f"{len(demos)} demonstrated hand paths, coloured by speed")
    figure.tight_layout()
    return figure


def plot_hand_paths(demos, *, path: str | os.PathLike[str], title: str | None = None) -> Path:
    """Draw the hand paths of a :class:`~imfo_runtime.demos.schema.DemoSet` as a PNG
    (:func:`draw_hand_paths`), written atomically.

    Args:
        demos: the demonstrations.
        path: the PNG file to write.
        title: figure title (default: counts per speed).

    Returns:
        The written path.
    """
    figure = draw_hand_paths(demos, title=title)
    target = Path(path)
    with atomic_path(target, suffix=".png") as tmp:
        figure.savefig(tmp, format="png", metadata={"Software": None})
    return target
