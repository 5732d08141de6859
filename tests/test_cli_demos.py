"""`imfo demos ...`: generate, info (table and JSON), import/export CSV, relabel, figure, bad files."""

from __future__ import annotations

import json

import pytest

from imfo_runtime.cli import main
from imfo_runtime.demos.io import load_demos


@pytest.fixture(scope="module")
def demos_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli_demos")
    path = folder / "demos.npz"
    assert main(["demos", "generate", "--seed", "0", "--out", str(path)]) == 0
    return path


def test_generate_writes_the_shipped_kind_of_file(demos_file, capsys):
    assert demos_file.stat().st_size < 1_000_000
    demos = load_demos(demos_file)
    assert len(demos) == 30 and demos.meta["seed"] == 0


def test_generate_prints_a_summary_and_can_draw(tmp_path, capsys):
    out, figure = tmp_path / "small.npz", tmp_path / "paths.png"
    assert main(["demos", "generate", "--seed", "2", "--per-speed", "1", "--frames", "20",
                 "--out", str(out), "--figure", str(figure)]) == 0
    printed = capsys.readouterr().out
    assert "3 actions (1 low, 1 normal, 1 high)" in printed
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_info_json(demos_file, capsys):
    assert main(["demos", "info", str(demos_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["actions"] == 30
    assert info["frames_per_action"] == 100
    assert info["has_columns"] == 11 and info["ras_columns"] == 8
    assert info["per_speed"] == {"low": 10, "normal": 10, "high": 10}
    assert info["per_kind"] == {"reach": 10, "grasp": 10, "place": 10}
    assert info["per_target"] == {"cup_1": 10, "cup_2": 10, "bowl": 10}
    assert info["limits_ok"] is True and 0.0 < info["max_speed_ratio"] <= 1.0
    assert info["labels_match_durations"] is True
    low, high = info["duration_range"]["all"]
    assert 4.0 <= low < 7.0 and 14.0 <= high <= 20.0
    assert info["duration_range"]["high"][1] < 7.0 <= info["duration_range"]["normal"][0]


def test_info_table(demos_file, capsys):
    assert main(["demos", "info", str(demos_file)]) == 0
    table = capsys.readouterr().out
    assert "actions: 30" in table and "limits: OK" in table
    assert any(line.split()[:2] == ["low", "10"] for line in table.splitlines())


@pytest.mark.parametrize("content", [b"", b"not an archive at all", b"PK\x03\x04truncated"])
def test_bad_file_is_one_line_and_exit_2(tmp_path, capsys, content):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(content)
    assert main(["demos", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("imfo: error: demos file") and err.count("\n") == 1


def test_truncated_shipped_file_exit_2(demos_file, tmp_path, capsys):
    cut = tmp_path / "cut.npz"
    cut.write_bytes(demos_file.read_bytes()[:5000])
    assert main(["demos", "info", str(cut), "--json"]) == 2
    err = capsys.readouterr().err
    assert "truncated or corrupt" in err and err.count("\n") == 1


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["demos", "info", str(tmp_path / "none.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_export_then_import_csv(demos_file, tmp_path, capsys):
    folder = tmp_path / "csv"
    assert main(["demos", "export-csv", str(demos_file), "--out", str(folder)]) == 0
    files = sorted(folder.glob("*.csv"))
    assert len(files) == 30
    out = tmp_path / "imported.npz"
    assert main(["demos", "import-csv", *map(str, files[:4]), "--out", str(out)]) == 0
    imported, original = load_demos(out), load_demos(demos_file)
    assert [a.speed for a in imported] == [a.speed for a in original.actions[:4]]
    assert abs(imported[2].has - original[2].has).max() < 1e-12
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n")
    assert main(["demos", "import-csv", str(bad), "--kind", "reach", "--target", "cup_1",
                 "--out", str(tmp_path / "x.npz")]) == 2
    assert "column 'shoulder_x' is missing" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_relabel_with_override(demos_file, tmp_path, capsys):
    out = tmp_path / "relabelled.npz"
    assert main(["demos", "relabel", str(demos_file), "--high-below", "5.3", "--override",
                 "0=low", "--out", str(out)]) == 0
    demos = load_demos(out)
    assert demos.by_id(0).speed == "low"
    assert dict(demos.meta["overrides"]) == {"0": "low"}
    assert demos.meta["thresholds"]["high_below"] == 5.3
    assert main(["demos", "relabel", str(out), "--clear", "0"]) == 0
    assert dict(load_demos(out).meta["overrides"]) == {}
    assert main(["demos", "relabel", str(out), "--override", "zero=low"]) == 2
    assert "is not ID=SPEED" in capsys.readouterr().err


def test_figure_command(demos_file, tmp_path):
    png = tmp_path / "fig" / "hands.png"
    assert main(["demos", "figure", str(demos_file), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in png.parent.iterdir()] == ["hands.png"]
