"""Speed shaping by the demonstrations the latent space recognises (beyond paper Sec. 3.3 c).

The paper unfolds the latent trajectory of the time-modulated human action to RAS with INV_Tr,
so the shape at a new duration is whatever the decoder returns between the speed strands. On
bench/speed_baselines.py's data that is worse than replaying the normal-speed trajectory: the
speed-dependent change of shape is small in joint space (0.2-0.4 % of the joint range) and the
2-D GP decoder's own error is as large (0.2-0.4 % on its training actions), more between strands.

Here the latent space does what it is good at, recognition, and the demonstrations give the shape:

1. for each demonstrated speed class c, the human action is time-modulated to that class's mean
   duration, projected into HLS (:meth:`IMFOModel.project_human`) and mapped to RLS with G_T
   (Eq. 1); among the training actions of class c, the one whose robot latent trajectory lies
   nearest (mean distance at equal phase) is the action's demonstration at that speed. Projected
   at the class's duration, the action lands on the strand of its own demonstration at that speed
   (measured: on 27 demonstrations, every class's pick was the same action's own version; the
   projection's start, among the training actions nearest in data space, already decides it
   there, the refinement changed no pick: docs/metrics.md). The
   match is made in RLS, after G_T, so a wrong association or a broken latent space picks wrong
   demonstrations (the sanity checks of docs/metrics.md still fail such a model);
2. the picked demonstrations' robot rows (RAS at equal phase, timestamps included) are blended
   linearly in log-duration between the two that bracket the requested duration
   (:func:`bracketing_weights`, every weight in [0, 1]; quadratic Lagrange weights through three
   speeds, used before, leave [0, 1] between them), and a demonstration exactly at the requested
   duration is returned unchanged.

What it gains and costs, measured, is in docs/metrics.md ("Speed baselines");
``reproduce(..., shaping="decoder")`` keeps the paper's path.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.demos.schema import KINDS
from imfo_runtime.errors import InputError
from imfo_runtime.learning.association import apply_association
from imfo_runtime.learning.reproduction.chord import chord_frame, to_chord
from imfo_runtime.learning.reproduction.timing import time_modulate
from imfo_runtime.learning.trajectory_projection import build_trajectory_bank
from imfo_runtime.robot.human import hand_to_grip

if TYPE_CHECKING:
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "DemonstrationBank",
    "PathGeometry",
    "SpeedBlend",
    "blend_demonstrations",
    "demonstration_bank",
    "bracketing_weights",
    "log_duration_weights",
    "QUERY_SOURCES",
    "Recognition",
    "no_demonstration_message",
    "geometry_distance",
    "path_geometry",
    "recognise",
    "recognise_demonstrations",
    "recognised_kind",
]

QUERY_SOURCES = ("real", "synthetic")
"""What a human action (the query) may be: a recording's movement or a generated one."""

_RAS_TIME = 7
_BANKS: weakref.WeakKeyDictionary[IMFOModel, dict[int, DemonstrationBank]] = (
    weakref.WeakKeyDictionary())
_GEOMETRY: weakref.WeakKeyDictionary[IMFOModel, dict[int, list[PathGeometry | None]]] = (
    weakref.WeakKeyDictionary())


class PathGeometry(NamedTuple):
    """Where-independent geometry of a human action's retargeted hand path (kind recognition).

    Attributes:
        shape: (T, 3) the path in its own chord frame (:func:`~.chord.to_chord`).
        along: (3,) the unit start-end chord direction.
        log_length: ln of the chord length (m).
    """

    shape: np.ndarray
    along: np.ndarray
    log_length: float


def path_geometry(hand: Float[np.ndarray, "T 3"]) -> PathGeometry | None:
    """A human hand path's :class:`PathGeometry` (HAS columns 6-8, retargeted to the grip);
    None where it has no chord to measure against (start and end within 0.1 mm)."""
    grip = hand_to_grip(np.asarray(hand, dtype=np.float64))
    if float(np.linalg.norm(grip[-1] - grip[0])) < 1e-4:
        return None
    _, axes, length = chord_frame(grip)
    return PathGeometry(to_chord(grip), axes[:, 0], float(np.log(length)))


def geometry_distance(a: PathGeometry, b: PathGeometry) -> float:
    """How unlike two paths' geometries are: RMS chord-shape difference (chord lengths) plus the
    chord directions' distance plus the chords' |ln length ratio|: none of them moves with a
    displaced target as far as the latent trajectories do (a grasp 20 cm off its demonstrated
    object keeps its chord: both ends move)."""
    if a.shape.shape != b.shape.shape:
        raise InputError(f"geometry: frame counts {a.shape.shape[0]} and {b.shape.shape[0]} differ")
    shape = float(np.sqrt(np.mean(np.sum((a.shape - b.shape) ** 2, axis=-1))))
    return shape + float(np.linalg.norm(a.along - b.along)) + abs(a.log_length - b.log_length)


def _bank_geometry(model: IMFOModel, frames: int) -> list[PathGeometry | None]:
    """Each bank row's human :class:`PathGeometry` (cached per model and T)."""
    cached = _GEOMETRY.setdefault(model, {})
    if frames not in cached:
        human = model.trajectory_bank(frames).data * np.asarray(model.hls_model.data_std) \
            + np.asarray(model.hls_model.data_mean)
        cached[frames] = [path_geometry(h[:, 6:9]) for h in human]
    return cached[frames]


def recognised_kind(model: IMFOModel, has: Float[np.ndarray, "T 11"],
                    per_class: list[tuple[np.ndarray, np.ndarray]]) -> str:
    """The kind of the bank row nearest the human action in latent distance and path geometry.

    Each row's score is its mean RLS distance over the median row's plus its
    :func:`geometry_distance` over the median row's, so neither unit decides alone. The latent
    trajectories place an action where it was demonstrated; a target displaced 20 cm lands some
    grasps nearest a reach (seed 2's displaced set, a validation set apart from the benches'
    seed 1: 4 of 67 misrecognised by the latent distance alone, 2 with the geometry; leave-one-
    out on the shipped set's 30 training actions: 0 either way, the geometry alone 2). On
    ``bench/correspondence.py``'s grid only the 0.2 m cells moved, the default's lower for every
    teacher (``combined`` 0.2 m at 24 s 18.0 -> 15.4 mm, ``displaced`` 4.0 -> 3.4 mm). Where
    the human path has no chord, the latent distance alone decides.

    Args:
        model: the trained model (its bank keeps kinds).
        has: (T, 11) the human action.
        per_class: per speed class, the bank rows and their mean RLS distances.

    Returns:
        The kind.
    """
    bank = demonstration_bank(model, frames=int(np.shape(has)[0]))
    assert bank.kinds is not None
    rows = np.concatenate([m for m, _ in per_class])
    latent = np.concatenate([d for _, d in per_class])
    query = path_geometry(np.asarray(has)[:, 6:9])
    geometry = _bank_geometry(model, int(np.shape(has)[0]))
    if query is None or any(geometry[r] is None for r in rows):
        return str(bank.kinds[rows[int(np.argmin(latent))]])
    apart = np.array([geometry_distance(query, g) for g in (geometry[r] for r in rows)
                      if g is not None])
    score = latent / max(float(np.median(latent)), 1e-12) \
        + apart / max(float(np.median(apart)), 1e-12)
    return str(bank.kinds[rows[int(np.argmin(score))]])


class DemonstrationBank(NamedTuple):
    """The training actions at equal phase, one row per action.

    Attributes:
        latent: (A, T, q) robot latent (RLS) trajectories.
        ras: (A, T, 8) robot rows in original units (joints, grasp, timestamp).
        durations: (A,) demonstrated durations (s).
        speeds: (A,) speed labels.
        action_ids: (A,) training action ids.
        kinds: (A,) kinds (reach / grasp / place), or None for a model file without them.
        real: (A,) True for a recording (``IMFOModel.real_action_ids``), or None when the
            model was trained on no recording.
    """

    latent: np.ndarray
    ras: np.ndarray
    durations: np.ndarray
    speeds: np.ndarray
    action_ids: np.ndarray
    kinds: np.ndarray | None = None
    real: np.ndarray | None = None


class SpeedBlend(NamedTuple):
    """A robot trajectory blended from recognised demonstrations.

    Attributes:
        ras: (T, 8) blended RAS rows (joints, grasp, timestamp), equal phase.
        action_ids: (K,) the training actions blended, one per demonstrated speed class.
        durations: (K,) their durations (s).
        weights: (K,) their weights (:func:`bracketing_weights`: in [0, 1], sum 1).
        distances: (K,) mean RLS distance between the projected action and each pick.
        shape_duration: the duration (s) the weights were taken at (the requested one clipped
            to ``durations``).
    """

    ras: np.ndarray
    action_ids: np.ndarray
    durations: np.ndarray
    weights: np.ndarray
    distances: np.ndarray
    shape_duration: float


def demonstration_bank(model: IMFOModel, *, frames: int) -> DemonstrationBank:
    """The model's training actions resampled to ``frames`` phases (cached per model and T)."""
    cached = _BANKS.setdefault(model, {})
    if frames not in cached:
        ids = np.asarray(model.train_action_ids)
        robot = build_trajectory_bank(model.rls_model, ids, frames=frames)
        ras = robot.data * np.asarray(model.rls_model.data_std) + np.asarray(
            model.rls_model.data_mean)
        _, first = np.unique(ids, return_index=True)
        first = np.sort(first)  # the banks' order: actions as they appear in the training rows
        durations = ras[:, -1, _RAS_TIME] - ras[:, 0, _RAS_TIME]
        kinds = None if model.train_kinds is None else np.asarray(model.train_kinds)[first]
        real_ids = model.real_action_ids
        real = np.isin(ids[first], np.asarray(real_ids, dtype=np.int64)) if real_ids else None
        cached[frames] = DemonstrationBank(robot.latent, ras, durations,
                                           np.asarray(model.train_speeds)[first], ids[first], kinds,
                                           real)
    return cached[frames]


def log_duration_weights(durations: Float[np.ndarray, " K"], duration: float) -> np.ndarray:
    """Lagrange weights in ln D: sum_k w_k f(D_k) is exact for any f quadratic (K = 3) in ln D.

    Between the nodes they can leave [0, 1] (quadratic interpolation); ``warp`` uses them for its
    speed shapes and says so (``Reproduction.blend_weights``); ``blend`` uses
    :func:`bracketing_weights`.

    Args:
        durations: (K,) distinct node durations (s), K >= 1.
        duration: where to interpolate (s).

    Returns:
        (K,) weights, summing to 1; one-hot where ``duration`` is a node.
    """
    seconds = np.asarray(durations, dtype=np.float64)
    if seconds.ndim != 1 or seconds.size == 0 or not np.all(np.isfinite(seconds)) or \
            np.any(seconds <= 0):
        raise InputError(f"durations: {durations!r} are not positive finite seconds")
    nodes = np.log(seconds)
    gaps = np.abs(nodes[:, None] - nodes[None, :]) + np.eye(nodes.size)
    if np.any(gaps < 1e-9):
        raise InputError(f"durations: {durations!r} are not distinct")
    x = np.log(float(duration))
    weights = np.ones(nodes.size)
    for i in range(nodes.size):
        for j in range(nodes.size):
            if i != j:
                weights[i] *= (x - nodes[j]) / (nodes[i] - nodes[j])
    return weights


def bracketing_weights(durations: Float[np.ndarray, " K"], duration: float) -> np.ndarray:
    """Weights in [0, 1] of the two nodes bracketing ``duration``, linear in ln D.

    Beyond the nodes the nearest one gets weight 1 (no extrapolation: the caller says when it
    extrapolates). ``blend`` uses them; ``warp`` keeps :func:`log_duration_weights` (measured
    with these: 0.4 mm more path error at 6 and 10 s, and cup_2 set down more than 20 mm off its
    tray slot in 9 of 20 trays instead of 0: docs/metrics.md).

    Args:
        durations: (K,) distinct node durations (s), K >= 1.
        duration: where to interpolate (s).

    Returns:
        (K,) weights, summing to 1, at most two non-zero; one-hot at a node.
    """
    seconds = np.asarray(durations, dtype=np.float64)
    if seconds.ndim != 1 or seconds.size == 0 or not np.all(np.isfinite(seconds)) or \
            np.any(seconds <= 0):
        raise InputError(f"durations: {durations!r} are not positive finite seconds")
    nodes = np.log(seconds)
    if np.any(np.abs(nodes[:, None] - nodes[None, :]) + np.eye(nodes.size) < 1e-9):
        raise InputError(f"durations: {durations!r} are not distinct")
    x = float(np.log(float(duration)))
    order = np.argsort(nodes)
    weights = np.zeros(nodes.size)
    if x <= nodes[order[0]] or nodes.size == 1:
        weights[order[0] if x <= nodes[order[0]] else order[-1]] = 1.0
        return weights
    if x >= nodes[order[-1]]:
        weights[order[-1]] = 1.0
        return weights
    upper = int(np.searchsorted(nodes[order], x))
    low, high = order[upper - 1], order[upper]
    share = (x - nodes[low]) / (nodes[high] - nodes[low])
    weights[low], weights[high] = 1.0 - share, share
    return weights

class Recognition(NamedTuple):
    """What recognition found (:func:`recognise`).

    Attributes:
        rows: (K,) bank rows, one per demonstrated speed class (by increasing mean duration).
        distances: (K,) their mean RLS distances to the projected action.
        hls: per speed class, the human action's HLS trajectory time-modulated to the class's
            mean duration (reused by the caller instead of projecting again).
        kind: the kind every pick is of (the query's, else the nearest action's); None where
            the model keeps no kinds.
        source: the source every pick is of ("real" or "synthetic": the query's, else the
            nearest action's); None where the model was trained on no recording and the query's
            source was not given.
    """

    rows: np.ndarray
    distances: np.ndarray
    hls: dict[str, np.ndarray]
    kind: str | None = None
    source: str | None = None


def recognise_demonstrations(model: IMFOModel, has: Float[np.ndarray, "T 11"], *,
                             query_kind: str | None = None, query_source: str | None = None
                             ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`recognise`'s rows and distances."""
    found = recognise(model, has, query_kind=query_kind, query_source=query_source)
    return found.rows, found.distances


def _sources(bank: DemonstrationBank) -> np.ndarray:
    """Per bank row, "real" or "synthetic" (all synthetic for a model trained on no recording)."""
    real = np.zeros(len(bank.action_ids), dtype=bool) if bank.real is None else bank.real
    return np.where(real, "real", "synthetic")


def _check_query(query_kind: str | None, query_source: str | None) -> None:
    if query_kind is not None and query_kind not in KINDS:
        raise InputError(f"query_kind: value {query_kind!r} is not one of {', '.join(KINDS)}")
    if query_source is not None and query_source not in QUERY_SOURCES:
        raise InputError(f"query_source: value {query_source!r} is not one of "
                         f"{', '.join(QUERY_SOURCES)}")


def recognise(model: IMFOModel, has: Float[np.ndarray, "T 11"], *,
              query_kind: str | None = None, query_source: str | None = None) -> Recognition:
    """Per demonstrated speed class, the bank row of the training action nearest in RLS.

    Every pick is of the query's own kind and source, where they are known: a reach is never
    shaped by a place (measured on 30 synthetic + 8 imported reaches before the kind rule: a
    real reach blended with a synthetic place), a recording never by a generated action (issue
    24: a real box lift bent 31-43 mm by a synthetic "reach cup_2 low"), nor the reverse, even
    where a demonstration of the other source lies nearest. Where the caller does not say
    (``None``), the kind is :func:`recognised_kind`'s (latent distance and path geometry) and
    the source the nearest action's over all classes (the kind only where the model keeps
    kinds; the source only where it was trained on recordings too,
    ``IMFOModel.real_action_ids``). A class with no action of that kind and source is left out;
    with none at all, ``rows`` is empty (:func:`no_demonstration_message` says why).

    Args:
        model: the trained model.
        has: (T, 11) the human action.
        query_kind: the human action's kind (reach / grasp / place), None: the nearest's.
        query_source: "real" (a recording's movement) or "synthetic", None: the nearest's.

    Returns:
        The :class:`Recognition` (classes by increasing mean duration: high, normal, low).

    Raises:
        InputError: a kind or source that is not one of the allowed values.
    """
    _check_query(query_kind, query_source)
    bank = demonstration_bank(model, frames=int(np.shape(has)[0]))
    per_class = []
    projections: dict[str, np.ndarray] = {}
    for speed in sorted(model.durations, key=lambda name: model.durations[name][0]):
        members = np.flatnonzero(bank.speeds == speed)
        if members.size == 0:
            continue
        hls = projections[speed] = model.project_human(
            time_modulate(has, model.durations[speed][0]))
        latent = apply_association(model.association, hls)
        distance = np.linalg.norm(bank.latent[members] - latent[None], axis=2).mean(axis=1)
        per_class.append((members, distance))
    kind: str | None = None
    source: str | None = query_source
    if per_class:
        if bank.kinds is not None:
            kind = query_kind if query_kind is not None else recognised_kind(
                model, has, [(m, d) for m, d in per_class if m.size])
            per_class = [(m[bank.kinds[m] == kind], d[bank.kinds[m] == kind]) for m, d in per_class]
        sources = _sources(bank)
        if source is None and bank.real is not None and any(m.size for m, _ in per_class):
            source = str(sources[_nearest(per_class)])
        if source is not None:
            # a recording is shaped by recordings only, a generated action by generated ones
            per_class = [(m[sources[m] == source], d[sources[m] == source]) for m, d in per_class]
    rows, distances = [], []
    for members, distance in per_class:
        if members.size == 0:
            continue
        best = int(np.argmin(distance))
        rows.append(int(members[best]))
        distances.append(float(distance[best]))
    return Recognition(np.asarray(rows, dtype=np.int64), np.asarray(distances), projections,
                       kind, source)


def _nearest(per_class: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """The bank row nearest the query over every class that has members."""
    members, distance = min(((m, d) for m, d in per_class if m.size),
                            key=lambda item: float(item[1].min()))
    return int(members[int(np.argmin(distance))])


def no_demonstration_message(model: IMFOModel, found: Recognition, *, frames: int) -> str:
    """One line: why recognition found no demonstration to shape from (empty ``found.rows``).

    Args:
        model: the model recognised in.
        found: :func:`recognise`'s answer.
        frames: the human action's frame count (the bank's resolution).
    """
    bank = demonstration_bank(model, frames=frames)
    if not len(bank.action_ids):
        return "model: it holds no demonstrated speed class to shape from"
    sources = _sources(bank)
    wanted = " ".join(word for word in (found.source, found.kind) if word) or "matching"
    held = ", ".join(f"{int(np.sum(sources == s))} {s}" for s in QUERY_SOURCES)
    return (f"model: no {wanted} demonstration to take a speed shape from (a {found.source or 'any'}"
            f" {found.kind or 'action'} is shaped only by demonstrations of its own source and "
            f"kind; the model holds {held}); train it with such demonstrations, or reproduce "
            "with shaping 'decoder'")


def blend_demonstrations(model: IMFOModel, has: Float[np.ndarray, "T 11"], *,
                         duration: float, query_kind: str | None = None,
                         query_source: str | None = None) -> SpeedBlend:
    """The robot trajectory at ``duration`` blended from the recognised demonstrations.

    Args:
        model: the trained model.
        has: (T, 11) the human action (any timing: it is time-modulated to each class).
        query_kind, query_source: the human action's kind and source (:func:`recognise`).
        duration: the duration (s) whose shape is wanted; it is clipped to the recognised
            demonstrations' durations (a quadratic extrapolates badly: measured on the novel
            actions of bench/speed_baselines.py, up to 25 % beyond them raised the error at
            4.8 s from 1.10 % to 1.28 %), so beyond them only the caller's time axis stretches.

    Returns:
        The :class:`SpeedBlend` (timestamps span the shape duration, not ``duration``).
    """
    found = recognise(model, has, query_kind=query_kind, query_source=query_source)
    rows, distances = found.rows, found.distances
    if rows.size == 0:
        raise InputError(no_demonstration_message(model, found, frames=int(np.shape(has)[0])))
    bank = demonstration_bank(model, frames=int(np.shape(has)[0]))
    durations = bank.durations[rows]
    shaped = float(np.clip(duration, durations.min(), durations.max()))
    weights = bracketing_weights(durations, shaped)
    ras = np.tensordot(weights, bank.ras[rows], axes=1)
    return SpeedBlend(ras, bank.action_ids[rows], durations, weights, distances, shaped)
