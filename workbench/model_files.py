"""The workbench's model files: which are in the output folder, what each was trained on, and
which one is current.

A model file's header (the JSON member of its ``.npz``, see
:mod:`imfo_runtime.learning.serialization`) says how it was trained; reading it alone costs a
millisecond, so a picker can describe every file without loading any. The notebooks share one
*current model*: ``current_model.json`` in the output folder names it, written atomically by
whoever trains or loads one, read by every notebook's header.
"""

from __future__ import annotations

import json
import os
import time
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from imfo_runtime.atomic import atomic_write_text
from imfo_runtime.errors import InputError

__all__ = ["CURRENT_FILE", "ModelCard", "current_model", "model_card", "model_file_name",
           "model_files", "set_current_model"]

CURRENT_FILE = "current_model.json"
# The header member and format save_model writes (imfo_runtime.learning.model); named here so
# that describing a file does not import JAX.
_HEADER_MEMBER = "__header__"
_MODEL_FORMAT = "imfo-model"


class ModelCard(NamedTuple):
    """What a model file says about itself, for a header line.

    Attributes:
        path: the file.
        trained_at: when it was written (its modification time, seconds since the epoch:
            the workbench saves a model the moment its training ends).
        demos: the training set: its file name (or ``memory``) and number of actions.
        steps: the trainer and its steps (e.g. ``sparse, 300 steps``).
        teacher: the demonstrations' teacher (``retarget`` unless they name another).
        fingerprint: the first 12 hex digits of the training set's sha256 ('' in schema-2 files).
    """

    path: Path
    trained_at: float
    demos: str
    steps: str
    teacher: str
    fingerprint: str

    def line(self) -> str:
        """The header line: ``model: <file>, trained <when>, on <demos>, <steps>, teacher <t>``."""
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(self.trained_at))
        kept = f" sha256 {self.fingerprint}" if self.fingerprint else ""
        return (f"model: {self.path.name}, trained {when}, on {self.demos}{kept}, {self.steps}, "
                f"teacher {self.teacher}")


def model_card(path: str | os.PathLike[str]) -> ModelCard:
    """Describe the model file at ``path`` from its header only.

    Args:
        path: a file written by ``save_model``.

    Returns:
        Its :class:`ModelCard`.

    Raises:
        InputError: not a readable model file (one line naming it and why).
    """
    target = Path(path)
    try:
        with np.load(target, allow_pickle=False) as archive:
            header = json.loads(archive[_HEADER_MEMBER].tobytes().decode("utf-8"))
        stamp = target.stat().st_mtime
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise InputError(f"model file '{target}': not a readable model file "
                         f"({type(exc).__name__})") from None
    if not isinstance(header, dict) or header.get("format") != _MODEL_FORMAT:
        raise InputError(f"model file '{target}': format is not {_MODEL_FORMAT!r}")
    meta: dict[str, Any] = header.get("meta") or {}
    report: dict[str, Any] = meta.get("report") or {}
    training: dict[str, Any] = meta.get("training") or {}
    source = training.get("path")
    actions = report.get("actions")
    demos = (Path(source).name if source else "demos in memory") + (
        f" ({actions} actions)" if actions is not None else "")
    return ModelCard(path=target, trained_at=float(stamp), demos=demos,
                     steps=f"{report.get('trainer', '?')}, {report.get('num_steps', '?')} steps",
                     teacher=str(report.get("teacher", "retarget")),
                     fingerprint=str(training.get("fingerprint", ""))[:12])


def model_file_name(*, trainer: str, steps: int, seed: int) -> str:
    """The file name a workbench training saves to: what was trained, in words.

    Args:
        trainer: the trainer (sparse, exact, algorithm1).
        steps: the fit's steps done (fewer than asked after a Stop).
        seed: the training seed.

    Returns:
        e.g. ``model_sparse_300steps_seed0.npz``.
    """
    return f"model_{trainer}_{int(steps)}steps_seed{int(seed)}.npz"


def model_files(folder: str | os.PathLike[str]) -> list[Path]:
    """The model files in ``folder`` (not its subfolders), newest first.

    Args:
        folder: the workbench's output folder (missing: no files).

    Returns:
        Every ``*.npz`` whose header is a model's; other archives (demonstrations) are left out.
    """
    root = Path(folder)
    if not root.is_dir():
        return []
    found = []
    for candidate in root.glob("*.npz"):
        try:
            found.append(model_card(candidate))
        except InputError:
            continue
    return [card.path for card in sorted(found, key=lambda c: (-c.trained_at, c.path.name))]


def current_model(folder: str | os.PathLike[str]) -> Path | None:
    """The current model: the file ``current_model.json`` names while it exists, else the
    newest model file in ``folder``, else None."""
    root = Path(folder)
    try:
        named = json.loads((root / CURRENT_FILE).read_text(encoding="utf-8")).get("path")
    except (OSError, ValueError, AttributeError):
        named = None
    if isinstance(named, str) and (root / named).is_file():
        return root / named
    files = model_files(root)
    return files[0] if files else None


def set_current_model(folder: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Make ``path`` the current model for every notebook (atomic write of the pointer).

    Args:
        folder: the output folder.
        path: a model file inside it (kept relative, so the folder can move).

    Returns:
        The pointer file written.

    Raises:
        InputError: ``path`` is not inside ``folder``.
    """
    root = Path(folder).resolve()
    target = Path(path).resolve()
    if target.parent != root:
        raise InputError(f"model file '{path}': not in the output folder '{folder}'; "
                         "the current model must be one of its files")
    return atomic_write_text(root / CURRENT_FILE, json.dumps({"path": target.name}) + "\n")
