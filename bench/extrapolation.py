"""Where the default's error at new durations comes from (issue 23): shape, departure, recognition.

For each teacher, a model trained on its 30 pairs (seed 0) and the held-out ``durations`` and
``combined`` cases (seed 1) at the requested durations, the default ``correspond``'s commanded
grip path (before IK) taken apart against the truth at equal phase (path RMS, mm, mean per cell):

- ``retimed``: the human's retargeted path only re-timed (no change of shape, no departure);
- ``ideal``: the human's path plus the truth's *own* change of chord shape from the human's
  duration to the requested one (what the chord-frame representation allows at best);
- ``shape``: the human's path plus the predicted change of shape (``warp_human_path``, the kind
  model) against the truth's human path: the speed shape's error alone;
- ``departure``: the predicted departure against the truth's (robot less human grip path);
- ``total``: the commanded path against the truth's robot grip path, as the harness runs it
  (no kind label: recognition picks it); ``total_kind``: with the case's kind given;
- ``misrecognised``: cases whose recognised kind is not theirs;
- ``sigma_shape`` / ``sigma_departure``: the square root of the mean reported variance (mm);
- ``gain G``: the shape error with the kind trend continued at share G of its slope, unfaded, the
  action's own deviation kept as the default does (``--gains``): what any choice of the trend's
  trust could give (the default's, validated and faded, is ``shape``).

``--shape-model kind_object`` runs the same with an intercept per object in the kind's regression
(:func:`~imfo_runtime.learning.reproduction.speed_warp.kind_shape_at_duration` ``labels``):
measured, it does not help (``retarget``, ``shape`` at 0 cm 16 / 20 / 24 s: 5.49 / 10.43 / 15.22
mm against the default's 5.33 / 10.28 / 14.22), so the objects' imbalance across speeds is not
what the 24 s error is made of. ``--end-line`` continues the line through the kind's
demonstrations nearest the end instead of the quadratic's end slope, as the default
``correspond`` does since issue 23's last round (this bench's own ``warp_human_path`` calls keep
its argument, so both are measured): measured (``retarget``, ``shape`` at 0 cm, mean of the
kinds) 4 s and 24 s err less (24 s 14.2 -> 13.3 mm), 20 s more (10.3 -> 10.6 mm; place 15.7 ->
17.0).

    .venv/bin/python bench/extrapolation.py [--teachers retarget combined] [--durations 16 20 24]
        [--displacements 0.2] [--gains 0 0.5 1] [--by-kind] [--shape-model kind] [--end-line]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

FIELDS = ("retimed", "ideal", "shape", "departure", "total", "total_kind", "misrecognised",
          "sigma_shape", "sigma_departure")


def _rms_mm(difference: np.ndarray) -> float:
    return 1000.0 * float(np.sqrt(np.mean(np.sum(difference ** 2, axis=-1))))


def run_teacher(teacher: str, args: argparse.Namespace) -> dict:
    """Every figure of one teacher (module docstring), per (set, displacement, duration)."""
    from imfo_runtime.demos.synth import generate_demos
    from imfo_runtime.learning import train_imfo
    from imfo_runtime.learning.evaluation.heldout import build_heldout_sets
    from imfo_runtime.learning.reproduction.correspondence import predict_departure
    from imfo_runtime.learning.reproduction.speed_blend import demonstration_bank
    from imfo_runtime.learning.reproduction.speed_warp import (
        deviation_scale,
        from_chord,
        kind_shape_at_duration,
        to_chord,
        warp_human_path,
    )
    from imfo_runtime.robot.human import hand_to_grip
    from imfo_runtime.robot.kinematics import grip_path

    model = train_imfo(generate_demos(seed=0, teacher=teacher), seed=args.train_seed)
    heldout = build_heldout_sets(seed=args.seed, sets=("durations", "combined"),
                                 durations=tuple(args.durations),
                                 displacements=tuple(args.displacements),
                                 directions=args.directions, teacher=teacher)
    frames = len(heldout.cases[0].human.has)
    bank = demonstration_bank(model, frames=frames)
    humans = model.trajectory_bank(frames).data * np.asarray(model.hls_model.data_std) \
        + np.asarray(model.hls_model.data_mean)
    shapes = np.stack([to_chord(hand_to_grip(h[:, 6:9])) for h in humans])
    cells: dict[tuple, dict[str, list[float]]] = {}
    for case in heldout.cases:
        has = np.asarray(case.human.has)
        duration = case.requested_duration
        truth_robot = grip_path(case.truth.joints)
        truth_human = hand_to_grip(np.asarray(case.truth.has)[:, 6:9])
        human = hand_to_grip(has[:, 6:9])
        figures: dict[str, float] = {
            "retimed": _rms_mm(human - truth_human),
            "ideal": _rms_mm(human + from_chord(to_chord(truth_human) - to_chord(human), human)
                             - truth_human)}
        for field, kind in (("total", None), ("total_kind", case.kind)):
            warp = warp_human_path(model, has, duration=duration, shape_source="human",
                                   shape_model=args.shape_model, query_kind=kind,
                                   end_line=args.end_line)
            departure = predict_departure(model, warp.rows, human_grip=warp.human_grip,
                                          duration=duration, has_grasp=warp.hold_orientation,
                                          path_grip=warp.grip)
            figures[field] = _rms_mm(warp.grip + departure.shift - truth_robot)
            if kind is None:
                assert warp.rows is not None
                figures["misrecognised"] = float(bank.kinds is not None and
                                                 bank.kinds[warp.rows[0]] != case.kind)
            else:
                figures["shape"] = _rms_mm(warp.grip - truth_human)
                figures["departure"] = _rms_mm(departure.shift - (truth_robot - truth_human))
                figures["sigma_shape"] = 1000.0 * float(np.sqrt(np.mean(warp.shape_variance)))
                figures["sigma_departure"] = 1000.0 * float(np.sqrt(np.mean(departure.variance)))
                members = np.flatnonzero(bank.kinds == case.kind) if bank.kinds is not None \
                    else np.arange(len(shapes))
                kind_shapes, kind_durations = shapes[members], bank.durations[members]
                labels = np.round(bank.ras[members, 0, 6]).astype(int) \
                    if args.shape_model == "kind_object" else None
                own_duration = float(has[-1, 10] - has[0, 10])
                scale = deviation_scale(kind_shapes, kind_durations, duration, own_duration)
                for gain in args.gains:
                    own = kind_shape_at_duration(kind_shapes, kind_durations, own_duration,
                                                 gain=gain, labels=labels, end_line=args.end_line)
                    change = (kind_shape_at_duration(kind_shapes, kind_durations, duration,
                                                     gain=gain, labels=labels,
                                                     end_line=args.end_line) - own
                              + (scale - 1.0) * (to_chord(human) - own))
                    figures[f"gain {gain:g}"] = _rms_mm(human + from_chord(change, human)
                                                        - truth_human)
        key = (case.set, round(case.displacement_m, 3), duration) + \
            ((case.kind,) if args.by_kind else ())
        for name, value in figures.items():
            cells.setdefault(key, {}).setdefault(name, []).append(value)
    return {"teacher": teacher, "cells": {k: {n: float(np.mean(v)) for n, v in c.items()}
                                          for k, c in cells.items()}}


def main(argv: list[str] | None = None) -> int:
    from imfo_runtime.demos.teachers import TEACHERS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teachers", nargs="+", default=["retarget", "combined"],
                        help=f"teachers ({', '.join(TEACHERS)})")
    parser.add_argument("--durations", nargs="+", type=float, default=[4.0, 16.0, 20.0, 24.0],
                        help="requested durations (s; the demonstrations span about 5-18 s)")
    parser.add_argument("--displacements", nargs="+", type=float, default=[0.2],
                        help="target displacements of the combined set (m)")
    parser.add_argument("--directions", type=int, default=2, help="directions per displacement")
    parser.add_argument("--gains", nargs="+", type=float, default=[0.0, 0.5, 1.0],
                        help="shares of the kind trend's slope to compare (unfaded)")
    parser.add_argument("--by-kind", action="store_true", help="one row per kind of action too")
    parser.add_argument("--shape-model", choices=("kind", "kind_object"), default="kind",
                        help="warp_human_path's shape model (kind: correspond's; kind_object: "
                             "an intercept per object, the ablation)")
    parser.add_argument("--end-line", action="store_true",
                        help="continue the line through the kind's slow (fast) end beyond the "
                             "durations, not the quadratic's end slope (the ablation)")
    parser.add_argument("--seed", type=int, default=1, help="held-out sets' seed (1)")
    parser.add_argument("--train-seed", type=int, default=0, help="training seed (0)")
    args = parser.parse_args(argv)
    for name in args.teachers:
        if name not in TEACHERS:
            print(f"bench/extrapolation.py: --teachers value {name!r} is not one of "
                  f"{', '.join(TEACHERS)}", file=sys.stderr)
            return 2
    from imfo_runtime import enable_float64

    enable_float64()
    columns = list(FIELDS) + [f"gain {g:g}" for g in args.gains]
    for name in args.teachers:
        record = run_teacher(name, args)
        print(f"== teacher {name}: path RMS mm (misrecognised: share of cases)")
        kind = ["kind"] if args.by_kind else []
        print("| " + " | ".join(["set", "cm", "s"] + kind + columns) + " |")
        print("|" + "---|" * (len(columns) + 3 + len(kind)))
        for key, figures in sorted(record["cells"].items()):
            set_name, displacement, duration = key[:3]
            print(" | ".join([f"| {set_name}", f"{100 * displacement:.0f}", f"{duration:g}"]
                             + list(key[3:]) + [f"{figures[c]:.2f}" for c in columns]) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
