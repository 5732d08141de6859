"""`imfo demos generate --seed S` is byte-identical across runs, and round-off cannot show in it
(issue 28, point 5): the values are stored on the 1e-9 grid of ``demos/fingerprint.py``."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from imfo_runtime.cli import main
from imfo_runtime.demos import (
    DEMO_DECIMALS,
    Action,
    demos_fingerprint,
    generate_demos,
    load_demos,
    quantise_demos,
    quantise_values,
)

SHIPPED = Path(__file__).resolve().parents[2] / "data" / "demos.npz"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_generate_twice_gives_identical_bytes_and_the_shipped_file(tmp_path, capsys):
    paths = [tmp_path / "a.npz", tmp_path / "b.npz"]
    for path in paths:
        assert main(["demos", "generate", "--seed", "0", "--out", str(path)]) == 0
    capsys.readouterr()
    assert _sha(paths[0]) == _sha(paths[1])
    assert _sha(paths[0]) == _sha(SHIPPED)  # data/README.md: same seed, same file
    assert main(["demos", "generate", "--seed", "1", "--out", str(tmp_path / "c.npz")]) == 0
    assert _sha(tmp_path / "c.npz") != _sha(paths[0])


def test_generated_values_sit_on_the_grid():
    demos = load_demos(SHIPPED)
    for matrix in (demos.has_matrix(), demos.ras_matrix()):
        assert np.array_equal(quantise_values(matrix), matrix)
        # not trivially: the values keep all nine decimals, not fewer
        assert not np.array_equal(np.round(matrix, DEMO_DECIMALS - 1), matrix)


def test_rounding_is_the_same_for_values_equal_to_round_off():
    rng = np.random.default_rng(0)
    values = quantise_values(rng.uniform(-3.0, 3.0, 20_000))
    noisy = values + rng.uniform(-3e-15, 3e-15, values.shape)  # the machines' largest difference
    assert np.count_nonzero(noisy != values) > 10_000
    assert quantise_values(noisy).tobytes() == values.tobytes()
    # a tiny negative and a tiny positive value round to the same bytes (no -0.0)
    assert quantise_values(np.array([-1e-15])).tobytes() == quantise_values(np.array([1e-15])).tobytes()
    # a difference at the grid's own size does show
    assert quantise_values(values + 1e-9).tobytes() != values.tobytes()


def test_fingerprint_covers_values_labels_and_the_meta_that_matters():
    demos = generate_demos(seed=0, per_speed=1, frames=20)
    base = demos_fingerprint(demos)
    assert demos_fingerprint(quantise_demos(demos)) == base
    first = demos.actions[0]

    def with_first(action: Action):
        return demos.replace_actions([action, *demos.actions[1:]])

    has = np.array(first.has)
    has[5, 7] += 4e-16
    assert demos_fingerprint(with_first(Action(has, first.ras, first.kind, first.target,
                                               first.speed, first.action_id))) == base
    has[5, 7] += 2e-9
    assert demos_fingerprint(with_first(Action(has, first.ras, first.kind, first.target,
                                               first.speed, first.action_id))) != base
    relabelled = with_first(first.with_speed("low" if first.speed != "low" else "high"))
    assert demos_fingerprint(relabelled) != base
    assert demos_fingerprint(demos.replace_actions(demos.actions, teacher="trailing")) != base
    # no teacher key means the default one
    assert demos_fingerprint(demos.replace_actions(demos.actions, teacher="retarget")) == base
    # where a set came from is not what it holds
    assert demos_fingerprint(demos.replace_actions(demos.actions, source="csv", seed=9)) == base
    assert demos_fingerprint(demos.replace_actions(demos.actions[::-1])) != base


@pytest.mark.parametrize("shift", [-2.5e-15, 2.5e-15])
def test_a_set_off_the_grid_by_round_off_has_the_generators_fingerprint(shift):
    demos = generate_demos(seed=0, per_speed=1, frames=20)

    def moved(values: np.ndarray, columns: int) -> np.ndarray:
        out = np.array(values)
        out[:, :columns] += shift  # positions and joint angles; grasp ids and times stay
        return out

    off = demos.replace_actions(Action(moved(a.has, 9), moved(a.ras, 6), a.kind, a.target,
                                       a.speed, a.action_id) for a in demos)
    assert any(not np.array_equal(a.has, b.has) for a, b in zip(off, demos, strict=True))
    assert demos_fingerprint(off) == demos_fingerprint(demos)


def test_info_prints_the_fingerprint(capsys):
    import json

    assert main(["demos", "info", str(SHIPPED), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)["fingerprint"]
    assert printed == demos_fingerprint(load_demos(SHIPPED))
    assert main(["demos", "info", str(SHIPPED)]) == 0
    assert f"sha256 (content at 1e-9; what a model trained on it records): {printed}" in \
        capsys.readouterr().out
