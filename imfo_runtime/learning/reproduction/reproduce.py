"""Speed-adapted reproduction of a human action by the JACO (paper Section 3.3, steps a-c).

``reproduce(model, action, duration=d)``:

1. time modulation: the human action's timestamp column is rescaled to span ``d`` (the spatial
   columns are kept; trained with the timestamp and the duration, the latent space places the
   action among the speed it resembles). Beyond the demonstrated durations the latent model has
   no data and its GP decoder reverts towards its mean, so the shape is taken at the nearest
   demonstrated duration (:func:`shape_duration`) and only the time axis is stretched to ``d``
   in step 5 (measured on bench/speed_baselines.py's actions at 19.5 s, demonstrated up to ~18 s);
   with "warp" the latent trajectory reported is recognition's own projection at the
   demonstrated speed class nearest the request (its mean duration), not a fourth projection;
2. HAS -> HLS with the human GPLVM (the whole action at once, see
   :mod:`imfo_runtime.learning.trajectory_projection`);
3. HLS -> RLS with G_T (Eq. 1);
4. RLS -> RAS with INV_Tr; the decoded timestamp column is the robot's timing. The decoded
   joints and timestamps are smoothed along the trajectory (Whittaker, second differences): the
   latent trajectory crosses between the GPLVM's strands, which leaves frame-to-frame jitter of
   a few hundredths of a radian and of ~0.05 s that finite differences would turn into joint-speed
   spikes several times the real motion's (measured: median peak speed at 4 s 2.6x the limit
   unsmoothed, 0.5x smoothed, with the hand-path error going down, not up);
5. timing rectification: the smoothed timestamps are made strictly increasing (each step at
   least ``MIN_STEP_FRACTION`` of the mean step; a GP decoder can flatten or fold back where
   the latent trajectory slows down) and rescaled affinely to start at 0 and end at ``d``; the
   decoded span before the rescale is reported as ``decoded_duration`` (the latent model's own
   estimate of the execution time, which E_t measures) next to ``requested_duration`` and
   ``achieved_duration`` (the span of ``times``);
6. joints clipped to the JACO's limits, joint speeds and accelerations checked against ``ARM_SPEED_LIMIT``
   and ``ARM_ACCEL_LIMIT`` (:func:`~imfo_runtime.learning.reproduction.timing.within_limits`): a duration the JACO cannot do is refused with
   the fastest feasible duration (0.01 s) in the message (:func:`fastest_feasible_duration`).

``shaping`` picks where the commanded joints come from (all three keep steps 1-3 for the latent
trajectories and their confidence, ``variance``):

- "warp" (the default): :mod:`imfo_runtime.learning.reproduction.speed_warp`. The human's own
  retargeted hand path says where; the demonstrations the latent spaces recognise at each
  demonstrated speed say how the path's shape changes from the human's speed to the requested
  one (blended in log-duration, continued at half the trend beyond them); IK along the warped
  path gives the joints, evenly timed over ``d``. It follows a moved target (end error
  ~0 mm where the human went) and re-shapes for the speed (docs/metrics.md,
  "Generalisation protocol");
- "blend": the recognised demonstrations' robot rows blended in log-duration at the shape
  duration (:mod:`~imfo_runtime.learning.reproduction.speed_blend`; their timestamps, rectified
  and rescaled as in step 5, are the timing): a demonstrated motion, wherever the human went;
- "decoder": the paper's path (steps 4-5 give the joints and their timing).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
from jaxtyping import Float

from imfo_runtime.duration_search import SEARCH_RESOLUTION, fastest_feasible
from imfo_runtime.errors import InputError, TooFastError
from imfo_runtime.learning.association import apply_association
from imfo_runtime.learning.gplvm import decode_latent
from imfo_runtime.learning.inverse import inverse_map
from imfo_runtime.learning.reproduction.correspondence import predict_departure
from imfo_runtime.learning.reproduction.speed_blend import blend_demonstrations
from imfo_runtime.learning.reproduction.speed_warp import warp_human_path, warp_joints
from imfo_runtime.learning.reproduction.timing import (
    JOINT_SMOOTHING,
    MAX_DURATION,
    MIN_DURATION,
    TIME_SMOOTHING,
    duration_scale,
    peak_accel_ratio,
    peak_speed_ratio,
    ratios_within_limits,
    rectify_timing,
    smooth_along,
    time_modulate,
)
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_UPPER

if TYPE_CHECKING:
    from imfo_runtime.demos.schema import Action
    from imfo_runtime.learning.model import IMFOModel

__all__ = [
    "Reproduction",
    "SHAPINGS",
    "fastest_feasible_duration",
    "reproduce",
    "shape_duration",
]

SHAPINGS = ("correspond", "warp", "blend", "decoder")
"""Where a reproduction's joints come from (see the module docstring)."""
_HAS_GRASP, _HAS_TIME, _RAS_TIME, _RAS_GRASP = 9, 10, 7, 6
_JOINT_NAMES = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")


class Reproduction(NamedTuple):
    """A reproduced JACO action.

    Attributes:
        times: (T,) commanded times (s), strictly increasing, 0 to ``achieved_duration``.
        joints: (T, 6) joint angles (rad), inside the JACO's limits.
        grasp: (T,) grasp id (0 / 1 / 2; -1 none): the action's decoded grasp (most frequent
            rounded value).
        hls: (T, q) the human action's latent trajectory.
        rls: (T, q) its image in the robot latent space (G_T).
        variance: (T,) the robot GPLVM's posterior variance at each RLS point (confidence).
        requested_duration: the duration asked for (the human action's own when None was given).
        achieved_duration: ``times[-1] - times[0]``.
        decoded_duration: span of the decoded timestamps before the rescale.
        peak_speed_ratio: largest joint speed over its limit (<= 1 means feasible).
        clipped_frames: frames where a decoded joint angle was clipped to a limit.
        rectified_steps: time steps raised to the minimum step by the rectification.
        inverse_method: "rbf" or "decoder".
        shape_duration: the duration whose shape the joints have: the requested one clipped to
            the demonstrated durations (:func:`shape_duration`) with "decoder", to the blended
            demonstrations' durations with "blend", the requested one with "warp" (beyond the
            recognised durations the shape's trend is continued, ``extrapolation``).
        shaping: "warp", "blend" or "decoder" (module docstring).
        blend_actions: with "warp" and "blend", the training action ids recognised (one per
            demonstrated speed class); empty with "decoder".
        blend_weights: their weights (sum 1) at the (clipped) shape duration: in [0, 1] with
            "blend"; with "warp" Lagrange weights, which can leave [0, 1] between the recognised
            durations (quadratic interpolation of the speed shapes).
        extrapolation: with "warp", ln(requested / nearest recognised duration): 0 inside the
            recognised durations (the shape is interpolated), else how far beyond it is guessed.
        path_shift_mm: with "warp", the largest change of the grip path (mm) from the human's
            retargeted path (the speed's change of shape); 0 otherwise.
        shape_used: with "warp", False where the recognised demonstrations are different
            movements (not one at several speeds): the human's path is only re-timed.
        peak_accel_ratio: largest joint acceleration over ``ARM_ACCEL_LIMIT`` (<= 1 feasible).
        departure_mm: with "correspond", the largest learned departure (mm) of the robot's path
            from the human's speed-shaped retargeted path (what the pairs teach); 0 otherwise.
        departure_variance: with "correspond", (T,) the departure's variance (m^2): the
            recognised demonstrations' spread near them, the pairs' mean square far from every
            demonstration (:mod:`~imfo_runtime.learning.reproduction.correspondence`).
        correspondence: "learned" where a departure was applied, "none" where none was learned
            (plain retargeting: an action with no grasp, a target far from every demonstration,
            or pairs whose robot paths are the human's retargeted ones).
        shape_note: "" where the speed shape (and the departure) came from demonstrations of
            the human action's own source and kind; else why none was taken (the model holds
            no demonstration of that source and kind: the human's path only re-timed, no
            departure).
        shape_variance: with "correspond", (T,) the speed shape's variance (m^2) beyond the
            demonstrated durations (the trend's error validated on the training set, grown with
            the distance: :func:`~imfo_runtime.learning.reproduction.speed_warp.validate_trend`),
            0 inside them; with "warp" zeros; None otherwise.
    """

    times: np.ndarray
    joints: np.ndarray
    grasp: np.ndarray
    hls: np.ndarray
    rls: np.ndarray
    variance: np.ndarray
    requested_duration: float
    achieved_duration: float
    decoded_duration: float
    peak_speed_ratio: float
    clipped_frames: int
    rectified_steps: int
    inverse_method: str
    shape_duration: float
    shaping: str = "decoder"
    blend_actions: tuple[int, ...] = ()
    blend_weights: tuple[float, ...] = ()
    extrapolation: float = 0.0
    path_shift_mm: float = 0.0
    peak_accel_ratio: float = 0.0
    shape_used: bool = True
    departure_mm: float = 0.0
    departure_variance: np.ndarray | None = None
    correspondence: str = "none"
    shape_note: str = ""
    shape_variance: np.ndarray | None = None


def _human_frames(human_action: Action | np.ndarray) -> np.ndarray:
    has = getattr(human_action, "has", human_action)
    has = np.asarray(has, dtype=np.float64)
    if has.ndim != 2 or has.shape[1] != 11 or has.shape[0] < 2:
        raise InputError(f"human_action: HAS shape {has.shape} is not (T, 11) with T >= 2")
    if not np.all(np.isfinite(has)):
        raise InputError("human_action: HAS has NaN or inf")
    steps = np.diff(has[:, _HAS_TIME])
    if np.any(steps <= 0):
        frame = int(np.argmax(steps <= 0)) + 1
        raise InputError(f"human_action: timestamp at frame {frame} is not after the one before")
    return has


def shape_duration(model: IMFOModel, duration: float) -> float:
    """The requested duration clipped to the shortest and longest demonstrated ones."""
    spans = list(model.durations.values())
    if not spans:
        return float(duration)
    return float(np.clip(duration, min(s[1] for s in spans), max(s[2] for s in spans)))


def _query_kind(human_action: Action | np.ndarray, query_kind: str | None) -> str | None:
    """The query's kind: given, else the action's own (an ``Action``), else None (a HAS)."""
    if query_kind is not None:
        return query_kind
    kind = getattr(human_action, "kind", None)
    return kind if isinstance(kind, str) else None


def _reproduce_unchecked(model: IMFOModel, has: np.ndarray, duration: float, *,
                         shaping: str = "correspond", query_kind: str | None = None,
                         query_source: str | None = None) -> Reproduction:
    warp = None
    departure = None
    if shaping == "warp":
        warp = warp_human_path(model, has, duration=duration, query_kind=query_kind,
                               query_source=query_source)
    elif shaping == "correspond":
        # the human's own speed shape, then the robot's departure the pairs teach (not the
        # robot paths' shape, which would count the departure's change with speed twice)
        # beyond the demonstrated durations, the line through the kind's demonstrations
        # nearest that end: the estimator the trend's trust is validated for (end_line)
        warp = warp_human_path(model, has, duration=duration, shape_source="human",
                               shape_model="kind", query_kind=query_kind,
                               query_source=query_source, end_line=True)
        assert warp.rows is not None  # warp_human_path always names the recognised rows
        if not warp.shape_note:  # a departure is a shape too: only from the query's source
            departure = predict_departure(model, warp.rows, human_grip=warp.human_grip,
                                          duration=duration, has_grasp=warp.hold_orientation,
                                          path_grip=warp.grip)
            warp = warp._replace(grip=warp.grip + departure.shift,
                                 shift=warp.shift + departure.shift)
    if warp is not None:  # recognition's projection at the nearest speed class: no fourth one
        shaped, hls = warp.hls_duration, warp.hls
    else:
        shaped = shape_duration(model, duration)
        hls = model.project_human(time_modulate(has, shaped))
    rls = apply_association(model.association, hls)
    ras = inverse_map(model.inverse, model.rls_model, rls)
    variance = decode_latent(model.rls_model, rls)[1]
    decoded_times = smooth_along(ras[:, _RAS_TIME], TIME_SMOOTHING)
    times, decoded_span, raised = rectify_timing(decoded_times, duration)
    blend_actions: tuple[int, ...] = ()
    blend_weights: tuple[float, ...] = ()
    extrapolation = shift_mm = 0.0
    shape_used = True
    if warp is not None:
        # equal phase = equal time: the demonstrations (and the truth) are sampled evenly
        times, raised = np.linspace(0.0, float(duration), len(has)), 0
        shaped_joints = warp_joints(warp)
        grasp_column = has[:, _HAS_GRASP]
        blend_actions = tuple(int(a) for a in warp.action_ids)
        blend_weights = tuple(float(w) for w in warp.weights)
        joints_shape, extrapolation = float(duration), warp.extrapolation
        shift_mm = 1000.0 * float(np.linalg.norm(warp.shift, axis=1).max())
        shape_used = warp.shape_used
    elif shaping == "blend":
        blend = blend_demonstrations(model, has, duration=duration, query_kind=query_kind,
                                     query_source=query_source)
        # demonstrations are sampled evenly in time: their blend needs no smoothing
        times, _, raised = rectify_timing(blend.ras[:, _RAS_TIME], duration)
        shaped_joints, grasp_column = blend.ras[:, :6], blend.ras[:, _RAS_GRASP]
        blend_actions = tuple(int(a) for a in blend.action_ids)
        blend_weights = tuple(float(w) for w in blend.weights)
        joints_shape = blend.shape_duration
    else:
        shaped_joints, grasp_column = smooth_along(ras[:, :6], JOINT_SMOOTHING), ras[:, _RAS_GRASP]
        joints_shape = shaped
    joints = np.clip(shaped_joints, ARM_LOWER, ARM_UPPER)
    clipped = int(np.sum(np.any(joints != shaped_joints, axis=1)))
    # grasp ids -1 (no grasp: an unknown target), 0, 1, 2; shifted by one for the vote
    rounded = np.clip(np.rint(grasp_column), -1, 2).astype(np.int64) + 1
    grasp = np.full(len(times), int(np.bincount(rounded, minlength=4).argmax()) - 1, dtype=np.int64)
    ratio, _ = peak_speed_ratio(times, joints)
    accel, _ = peak_accel_ratio(times, joints)
    # the decoded span is the model's estimate for the shape's duration; the stretch is exact
    decoded_span *= float(duration) / shaped
    departure_mm = 0.0 if departure is None else \
        1000.0 * float(np.linalg.norm(departure.shift, axis=1).max())
    return Reproduction(times, joints, grasp, hls, rls, variance, float(duration),
                        float(times[-1] - times[0]), decoded_span, ratio, clipped, raised,
                        model.inverse.method, joints_shape, shaping, blend_actions,
                        blend_weights, extrapolation, shift_mm, accel, shape_used,
                        departure_mm, None if departure is None else departure.variance,
                        "learned" if departure is not None and departure.learned else "none",
                        "" if warp is None else warp.shape_note,
                        None if warp is None else warp.shape_variance)


def _limit_factor(result: Reproduction) -> float:
    return duration_scale(result.peak_speed_ratio, result.peak_accel_ratio)


def _keeps_limits(result: Reproduction) -> bool:
    # the ratios the reproduction already holds, of its commanded joints: not computed again
    return ratios_within_limits(result.peak_speed_ratio, result.peak_accel_ratio)


def fastest_feasible_duration(model: IMFOModel, human_action: Action | np.ndarray, *,
                              start: float, lower: float = MIN_DURATION,
                              resolution: float = SEARCH_RESOLUTION,
                              shaping: str = "correspond", query_kind: str | None = None,
                              query_source: str | None = None) -> float | None:
    """Shortest duration (s, on the ``resolution`` grid) whose reproduction with ``shaping``
    (:func:`reproduce`) keeps the JACO's speed and acceleration limits (:func:`~imfo_runtime.learning.reproduction.timing.within_limits`).

    Args:
        model: the trained model.
        human_action: an ``Action`` or its (T, 11) HAS array.
        start: the search's first guess (s), e.g. a refused duration times its limit ratio.
        lower: the shortest duration considered (s; a refused duration: the answer is above it).
        resolution: the answer's precision (s): it is feasible, ``resolution`` faster is not.
        shaping: the reproduction's shaping.
        query_kind, query_source: as for :func:`reproduce`.

    Returns:
        The fastest feasible duration in [``lower``, ``MAX_DURATION``] (bracketed from
        below and above, then bisected: :func:`~imfo_runtime.duration_search.fastest_feasible`),
        or None when none is (a duration whose path leaves the JACO's reach counts as refused).
    """
    has = _human_frames(human_action)
    kind = _query_kind(human_action, query_kind)

    def feasible(duration: float) -> bool:
        try:
            return _keeps_limits(
                _reproduce_unchecked(model, has, duration, shaping=shaping, query_kind=kind,
                                     query_source=query_source))
        except InputError:  # the path re-shaped for this duration leaves the JACO's reach
            return False

    return fastest_feasible(feasible, guess=float(start), lower=max(float(lower), MIN_DURATION),
                            upper=MAX_DURATION, resolution=resolution)


def reproduce(model: IMFOModel, human_action: Action | Float[np.ndarray, "T 11"], *,
              duration: float | None = None, check_speed: bool = True,
              shaping: Literal["correspond", "warp", "blend", "decoder"] = "correspond",
              query_kind: str | None = None, query_source: str | None = None
              ) -> Reproduction:
    """Reproduce a human action on the JACO at a requested duration (Section 3.3 a-c).

    Args:
        model: the trained :class:`~imfo_runtime.learning.model.IMFOModel`.
        human_action: an ``Action`` or its (T, 11) HAS array.
        duration: requested execution time (s); None keeps the human action's own.
        check_speed: refuse a reproduction faster than the JACO's joint speed or acceleration
            limits (False returns it anyway, with ``peak_speed_ratio`` or ``peak_accel_ratio``
            > 1: for offline evaluation only).
        shaping: "correspond" (default: the human's path re-shaped for the speed plus the
            robot's departure the training pairs teach), "warp" (the human's path re-shaped by
            the robot demonstrations' speed shape), "blend" (the recognised demonstrations
            blended in log-duration) or "decoder" (the paper's INV_Tr output), see the module
            docstring.
        query_kind: the human action's kind; None: an ``Action``'s own, else (a HAS array)
            the nearest demonstration's. The speed shape ("correspond", "warp", "blend") is
            taken only from demonstrations of this kind.
        query_source: "real" (the human action is a recording's movement) or "synthetic"; the
            speed shape (and the "correspond" departure) is taken only from demonstrations of
            this source (a recording never borrows a generated action's shape,
            :func:`~imfo_runtime.learning.reproduction.speed_blend.recognise`); where the
            model holds none, "warp" and "correspond" re-time the human's path and say so
            (``shape_note``), "blend" (which has nothing else to give) refuses; None: the
            nearest demonstration's source.

    Returns:
        The :class:`Reproduction` (times span exactly the requested duration).

    Raises:
        InputError: bad input, or a path out of the JACO's reach ("warp").
        TooFastError: a duration too fast for the JACO's joint speed or acceleration limits
            (its ``fastest_s`` is the fastest feasible duration the message names).
    """
    if shaping not in SHAPINGS:
        raise InputError(f"shaping: {shaping!r} is not one of {', '.join(SHAPINGS)}")
    has = _human_frames(human_action)
    human_duration = float(has[-1, _HAS_TIME] - has[0, _HAS_TIME])
    target = human_duration if duration is None else duration
    if isinstance(target, bool) or not isinstance(target, int | float | np.floating) or \
            not math.isfinite(target) or not MIN_DURATION <= target <= MAX_DURATION:
        raise InputError(f"duration: value {duration!r} is not a number of seconds in "
                         f"[{MIN_DURATION:g}, {MAX_DURATION:g}]")
    kind = _query_kind(human_action, query_kind)
    result = _reproduce_unchecked(model, has, float(target), shaping=shaping, query_kind=kind,
                                  query_source=query_source)
    if check_speed and not _keeps_limits(result):
        fastest_s = fastest_feasible_duration(model, has, start=float(target) *
                                              _limit_factor(result), lower=float(target),
                                              shaping=shaping, query_kind=kind,
                                              query_source=query_source)
        fastest_text = (f"fastest feasible duration is {fastest_s:.2f} s" if fastest_s is not None
                        else f"no duration up to {MAX_DURATION:g} s keeps its limits")
        if result.peak_speed_ratio > 1.0:
            ratio, joint = peak_speed_ratio(result.times, result.joints)
            what = f"would move at {ratio:.2f} x its speed limit"
        else:
            ratio, joint = peak_accel_ratio(result.times, result.joints)
            what = f"would accelerate at {ratio:.2f} x its acceleration limit"
        raise TooFastError(
            f"duration: {float(target):.2f} s is too fast for the JACO ({_JOINT_NAMES[joint]} "
            f"{what}); {fastest_text}", duration_s=float(target), fastest_s=fastest_s)
    return result
