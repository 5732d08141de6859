"""The Fig. 3-style plot: a PNG, written atomically, the same bytes for the same inputs."""

from __future__ import annotations

from imfo_runtime.figures_timing import plot_intersection
from imfo_runtime.timing import Trapezoid

A_B = Trapezoid(-11, -9, 7, 8)
T_B = Trapezoid(3, 6, 9, 10)


def test_plot_is_a_deterministic_png_and_leaves_no_temporary_files(tmp_path):
    first = plot_intersection(A_B, T_B, path=tmp_path / "a.png")
    second = plot_intersection(A_B, T_B, path=tmp_path / "b.png")
    data = first.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert data == second.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]


def test_plot_differs_with_the_inputs_and_handles_empty_and_kinked_cases(tmp_path):
    paper = plot_intersection(A_B, T_B, path=tmp_path / "paper.png").read_bytes()
    empty = plot_intersection(A_B, Trapezoid(20, 21, 22, 23), path=tmp_path / "empty.png")
    kinked = plot_intersection(Trapezoid(0, 10, 20, 30), Trapezoid(2, 4, 20, 30),
                               path=tmp_path / "kink.png")
    assert empty.read_bytes() != paper and kinked.read_bytes() != paper
