"""The hand-path figure: a PNG of every demonstration, written atomically."""

from __future__ import annotations

import pytest

from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.figures_demos import (
    MAX_LABELLED,
    SPEED_COLOURS,
    draw_hand_paths,
    movement_label,
    plot_hand_paths,
)


def test_png_of_the_hand_paths(tmp_path, action_factory):
    demos = DemoSet(tuple(action_factory(action_id=i, speed=s, duration=d)
                          for i, (s, d) in enumerate([("low", 15.0), ("high", 5.0)])))
    path = plot_hand_paths(demos, path=tmp_path / "out" / "paths.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert set(SPEED_COLOURS) == {"low", "normal", "high"}


def test_failed_draw_leaves_nothing(tmp_path, action_factory, monkeypatch):
    from matplotlib.figure import Figure

    def broken(self, *args, **kwargs):
        raise RuntimeError("renderer died")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="renderer died"):
        plot_hand_paths(DemoSet((action_factory(),)), path=tmp_path / "paths.png")
    assert list(tmp_path.iterdir()) == []


def test_each_movement_is_labelled_and_the_table_is_drawn(action_factory):
    demos = DemoSet(tuple(action_factory(action_id=i, speed="normal", duration=9.0)
                          for i in (3, 8)))
    figure = draw_hand_paths(demos)
    _, top, side = figure.axes
    names = [movement_label(a) for a in demos]
    assert names == [f"3 {demos[0].kind} {demos[0].target}", f"8 {demos[1].kind} {demos[1].target}"]
    for axis in (top, side):
        assert names == [t.get_text() for t in axis.texts if t.get_text() in names]
    # the table top: a horizontal line at z = 0 in the side view, the outline in the top view
    assert any(list(line.get_ydata()) == [0.0, 0.0] for line in side.lines)
    assert any(getattr(p, "get_label", lambda: "")() == "table" for p in top.patches)
    many = DemoSet(tuple(action_factory(action_id=i) for i in range(MAX_LABELLED + 1)))
    assert not any(t.get_text().startswith("0 ") for t in draw_hand_paths(many).axes[1].texts)
