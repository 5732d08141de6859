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


# --- imfo demos info: exit status on violated limits ------------------------------------------


def _too_fast(action):
    """The same path in a tenth of the time: joint speeds x10, over the JACO's limits."""
    from imfo_runtime.demos.schema import Action

    has, ras = action.has.copy(), action.ras.copy()
    has[:, 10] /= 10.0
    ras[:, 7] /= 10.0
    return Action(has, ras, action.kind, action.target, "high", action.action_id)


@pytest.fixture(scope="module")
def violating_file(demos_file, tmp_path_factory):
    from imfo_runtime.demos.io import save_demos

    demos = load_demos(demos_file).select(action_ids=[0, 1, 2])
    fast = demos.replace_actions([_too_fast(demos.by_id(1)), demos.by_id(0), demos.by_id(2)])
    return save_demos(fast, tmp_path_factory.mktemp("violating") / "fast.npz")


def test_info_exits_1_when_limits_are_violated(violating_file, capsys):
    assert main(["demos", "info", str(violating_file)]) == 1
    captured = capsys.readouterr()
    assert "limits: VIOLATED" in captured.out
    line = next(line for line in captured.out.splitlines() if "VIOLATED: action" in line)
    assert "action 1 joint j" in line and "% of the JACO limit" in line
    assert captured.err.count("\n") == 1 and "action 1 joint j" in captured.err
    assert "--allow-violations" in captured.err


def test_info_allow_violations_exits_0_and_json_lists_them(violating_file, capsys):
    assert main(["demos", "info", str(violating_file), "--allow-violations"]) == 0
    capsys.readouterr()
    assert main(["demos", "info", str(violating_file), "--json"]) == 1
    info = json.loads(capsys.readouterr().out)
    assert info["limits_ok"] is False and info["max_speed_ratio"] > 1.0
    [violation] = info["violations"]
    assert violation["action"] == 1 and violation["joint"] in {f"j{i}" for i in range(1, 7)}
    assert violation["peak_speed_pct"] == pytest.approx(100 * info["max_speed_ratio"], abs=0.1)


def test_info_of_a_good_file_lists_no_violation(demos_file, capsys):
    assert main(["demos", "info", str(demos_file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["violations"] == []


# --- imfo demos merge / split -----------------------------------------------------------------


@pytest.fixture(scope="module")
def two_parts(demos_file, tmp_path_factory):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.labels import override_speed

    folder = tmp_path_factory.mktemp("parts")
    demos = load_demos(demos_file)
    first = demos.select(action_ids=[0, 1, 2])
    second = override_speed(demos.select(action_ids=[10, 20]), 20, "normal")
    return save_demos(first, folder / "a.npz"), save_demos(second, folder / "b.npz")


def test_merge_renumbers_and_reports_the_ids(two_parts, tmp_path, capsys):
    a, b = two_parts
    out = tmp_path / "merged.npz"
    assert main(["demos", "merge", str(a), str(b), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0..2 -> 0..2" in printed and "10->3, 20->4" in printed
    merged = load_demos(out)
    assert merged.action_ids == (0, 1, 2, 3, 4)
    original = load_demos(b)
    assert (merged.by_id(4).has == original.by_id(20).has).all()
    assert dict(merged.meta["overrides"]) == {"4": "normal"}
    assert merged.meta["source"] == "merge"
    assert [s["file"] for s in merged.meta["sources"]] == [str(a), str(b)]
    assert merged.meta["sources"][1]["ids"] == {"10": 3, "20": 4}
    assert main(["demos", "merge", str(b), str(a), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["actions"] == 5 and report["files"][0]["ids"] == {"10": 0, "20": 1}


def test_merge_refuses_mismatched_frames_and_thresholds(two_parts, tmp_path, capsys):
    from imfo_runtime.demos.io import save_demos
    from imfo_runtime.demos.labels import relabel
    from imfo_runtime.demos.synth import generate_demos

    a, _ = two_parts
    short = save_demos(generate_demos(seed=1, per_speed=1, frames=20), tmp_path / "short.npz")
    out = tmp_path / "merged.npz"
    assert main(["demos", "merge", str(a), str(short), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "short.npz' field 'frames' value 20" in err
    assert "differs from 100" in err and not out.exists()
    other = save_demos(relabel(load_demos(a), high_below=6.0), tmp_path / "other.npz")
    assert main(["demos", "merge", str(a), str(other), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "field 'thresholds' value 6/14 s differs from 7/14 s" in err and not out.exists()
    assert main(["demos", "merge", str(a), "--out", str(out)]) == 2
    assert "merging needs two or more" in capsys.readouterr().err


def test_merge_refuses_a_mismatched_schema_version(two_parts):
    from imfo_runtime.cli.demos import merge_demosets
    from imfo_runtime.errors import InputError

    a, b = two_parts

    class Future:  # a set from a future schema (load_demos would refuse it already)
        def __init__(self, demos):
            self.meta = {**dict(demos.meta), "schema_version": 2}
            self._demos = demos

        def __iter__(self):
            return iter(self._demos)

    with pytest.raises(InputError, match=r"'b' field 'schema_version' value 2 differs from 1"):
        merge_demosets([load_demos(a), Future(load_demos(b))], ["a", "b"])


def test_split_writes_both_parts(demos_file, tmp_path, capsys):
    train, test = tmp_path / "train.npz", tmp_path / "test.npz"
    assert main(["demos", "split", str(demos_file), "--holdout", "3", "7", "--train", str(train),
                 "--test", str(test)]) == 0
    assert "ids 3, 7" in capsys.readouterr().out
    assert load_demos(test).action_ids == (3, 7)
    kept = load_demos(train)
    assert len(kept) == 28 and 3 not in kept.action_ids
    assert kept.meta["split"] == {"from": str(demos_file), "part": "train", "holdout": [3, 7]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["test.npz", "train.npz"]


@pytest.mark.parametrize(("holdout", "message"), [
    (["3", "99"], "--holdout: value 99 is not an action id of"),
    ([str(i) for i in range(30)], "holds out all 30 actions"),
])
def test_split_bad_ids_exit_2_and_write_nothing(demos_file, tmp_path, capsys, holdout, message):
    train, test = tmp_path / "train.npz", tmp_path / "test.npz"
    assert main(["demos", "split", str(demos_file), "--holdout", *holdout, "--train", str(train),
                 "--test", str(test)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert list(tmp_path.iterdir()) == []


def test_split_same_output_twice_exit_2(demos_file, tmp_path, capsys):
    same = tmp_path / "x.npz"
    assert main(["demos", "split", str(demos_file), "--holdout", "1", "--train", str(same),
                 "--test", str(same)]) == 2
    assert "is the --train file too" in capsys.readouterr().err


def test_split_failure_writes_neither_file(demos_file, tmp_path, monkeypatch):
    from imfo_runtime.demos import io as demos_io

    train, test = tmp_path / "train.npz", tmp_path / "test.npz"
    train.write_bytes(b"old")
    calls = {"n": 0}
    real = demos_io.save_demos

    def failing(demos, path):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("disk full")
        return real(demos, path)

    monkeypatch.setattr("imfo_runtime.demos.save_demos", failing)
    with pytest.raises(OSError, match="disk full"):
        main(["demos", "split", str(demos_file), "--holdout", "1", "--train", str(train),
              "--test", str(test)])
    assert train.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "train.npz"]


# --- imfo demos import ------------------------------------------------------------------------


def test_import_csv_format_matches_import_csv(demos_file, tmp_path, capsys):
    folder = tmp_path / "csv"
    assert main(["demos", "export-csv", str(demos_file), "--out", str(folder)]) == 0
    files = sorted(map(str, folder.glob("*.csv")))[:3]
    capsys.readouterr()
    out = tmp_path / "imported.npz"
    assert main(["demos", "import", *files, "--out", str(out), "--json"]) == 0  # format from .csv
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "csv" and report["actions"] == 3 and report["files"] == files
    assert [r["action_ids"] for r in report["report"]] == [[0], [1], [2]]
    imported, original = load_demos(out), load_demos(demos_file)
    assert abs(imported[1].has - original[1].has).max() < 1e-12
    assert main(["demos", "import", *files, "--format", "csv", "--thresholds", "3", "20",
                 "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert load_demos(out).meta["thresholds"] == {"high_below": 3.0, "low_from": 20.0}


def test_import_csv_in_mm_is_refused_then_converted(action_factory, tmp_path, capsys):
    from imfo_runtime.demos.io import CSV_COLUMNS, export_csv_action

    path = export_csv_action(action_factory(), tmp_path / "mm.csv")
    lines = path.read_text().splitlines()
    rows = [[float(v) for v in line.split(",")] for line in lines[1:]]
    for row in rows:
        row[1:10] = [1000.0 * v for v in row[1:10]]
    path.write_text("\n".join([",".join(CSV_COLUMNS), *(",".join(map(repr, r)) for r in rows)]))
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mm.csv': line " in err and "--units mm" in err
    assert not out.exists()
    assert main(["demos", "import", str(path), "--units", "mm", "--out", str(out)]) == 0
    assert "note: csv" in capsys.readouterr().out
    np_has = load_demos(out)[0].has
    assert abs(np_has[:, :9] - action_factory().has[:, :9]).max() < 1e-9


@pytest.mark.parametrize(("args", "message"), [
    (["--format", "csv", "--map", "shoulder=A"], "--map: value 'shoulder=A' does not apply to "
                                                 "--format csv"),
    (["--format", "csv", "--no-segment"], "--segment: value False does not apply"),
    (["--format", "bvh", "--kind", "reach"], "--kind: value 'reach' applies to --format csv"),
    (["--thresholds", "9", "4"], "field 'high_below' value 9.0 is not < low_from 4.0"),
    (["--format", "bvh", "--speed-threshold", "0"], "--speed-threshold: value 0 is not in (0, 1)"),
    (["--format", "c3d", "--frames", "1"], "--frames: value 1 is not an integer >= 2"),
    (["--format", "csv", "--frames", "50"], "--frames: value 50 does not apply to --format csv"),
])
def test_import_bad_options_exit_2_with_one_line(tmp_path, capsys, args, message):
    rec = tmp_path / "rec.csv"
    rec.write_text("t\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_import_needs_a_format_it_can_tell(tmp_path, capsys):
    (tmp_path / "a.txt").write_text("x")
    assert main(["demos", "import", str(tmp_path / "a.txt"), "--out", str(tmp_path / "o.npz")]) == 2
    assert "--format: not given and the file extensions (.txt)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["demos", "import", "a.bvh", "--format", "fbx", "--out", "o.npz"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'fbx'" in capsys.readouterr().err
    assert main(["demos", "import", str(tmp_path / "none.bvh"), "--out", "o.npz"]) == 2
    assert capsys.readouterr().err == f"imfo: error: bvh file '{tmp_path / 'none.bvh'}' does " \
                                      "not exist\n"


class _FakeResult:
    def __init__(self, demos, report):
        self.demos, self.report = demos, report


@pytest.fixture
def fake_importers(monkeypatch, action_factory):
    """Readers and importer replaced: each 'recording' is its path; two actions per file."""
    from imfo_runtime.cli import demos_import as cli_demos
    from imfo_runtime.demos.schema import DemoSet

    calls: list[dict] = []

    def reader(path, *, mapping=None, units=None, up_axis=None):
        calls.append({"read": str(path), "mapping": mapping, "units": units, "up": up_axis})
        return str(path)

    def retarget_take(recording, *, calibration=None, place=None, segment=True,
                      speed_threshold=None, labels=None, frames=6):
        calls.append({"import": recording, "segment": segment, "frames": frames,
                      "speed_threshold": speed_threshold, "labels": labels, "place": place,
                      "calibration": calibration})
        return {"recording": recording, "count": 2 if segment else 1,
                "units": next(c["units"] for c in reversed(calls) if "read" in c)}

    def pace_takes(takes, *, thresholds=None, allow_below_table=False):
        calls.append({"pace": [t["recording"] for t in takes], "thresholds": thresholds,
                      "allow": allow_below_table})
        actions, files = [], []
        for take in takes:
            ids = list(range(len(actions), len(actions) + take["count"]))
            actions += [action_factory(action_id=i, duration=5.0, speed="high") for i in ids]
            files.append({"segments": take["count"], "units": take["units"], "action_ids": ids})
        return _FakeResult(DemoSet(tuple(actions), {"source": "fake", "time_scale": 3.0}),
                           {"files": files})

    for name in ("bvh", "c3d"):
        monkeypatch.setitem(cli_demos.IMPORTERS, name, reader)
    monkeypatch.setitem(cli_demos.IMPORTERS, "retarget_take", retarget_take)
    monkeypatch.setitem(cli_demos.IMPORTERS, "pace_takes", pace_takes)
    monkeypatch.setitem(cli_demos.IMPORTERS, "parse_mapping_text",
                        lambda text, source="--map": dict(p.split("=") for p in text.split(",")))
    return calls


def test_import_bvh_files_continue_the_ids(fake_importers, tmp_path, capsys):
    files = [tmp_path / "one.bvh", tmp_path / "two.bvh"]
    for path in files:
        path.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", *map(str, files), "--map", "shoulder=RightArm,wrist=RHand",
                 "--units", "cm", "--up", "y", "--thresholds", "6", "12", "--out", str(out),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["actions"] == 4 and report["format"] == "bvh"
    assert [r["action_ids"] for r in report["report"]] == [[0, 1], [2, 3]]
    assert report["report"][0]["segments"] == 2 and report["report"][0]["units"] == "cm"
    reads = [c for c in fake_importers if "read" in c]
    assert reads[0]["mapping"] == {"shoulder": "RightArm", "wrist": "RHand"}
    assert (reads[0]["units"], reads[0]["up"]) == ("cm", "y")
    imports = [c for c in fake_importers if "import" in c]
    assert [c["place"] for c in imports] == ["auto", "auto"] and imports[0]["segment"] is True
    [pace] = [c for c in fake_importers if "pace" in c]  # one pacing for all the files
    assert pace["pace"] == [str(f) for f in files] and tuple(pace["thresholds"]) == (6.0, 12.0)
    assert pace["allow"] is False
    demos = load_demos(out)
    assert demos.action_ids == (0, 1, 2, 3) and demos.meta["source"] == "bvh"
    assert demos.meta["files"] == ["one.bvh", "two.bvh"]


def test_import_maps_per_file_and_a_maps_file(fake_importers, tmp_path, capsys):
    files = [tmp_path / "one.bvh", tmp_path / "two.bvh"]
    for path in files:
        path.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", *map(str, files), "--map", "pelvis=Hips",
                 "--map", "two.bvh=shoulder=RUpperArm,pelvis=Root", "--out", str(out)]) == 0
    reads = [c["mapping"] for c in fake_importers if "read" in c]
    # every file gets the common choice; the named file its own on top (its own wins)
    assert reads == [{"pelvis": "Hips"}, {"pelvis": "Root", "shoulder": "RUpperArm"}]
    maps = tmp_path / "maps.json"
    maps.write_text(json.dumps({"one.bvh": {"wrist": "RHand"}, "*": {"elbow": ["A", "B"]}}))
    fake_importers.clear()
    assert main(["demos", "import", *map(str, files), "--map", str(maps), "--out",
                 str(out)]) == 0
    reads = [c["mapping"] for c in fake_importers if "read" in c]
    assert reads == [{"elbow": ("A", "B"), "wrist": "RHand"}, {"elbow": ("A", "B")}]
    assert main(["demos", "import", *map(str, files), "--map", "three.bvh=wrist=X", "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--map: value 'three.bvh=wrist=X' names file 'three.bvh', " \
        "not one of the files given (one.bvh, two.bvh)" in err


@pytest.mark.parametrize(("args", "message"), [
    (["--place", "standing"], "--place: value 'standing' is not auto, seated or X,Y,Z"),
    (["--place", "0,1"], "--place: value '0,1' is not auto, seated or X,Y,Z"),
    (["--units", "furlong"], "--units: value 'furlong' is not a unit: m, cm, mm, in, cmu"),
])
def test_import_bad_place_or_units_exit_2(fake_importers, tmp_path, capsys, args, message):
    rec = tmp_path / "one.bvh"
    rec.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and not out.exists()


def test_import_place_and_allow_reach_the_importer(fake_importers, tmp_path):
    rec = tmp_path / "one.bvh"
    rec.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), "--place", "0.1,-0.8,0.5", "--units", "0.05",
                 "--allow-below-table", "--out", str(out)]) == 0
    [take] = [c for c in fake_importers if "import" in c]
    assert take["place"] == "fixed"
    assert take["calibration"].shoulder.tolist() == [0.1, -0.8, 0.5]
    assert [c["units"] for c in fake_importers if "read" in c] == ["0.05"]
    assert [c["allow"] for c in fake_importers if "pace" in c] == [True]
    fake_importers.clear()
    assert main(["demos", "import", str(rec), "--place", "seated", "--out", str(out)]) == 0
    [take] = [c for c in fake_importers if "import" in c]
    assert take["place"] == "fixed" and take["calibration"].height_offset == 0.0


def test_import_labels_by_hand_reach_the_right_file(fake_importers, tmp_path, capsys):
    files = [tmp_path / "one.bvh", tmp_path / "two.bvh"]
    for path in files:
        path.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", *map(str, files), "--label", "1=reach:unknown",
                 "--label", "1.0=place:cup_2:0", "--label", "0.0=grasp:bowl", "--out",
                 str(out)]) == 0
    imports = [c for c in fake_importers if "import" in c]
    # the object's usual grasp when none is given (bowl: 2), none (-1) for an unknown target
    assert imports[0]["labels"] == {0: ("grasp", "bowl", 2), 1: ("reach", "unknown", -1)}
    assert imports[1]["labels"] == {0: ("place", "cup_2", 0)}


@pytest.mark.parametrize(("label", "message"), [
    ("x=reach:cup_1", "--label: value 'x=reach:cup_1' is not [F.]S=KIND:TARGET[:GRASP]"),
    ("0=reach", "--label: value '0=reach' is not [F.]S=KIND:TARGET[:GRASP]"),
    ("0=wave:cup_1", "value ('wave', 'cup_1', 1) is not (kind in reach, grasp, place"),
    ("0=reach:unknown:1", "value ('reach', 'unknown', 1) is not"),
    ("3.0=reach:cup_1", "--label: value '3.0=reach:cup_1' names file 3; 1 file(s) given (0..0)"),
])
def test_import_bad_labels_exit_2(fake_importers, tmp_path, capsys, label, message):
    rec = tmp_path / "one.bvh"
    rec.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), "--label", label, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and not out.exists()


def test_import_c3d_without_segmenting_and_a_json_map(fake_importers, tmp_path, capsys):
    rec = tmp_path / "walk.c3d"
    rec.write_bytes(b"\x02P")
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"shoulder": "RSHO", "pelvis": ["LASI", "RASI"]}))
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), "--no-segment", "--map", str(mapping), "--out",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert "walk.c3d: 1 action(s) (ids 0..0)" in printed and "wrote" in printed
    reads = [c for c in fake_importers if "read" in c]
    assert reads[0]["mapping"] == {"shoulder": "RSHO", "pelvis": ("LASI", "RASI")}
    assert [c["segment"] for c in fake_importers if "import" in c] == [False]
    mapping.write_text("{broken")
    assert main(["demos", "import", str(rec), "--map", str(mapping), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 1" in err and "map.json" in err


def test_import_reader_error_is_one_line_and_writes_nothing(fake_importers, tmp_path, capsys,
                                                           monkeypatch):
    from imfo_runtime.cli import demos_import as cli_demos
    from imfo_runtime.errors import InputError

    def broken(path, **_):
        raise InputError(f"bvh '{path}': line 7: field 'CHANNELS' value 'x' is not a count")

    monkeypatch.setitem(cli_demos.IMPORTERS, "bvh", broken)
    rec = tmp_path / "bad.bvh"
    rec.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"imfo: error: bvh '{rec}': line 7: field 'CHANNELS' value 'x' is not a count\n"
    assert not out.exists()


def test_import_missing_module_is_one_line(monkeypatch, tmp_path, capsys):
    from imfo_runtime.cli import demos_import as cli_demos

    monkeypatch.setitem(cli_demos.IMPORTERS, "c3d", "imfo_runtime.demos.no_such_module:read")
    rec = tmp_path / "a.c3d"
    rec.write_bytes(b"x")
    assert main(["demos", "import", str(rec), "--out", str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_module.read is not available" in err


def test_import_that_finds_no_action_exit_2(fake_importers, monkeypatch, tmp_path, capsys):
    from imfo_runtime.cli import demos_import as cli_demos
    from imfo_runtime.demos.schema import DemoSet

    monkeypatch.setitem(cli_demos.IMPORTERS, "pace_takes",
                        lambda takes, **_: _FakeResult(DemoSet((), {}), {"files": [{}]}))
    rec = tmp_path / "still.bvh"
    rec.write_text("HIERARCHY\n")
    assert main(["demos", "import", str(rec), "--out", str(tmp_path / "o.npz")]) == 2
    assert "no action found in 1 bvh file(s)" in capsys.readouterr().err


def test_import_several_recordings_are_paced_together(fake_importers, tmp_path, capsys):
    files = [tmp_path / "one.bvh", tmp_path / "two.bvh"]
    for path in files:
        path.write_text("HIERARCHY\n")
    out = tmp_path / "out.npz"
    assert main(["demos", "import", *map(str, files), "--frames", "40", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "4 actions from 2 bvh file(s)" in printed
    assert "one slow-down for the whole import: x3" in printed
    imports = [c for c in fake_importers if "import" in c]
    assert [c["frames"] for c in imports] == [40, 40]
    assert [c["thresholds"] for c in fake_importers if "pace" in c] == [None]


def test_import_a_written_bvh_end_to_end(tmp_path, capsys):
    from test_segment import continuous_recording

    from imfo_runtime.demos.bvh import write_bvh

    recording, truth = continuous_recording(speedup=4.0)
    path = write_bvh(tmp_path / "session.bvh", shoulder=recording.shoulder,
                     elbow=recording.elbow, wrist=recording.wrist, pelvis=recording.pelvis,
                     left_shoulder=recording.left_shoulder,
                     frame_time=float(recording.times[1] - recording.times[0]))
    out = tmp_path / "imported.npz"
    assert main(["demos", "import", str(path), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "bvh" and report["actions"] == len(truth) == 3
    [entry] = report["report"]
    assert entry["action_ids"] == [0, 1, 2] and entry["imported"] == 3
    demos = load_demos(out)
    assert [(a.kind, a.target) for a in demos] == [("reach", "cup_2"), ("grasp", "cup_2"),
                                                   ("place", "cup_2")]
    assert demos.meta["source"] == "bvh" and demos.meta["files"] == ["session.bvh"]
    assert main(["demos", "info", str(out), "--json"]) == 0  # inside the JACO's limits
    assert json.loads(capsys.readouterr().out)["limits_ok"] is True
    twice = tmp_path / "twice.npz"
    assert main(["demos", "import", str(path), str(path), "--no-segment", "--out",
                 str(twice)]) == 0
    printed = capsys.readouterr().out
    assert "session.bvh: 1 action(s) (ids 0..0)" in printed
    assert "session.bvh: 1 action(s) (ids 1..1)" in printed
    assert load_demos(twice).action_ids == (0, 1)


def test_files_imported_together_share_one_slow_down(tmp_path, capsys):
    from test_segment import continuous_recording

    from imfo_runtime.demos.bvh import write_bvh

    paths = []
    for name, speedup in (("fast", 4.0), ("slow", 2.0)):
        recording, _ = continuous_recording(speedup=speedup)
        paths.append(write_bvh(tmp_path / f"{name}.bvh", shoulder=recording.shoulder,
                               elbow=recording.elbow, wrist=recording.wrist,
                               pelvis=recording.pelvis, left_shoulder=recording.left_shoulder,
                               frame_time=float(recording.times[1] - recording.times[0])))
    out = tmp_path / "both.npz"
    assert main(["demos", "import", *map(str, paths), "--out", str(out), "--json"]) == 0
    fast, slow = json.loads(capsys.readouterr().out)["report"]
    assert fast["time_scale"] == slow["time_scale"] > 1.0
    demos = load_demos(out)
    durations = {i: a.duration for i, a in zip(demos.action_ids, demos, strict=True)}
    # the person's own speeds survive: every fast movement stays shorter than its slow twin,
    # by the person's own ratio (one factor for all)
    human = [seg["duration"] for seg in fast["segments"] + slow["segments"]]
    for i in range(3):
        assert durations[i] < durations[i + 3]
        assert durations[i] / durations[i + 3] == pytest.approx(human[i] / human[i + 3])
    # labels from the person's time (1.3-1.5 s and 2.6-3.0 s): tertiles of six, in order
    rank = {"high": 0, "normal": 1, "low": 2}
    by_time = sorted(zip(human, (a.speed for a in demos), strict=True))
    assert [speed for _, speed in by_time] == ["high", "high", "normal", "normal", "low", "low"]
    assert all(rank[demos[i].speed] < rank[demos[i + 3].speed] for i in range(3))
    assert demos.meta["human_thresholds"]["high_below"] < 2.0


def test_generate_with_a_teacher_and_triplets_and_info_shows_them(tmp_path, capsys):
    out = tmp_path / "taught.npz"
    assert main(["demos", "generate", "--seed", "3", "--per-speed", "1", "--teacher",
                 "grip_offset", "--triplets", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "teacher grip_offset, 1 spatial actions x 3 speeds" in printed
    demos = load_demos(out)
    assert demos.meta["teacher"] == "grip_offset"
    assert demos.meta["spatial_groups"] == [[0, 1, 2]]
    assert main(["demos", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["teacher"] == "grip_offset" and info["robot_rows"] == "demonstrated"
    low, high = info["departure_rms_mm"]["range"]
    assert 15.0 < low <= info["departure_rms_mm"]["set"] <= high < 60.0
    assert main(["demos", "info", str(out)]) == 0
    table = capsys.readouterr().out
    assert (f"teacher: grip_offset; robot grip path from plain retargeting: "
            f"{info['departure_rms_mm']['set']:.1f} mm RMS") in table


def test_info_of_a_default_file_says_retarget_and_about_0_mm(demos_file, capsys):
    assert main(["demos", "info", str(demos_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["teacher"] == "retarget" and info["departure_rms_mm"]["set"] < 0.2
    assert info["robot_rows"] == "demonstrated" and info["retargeted_actions"] == []


def test_info_says_when_robot_rows_were_retargeted(demos_file, tmp_path, capsys):
    from imfo_runtime.demos import DemoSet, save_demos

    demos = load_demos(demos_file)
    out = save_demos(DemoSet(demos.actions, {**dict(demos.meta), "retargeted": [0, 1]}),
                     tmp_path / "imported.npz")
    assert main(["demos", "info", str(out)]) == 0
    assert ("robot rows: 2 of 30 action(s) retargeted from a human-only recording"
            in capsys.readouterr().out)
    assert main(["demos", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["robot_rows"] == "mixed" and info["retargeted_actions"] == [0, 1]


def test_unknown_teacher_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "never.npz"
    assert main(["demos", "generate", "--teacher", "mimic", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--teacher: value 'mimic' is not one of retarget," in err[0]
    assert not out.exists()


def test_cli_teacher_names_are_the_generators():
    from imfo_runtime.cli.demos import TEACHER_NAMES
    from imfo_runtime.demos.teachers import TEACHERS

    assert TEACHER_NAMES == TEACHERS


def test_merge_and_split_keep_spatial_groups_and_one_teacher(tmp_path, capsys):
    from imfo_runtime.demos import generate_demos, save_demos
    from imfo_runtime.demos.schema import DemoSet

    trip = generate_demos(seed=4, per_speed=2, frames=20, triplets=True)  # groups [0,2,4] [1,3,5]
    plain = generate_demos(seed=5, per_speed=1, frames=20)
    first = save_demos(trip, tmp_path / "trip.npz")
    second = save_demos(plain, tmp_path / "plain.npz")
    merged = tmp_path / "merged.npz"
    assert main(["demos", "merge", str(second), str(first), "--out", str(merged)]) == 0
    assert load_demos(merged).meta["spatial_groups"] == [[3, 5, 7], [4, 6, 8]]
    train, test = tmp_path / "train.npz", tmp_path / "test.npz"
    assert main(["demos", "split", str(first), "--holdout", "4", "--train", str(train),
                 "--test", str(test)]) == 0
    assert load_demos(train).meta["spatial_groups"] == [[0, 2], [1, 3, 5]]
    assert load_demos(test).meta["spatial_groups"] == []
    taught = save_demos(DemoSet(plain.actions, {**dict(plain.meta), "teacher": "trailing"}),
                        tmp_path / "taught.npz")
    capsys.readouterr()
    assert main(["demos", "merge", str(second), str(taught), "--out", str(merged)]) == 2
    assert "field 'teacher' value 'trailing' differs from 'retarget'" in capsys.readouterr().err
