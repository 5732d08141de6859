"""The ping-pong floor of ``bench/zenoh_floor.py`` and the floor comparison of ``bench/runtime.py``.

The floor runs real pong/ping processes on loopback for about a second; the comparison is checked
on a hand-made report."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from imfo_runtime.errors import InputError

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load(name: str) -> ModuleType:
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ping_pong_floor_measures_round_trips() -> None:
    floor = _load("zenoh_floor")
    rows = floor.ping_pong([(64, 0.0, 300), (1024, 0.01, 40)], warmup_s=0.2, timeout_s=60)
    assert [(row["payload_bytes"], row["paced_hz"], row["samples"]) for row in rows] == [
        (64, 0.0, 300), (1024, 100.0, 40)]
    for row in rows:
        assert 0 < row["min_ms"] <= row["p50_ms"] <= row["p99_ms"] <= row["max_ms"]
        assert row["p99_ms"] < 100.0


def test_floor_cli_prints_json() -> None:
    out = subprocess.run([sys.executable, str(BENCH / "zenoh_floor.py"), "--sizes", "64",
                          "--seconds", "0.3"], capture_output=True, text=True, timeout=60,
                         check=True).stdout
    report = json.loads(out[:out.index("\n}\n") + 2])
    assert report["bench"] == "zenoh_floor"
    assert {"load_avg_1min_start", "load_avg_1min_end"} <= report.keys()
    assert [(row["payload_bytes"], row["paced_hz"], row["samples"]) for row in report["cases"]] == [
        (64, 0.0, 2000), (64, 100.0, 30)]
    for row in report["cases"]:
        assert {"min_ms", "p50_ms", "p99_ms", "max_ms", "period_s"} <= row.keys()
        assert 0 < row["p50_ms"] < 100.0
    assert "64 B back-to-back" in out and "64 B 100 Hz" in out


@pytest.mark.parametrize("case", [(0, 0.0, 10), (64, -0.01, 10), (64, 0.0, 0)])
def test_bad_case_is_an_input_error(case: tuple[int, float, int]) -> None:
    floor = _load("zenoh_floor")
    with pytest.raises(InputError, match="allowed bytes >= 1"):
        floor.ping_pong([case])


def test_versus_floor_and_targets() -> None:
    runtime = _load("runtime")

    def row(p50: float, p99: float, size: int = 1200, hz: float = 100.0) -> dict:
        return {"payload_bytes": size, "paced_hz": hz, "p50_ms": p50, "p99_ms": p99}

    report = {
        "runtime": {"p50_ms": 0.6, "p99_ms": 3.0, "lost": 0},
        "raw_zenoh": {"p50_ms": 0.5, "p99_ms": 1.5, "lost": 0},
        "floor_under_load": row(0.3, 2.0),
        "floor": [row(0.1, 0.5, hz=0.0), row(0.2, 1.0), row(0.05, 0.2, size=64, hz=0.0)],
        "ratio_p50": 1.2, "p99_minus_raw_ms": 1.5,
    }
    versus = runtime.versus_floor(report)
    assert versus["runtime_vs_alone_back_to_back"] == {"ratio_p50": 6.0, "p99_minus_ms": 2.5}
    assert versus["raw_zenoh_vs_alone_paced"] == {"ratio_p50": 2.5, "p99_minus_ms": 0.5}
    assert versus["runtime_vs_under_load_paced"] == {"ratio_p50": 2.0, "p99_minus_ms": 1.0}
    assert len(versus) == 6
    assert runtime.targets_met(report) == {"ratio_p50": True, "p99_minus_raw_ms": False,
                                           "lost": True}
