"""The speed shape warped onto the human's path: the default reproduction (beyond paper Sec. 3.3 c).

The paper unfolds the human action's latent trajectory to RAS with INV_Tr; ``blend`` replaces the
decoder's output with the demonstrations the latent space recognises. Both give back a
*demonstrated* motion: the JACO goes where the object was demonstrated, whatever the human did
(docs/metrics.md, "Generalisation protocol": follow 0.00 on displaced targets). Here the human's
own hand path says *where*, and the latent spaces say *how the shape changes with the speed*:

1. where: the human's retargeted hand path ``g_h`` (the wrist less the retargeting offset,
   :func:`~imfo_runtime.robot.human.hand_to_grip`), at the human's own duration ``T_h``;
2. recognition (the latent spaces): per demonstrated speed class, the training action whose robot
   latent trajectory lies nearest the human action's (projected into HLS at that class's
   duration, mapped to RLS with G_T, Eq. 1; :func:`~.speed_blend.recognise_demonstrations`).
   These are this action's demonstrations at each speed; measured, a hard pick beats weighting
   every member of a class by its latent distance (7.9 vs 11.7 mm at 6 s, docs/metrics.md);
3. speed shape: each recognised demonstration's grip path is written in its own chord frame
   (origin at its start, axes along the start-end chord, "up" and "side", lengths over the chord
   length: :func:`to_chord`), so shapes of movements of other lengths and directions compare;
   the shape at a duration ``S(D)`` is their Lagrange blend in ln D (quadratic through three
   speeds; its weights can leave [0, 1] between them, which ``blend_weights`` shows: measured,
   linear weights in [0, 1] set cup_2 down more than 20 mm off its tray slot in 9 of 20 trays
   instead of 0, docs/metrics.md), and beyond the
   recognised durations the linear trend of the three in ln D continues at
   :data:`EXTRAPOLATION_GAIN` of its slope (the demonstrations say nothing there; half the trend
   is the measured compromise between freezing the shape and trusting a line); only where the
   recognised demonstrations are one movement at several speeds: their chord shapes' RMS spread
   at most :data:`SHAPE_AGREEMENT`. Otherwise (measured on the shipped real recording: reaches
   toward no object, each a different movement, spread 0.13-0.75 against at most 0.095 for
   every synthetic action) their differences are not a speed's shape, and the human's own path
   is kept, only re-timed (``SpeedWarp.shape_used`` False);
   3b. with the "kind" shape model (``correspond``'s, the humans' shapes): the shape is regressed
   over every demonstration of the kind (:func:`kind_shape_at_duration`); how much of its trend
   to continue beyond the demonstrated durations, and how far, is validated on the training set
   itself (:func:`validate_trend`: each kind's slowest or fastest third held out, the line
   through the rest continued to them), the trend fades beyond the distance it was validated
   over (:func:`trusted_distance`; the slope continued is the line's through the kind's
   demonstrations nearest that end, ``end_line``, the estimator the gain is validated for) and
   the shape's variance there is reported
   (``SpeedWarp.shape_variance``); asked (``own_deviation``), the action's own deviation from
   the kind is grown or shrunk as the kind's spread is at the two durations
   (:func:`deviation_scale`);
4. warp: the commanded grip path is ``g_h + F_h(S(D) - S(T_h))``, the human's path plus the
   change of shape from the human's speed to the requested one, carried from chord coordinates
   into the human's chord frame ``F_h`` (scaled by its length). At the human's own duration the
   change is zero: the JACO does what the human did, where the human did it;
5. the JACO's joints: IK along that path (:func:`~imfo_runtime.robot.kinematics.solve_ik_path`),
   each frame warm-started from the one before, the first from the recognised demonstrations'
   blended joints, the hand orientation of those blended joints at each phase (so the grasp's
   and the place's hand turn come from the demonstrations, not from labels); a human action
   with no grasp (an imported movement toward no object, grasp id -1) holds no orientation:
   position only, from the IK of its first point, as its import retargeted it.

A grip path out of the JACO's reach is refused (IK error above :data:`WARP_IK_TOLERANCE`, also
with the position alone).
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.learning.reproduction.chord import chord_frame, from_chord, to_chord
from imfo_runtime.learning.reproduction.speed_blend import (
    demonstration_bank,
    log_duration_weights,
    no_demonstration_message,
    recognise,
)
from imfo_runtime.robot.human import hand_to_grip
from imfo_runtime.robot.kinematics import forward_kinematics, grip_path, solve_ik, solve_ik_path

if TYPE_CHECKING:
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "EXTRAPOLATION_GAIN",
    "SHAPE_AGREEMENT",
    "SHAPE_MODELS",
    "SHAPE_SOURCES",
    "WARP_IK_TOLERANCE",
    "TREND_HELD_OUT",
    "SpeedWarp",
    "TrendTrust",
    "chord_frame",
    "from_chord",
    "deviation_scale",
    "kind_shape_at_duration",
    "trusted_distance",
    "validate_trend",
    "shape_at_duration",
    "to_chord",
    "warp_human_path",
    "warp_joints",
]

EXTRAPOLATION_GAIN = 0.5
"""Share of the recognised shapes' ln-duration trend continued beyond their durations."""
SHAPE_AGREEMENT = 0.12
"""Largest RMS spread (chord lengths) of the recognised demonstrations' chord shapes for their
differences to be read as the speed's shape (the synthetic set's largest is 0.095)."""
WARP_IK_TOLERANCE = 1e-3
"""Largest grip-site IK error (m) accepted along the warped path (the demonstrations' own)."""
_HAS_GRASP, _HAS_TIME, _RAS_GRASP, _RAS_TIME = 9, 10, 6, 7
_TRUST: weakref.WeakKeyDictionary[IMFOModel, dict[tuple[int, str, bool, int, bool], TrendTrust]] = (
    weakref.WeakKeyDictionary())
_PATHS: weakref.WeakKeyDictionary[IMFOModel, dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]] = (
    weakref.WeakKeyDictionary())


class SpeedWarp(NamedTuple):
    """A human action's grip path re-shaped for a requested duration.

    Attributes:
        grip: (T, 3) the commanded grip-site path (m, robot frame), at equal phase.
        human_grip: (T, 3) the human's retargeted path (where the human did it).
        shift: (T, 3) ``grip - human_grip``: the change of shape for the new speed (m).
        rotations: (T, 3, 3) hand orientations (of the recognised demonstrations' blend).
        warm: (6,) joints to start the IK from (the blend's first frame).
        action_ids: (K,) the recognised training actions, one per demonstrated speed class.
        durations: (K,) their durations (s).
        weights: (K,) their Lagrange weights at the requested duration clipped to their range
            (they can leave [0, 1] between the recognised durations: quadratic interpolation).
        human_duration: the human action's own duration (s).
        extrapolation: ln(requested / nearest recognised duration), 0 inside their range.
        hls: (T, q) the human action's HLS trajectory at ``hls_duration`` (recognition's own
            projection at the demonstrated speed class nearest the request, in ln D).
        hls_duration: that class's mean duration (s).
        hold_orientation: False for a human action with no grasp (grasp column -1: an imported
            movement toward no object): its joints are solved for the position alone, from the
            IK of its first point, as its import retargeted it.
        shape_spread: RMS spread of the recognised demonstrations' chord shapes (chord lengths).
        shape_used: whether the speed shape was applied (``shape_spread`` at most
            :data:`SHAPE_AGREEMENT`); False: the human's path re-timed, ``shift`` zero.
        rows: (K,) the recognised demonstrations' rows in the demonstration bank.
        shape_note: "" where the recognised demonstrations are of the human action's source
            and kind; else why no speed shape was taken (none of that source and kind: the
            human's path only re-timed, ``rows`` then of the kind alone, for the hand's
            orientation and the IK's start).
        shape_variance: (T,) with the "kind" shape model, the variance (m^2) of the speed
            shape beyond the demonstrated durations: the trend's validated error per phase
            (:func:`validate_trend`) times (distance / validated reach)^2, in the human's chord
            length; 0 inside them and with the "recognised" model.
    """

    grip: np.ndarray
    human_grip: np.ndarray
    shift: np.ndarray
    rotations: np.ndarray
    warm: np.ndarray
    action_ids: np.ndarray
    durations: np.ndarray
    weights: np.ndarray
    human_duration: float
    extrapolation: float
    hls: np.ndarray
    hls_duration: float
    hold_orientation: bool = True
    shape_spread: float = 0.0
    shape_used: bool = True
    rows: np.ndarray | None = None
    shape_note: str = ""
    shape_variance: np.ndarray | None = None


def shape_at_duration(shapes: Float[np.ndarray, "K T 3"], durations: Float[np.ndarray, " K"],
                      duration: float, *, gain: float = EXTRAPOLATION_GAIN,
                      reach: float = float("inf")) -> Float[np.ndarray, "T 3"]:
    """The speed shape at ``duration`` from K shapes at their durations (module step 3).

    Inside [min, max] of ``durations``: the Lagrange blend in ln D
    (:func:`~.speed_blend.log_duration_weights`, exact for shapes quadratic in ln D). Beyond:
    the blend at the nearest end plus ``gain`` times the least-squares slope of
    the shapes in ln D times the distance in ln D (:func:`trusted_distance` of it with a finite
    ``reach``: faded past it).
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    durations = np.asarray(durations, dtype=np.float64)
    clipped = float(np.clip(duration, durations.min(), durations.max()))
    shape = np.tensordot(log_duration_weights(durations, clipped), shapes, axes=1)
    beyond = float(np.log(duration) - np.log(clipped))
    if beyond != 0.0 and durations.size > 1 and gain != 0.0:
        x = np.log(durations) - np.log(durations).mean()
        slope = np.tensordot(x / float(x @ x), shapes, axes=1)
        shape = shape + gain * np.sign(beyond) * trusted_distance(beyond, reach) * slope
    return shape


SHAPE_SOURCES = ("robot", "human")
"""Whose grip paths give the speed shape: the recognised demonstrations' robot paths (``warp``)
or their humans' retargeted paths (``correspond``, which adds the robot's departure itself)."""


def trusted_distance(beyond: float, reach: float) -> float:
    """How much of ``beyond`` (ln D past the demonstrated durations) the trend is carried over.

    All of it up to ``reach`` (the distance the trend was validated over,
    :func:`validate_trend`); past it the trend's share fades as a raised cosine to none over
    another ``reach``, so the shape freezes at most ``1.5 reach`` beyond: where nothing was
    validated the safest estimate is the last one that was.
    """
    beyond, reach = abs(float(beyond)), float(reach)
    if not np.isfinite(reach) or beyond <= reach:
        return beyond
    faded = min(beyond - reach, reach)
    return reach + 0.5 * faded + reach / (2.0 * np.pi) * float(np.sin(np.pi * faded / reach))


def _trend_design(x: np.ndarray, degree: int, labels: np.ndarray | None,
                  levels: np.ndarray | None = None) -> np.ndarray:
    """Least-squares design in centred ln D: powers ``degree .. 1``, then one intercept per
    label level (or one shared intercept without labels)."""
    columns = [x ** power for power in range(degree, 0, -1)]
    if labels is None or levels is None:
        columns.append(np.ones_like(x))
    else:
        columns += [(labels == level).astype(np.float64) for level in levels]
    return np.stack(columns, axis=1)


def _label_levels(labels: object, count: int) -> np.ndarray | None:
    """The distinct labels, or None where fewer than two (a single intercept then)."""
    if labels is None:
        return None
    labels = np.asarray(labels)
    if labels.shape != (count,):
        raise InputError(f"labels: shape {labels.shape} is not ({count},) (one per shape)")
    levels = np.unique(labels)
    return levels if levels.size > 1 else None


def kind_shape_at_duration(shapes: Float[np.ndarray, "A T 3"], durations: Float[np.ndarray, " A"],
                           duration: float, *, gain: float = EXTRAPOLATION_GAIN,
                           reach: float = float("inf"), labels: np.ndarray | None = None,
                           end_line: bool = False) -> Float[np.ndarray, "T 3"]:
    """The speed shape at ``duration`` regressed over every demonstration of one kind.

    At each phase, a least-squares polynomial in ln D (quadratic with three or more distinct
    durations, else of lower degree) through all A shapes: one action's own variation averages
    out instead of being read as the speed's (measured on the ``durations`` set, issue 23's
    teachers: 4-24 s path RMS 11.7 / 7.3 / 5.3 / 10.2 / 14.1 mm against 13.7 / 8.0 / 6.7 / 13.0 /
    15.6 mm for the Lagrange blend of the three recognised ones). Beyond the demonstrated
    durations the polynomial's slope at the nearest end continues at ``gain``, over
    :func:`trusted_distance` of the distance (all of it up to ``reach``, fading beyond).

    Args:
        shapes: (A, T, 3) chord shapes of the kind's demonstrations.
        durations: (A,) their durations (s).
        duration: where to evaluate (s).
        gain: share of the end slope continued beyond the durations.
        reach: ln-D distance beyond the durations over which the trend is carried in full
            (:func:`trusted_distance`; infinite: no fade).
        labels: (A,) each demonstration's object (its grasp id), or None. With two or more
            objects each gets its own intercept and the polynomial's trend is shared: the
            objects' own shapes (a place's 10 cm lift over a 0.29 m or a 0.5 m chord) do not
            pass for a speed's where one object is demonstrated more at one speed (the shipped
            set's slow class holds two bowl places of four). The shape returned is at the
            objects' mean intercept (what reproduction uses is its change with the duration,
            which the intercepts leave alone).
        end_line: beyond the durations, continue the slope of the least-squares line through
            the demonstrations nearest that end (all but the :data:`TREND_HELD_OUT` farthest:
            the estimator :func:`validate_trend` validates the gain for) instead of the
            quadratic's slope at the end.

    Returns:
        (T, 3) the shape at ``duration``.
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    x = np.log(np.asarray(durations, dtype=np.float64))
    levels = _label_levels(labels, len(x))
    degree = min(2, np.unique(np.round(x, 9)).size - 1)
    flat = shapes.reshape(len(x), -1)
    if degree <= 0:
        return flat.mean(axis=0).reshape(shapes.shape[1:])
    centre = float(x.mean())
    design = _trend_design(x - centre, degree, None if levels is None else np.asarray(labels),
                           levels)
    coefficients = np.linalg.lstsq(design, flat, rcond=None)[0]
    trend, intercept = coefficients[:degree], coefficients[degree:].mean(axis=0)
    at = float(np.log(duration))
    clipped = float(np.clip(at, x.min(), x.max()))
    powers = np.arange(degree, 0, -1)
    value = ((clipped - centre) ** powers)[None] @ trend + intercept
    if at != clipped and gain != 0.0:
        if end_line:
            slope = _end_line_slope(x, flat, side=1 if at > clipped else -1)
        else:
            slope = (powers * (clipped - centre) ** (powers - 1))[None] @ trend
        value = value + gain * np.sign(at - clipped) * trusted_distance(at - clipped, reach) \
            * slope
    return value.reshape(shapes.shape[1:])


def _end_line_slope(x: np.ndarray, flat: np.ndarray, *, side: int) -> np.ndarray:
    """The least-squares slope in ln D of the shapes nearest one end: all but the
    :data:`TREND_HELD_OUT` farthest from it (what :func:`validate_trend` continues, one share
    nearer the end)."""
    order = np.argsort(side * x)
    count = max(1, int(round(TREND_HELD_OUT * x.size)))
    near = order[count:] if np.unique(np.round(x[order[count:]], 9)).size >= 2 else order
    xs = x[near]
    return np.polyfit(xs - xs.mean(), flat[near], 1)[0][None]


class TrendTrust(NamedTuple):
    """How far the kinds' ln-D shape trend holds beyond its durations, validated on training data.

    Attributes:
        gain: the share of the trend's slope that predicted the held-out end best (in [0, 1]).
        reach: the mean ln-D distance it was validated over (0: nothing to validate on).
        error: (T,) mean squared chord-shape error per phase of the held-out demonstrations
            about their validated extrapolation (chord lengths squared).
        held_out: how many demonstrations were held out.
    """

    gain: float
    reach: float
    error: np.ndarray
    held_out: int


TREND_HELD_OUT = 1.0 / 3.0
"""Share of each kind's demonstrations held out at an end of its durations by
:func:`validate_trend`."""


def validate_trend(shapes: Float[np.ndarray, "A T 3"], durations: Float[np.ndarray, " A"],
                   groups: Sequence[np.ndarray], *, side: int,
                   labels: np.ndarray | None = None) -> TrendTrust:
    """How much of the ln-D trend of the shapes to trust beyond their durations (issue 23).

    In each group (one kind of one source) the slowest (``side`` +1) or fastest (-1)
    :data:`TREND_HELD_OUT` of the demonstrations are held out; the least-squares line in ln D
    through the others is continued from their end to the held-out durations at a gain; the
    gain, pooled over the groups by least squares and clipped to [0, 1], is the one that
    predicts the held-out shapes best (0: the trend does not carry past its data, the shape is
    held; 1: it does in full). Each demonstration is another action, so its own variation is
    noise about the trend: pooling the kinds keeps it from deciding the gain. Measured on the
    shipped set's humans (seed 0): 0.52 slower, 0.51 faster (per kind 0.18-0.64, too few to
    decide alone).

    Args:
        shapes: (A, T, 3) chord shapes.
        durations: (A,) their durations (s).
        groups: index arrays of the groups (each a kind of one source).
        side: +1 to validate beyond the slowest, -1 beyond the fastest.
        labels: (A,) each shape's object, or None: as :func:`kind_shape_at_duration`'s, the
            line's intercept is per object where a group's fitted part holds two or more, and a
            held-out shape starts from its own object's (the shared one where its object is not
            in the fitted part).

    Returns:
        The :class:`TrendTrust` (gain 0, reach 0 where no group has three distinct durations:
        no trend is trusted that nothing validated).
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    x_all = np.log(np.asarray(durations, dtype=np.float64))
    frames = shapes.shape[1]
    parts = []
    for members in groups:
        members = np.asarray(members, dtype=np.int64)
        x = x_all[members]
        if np.unique(np.round(x, 9)).size < 3:
            continue
        order = members[np.argsort(side * x)]
        count = max(1, int(round(TREND_HELD_OUT * members.size)))
        held, fit = order[-count:], order[:-count]
        if np.unique(np.round(x_all[fit], 9)).size < 2:
            continue
        xf = x_all[fit]
        fit_labels = None if labels is None else np.asarray(labels)[fit]
        levels = _label_levels(fit_labels, fit.size)
        design = _trend_design(xf - xf.mean(), 1, fit_labels, levels)
        coefficients = np.linalg.lstsq(design, shapes[fit].reshape(fit.size, -1), rcond=None)[0]
        slope = coefficients[0]
        if levels is None or fit_labels is None:
            offsets = np.repeat(coefficients[1:2], held.size, axis=0)
        else:
            held_labels = np.asarray(labels)[held]
            offsets = np.stack([coefficients[1 + int(np.flatnonzero(levels == label)[0])]
                                if label in levels else coefficients[1:].mean(axis=0)
                                for label in held_labels])
        edge = float(xf.max() if side > 0 else xf.min())
        start = offsets + slope * (edge - xf.mean())
        miss = shapes[held].reshape(held.size, -1) - start  # what the end does not explain
        trend = (x_all[held] - edge)[:, None] * slope[None]
        parts.append((miss, trend, np.abs(x_all[held] - edge)))
    if not parts:
        return TrendTrust(0.0, 0.0, np.zeros(frames), 0)
    power = sum(float(np.sum(t * t)) for _, t, _ in parts)
    gain = float(np.clip(sum(float(np.sum(m * t)) for m, t, _ in parts) / power, 0.0, 1.0)) \
        if power > 1e-12 else 0.0
    errors = np.concatenate([(m - gain * t).reshape(len(m), frames, 3) for m, t, _ in parts])
    distances = np.concatenate([d for _, _, d in parts])
    return TrendTrust(gain, float(distances.mean()), np.mean(np.sum(errors ** 2, axis=-1), axis=0),
                      int(distances.size))


def deviation_scale(shapes: Float[np.ndarray, "A T 3"], durations: Float[np.ndarray, " A"],
                    duration: float, human_duration: float) -> float:
    """How much of one action's own deviation from its kind's shape it keeps at ``duration``.

    An action departs from its kind's regressed shape in its own way (how much and to which side
    it bends); that deviation is taken to persist across speeds, grown or shrunk as the kind's
    spread about its shape grows or shrinks with the duration. The spread is the least-squares
    line in ln D of the members' mean squared residuals about :func:`kind_shape_at_duration`
    (over every phase and axis: one factor for the whole path, so the deviation keeps its own
    smooth form; a factor per phase, measured, made paths the JACO could not follow at short
    durations), read inside the demonstrated durations only (beyond them the spread is not
    extrapolated) and at least a tenth of the mean spread (so the factor is bounded: at most
    sqrt(10 x the largest spread over the mean)).

    Args:
        shapes: (A, T, 3) chord shapes of the kind's demonstrations.
        durations: (A,) their durations (s).
        duration: the requested duration (s).
        human_duration: the human action's own duration (s).

    Returns:
        The ratio of the spread's square root at ``duration`` to that at ``human_duration``
        (1 with fewer than three distinct durations: no spread's trend to read).
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    x = np.log(np.asarray(durations, dtype=np.float64))
    if np.unique(np.round(x, 9)).size < 3:
        return 1.0
    # the members about kind_shape_at_duration's polynomial (quadratic: three durations or more)
    design = np.vander(x - x.mean(), 3)
    flat = shapes.reshape(len(x), -1)
    fitted = design @ np.linalg.lstsq(design, flat, rcond=None)[0]
    spread = np.mean((flat - fitted) ** 2, axis=1)  # (A,)
    slope, offset = np.polyfit(x - x.mean(), spread, 1)
    floor = 0.1 * float(np.mean(spread)) + 1e-12

    def spread_at(seconds: float) -> float:
        at = float(np.clip(np.log(seconds), x.min(), x.max())) - x.mean()
        return max(float(slope * at + offset), floor)

    return float(np.sqrt(spread_at(duration) / spread_at(human_duration)))


SHAPE_MODELS = ("recognised", "kind", "kind_object")
"""How the speed shape is read off the demonstrations (:func:`warp_human_path`): the recognised
ones' blend, the kind's regression (``correspond``'s), or the kind's regression with an intercept
per object (its grasp id; measured on the shipped set's humans it errs more at new durations,
15.2 against 14.2 mm at 24 s, ``bench/extrapolation.py --shape-model kind_object``)."""


def _bank_paths(model: IMFOModel, frames: int, source: str = "robot"
                ) -> tuple[np.ndarray, np.ndarray]:
    """The training actions' grip paths in chord coordinates (A, T, 3), cached per model, T and
    source (the robot's grip paths or the humans' retargeted ones), with the bank's joints
    (A, T, 6)."""

    cached = _PATHS.setdefault(model, {})
    if (frames, source) not in cached:
        bank = demonstration_bank(model, frames=frames)
        joints = np.asarray(bank.ras[:, :, :6])
        if source == "robot":
            paths = [grip_path(q) for q in joints]
        else:
            human = model.trajectory_bank(frames).data * np.asarray(model.hls_model.data_std) \
                + np.asarray(model.hls_model.data_mean)
            paths = [hand_to_grip(h[:, 6:9]) for h in human]
        cached[(frames, source)] = (np.stack([to_chord(p) for p in paths]), joints)
    return cached[(frames, source)]


def _object_labels(model: IMFOModel, frames: int) -> np.ndarray:
    """Each bank row's object: its grasp id (RAS grasp column; -1 for an unknown target)."""
    bank = demonstration_bank(model, frames=frames)
    return np.round(np.asarray(bank.ras[:, 0, _RAS_GRASP])).astype(np.int64)


def _trend_trust(model: IMFOModel, frames: int, source: str, real: bool, side: int,
                 per_object: bool = False) -> TrendTrust:
    """:func:`validate_trend` over every kind of the model's demonstrations of one source (real
    or generated), cached per model, T, shape source, side and object intercepts."""

    cached = _TRUST.setdefault(model, {})
    key = (frames, source, real, side, per_object)
    if key not in cached:
        bank = demonstration_bank(model, frames=frames)
        shapes, _ = _bank_paths(model, frames, source)
        flags = np.zeros(len(bank.durations), dtype=bool) if bank.real is None else bank.real
        kinds = bank.kinds if bank.kinds is not None else np.zeros(len(bank.durations))
        groups = [np.flatnonzero((kinds == kind) & (flags == real)) for kind in np.unique(kinds)]
        cached[key] = validate_trend(shapes, bank.durations, [g for g in groups if g.size],
                                     side=side,
                                     labels=_object_labels(model, frames) if per_object else None)
    return cached[key]


def warp_human_path(model: IMFOModel, has: Float[np.ndarray, "T 11"], *,
                    duration: float, shape_source: str = "robot",
                    shape_model: str = "recognised", query_kind: str | None = None,
                    query_source: str | None = None, own_deviation: bool = False,
                    end_line: bool = False) -> SpeedWarp:
    """The human's grip path re-shaped for ``duration`` (module steps 1-4).

    Args:
        model: the trained model (its latent spaces recognise the demonstrations).
        has: (T, 11) the human action (its timestamps give its own duration).
        duration: the requested duration (s).
        shape_source: one of :data:`SHAPE_SOURCES`: whose paths give the speed shape.
        shape_model: one of :data:`SHAPE_MODELS`: the recognised demonstrations' Lagrange blend
            (:func:`shape_at_duration`) or the regression over every demonstration of their
            kind (:func:`kind_shape_at_duration`; "kind_object": with an intercept per
            object), all only of the recognised source.
        query_kind, query_source: the human action's kind and source ("real" or "synthetic"):
            the speed shape is taken only from demonstrations of these
            (:func:`~.speed_blend.recognise`; None: the nearest demonstration's); with none
            of that source, none is taken (``shape_note`` says why).
        own_deviation: with the "kind" shape model and the humans' shapes, also grow or shrink
            the action's own deviation from its kind as the kind's spread does
            (:func:`deviation_scale`). Off by default: measured on the shipped set it gained
            nothing at 24 s (14.1 mm either way, ``durations``) and lost 0.37 mm cross-speed
            (7.50 -> 7.87 mm, ``retarget`` teacher, 5 folds).
        end_line: with the "kind" shape models, continue beyond the demonstrated durations the
            slope of the line through the kind's demonstrations nearest that end
            (:func:`kind_shape_at_duration`) instead of the quadratic's end slope: the
            estimator whose gain :func:`validate_trend` validates. Off here, on in ``correspond``
            (``reproduce``): measured (``bench/extrapolation.py [--end-line] --teachers retarget
            combined trailing --durations 4 6 16 20 24 --displacements 0.1 0.2``, the commanded
            path before IK) it errs less at 4 s and 24 s (24 s, 0 cm: 14.22 -> 13.28 mm shape;
            ``combined`` teacher at 20 cm: 15.43 -> 14.49 mm total) and more at 20 s (10.28 ->
            10.56 mm), inside the demonstrated durations it changes nothing.

    Returns:
        The :class:`SpeedWarp`.

    Raises:
        InputError: a bad option, or no demonstration of the query's kind at all.
    """

    has = np.asarray(has, dtype=np.float64)
    frames = int(has.shape[0])
    human_grip = hand_to_grip(has[:, 6:9])
    human_duration = float(has[-1, _HAS_TIME] - has[0, _HAS_TIME])
    found = recognise(model, has, query_kind=query_kind, query_source=query_source)
    note = ""
    if found.rows.size == 0 and query_source is not None:
        # none of the query's source: no shape is borrowed from the other one; the hand's
        # orientation and the IK's start still come from the kind's demonstrations
        note = no_demonstration_message(model, found, frames=frames)
        found = recognise(model, has, query_kind=found.kind)
    rows = found.rows
    if rows.size == 0:
        raise InputError(no_demonstration_message(model, found, frames=frames))
    bank = demonstration_bank(model, frames=frames)
    if shape_source not in SHAPE_SOURCES:
        raise InputError(f"shape_source: value {shape_source!r} is not one of "
                         f"{', '.join(SHAPE_SOURCES)}")
    shapes, joints = _bank_paths(model, frames, shape_source)
    durations = bank.durations[rows]
    spread = float(np.sqrt(np.mean(np.sum((shapes[rows] - shapes[rows].mean(axis=0)) ** 2,
                                          axis=-1))))
    shape_used = spread <= SHAPE_AGREEMENT and not note
    if shape_model not in SHAPE_MODELS:
        raise InputError(f"shape_model: value {shape_model!r} is not one of "
                         f"{', '.join(SHAPE_MODELS)}")
    shape_variance = np.zeros(frames)
    if not shape_used:
        change = np.zeros_like(shapes[rows[0]])
    elif shape_model in ("kind", "kind_object") and bank.kinds is not None:
        # every demonstration of the recognised kind and source (a recording's shape is not
        # regressed on generated actions, nor the reverse)
        same = bank.kinds == bank.kinds[rows[0]]
        if found.source is not None:
            real = np.zeros(same.shape, dtype=bool) if bank.real is None else bank.real
            same &= real == (found.source == "real")
        members = np.flatnonzero(same)
        kind_shapes, kind_durations = shapes[members], bank.durations[members]
        is_real = bool(bank.real[members[0]]) if bank.real is not None else False
        per_object = shape_model == "kind_object"
        trust = {side: _trend_trust(model, frames, shape_source, is_real, side, per_object)
                 for side in (1, -1)}
        labels = _object_labels(model, frames)[members] if per_object else None

        def at(seconds: float) -> np.ndarray:
            side = 1 if seconds > kind_durations.max() else -1
            return kind_shape_at_duration(kind_shapes, kind_durations, seconds,
                                          gain=trust[side].gain, reach=trust[side].reach,
                                          labels=labels, end_line=end_line)

        own = at(human_duration)
        # the kind's change of shape, and (the shapes being the humans', comparable with this
        # human's own) the action's own deviation from the kind grown or shrunk as the kind's
        # spread does (deviation_scale)
        scale = deviation_scale(kind_shapes, kind_durations, float(duration), human_duration) \
            if own_deviation and shape_source == "human" else 1.0
        change = at(float(duration)) - own + (scale - 1.0) * (to_chord(human_grip) - own)
        beyond = float(np.log(duration) - np.log(np.clip(duration, kind_durations.min(),
                                                         kind_durations.max())))
        validated = trust[1 if beyond > 0 else -1]
        if beyond != 0.0 and validated.reach > 0.0:
            # the validated error, grown with the square of the distance (the fade holds the
            # shape, it does not make the guess surer)
            length = chord_frame(human_grip)[2]
            shape_variance = length ** 2 * validated.error * (beyond / validated.reach) ** 2
    else:
        change = (shape_at_duration(shapes[rows], durations, float(duration))
                  - shape_at_duration(shapes[rows], durations, human_duration))
    shift = from_chord(change, human_grip)
    clipped = float(np.clip(duration, durations.min(), durations.max()))
    weights = log_duration_weights(durations, clipped)
    blended = np.tensordot(weights, joints[rows], axes=1)
    rotations = np.stack([forward_kinematics(q)[1] for q in blended])
    nearest = min(found.hls, key=lambda speed: abs(np.log(model.durations[speed][0] / clipped)))
    return SpeedWarp(human_grip + shift, human_grip, shift, rotations, blended[0],
                     bank.action_ids[rows], durations, weights, human_duration,
                     float(np.log(duration) - np.log(clipped)), found.hls[nearest],
                     float(model.durations[nearest][0]),
                     hold_orientation=bool(np.all(has[:, _HAS_GRASP] >= 0)),
                     shape_spread=spread, shape_used=shape_used, rows=rows, shape_note=note,
                     shape_variance=shape_variance)


def warp_joints(warp: SpeedWarp) -> Float[np.ndarray, "T 6"]:
    """The JACO's joints along the warped path (module step 5).

    Where the recognised hand orientation cannot be kept along the whole path (measured: with
    wrongly recognised demonstrations, e.g. a model with shuffled latents), the path is solved
    again for the position alone.

    Raises:
        InputError: a frame whose grip-site IK error is above :data:`WARP_IK_TOLERANCE`.
    """

    if not warp.hold_orientation:
        # no grasp, so no hand orientation to keep: the importer's own position-only solution
        # (at the human's duration these are the action's robot rows, inside the JACO's limits;
        # the recognised demonstrations' orientations would turn the wrist for nothing)
        solved = solve_ik_path(warp.grip, q_init=solve_ik(warp.grip[0], restarts=8).q)
    else:
        solved = solve_ik_path(warp.grip, target_rot=warp.rotations, q_init=warp.warm)
    if warp.hold_orientation and np.max(solved.position_error) > WARP_IK_TOLERANCE:
        # the recognised hand orientation cannot be kept there: the position comes first
        solved = solve_ik_path(warp.grip, q_init=warp.warm)
    worst = int(np.argmax(solved.position_error))
    if solved.position_error[worst] > WARP_IK_TOLERANCE:
        point = np.round(warp.grip[worst], 3).tolist()
        raise InputError(f"human_action: frame {worst} grip point {point} m is out of the JACO's "
                         f"reach (IK error {1000 * solved.position_error[worst]:.1f} mm, allowed "
                         f"{1000 * WARP_IK_TOLERANCE:.0f} mm)")
    return solved.q
