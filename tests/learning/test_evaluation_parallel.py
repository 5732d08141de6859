"""Threads in an evaluation: the figures do not depend on the worker count; bad counts refused."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from imfo_runtime.cli import main
from imfo_runtime.errors import InputError
from imfo_runtime.learning.evaluation import build_heldout_sets, evaluate_generalisation
from imfo_runtime.learning.evaluation.parallel import MAX_WORKERS, map_in_threads, resolve_workers
from imfo_runtime.learning.evaluation.table_one import evaluate_model


def _figures(record: dict) -> dict:
    return {key: value for key, value in record.items() if key != "details"}


def test_table_one_is_the_same_with_one_or_two_threads(small_imfo_model):
    pairs = (("reach", "cup_1"), ("place", "bowl"))
    alone = evaluate_model(small_imfo_model, seed=3, M=3, pairs=pairs, workers=1)
    side_by_side = evaluate_model(small_imfo_model, seed=3, M=3, pairs=pairs, workers=2)
    assert _figures(alone) == _figures(side_by_side)
    assert alone["E_EF"]["L"]["mean"] > 0 and alone["E_EF"]["L"]["std"] > 0  # not vacuous


def test_generalisation_rows_are_the_same_with_one_or_two_threads(small_imfo_model,
                                                                  learning_demos):
    sets = build_heldout_sets(seed=4, pairs=(("reach", "cup_2"),), displacements=(0.1,),
                              durations=(6.0,), directions=2)
    runs = [evaluate_generalisation(small_imfo_model, list(sets.cases),
                                    train_demos=learning_demos, methods=("warp", "replay"),
                                    workers=workers)
            for workers in (1, 2)]
    assert runs[0]["rows"] == runs[1]["rows"] and runs[0]["latent"] == runs[1]["latent"]
    assert any(row["path_rms_mm"] is not None for row in runs[0]["rows"])


def test_map_in_threads_keeps_order_uses_threads_and_raises_the_first_error():
    seen: set[str] = set()

    def square(value: int) -> int:
        seen.add(threading.current_thread().name)
        return value * value

    with map_in_threads(2) as mapper:
        assert mapper(square, list(range(50))) == [v * v for v in range(50)]
    assert any(name.startswith("imfo-eval") for name in seen)
    with map_in_threads(1) as mapper:
        assert mapper(square, [3]) == [9]

    def fail(value: int) -> int:
        raise InputError(f"item {value}")

    with pytest.raises(InputError, match="item 0"), map_in_threads(2) as mapper:
        mapper(fail, [0, 1])


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_worker_counts_are_refused(bad):
    with pytest.raises(InputError, match=r"workers: value .* is not an integer >= 1"):
        resolve_workers(bad)


def test_default_worker_count_is_bounded():
    assert 1 <= resolve_workers(None) <= MAX_WORKERS
    assert resolve_workers(3) == 3


def test_cli_workers_zero_exits_2_with_one_line(small_imfo_model_path, capsys):
    status = main(["evaluate", "--model", str(small_imfo_model_path), "--seed", "1",
                   "--workers", "0"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "--workers: value 0 is not an integer >= 1" in err


def test_projection_memo_is_safe_from_two_threads(small_imfo_model, learning_demos):
    import dataclasses

    model = dataclasses.replace(small_imfo_model)
    inputs = [learning_demos[i].has for i in (0, 1, 0, 1, 2, 0)]
    alone = [model.project_human(has) for has in inputs]
    fresh = dataclasses.replace(small_imfo_model)
    with map_in_threads(2) as mapper:
        threaded = mapper(fresh.project_human, inputs)
    for a, b in zip(alone, threaded, strict=True):
        np.testing.assert_array_equal(a, b)
