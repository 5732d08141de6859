"""``bench/extrapolation.py`` (issue 23's decomposition of the default's error at new durations):
its refusal of an unknown teacher. The run itself trains a model per teacher: it lives in
`make bench`."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench"


def test_an_unknown_teacher_is_refused_with_exit_2(capsys) -> None:
    spec = importlib.util.spec_from_file_location("_bench_extrapolation", BENCH / "extrapolation.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--teachers", "retarget", "sloppy"]) == 2
    assert "--teachers value 'sloppy' is not one of" in capsys.readouterr().err
