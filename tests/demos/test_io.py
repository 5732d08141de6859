"""Demo files: npz round trip, byte determinism, refusal of bad files, atomic writes, CSV import."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from imfo_runtime.demos import io as demos_io
from imfo_runtime.demos.io import (
    CSV_COLUMNS,
    export_csv_action,
    import_csv_action,
    import_csv_actions,
    load_demos,
    save_demos,
)
from imfo_runtime.demos.labels import override_speed
from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.errors import InputError


@pytest.fixture
def small_set(action_factory) -> DemoSet:
    actions = (action_factory(action_id=0, duration=5.0, speed="high", frames=5),
               action_factory(action_id=3, duration=15.0, speed="low", kind="place",
                              target="bowl", grasp=2, frames=7))
    return override_speed(DemoSet(actions, {"seed": 11, "source": "test"}), 3, "normal")


def _rewrite_member(src, dst, name, array) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename == f"{name}.npy":
                with zout.open(item.filename, "w") as fh:
                    np.lib.format.write_array(fh, array, allow_pickle=False)
            else:
                zout.writestr(item, zin.read(item.filename))


def test_round_trip(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    loaded = load_demos(path)
    assert loaded.action_ids == (0, 3)
    for a, b in zip(small_set, loaded, strict=True):
        np.testing.assert_array_equal(a.has, b.has)
        np.testing.assert_array_equal(a.ras, b.ras)
        assert (a.kind, a.target, a.speed) == (b.kind, b.target, b.speed)
    assert dict(loaded.meta) == dict(small_set.meta)
    assert dict(loaded.meta["overrides"]) == {"3": "normal"}


def test_plain_numpy_reads_it_without_pickle(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    with np.load(path, allow_pickle=False) as archive:
        assert set(archive.files) == {"meta", "has", "ras", "frames", "action_id", "kind",
                                      "target", "speed"}
        assert archive["meta"].dtype == np.uint8
        meta = json.loads(bytes(archive["meta"]).decode())
        assert meta["schema_version"] == 1
        assert archive["has"].shape == (12, 11)
        assert list(archive["frames"]) == [5, 7]


def test_same_set_same_bytes(tmp_path, small_set):
    first = save_demos(small_set, tmp_path / "a.npz").read_bytes()
    second = save_demos(small_set, tmp_path / "b.npz").read_bytes()
    assert first == second


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"demos file '.*nope.npz' does not exist"):
        load_demos(tmp_path / "nope.npz")


def test_truncated_file(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    for size in (len(data) // 2, len(data) - 30, 10):
        cut.write_bytes(data[:size])
        with pytest.raises(InputError, match=r"demos file '.*cut.npz': .*(truncated or corrupt)"):
            load_demos(cut)


def test_not_an_archive(tmp_path):
    path = tmp_path / "text.npz"
    path.write_text("t,shoulder_x\n0,1\n")
    with pytest.raises(InputError, match=r"not an .npz archive"):
        load_demos(path)


def test_corrupt_member(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    data = bytearray(path.read_bytes())
    start = data.find(b"has.npy") + 200  # inside the compressed HAS data
    data[start:start + 40] = bytes(40)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"truncated or corrupt"):
        load_demos(bad)


def test_unknown_schema_version_in_file(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    meta = dict(small_set.meta, schema_version=99)
    encoded = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    future = tmp_path / "future.npz"
    _rewrite_member(path, future, "meta", encoded)
    with pytest.raises(InputError, match=r"field 'schema_version' value 99 is not supported"):
        load_demos(future)


def test_missing_entry_and_bad_shapes(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    short = tmp_path / "short.npz"
    _rewrite_member(path, short, "has", np.zeros((11, 11)))
    with pytest.raises(InputError, match=r"entry 'has' has shape \(11, 11\), not \(12, ...\)"):
        load_demos(short)
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp_path / "partial.npz", "w") as zout:
        for item in zin.infolist():
            if item.filename != "speed.npy":
                zout.writestr(item, zin.read(item.filename))
    with pytest.raises(InputError, match=r"entry 'speed' is missing"):
        load_demos(tmp_path / "partial.npz")


def test_invalid_action_in_file_is_named(tmp_path, small_set):
    path = save_demos(small_set, tmp_path / "demos.npz")
    has = small_set.has_matrix().copy()
    has[6, 7] = np.nan  # frame 1 of action 3
    bad = tmp_path / "nan.npz"
    _rewrite_member(path, bad, "has", has)
    with pytest.raises(InputError, match=r"action 3: field 'has' column 7 \(wrist_y\): value nan "
                                         r"at frame 1"):
        load_demos(bad)


def test_failed_save_keeps_the_old_file(tmp_path, small_set, monkeypatch):
    target = save_demos(small_set, tmp_path / "demos.npz")
    before = target.read_bytes()
    calls = {"n": 0}
    real = demos_io._npz_bytes_member

    def failing(archive, name, array):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        real(archive, name, array)

    monkeypatch.setattr(demos_io, "_npz_bytes_member", failing)
    with pytest.raises(OSError, match="disk full"):
        save_demos(small_set.select(speed="high"), target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz"]


def test_csv_round_trip_with_sidecar(tmp_path, action_factory):
    action = action_factory(action_id=7, duration=15.0, speed="low", kind="grasp", target="cup_2",
                            grasp=0)
    path = export_csv_action(action, tmp_path / "rec.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    assert json.loads((tmp_path / "rec.json").read_text())["kind"] == "grasp"
    loaded = import_csv_action(path)
    np.testing.assert_array_equal(loaded.has, action.has)
    np.testing.assert_array_equal(loaded.ras, action.ras)
    assert (loaded.kind, loaded.target, loaded.speed, loaded.action_id) == \
        ("grasp", "cup_2", "low", 7)


def test_csv_arguments_beat_sidecar_and_speed_comes_from_duration(tmp_path, action_factory):
    path = export_csv_action(action_factory(duration=5.0, speed="high"), tmp_path / "a.csv",
                             sidecar=False)
    with pytest.raises(InputError, match=r"field 'kind' is not given"):
        import_csv_action(path)
    loaded = import_csv_action(path, kind="place", target="tray")
    assert (loaded.kind, loaded.target, loaded.speed) == ("place", "tray", "high")
    assert import_csv_action(path, kind="reach", target="bowl", high_below=4.0).speed == "normal"


def test_csv_time_is_shifted_to_zero(tmp_path, action_factory):
    path = export_csv_action(action_factory(duration=10.0), tmp_path / "a.csv")
    lines = path.read_text().splitlines()
    shifted = [lines[0]] + [f"{float(line.split(',')[0]) + 1000.0}," + line.split(",", 1)[1]
                            for line in lines[1:]]
    path.write_text("\n".join(shifted) + "\n")
    loaded = import_csv_action(path)
    assert loaded.times[0] == 0.0
    assert loaded.duration == pytest.approx(10.0)


def test_csv_errors(tmp_path, action_factory):
    path = export_csv_action(action_factory(), tmp_path / "a.csv")
    text = path.read_text()
    (tmp_path / "b.csv").write_text(text.replace("j6", "j7"))
    with pytest.raises(InputError, match=r"csv '.*b.csv': column 'j6' is missing"):
        import_csv_action(tmp_path / "b.csv", kind="reach", target="cup_1")
    lines = text.splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[2], "abc", 1)
    (tmp_path / "c.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"line 4 column 'shoulder_y' value 'abc' is not a number"):
        import_csv_action(tmp_path / "c.csv", kind="reach", target="cup_1")
    (tmp_path / "d.csv").write_text("\n".join(text.splitlines()[:2]) + "\n")
    with pytest.raises(InputError, match=r"field 'has' has 1 frame\(s\); at least 2"):
        import_csv_action(tmp_path / "d.csv", kind="reach", target="cup_1")
    (tmp_path / "e.json").write_text("{not json")
    (tmp_path / "e.csv").write_text(text)
    with pytest.raises(InputError, match=r"sidecar '.*e.json': not valid JSON"):
        import_csv_action(tmp_path / "e.csv")


def test_import_many_records_hand_labels_as_overrides(tmp_path, action_factory):
    fast = export_csv_action(action_factory(duration=5.0, speed="high"), tmp_path / "fast.csv")
    slow = export_csv_action(action_factory(duration=15.0, speed="normal"), tmp_path / "slow.csv")
    demos = import_csv_actions([fast, slow])
    assert demos.action_ids == (0, 1)
    assert [a.speed for a in demos] == ["high", "normal"]
    assert dict(demos.meta["overrides"]) == {"1": "normal"}  # 15 s would be "low"
    assert demos.meta["files"] == ["fast.csv", "slow.csv"]
    with pytest.raises(InputError, match=r"field 'paths' is empty"):
        import_csv_actions([])


# --- CSV robustness: encodings, separators, units, line numbers -------------------------------


def _csv_text(action, sep=",", decimal="."):
    table = np.hstack([action.has[:, 10:11], action.has[:, :9], action.has[:, 9:10],
                       action.ras[:, :6]])
    rows = [sep.join(repr(float(v)).replace(".", decimal) for v in row) for row in table]
    return "\n".join([sep.join(CSV_COLUMNS), *rows]) + "\n"


def test_csv_with_a_byte_order_mark(tmp_path, action_factory):
    action = action_factory()
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + _csv_text(action).encode())
    loaded = import_csv_action(path, kind="reach", target="cup_1")
    np.testing.assert_array_equal(loaded.has, action.has)


@pytest.mark.parametrize(("sep", "decimal"), [(";", "."), (";", ","), ("\t", ",")])
def test_csv_with_semicolons_tabs_and_decimal_commas(tmp_path, action_factory, sep, decimal):
    action = action_factory()
    path = tmp_path / "excel.csv"
    path.write_text(_csv_text(action, sep, decimal))
    loaded = import_csv_action(path, kind="reach", target="cup_1")
    np.testing.assert_allclose(loaded.has, action.has, atol=1e-12)


def test_csv_in_latin1_is_read_with_a_note(tmp_path, action_factory):
    action = action_factory()
    text = "# Aufnahme: Jürgen, Raum Süd\n" + _csv_text(action)
    path = tmp_path / "latin.csv"
    path.write_bytes(text.encode("latin-1"))
    notes: list[str] = []
    loaded = import_csv_action(path, kind="reach", target="cup_1", notes=notes)
    np.testing.assert_array_equal(loaded.has, action.has)
    assert notes == [f"csv '{path}': line 1 is not UTF-8 (byte 0xfc); the file was read as "
                     "Latin-1"]
    demos = import_csv_actions([path], kind="reach", target="cup_1")
    assert demos.meta["notes"] == notes


def test_csv_latin1_bad_value_names_file_and_line(tmp_path, action_factory):
    lines = _csv_text(action_factory()).splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[1], "0.1°", 1)
    path = tmp_path / "deg.csv"
    path.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    with pytest.raises(InputError, match=r"csv '.*deg.csv': line 4 column 'shoulder_x' value "
                                         r"'0.1°' is not a number"):
        import_csv_action(path, kind="reach", target="cup_1")


@pytest.mark.parametrize(("scale", "units"), [(1000.0, "mm"), (100.0, "cm")])
def test_csv_in_mm_or_cm_is_refused_unless_units_are_given(tmp_path, action_factory, scale,
                                                           units):
    action = action_factory()
    has = action.has.copy()
    has[:, :9] *= scale
    path = tmp_path / "big.csv"
    path.write_text(_csv_text(type(action)(has, action.ras, action.kind, action.target,
                                           action.speed)))
    with pytest.raises(InputError, match=rf"csv '.*big.csv': line \d+ column '\w+' value "
                                         rf"[-0-9.]+ is not a position in metres .*looks like "
                                         rf"{units}: convert with --units {units}"):
        import_csv_action(path, kind="reach", target="cup_1")
    notes: list[str] = []
    loaded = import_csv_action(path, kind="reach", target="cup_1", units=units, notes=notes)
    np.testing.assert_allclose(loaded.has, action.has, atol=1e-12)
    assert notes == [f"csv '{path}': positions converted from {units} to m"]
    with pytest.raises(InputError, match=r"field 'units' value 'inch' is not one of m, cm, mm"):
        import_csv_action(path, kind="reach", target="cup_1", units="inch")


def test_csv_with_millisecond_timestamps_is_converted(tmp_path, action_factory):
    action = action_factory(duration=8.0)
    has, ras = action.has.copy(), action.ras.copy()
    has[:, 10] *= 1000.0
    ras[:, 7] *= 1000.0
    path = tmp_path / "ms.csv"
    path.write_text(_csv_text(type(action)(has, ras, "reach", "cup_1", "normal")))
    notes: list[str] = []
    loaded = import_csv_action(path, kind="reach", target="cup_1", notes=notes)
    assert loaded.duration == pytest.approx(8.0) and loaded.speed == "normal"
    assert notes == [f"csv '{path}': column 't' spans 8000 (milliseconds: converted to 8 s)"]


def test_csv_y_up_is_turned_to_z_up(tmp_path, action_factory):
    action = action_factory()
    has = action.has.copy()
    for base in (0, 3, 6):  # z-up -> y-up: (x, y, z) -> (x, z, -y)
        y, z = has[:, base + 1].copy(), has[:, base + 2].copy()
        has[:, base + 1], has[:, base + 2] = z, -y
    path = tmp_path / "yup.csv"
    path.write_text(_csv_text(type(action)(has, action.ras, "reach", "cup_1", "normal")))
    loaded = import_csv_action(path, kind="reach", target="cup_1", up_axis="y")
    np.testing.assert_allclose(loaded.has, action.has, atol=1e-12)
    with pytest.raises(InputError, match=r"field 'up_axis' value 'x' is not one of z, y"):
        import_csv_action(path, kind="reach", target="cup_1", up_axis="x")


def test_csv_validation_errors_name_the_line(tmp_path, action_factory):
    lines = _csv_text(action_factory(frames=6)).splitlines()
    cells = lines[4].split(",")
    cells[0] = "0.5"  # frame 3's timestamp before frame 2's
    lines[4] = ",".join(cells)
    path = tmp_path / "order.csv"
    path.write_text("# comment\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"csv '.*order.csv': line 6: action 0: field 'has' "
                                         r"column 10 \(t\): value 0.5 at frame 3 is not >"):
        import_csv_action(path, kind="reach", target="cup_1")
    lines[4] = ",".join(cells[:-1])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"csv '.*order.csv': line 5 has 16 values, the header 17"):
        import_csv_action(path, kind="reach", target="cup_1")


def test_csv_empty_and_broken_quoting_are_one_line(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_bytes(b"\xef\xbb\xbf\n\n")
    with pytest.raises(InputError, match=r"csv '.*empty.csv': empty file \(line 1: header"):
        import_csv_action(empty, kind="reach", target="cup_1")
    nul = tmp_path / "nul.csv"
    nul.write_bytes(b",".join(c.encode() for c in CSV_COLUMNS) + b"\n0,\x00\n")
    with pytest.raises(InputError, match=r"csv '.*nul.csv': line 2"):
        import_csv_action(nul, kind="reach", target="cup_1")


def test_a_wrist_away_from_the_robot_rows_grip_site_is_noted(action_factory, tmp_path):
    action = action_factory(frames=6)
    has = np.array(action.has)
    has[3, 6:9] += np.array([0.0, 0.12, 0.0])  # one frame's wrist 12 cm off
    moved = type(action)(has, action.ras, action.kind, action.target, action.speed, 0)
    path = export_csv_action(moved, tmp_path / "off.csv")
    notes: list[str] = []
    import_csv_action(path, notes=notes)
    assert len(notes) == 1 and "line 5: field 'wrist' is 120 mm from the JACO's grip site" in \
        notes[0]
    clean: list[str] = []
    import_csv_action(export_csv_action(action, tmp_path / "on.csv"), notes=clean)
    assert clean == []
