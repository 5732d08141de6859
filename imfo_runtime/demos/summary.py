"""A plain-data summary of a demonstration set: counts, durations, limit checks (``imfo demos info``)."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from imfo_runtime.demos.fingerprint import demos_fingerprint
from imfo_runtime.demos.labels import duration_labels, thresholds_of
from imfo_runtime.demos.scene_check import SceneContact, format_contact, scene_contacts
from imfo_runtime.demos.schema import HAS_COLUMNS, KINDS, RAS_COLUMNS, SPEEDS, TARGETS, DemoSet
from imfo_runtime.demos.teachers import DEFAULT_TEACHER, departure_rms
from imfo_runtime.robot.jaco import ARM_LOWER, ARM_SPEED_LIMIT, ARM_UPPER

__all__ = [
    "MIN_REAL_PER_GROUP",
    "format_scene_violation",
    "format_summary",
    "format_thin_groups",
    "format_violation",
    "summarize_demos",
    "thin_real_groups",
]

MIN_REAL_PER_GROUP = 3
"""Fewest real (recorded, ``meta["retargeted"]``) movements per (kind, target) a model should
learn from before its figures on them mean much (issue 24)."""


def thin_real_groups(demos: DemoSet, *, minimum: int = MIN_REAL_PER_GROUP) -> dict[str, int]:
    """The (kind, target) groups with fewer than ``minimum`` real movements, and their counts.

    Args:
        demos: a set; its real movements are the ids in ``meta["retargeted"]`` (imported
            recordings, whose robot rows were made by retargeting).
        minimum: the fewest wanted per group.

    Returns:
        ``"kind target"`` -> count (1 .. minimum - 1), sorted; empty when the set has no real
        movement or every group has enough.
    """
    real = {int(i) for i in demos.meta.get("retargeted", [])}
    counts = Counter(f"{a.kind} {a.target}" for a in demos if a.action_id in real)
    return {group: n for group, n in sorted(counts.items()) if n < minimum}


def format_thin_groups(groups: dict[str, int], *, minimum: int = MIN_REAL_PER_GROUP) -> str:
    """One warning line for :func:`thin_real_groups` (empty string when there are none)."""
    if not groups:
        return ""
    listed = ", ".join(f"{group} ({n})" for group, n in groups.items())
    return (f"warning: fewer than {minimum} real movements per (kind, target): {listed}; a model "
            "learns little about them (record more, or read their figures with care)")


def _range(values: list[float]) -> list[float] | None:
    return [round(min(values), 4), round(max(values), 4)] if values else None


def summarize_demos(demos: DemoSet) -> dict[str, Any]:
    """Counts per speed / kind / target / grasp, duration ranges, and the JACO limit checks.

    Returns:
        A JSON-ready dict with at least ``actions``, ``frames_per_action`` (an int when all
        actions have the same count, else ``[min, max]``), ``has_columns`` (11), ``ras_columns``
        (8), ``per_speed``, ``per_kind``, ``per_target``, ``per_grasp``, ``duration_range``
        (overall and per speed, s), ``limits_ok`` (joint angles inside the limits and joint
        speeds under ``ARM_SPEED_LIMIT``), ``max_speed_ratio`` (peak joint speed / limit),
        ``labels_match_durations``, ``overrides``, ``thresholds``, ``schema_version``, ``seed``,
        and ``violations``: one entry per action over a limit, worst first (``action``,
        ``joint`` "j1".."j6", ``frame``, ``peak_speed_pct`` of the limit, ``angle_ok``);
        ``teacher`` (the robot rows' correspondence from the file's meta, "retarget" when it
        names none), ``departure_rms_mm`` (the robot grip path's RMS from plain retargeting:
        ``set``, per-action ``range``; :func:`~imfo_runtime.demos.teachers.departure_rms`),
        ``retargeted_actions`` (ids whose robot rows were made by retargeting a human-only
        recording, ``meta["retargeted"]``), ``robot_rows`` ("demonstrated", "retargeted" or
        "mixed"), ``fingerprint`` (:func:`~imfo_runtime.demos.fingerprint.demos_fingerprint`,
        the sha256 a model trained on the set records); ``scene_ok`` (no grip point of any
        action below the table top or inside a scene object), ``scene_contacts`` (per action
        and obstacle, deepest first: :func:`~imfo_runtime.demos.scene_check.scene_contacts`)
        and ``thin_real_groups`` (:func:`thin_real_groups`).
    """

    frames = sorted({a.frames for a in demos})
    durations = {speed: [a.duration for a in demos if a.speed == speed] for speed in SPEEDS}
    ratio = 0.0
    inside = True
    violations: list[dict[str, Any]] = []
    for action in demos:
        joints = action.joints
        angle_ok = bool(np.all((joints >= ARM_LOWER) & (joints <= ARM_UPPER)))
        inside &= angle_ok
        ratios = np.abs(np.gradient(joints, action.times, axis=0)) / ARM_SPEED_LIMIT
        frame, joint = (int(i) for i in np.unravel_index(np.argmax(ratios), ratios.shape))
        peak = float(ratios[frame, joint])
        ratio = max(ratio, peak)
        if peak > 1.0 or not angle_ok:
            if not angle_ok and peak <= 1.0:
                bad = (joints < ARM_LOWER) | (joints > ARM_UPPER)
                frame, joint = (int(i) for i in np.argwhere(bad)[0])
            violations.append({"action": action.action_id, "joint": f"j{joint + 1}",
                               "frame": frame, "peak_speed_pct": round(100.0 * peak, 1),
                               "angle_ok": angle_ok})
    violations.sort(key=lambda v: (v["angle_ok"], -v["peak_speed_pct"]))
    auto = duration_labels(demos)
    mismatched = sorted(a.action_id for a in demos if auto[a.action_id] != a.speed)
    every = [a.duration for a in demos]
    departure = departure_rms(demos)
    retargeted = sorted(int(i) for i in demos.meta.get("retargeted", []))
    contacts = [c.to_dict() for c in scene_contacts(demos)]
    robot_rows = ("demonstrated" if not retargeted else
                  "retargeted" if set(retargeted) >= set(demos.action_ids) else "mixed")
    return {
        "actions": len(demos),
        "frames_per_action": frames[0] if len(frames) == 1 else ([frames[0], frames[-1]] if frames else 0),
        "frames_total": int(sum(a.frames for a in demos)),
        "has_columns": len(HAS_COLUMNS),
        "ras_columns": len(RAS_COLUMNS),
        "per_speed": {speed: sum(a.speed == speed for a in demos) for speed in SPEEDS},
        "per_kind": {kind: sum(a.kind == kind for a in demos) for kind in KINDS},
        "per_target": {t: n for t in TARGETS if (n := sum(a.target == t for a in demos))},
        "per_grasp": {str(g): n for g, n in sorted(Counter(a.grasp for a in demos).items())},
        "duration_range": {"all": _range(every),
                           **{speed: _range(values) for speed, values in durations.items()}},
        "limits_ok": bool(inside and ratio <= 1.0),
        "joint_limits_ok": bool(inside),
        "max_speed_ratio": round(ratio, 4),
        "violations": violations,
        "labels_match_durations": not mismatched,
        "label_mismatches": mismatched,
        "overrides": dict(demos.meta.get("overrides", {})),
        "thresholds": thresholds_of(demos).to_dict(),
        "schema_version": demos.meta.get("schema_version"),
        "seed": demos.meta.get("seed"),
        "source": demos.meta.get("source"),
        "teacher": str(demos.meta.get("teacher", DEFAULT_TEACHER)),
        "departure_rms_mm": {"set": departure["set_mm"], "range": departure["range_mm"]},
        "retargeted_actions": retargeted,
        "robot_rows": robot_rows,
        "fingerprint": demos_fingerprint(demos),
        "thin_real_groups": thin_real_groups(demos),
        "scene_ok": not contacts,
        "scene_contacts": contacts,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a short text table (what ``imfo demos info`` prints without ``--json``)."""
    lines = [
        f"actions: {summary['actions']}  frames/action: {summary['frames_per_action']}  "
        f"HAS columns: {summary['has_columns']}  RAS columns: {summary['ras_columns']}  "
        f"schema: v{summary['schema_version']}  seed: {summary['seed']}",
        "",
        f"{'speed':<8}{'count':>6}{'min s':>9}{'max s':>9}",
    ]
    for speed in SPEEDS:
        span = summary["duration_range"].get(speed)
        low, high = (f"{span[0]:.2f}", f"{span[1]:.2f}") if span else ("-", "-")
        lines.append(f"{speed:<8}{summary['per_speed'][speed]:>6}{low:>9}{high:>9}")
    lines.append("")
    lines.append("kind    " + "  ".join(f"{k}: {n}" for k, n in summary["per_kind"].items()))
    lines.append("target  " + "  ".join(f"{k}: {n}" for k, n in summary["per_target"].items()))
    lines.append("grasp   " + "  ".join(f"{k}: {n}" for k, n in summary["per_grasp"].items()))
    thresholds = summary["thresholds"]
    lines.append(f"thresholds: high < {thresholds['high_below']:g} s <= normal < "
                 f"{thresholds['low_from']:g} s <= low; overrides: {len(summary['overrides'])}; "
                 f"labels match durations: {'yes' if summary['labels_match_durations'] else 'no'}")
    lines.append(f"limits: {'OK' if summary['limits_ok'] else 'VIOLATED'} (joint angles inside: "
                 f"{'yes' if summary['joint_limits_ok'] else 'no'}; peak joint speed "
                 f"{100 * summary['max_speed_ratio']:.0f}% of the JACO limit)")
    departure = summary.get("departure_rms_mm")
    if departure is not None:
        span = departure["range"]
        per_action = f" (per action {span[0]:.1f}-{span[1]:.1f} mm)" if span else ""
        lines.append(f"teacher: {summary['teacher']}; robot grip path from plain retargeting: "
                     f"{departure['set']:.1f} mm RMS{per_action}")
    if "fingerprint" in summary:
        lines.append(f"sha256 (content at 1e-9; what a model trained on it records): "
                     f"{summary['fingerprint']}")
    if summary.get("robot_rows") in ("retargeted", "mixed"):
        count = len(summary["retargeted_actions"])
        lines.append(f"robot rows: {count} of {summary['actions']} action(s) retargeted from a "
                     "human-only recording (no demonstrated robot motion: correspondence none)")
    if summary.get("thin_real_groups"):
        lines.append(format_thin_groups(summary["thin_real_groups"]))
    contacts = summary.get("scene_contacts", [])
    if "scene_ok" in summary:
        lines.append("table and objects: " + ("OK (no grip point below the table top or inside an "
                                              "object)" if summary["scene_ok"] else
                                              f"VIOLATED ({len(contacts)} contact(s))"))
    for entry in contacts[:_LISTED_VIOLATIONS]:
        lines.append(format_scene_violation(entry))
    violations = summary.get("violations", [])
    for entry in violations[:_LISTED_VIOLATIONS]:
        lines.append(format_violation(entry))
    if len(violations) > _LISTED_VIOLATIONS:
        lines.append(f"  ... and {len(violations) - _LISTED_VIOLATIONS} more action(s) over a "
                     "limit")
    return "\n".join(lines)


_LISTED_VIOLATIONS = 10


def format_scene_violation(entry: dict[str, Any]) -> str:
    """One scene contact of :func:`summarize_demos` as a line: action, depth, obstacle."""
    contact = SceneContact(int(entry["action"]), str(entry["obstacle"]), int(entry["frame"]),
                           float(entry["depth_m"]), tuple(entry["point"]))
    return f"  VIOLATED: action {contact.action_id} {format_contact(contact)}"


def format_violation(entry: dict[str, Any]) -> str:
    """One violation of :func:`summarize_demos` as a line: action, joint, peak speed %."""
    where = "" if entry["angle_ok"] else "; joint angle outside the JACO limits"
    return (f"  VIOLATED: action {entry['action']} joint {entry['joint']} peak speed "
            f"{entry['peak_speed_pct']:.0f}% of the JACO limit at frame {entry['frame']}{where}")
