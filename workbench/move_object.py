""""Move the cup": put an object somewhere new, pick a duration, and see how the JACO copes.

The user moves an object on the table (sliders for dx and dy, or typed into their boxes: the
Meshcat 0.3.2 viewer sends no drag events back to Python, so the object follows the numbers in
the 3-D view at once) and picks an action and a duration. Then:

- the human action toward the moved object is synthesized as the demonstrations were
  (`synthesize_action` with ``target_offset``; a place starts where the moved object was picked
  up, ``pick_offset``), at the duration of the normal-speed demonstration of that action;
- the default method (`reproduce`'s "correspond") and one baseline ("replay" by default: the nearest
  training trajectory, which knows nothing of the move) answer it at the requested duration,
  under the protocol's one feasibility rule (`run_method`: faster than the JACO's joint speed
  limits is a refusal);
- both are scored against the JACO's ground truth for that move and duration (the generator's
  own IK along the moved path, never shown to a method): end error and path RMS of the grip
  site (mm), the share of the move followed, refused or not;
- two Meshcat views side by side replay them, with the human's retargeted hand path (orange),
  each method's grip path (blue) and the ground truth's (green); for a place the object rides
  in the hand.
"""

from __future__ import annotations

import html
import threading
from collections.abc import Callable
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np
from jaxtyping import Float

from imfo_runtime.learning.evaluation.methods import DEFAULT_METHOD
from workbench._messages import MessageArea
from workbench.downloads import table_links
from workbench.progress import ProgressPanel, Stage
from workbench.stale import StaleBadge

__all__ = ["BASELINES", "MethodOutcome", "MoveRequest", "MoveObjectView", "carried_track",
           "compare_methods", "ground_truth", "human_action_toward", "moved_pose",
           "outcome_records", "outcome_rows"]

BASELINES = ("replay", "retarget", "dmp", "promp")
KINDS = ("reach", "grasp", "place")
TARGETS = ("cup_1", "cup_2", "bowl")
# Synthesis seed of the moved human action: beyond the training seeds (< 2^31 - 1).
NOVEL_SEED = 2**31 + 16
MAX_SHIFT_M = 0.2
_COLOURS = {"human": 0xFF7F0E, "method": 0x1F77B4, "truth": 0x2CA02C, "spot": 0x888888}


class MoveRequest(NamedTuple):
    """What the user asked: an action on an object moved by (dx, dy) m, at a duration (s)."""

    kind: str
    target: str
    dx: float
    dy: float
    duration: float
    seed: int = NOVEL_SEED

    @property
    def offset(self) -> np.ndarray:
        """(3,) the object's displacement (m)."""
        return np.array([self.dx, self.dy, 0.0])

    @property
    def displacement_m(self) -> float:
        """How far the object was moved (m)."""
        return float(np.hypot(self.dx, self.dy))


class MethodOutcome(NamedTuple):
    """One method's answer: its name, the harness's `MethodResult`, and its figures (None
    when refused)."""

    name: str
    result: Any
    figures: dict[str, float | None] | None


def _check(request: MoveRequest) -> None:
    if request.kind not in KINDS:
        raise ValueError(f"action: {request.kind!r} is not one of {', '.join(KINDS)}")
    if request.target not in TARGETS:
        raise ValueError(f"object: {request.target!r} is not one of {', '.join(TARGETS)}")
    for label, value in (("dx", request.dx), ("dy", request.dy)):
        if not np.isfinite(value) or abs(value) > MAX_SHIFT_M + 1e-9:
            raise ValueError(f"{label}: {value:.2f} m is not within +-{MAX_SHIFT_M:g} m")
    if not np.isfinite(request.duration) or not 1.0 <= request.duration <= 60.0:
        raise ValueError(f"duration: {request.duration:.1f} s is not in [1, 60] s")


def _moved(request: MoveRequest) -> dict[str, np.ndarray]:
    return ({"pick_offset": request.offset} if request.kind == "place"
            else {"target_offset": request.offset})


def reference_duration(demos: Any, kind: str, target: str) -> float:
    """The median duration of the normal-speed demonstrations of (kind, target) (10 s if none)."""
    durations = [a.duration for a in demos
                 if a.kind == kind and a.target == target and a.speed == "normal"]
    return float(np.median(durations)) if durations else 10.0


def human_action_toward(request: MoveRequest, *, demos: Any) -> Any:
    """The human's demonstration of the action toward the moved object (module docstring)."""
    from imfo_runtime.demos.synth import synthesize_action

    _check(request)
    return synthesize_action(kind=request.kind, target=request.target,
                             duration=reference_duration(demos, request.kind, request.target),
                             seed=request.seed, speed="normal", action_id=9000,
                             **_moved(request))


def ground_truth(request: MoveRequest) -> Any:
    """The JACO's execution of the moved action at the requested duration (for scoring only;
    kept when faster than the JACO's speed limits, as the protocol does)."""
    from imfo_runtime.demos.synth import synthesize_action

    _check(request)
    return synthesize_action(kind=request.kind, target=request.target, duration=request.duration,
                             seed=request.seed, check_speed=False, action_id=9001,
                             **_moved(request))


def compare_methods(model: Any, demos: Any, request: MoveRequest, *, human: Any, truth: Any,
                    methods: tuple[str, ...]) -> list[MethodOutcome]:
    """Each method's answer to the human action at the requested duration, scored on the truth.

    The follow figure is for a moved target (reach, grasp); a place ends on the tray, which
    did not move, so it has none.
    """
    from imfo_runtime.learning.evaluation.generalisation import joint_ranges, score_trajectory
    from imfo_runtime.learning.evaluation.methods import MethodRequest, make_method, run_method

    ranges = joint_ranges(demos)
    ask = MethodRequest(np.asarray(human.has), request.kind, request.target, int(human.grasp),
                        float(request.duration))
    moved = 0.0 if request.kind == "place" else request.displacement_m
    outcomes = []
    for name in methods:
        result = run_method(make_method(name, model=model, train_demos=demos), ask)
        figures = None
        if not result.refused and result.trajectory is not None:
            figures = score_trajectory(*result.trajectory, truth_joints=truth.joints,
                                       requested=float(request.duration), displacement_m=moved,
                                       ranges=ranges)
        outcomes.append(MethodOutcome(name, result, figures))
    return outcomes


def moved_pose(target: str, dx: float, dy: float) -> np.ndarray:
    """(7,) the object's free-joint pose on the table after the move (its demonstrated yaw)."""
    from imfo_runtime.robot import SCENE_OBJECTS

    item = SCENE_OBJECTS[target]
    yaw = float(item.yaw)
    return np.concatenate([item.position + np.array([dx, dy, 0.0]),
                           [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]])


def carried_track(joints: Float[np.ndarray, "T 6"],
                  start: Float[np.ndarray, "7"]) -> Float[np.ndarray, "T 7"]:
    """An object held by the hand: at frame 0 at ``start``, then fixed to the grip site."""
    import mujoco

    from imfo_runtime.robot.kinematics import site_poses

    positions, rotations = site_poses(np.asarray(joints, dtype=np.float64))
    start_rot = np.zeros(9)
    mujoco.mju_quat2Mat(start_rot, np.asarray(start[3:], dtype=np.float64))
    start_rot = start_rot.reshape(3, 3)
    # the object's pose in the grip frame, held from frame 0 on
    rel_rot = rotations[0].T @ start_rot
    rel_pos = rotations[0].T @ (np.asarray(start[:3]) - positions[0])
    track = np.empty((len(joints), 7))
    for t, (pos, rot) in enumerate(zip(positions, rotations, strict=True)):
        track[t, :3] = pos + rot @ rel_pos
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (rot @ rel_rot).reshape(-1))
        track[t, 3:] = quat
    return track


def _figure(value: float | None, unit: str = "", digits: int = 1) -> str:
    return "&ndash;" if value is None else f"{value:.{digits}f}{unit}"


def outcome_records(outcomes: list[MethodOutcome]) -> list[dict[str, Any]]:
    """The figures table as rows for download (mm, fractions, s; None where not measured)."""
    records = []
    for outcome in outcomes:
        result, figures = outcome.result, outcome.figures or {}
        ratio = float(result.peak_speed_ratio)
        records.append({"method": outcome.name, "end_error_mm": figures.get("end_error_mm"),
                        "path_rms_mm": figures.get("path_rms_mm"),
                        "move_followed": figures.get("follow"), "refused": bool(result.refused),
                        "reason": result.reason or "",
                        "fastest_feasible_s": result.fastest_feasible_s,
                        "peak_speed_over_limit": ratio if np.isfinite(ratio) else None})
    return records


def outcome_rows(outcomes: list[MethodOutcome], *, default: str = DEFAULT_METHOD) -> str:
    """The figures as an HTML table, one row per method (the default marked)."""
    pad = "style='padding:2px 10px;text-align:right'"
    head = "".join(f"<th {pad}>{h}</th>" for h in (
        "method", "end error [mm]", "path RMS [mm]", "move followed", "refused",
        "fastest feasible [s]", "peak speed / limit"))
    rows = []
    for outcome in outcomes:
        result, figures = outcome.result, outcome.figures or {}
        follow = figures.get("follow")
        refused = "yes" + (f": {html.escape(result.reason)}" if result.reason else "") \
            if result.refused else "no"
        name = outcome.name + (" (default)" if outcome.name == default else " (baseline)")
        ratio = result.peak_speed_ratio
        rows.append(
            f"<tr class='imfo-method-{outcome.name}'><td {pad}>{html.escape(name)}</td>"
            f"<td {pad}>{_figure(figures.get('end_error_mm'))}</td>"
            f"<td {pad}>{_figure(figures.get('path_rms_mm'))}</td>"
            f"<td {pad}>{'&ndash;' if follow is None else f'{100 * follow:.0f} %'}</td>"
            f"<td {pad}>{refused}</td>"
            f"<td {pad}>{_figure(result.fastest_feasible_s, digits=2)}</td>"
            f"<td {pad}>{'&ndash;' if not np.isfinite(ratio) else f'{ratio:.2f}'}</td></tr>")
    return f"<table class='imfo-move-figures'><tr>{head}</tr>{''.join(rows)}</table>"


class MoveObjectView:
    """Move an object, pick an action and a duration; the default method and a baseline side
    by side (module docstring).

    Args:
        model: the trained IMFO model.
        demos: its training demonstrations (the baselines learn from them); default the set
            the model keeps.
        kind, target, dx, dy, duration: the starting request.
        baseline: the baseline shown beside the default method.
        visualizers: two Meshcat visualizers for the two views (default their own).
    """

    def __init__(self, model: Any, demos: Any = None, *, kind: str = "grasp",
                 target: str = "cup_1",
                 dx: float = 0.08, dy: float = 0.04, duration: float = 8.0,
                 baseline: str = "replay", visualizers: tuple[Any, Any] | None = None) -> None:
        from workbench.replay import ReplayViewer

        if baseline not in BASELINES:
            raise ValueError(f"baseline: {baseline!r} is not one of {', '.join(BASELINES)}")
        if demos is None:  # the demonstrations the model file keeps (schema 3)
            kept = getattr(model, "training", None)
            if kept is None:
                raise ValueError("demos: not given, and the model keeps no training set (a "
                                 "model file written before schema 3): pass the demonstrations")
            demos = kept.demos
        self.model, self.demos = model, demos
        self.outcomes: list[MethodOutcome] = []
        self.request: MoveRequest | None = None
        self.shown_baseline = ""  # the baseline of the results on screen
        self.human: Any = None
        self.truth: Any = None
        self.state = "idle"  # idle | working | done | failed
        self._thread: threading.Thread | None = None
        self.message = MessageArea()
        style = {"description_width": "initial"}
        self.kind = widgets.Dropdown(options=list(KINDS), value=kind, description="action")
        self.target = widgets.Dropdown(options=[(t.replace("_", " "), t) for t in TARGETS],
                                       value=target, description="object")

        def shift(label: str, value: float) -> widgets.FloatSlider:
            return widgets.FloatSlider(value=value, min=-MAX_SHIFT_M, max=MAX_SHIFT_M, step=0.01,
                                       description=label, readout_format=".2f",
                                       continuous_update=True, style=style)

        self.dx = shift("move x [m]", dx)
        self.dy = shift("move y [m]", dy)
        self.duration = widgets.FloatSlider(value=duration, min=3.0, max=24.0, step=0.1,
                                            description="duration [s]", readout_format=".1f",
                                            continuous_update=False, style=style)
        self.baseline = widgets.Dropdown(options=list(BASELINES), value=baseline,
                                         description="baseline")
        self.button = widgets.Button(description="reproduce", icon="play",
                                     button_style="primary")
        self.panel = ProgressPanel()
        self.stale = StaleBadge("the figures and replays below")
        self.figures = widgets.HTML(value="")
        self.figures_downloads = widgets.HTML(value="")
        self.legend = widgets.HTML(value=(
            "<span style='color:#ff7f0e'>&#9644; human's hand path (retargeted)</span> &nbsp; "
            "<span style='color:#1f77b4'>&#9644; the method's grip path</span> &nbsp; "
            "<span style='color:#2ca02c'>&#9644; JACO ground truth</span> &nbsp; "
            "<span style='color:#888'>&#9679; where the object was demonstrated</span>"))
        start = self._pose()
        home = self._home_trajectory()
        self.viewers = []
        for index, title in enumerate(("default method: warp", f"baseline: {baseline}")):
            visualizer = visualizers[index] if visualizers is not None else None
            self.viewers.append(ReplayViewer(times=home[0], joints=home[1], title=title,
                                             show_plot=False, view_size=(470, 360),
                                             visualizer=visualizer,
                                             base_objects={target: start}))
        self.widget = widgets.VBox([
            widgets.HBox([widgets.VBox([self.target, self.kind, self.baseline]),
                          widgets.VBox([self.dx, self.dy, self.duration]),
                          widgets.VBox([self.button])],
                         layout=widgets.Layout(flex_flow="row wrap")),
            self.panel.widget,
            self.message.widget,
            self.stale.widget,
            self.figures,
            self.figures_downloads,
            # side by side where there is room, one above the other where not
            widgets.HBox([v.widget for v in self.viewers],
                         layout=widgets.Layout(align_items="flex-start", flex_flow="row wrap")),
            self.legend,
        ])
        self.widget.add_class("imfo-move-object")
        for control in (self.dx, self.dy, self.target):
            control.observe(lambda _c: self._move_object(), names="value")
        for control in (self.dx, self.dy, self.target, self.kind, self.duration, self.baseline):
            control.observe(lambda _c: self._mark_stale(), names="value")
        self.button.on_click(lambda _b: self.reproduce(background=True))
        self._move_object()

    # -- the scene follows the numbers ------------------------------------------------------

    def _home_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        from imfo_runtime.robot import HOME_Q

        return np.array([0.0, 0.1]), np.tile(np.asarray(HOME_Q, dtype=float), (2, 1))

    def _pose(self) -> np.ndarray:
        return moved_pose(self.target.value, float(self.dx.value), float(self.dy.value))

    def object_poses(self, target: str, dx: float, dy: float) -> dict[str, np.ndarray]:
        """Every movable object's pose: ``target`` moved by (dx, dy), the others where they
        were demonstrated."""
        from imfo_runtime.robot import MOVABLE_OBJECTS

        poses = {name: moved_pose(name, 0.0, 0.0) for name in MOVABLE_OBJECTS}
        poses[target] = moved_pose(target, dx, dy)
        return poses

    def _move_object(self) -> None:
        from imfo_runtime.robot import SCENE_OBJECTS

        poses = self.object_poses(self.target.value, float(self.dx.value), float(self.dy.value))
        spot = SCENE_OBJECTS[self.target.value].position
        for viewer in self.viewers:
            viewer.place_objects(poses)
            viewer.scene.show_marker("demonstrated_spot", spot, color=_COLOURS["spot"])

    def _mark_stale(self) -> None:
        """Results on screen for another request than the widgets hold are marked stale."""
        shown = self.request
        if shown is None or self.state == "working":
            return
        try:
            now = self.request_now()
        except ValueError:
            now = None
        if now == shown and self.baseline.value == self.shown_baseline:
            self.stale.clear()
            return
        self.stale.mark(f"they are for {shown.kind} of {shown.target.replace('_', ' ')} moved "
                        f"({shown.dx:+.2f}, {shown.dy:+.2f}) m in {shown.duration:.1f} s, "
                        f"baseline {self.shown_baseline}; press reproduce")

    def request_now(self) -> MoveRequest:
        """The request the widgets hold (checked)."""
        request = MoveRequest(self.kind.value, self.target.value, round(float(self.dx.value), 3),
                              round(float(self.dy.value), 3), round(float(self.duration.value), 1))
        _check(request)
        return request

    # -- reproducing ------------------------------------------------------------------------

    def reproduce(self, *, background: bool = False) -> bool:
        """Synthesize the human action, run both methods, score and show them.

        Returns:
            True if it started (False while one is running, or for bad values: see message).
        """
        if self.state == "working":
            self.message.show("already reproducing: wait for it", level="warning")
            return False
        try:
            request = self.request_now()
        except ValueError as exc:
            self.message.show(str(exc))
            return False
        self.message.clear()
        self.state = "working"
        self.button.disabled = True
        self.figures.value = (f"<i>computing {html.escape(request.kind)} of "
                              f"{html.escape(request.target)} moved ({request.dx:+.2f}, "
                              f"{request.dy:+.2f}) m in {request.duration:.1f} s...</i>")
        methods = (DEFAULT_METHOD, self.baseline.value)
        self.panel.begin([Stage("human", "the human action toward the moved object"),
                          Stage("truth", "the JACO's ground truth (for scoring only)"),
                          Stage("methods", f"{methods[0]} and {methods[1]}", total=2,
                                unit="methods"),
                          Stage("show", "replays")])
        if background:
            self._thread = threading.Thread(target=self._work, args=(request, methods),
                                            name="imfo-move-object", daemon=True)
            self._thread.start()
        else:
            self._work(request, methods)
        return True

    def wait(self, timeout: float | None = None) -> str:
        """Block until a background reproduction ends; returns the state."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.state

    def _step(self, key: str, work: Callable[[], Any]) -> Any:
        self.panel.start(key)
        value = work()
        self.panel.end(key)
        return value

    def _work(self, request: MoveRequest, methods: tuple[str, str]) -> None:
        try:
            human = self._step("human", lambda: human_action_toward(request, demos=self.demos))
            truth = self._step("truth", lambda: ground_truth(request))
            self.panel.start("methods")
            outcomes = []
            for count, name in enumerate(methods, start=1):
                outcomes += compare_methods(self.model, self.demos, request, human=human,
                                            truth=truth, methods=(name,))
                self.panel.advance("methods", count)
            self.panel.end("methods")
            self._step("show", lambda: self._show(request, human, truth, outcomes))
        except Exception as exc:  # noqa: BLE001 - shown in the widget, never a traceback
            lines = str(exc).strip().splitlines()
            self.state = "failed"
            self.panel.finish(bar_style="danger")
            self.figures.value = ""
            self.figures_downloads.value = ""
            self.message.show(f"cannot reproduce this: {lines[0] if lines else type(exc).__name__}")
        else:
            self.request, self.human, self.truth, self.outcomes = request, human, truth, outcomes
            self.shown_baseline = methods[1]
            self.state = "done"
            self._mark_stale()  # cleared, unless the widgets changed while it ran
            self.panel.finish(bar_style="success")
        finally:
            self.button.disabled = False

    def _show(self, request: MoveRequest, human: Any, truth: Any,
              outcomes: list[MethodOutcome]) -> None:
        from imfo_runtime.robot.human import hand_to_grip
        from imfo_runtime.robot.kinematics import grip_path

        hand = hand_to_grip(np.asarray(human.has)[:, 6:9])
        truth_path = grip_path(np.asarray(truth.joints))
        start = moved_pose(request.target, request.dx, request.dy)
        for viewer, outcome in zip(self.viewers, outcomes, strict=True):
            trajectory = outcome.result.trajectory
            label = outcome.name + (" (default)" if outcome.name == DEFAULT_METHOD else " (baseline)")
            if trajectory is None:
                times, joints = self._home_trajectory()
                note = f"{label} refused: {outcome.result.reason}"
            else:
                times, joints = np.asarray(trajectory.times), np.asarray(trajectory.joints)
                note = (f"{label} refused: faster than the JACO's joint speed limits "
                        f"(x{outcome.result.peak_speed_ratio:.2f}), shown anyway"
                        if outcome.result.refused else "")
            objects = ({request.target: carried_track(joints, start)}
                       if request.kind == "place" else None)
            # the moved object stays moved in the replay (load would put it back otherwise)
            viewer.load(times=times, joints=joints, objects=objects, note=note,
                        base_objects=self.object_poses(request.target, request.dx, request.dy))
            viewer.header.value = f"<b>{html.escape(label)}</b>"
            viewer.scene.show_path("human", hand, color=_COLOURS["human"])
            viewer.scene.show_path("truth", truth_path, color=_COLOURS["truth"], linewidth=2.0)
            if trajectory is not None:
                viewer.scene.show_path("method", grip_path(joints), color=_COLOURS["method"])
            else:
                viewer.scene.clear_overlay("method")
        self.figures.value = (
            f"<b>{html.escape(request.kind)} of {html.escape(request.target.replace('_', ' '))}"
            f"</b> moved by ({request.dx:+.2f}, {request.dy:+.2f}) m "
            f"({100 * request.displacement_m:.0f} cm), requested in {request.duration:.1f} s; "
            f"the human showed it in {human.duration:.1f} s. Scored against the JACO's ground "
            f"truth:" + outcome_rows(outcomes))
        self.figures_downloads.value = table_links(
            outcome_records(outcomes),
            name=f"move_{request.kind}_{request.target}_{request.dx:+.2f}_{request.dy:+.2f}")

    def close(self) -> None:
        """Stop both viewers' Meshcat servers (those they started)."""
        for viewer in self.viewers:
            viewer.close()
