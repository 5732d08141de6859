"""The hand-path figure: a PNG of every demonstration, written atomically."""

from __future__ import annotations

import pytest

from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.figures_demos import SPEED_COLOURS, plot_hand_paths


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
