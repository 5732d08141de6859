"""``bench/faults.py --quick``: the fault corpus against a single-process runtime, its JSON
report and table (issue 26). Timing verdicts (gaps, lateness) are the bench's to print; what
is asserted here is counted: every malformed payload answered, no state lost to the slow
reader, replays put, the report written whole."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(REPO / "bench" / "faults.py"), *args],
                          capture_output=True, text=True, timeout=240, cwd=REPO)


def test_the_quick_corpus_runs_against_the_single_process_runtime(tmp_path):
    out = tmp_path / "faults.json"
    done = _run("--quick", "--pause", "1", "--json-out", str(out))
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(out.read_text())
    rows = {row["fault"]: row for row in report["faults"]}
    assert [row["target"] for row in report["faults"]] == ["single"] * 4
    assert set(rows) == {"malformed", "burst", "replay", "slow_reader"}
    assert rows["malformed"]["answered"] == rows["malformed"]["tried"] == 8
    assert rows["burst"]["tried"] == 2000 and rows["burst"]["late_steps"] is not None
    assert rows["replay"]["tried"] == 100 and rows["replay"]["survived"]
    assert rows["slow_reader"]["pause_s"] == 1.0 and rows["slow_reader"]["lost"] == 0
    assert rows["slow_reader"]["late_steps"] == 0
    assert report["tried"] == 4 and report["survived"] == sum(r["survived"] for r in rows.values())
    lines = done.stdout.strip().splitlines()
    assert lines[-1] == f"{report['survived']} of 4 faults survived"
    assert lines[-6].split()[:2] == ["target", "fault"]


def test_an_unknown_target_is_one_line_and_exit_2():
    done = _run("--targets", "single,moon")
    assert done.returncode == 2
    assert done.stderr.strip() == ("bench/faults.py: --targets 'moon': give some of "
                                   "single,split,fleet")
