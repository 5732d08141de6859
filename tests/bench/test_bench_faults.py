"""``bench/faults.py --quick``: the fault corpus against a single-process runtime, its JSON
report and table (issue 26). Timing verdicts (gaps, lateness, late steps) are the bench's to
print (a loaded machine moves them); what is asserted here is counted: every malformed payload
answered, replays put without disturbing a task, each fault run, the report written whole."""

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
    assert [row["target"] for row in report["faults"]] == ["single"] * 5
    assert set(rows) == {"none", "malformed", "burst", "replay", "slow_reader"}
    assert rows["none"]["tried"] == 0 and rows["none"]["pause_s"] == 1.0
    assert rows["malformed"]["answered"] == rows["malformed"]["tried"] == 8
    assert rows["burst"]["tried"] == 2000 and rows["burst"]["late_steps"] is not None
    assert rows["replay"]["tried"] == 100 and rows["replay"]["survived"]
    # the slow reader's verdict is timing (the bench prints it); that it ran is counted
    # ... over a window that runs past the pause into the reader's resumption (2.5 s, not 1)
    assert rows["slow_reader"]["pause_s"] == 1.0 and rows["slow_reader"]["states"] >= 150
    assert 0.0 <= rows["slow_reader"]["max_gap_at_s"] <= rows["slow_reader"]["states"] / 50
    assert rows["slow_reader"]["gaps_over_limit"] >= 0
    assert rows["slow_reader"]["late_steps"] >= 0 and rows["slow_reader"]["lost"] >= 0
    faults = [row for name, row in rows.items() if name != "none"]
    assert report["tried"] == 4 and report["survived"] == sum(r["survived"] for r in faults)
    lines = done.stdout.strip().splitlines()
    assert lines[-1].startswith(f"{report['survived']} of 4 faults survived")
    assert lines[-7].split()[:2] == ["target", "fault"]


def test_an_unknown_target_is_one_line_and_exit_2():
    done = _run("--targets", "single,moon")
    assert done.returncode == 2
    assert done.stderr.strip() == ("bench/faults.py: --targets 'moon': give some of "
                                   "single,split,fleet")
