"""The workbench's model files: which are in the output folder, what each was trained on, and
which one is current.

A model file's header (the JSON member of its ``.npz``, see
:mod:`imfo_runtime.learning.serialization`) says how it was trained; reading it alone costs a
millisecond, so a picker can describe every file without loading any. The notebooks share one
*current model*: ``current_model.json`` in the output folder names it, written atomically by
whoever trains or loads one, read by every notebook's header.

When a model was trained is not in its file (the same seed gives the same bytes): the workbench
keeps it in ``trainings.json`` beside the files (`record_training`, written atomically when a
notebook saves what it trained), keyed by file name and checked against the file's sha256, so a
file overwritten elsewhere is not given another file's time. A file the registry does not vouch
for is described by its modification time, worded "saved", never "trained".
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from imfo_runtime.atomic import atomic_write_text
from imfo_runtime.errors import InputError

__all__ = ["CURRENT_FILE", "TRAININGS_FILE", "ModelCard", "current_model", "model_card",
           "model_file_name", "model_files", "record_training", "set_current_model",
           "training_time"]

CURRENT_FILE = "current_model.json"
TRAININGS_FILE = "trainings.json"
# The header member and format save_model writes (imfo_runtime.learning.model); named here so
# that describing a file does not import JAX.
_HEADER_MEMBER = "__header__"
_MODEL_FORMAT = "imfo-model"


class ModelCard(NamedTuple):
    """What a model file says about itself, for a header line.

    Attributes:
        path: the file.
        trained_at: when its training ended (seconds since the epoch) where the workbench
            recorded it (`record_training`), else the file's modification time.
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
    recorded: bool = False

    def line(self) -> str:
        """The header line: ``model: <file>, trained <when>, on <demos>, <steps>, teacher <t>``
        (``saved <when> (file time)`` for a file whose training time was not recorded here)."""
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(self.trained_at))
        stamp = f"trained {when}" if self.recorded else f"saved {when} (file time)"
        kept = f" sha256 {self.fingerprint}" if self.fingerprint else ""
        return (f"model: {self.path.name}, {stamp}, on {self.demos}{kept}, {self.steps}, "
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
    recorded = training_time(target)
    return ModelCard(path=target, trained_at=float(stamp if recorded is None else recorded),
                     demos=demos,
                     steps=f"{report.get('trainer', '?')}, {report.get('num_steps', '?')} steps",
                     teacher=str(report.get("teacher", "retarget")),
                     fingerprint=str(training.get("fingerprint", ""))[:12],
                     recorded=recorded is not None)


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _trainings(folder: Path) -> dict[str, Any]:
    try:
        entries = json.loads((folder / TRAININGS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return entries if isinstance(entries, dict) else {}


def record_training(path: str | os.PathLike[str], *, trained_at: float) -> Path:
    """Record when the model saved at ``path`` was trained, in ``trainings.json`` beside it.

    Args:
        path: the model file just written.
        trained_at: when its training ended (seconds since the epoch).

    Returns:
        The registry file written (atomically; other files' entries kept).
    """
    target = Path(path)
    entries = _trainings(target.parent)
    entries[target.name] = {"trained_at": float(trained_at), "sha256": _file_sha256(target)}
    return atomic_write_text(target.parent / TRAININGS_FILE,
                             json.dumps(entries, indent=1, sort_keys=True) + "\n")


def training_time(path: str | os.PathLike[str]) -> float | None:
    """When the model file at ``path`` was trained, as recorded beside it; None when no entry
    vouches for these bytes (not recorded, or the file was rewritten since)."""
    target = Path(path)
    entry = _trainings(target.parent).get(target.name)
    if not isinstance(entry, dict) or not isinstance(entry.get("trained_at"), int | float):
        return None
    try:
        same = entry.get("sha256") == _file_sha256(target)
    except OSError:
        return None
    return float(entry["trained_at"]) if same else None


def model_file_name(*, trainer: str, steps: int, seed: int,
                    stopped_at: int | None = None) -> str:
    """The file name a workbench training saves to: what was trained, in words.

    Args:
        trainer: the trainer (sparse, exact, algorithm1).
        steps: the steps the training was asked for.
        seed: the training seed.
        stopped_at: the steps reported when a Stop ended the fit (None: it ran to the end).
            A stopped model gets a name of its own, so that it never replaces the finished
            model of the same settings.

    Returns:
        e.g. ``model_sparse_300steps_seed0.npz``, ``model_sparse_300steps_seed0_stopped75.npz``.
    """
    stopped = "" if stopped_at is None else f"_stopped{int(stopped_at)}"
    return f"model_{trainer}_{int(steps)}steps_seed{int(seed)}{stopped}.npz"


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
