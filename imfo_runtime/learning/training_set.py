"""What a model was trained on: the demonstrations themselves, their fingerprint and their path.

A model file keeps its training set (schema 3, :func:`~imfo_runtime.learning.model.save_model`),
so the commands that need it (``imfo evaluate``, ``imfo reproduce`` with a baseline, ``imfo
scenario``) take it from the model, and a file given in its place is checked by fingerprint
(:func:`~imfo_runtime.demos.fingerprint.demos_fingerprint`: the values at 1e-9, the labels and
the meta that matters). The demonstrations kept are the ones the model learned from: on the
fingerprint's grid, as :func:`~imfo_runtime.learning.model.train_imfo` rounds its inputs.
"""

from __future__ import annotations

from typing import NamedTuple

from imfo_runtime.demos.fingerprint import demos_fingerprint, quantise_demos
from imfo_runtime.demos.schema import DemoSet
from imfo_runtime.errors import InputError

__all__ = [
    "TrainingSet",
    "check_training_set",
    "training_set_of",
]


class TrainingSet(NamedTuple):
    """A model's record of its training demonstrations.

    Attributes:
        fingerprint: :func:`~imfo_runtime.demos.fingerprint.demos_fingerprint` of ``demos``.
        path: the file they were read from, as it was given to ``imfo train`` (None when the
            set was made in memory).
        demos: the demonstrations, on the fingerprint's grid.
    """

    fingerprint: str
    path: str | None
    demos: DemoSet


def training_set_of(demos: DemoSet, *, path: str | None = None) -> TrainingSet:
    """The record of training on ``demos``: the set rounded onto the grid, and its fingerprint.

    Args:
        demos: the training demonstrations.
        path: where they were read from (kept for the record; None: made in memory).

    Returns:
        The :class:`TrainingSet`.
    """
    rounded = quantise_demos(demos)
    return TrainingSet(demos_fingerprint(rounded), None if path is None else str(path), rounded)


def check_training_set(record: TrainingSet, demos: DemoSet, *, source: str,
                       field: str = "--train-demos") -> None:
    """Refuse ``demos`` unless their fingerprint is the record's.

    Args:
        record: the model's :class:`TrainingSet`.
        demos: the demonstrations given as the training set.
        source: where they came from (named in the error).
        field: the argument that gave them (named in the error).

    Raises:
        InputError: one line naming the file and both fingerprints.
    """
    given = demos_fingerprint(demos)
    if given != record.fingerprint:
        trained = f" (trained on '{record.path}')" if record.path else ""
        raise InputError(f"{field}: {source} is not the model's training set: its "
                         f"demonstrations' sha256 is {given}, the model's record is "
                         f"{record.fingerprint}{trained}; leave {field} out to use the set "
                         "the model keeps")
