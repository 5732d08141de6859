"""Objects placed off their demonstrated spots: the tray scenario's ``displace`` variant.

``imfo scenario tray --displace R`` moves each object's start spot on the table (cup_1, cup_2,
bowl) by ``R`` metres in a horizontal direction drawn from the scenario seed, and shows the
reproducer the human demonstration *toward the displaced object*:

- reach and grasp of an object: synthesized by :func:`imfo_runtime.demos.synth.synthesize_action`
  with ``target_offset`` = the object's offset (the demonstrator reaches for, and closes on, the
  object where it now stands), at the duration and speed class of the demonstration the
  reproducer would otherwise use (10 s, "normal" without one);
- place: the tray does not move, so the place ends on the demonstrated slot; it starts where
  the displaced object was picked up (``synthesize_action(pick_offset=...)``).

Placement draws (seeded: ``numpy.random.default_rng(SeedSequence([seed, 0x5D15]))``, a stream of
its own, so the queue and the disturbances are the same with and without ``displace``): per
object in the tray's order, a direction uniform in [0, 2 pi); it is redrawn (up to
:data:`PLACEMENT_TRIES` times) while the displaced object would not keep
:data:`RIM_CLEARANCE` from the objects already placed and from the tray, would leave the table,
or the demonstration toward it cannot be synthesized (the JACO's IK out of reach, a joint limit
or a speed limit). An object with no acceptable direction is refused with an error.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imfo_runtime.demos.synth import synthesize_action
from imfo_runtime.demos.targets import MAX_TARGET_OFFSET
from imfo_runtime.errors import InputError
from imfo_runtime.robot import SCENE_OBJECTS

__all__ = [
    "PLACEMENT_TRIES",
    "RIM_CLEARANCE",
    "Placements",
    "check_displace",
    "draw_placements",
]

PLACEMENT_TRIES = 50
"""Directions tried per object before the displacement is refused."""
RIM_CLEARANCE = 0.05
"""Least gap (m) between a displaced object's rim and another object's or the tray's (handles
and the open fingers need it)."""
_STREAM = 0x5D15
_SYNTH_KINDS = ("reach", "grasp", "place")


@dataclass(frozen=True)
class Placements:
    """Where the objects stand in a displaced scenario and the demonstrations toward them."""

    displace: float
    """Distance (m) each object was moved from its demonstrated spot."""
    offsets: dict[str, tuple[float, float]]
    """Per object, its (dx, dy) displacement (m)."""
    draws: dict[str, int]
    """Per object, the directions drawn until one was accepted."""
    human_actions: dict[tuple[str, str], Any] = field(repr=False)
    """{(kind, object): Action}: the synthesized reach, grasp and place of each displaced object."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the report's ``displacement``)."""
        return {"displace": float(self.displace),
                "object_offsets": {k: [float(v) for v in xy] for k, xy in self.offsets.items()},
                "draws": dict(self.draws)}


def check_displace(value: object) -> float:
    """A displacement distance (m) in [0, ``MAX_TARGET_OFFSET``] (0.5 m).

    Raises:
        InputError: not a finite number in that range (one line naming the field and value).
    """

    ok = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
    if not ok or not np.isfinite(value) or not 0.0 <= float(value) <= MAX_TARGET_OFFSET:
        raise InputError(f"scenario: field 'displace' value {value!r} is not a distance in "
                         f"[0, {MAX_TARGET_OFFSET:g}] m")
    return float(value)


def _rim_gap(name: str, centre: np.ndarray, other: str, other_centre: np.ndarray) -> float:

    distance = float(np.linalg.norm(centre[:2] - other_centre[:2]))
    return distance - SCENE_OBJECTS[name].radius - SCENE_OBJECTS[other].radius


def _clear(name: str, offset: np.ndarray, placed: dict[str, np.ndarray]) -> str:
    """Why ``name`` moved by ``offset`` does not fit the scene ('' when it does)."""

    centre = SCENE_OBJECTS[name].position + offset
    table = SCENE_OBJECTS["table"]
    if np.linalg.norm(centre[:2] - table.position[:2]) + SCENE_OBJECTS[name].radius > table.radius:
        return "off the table"
    if _rim_gap(name, centre, "tray", SCENE_OBJECTS["tray"].position) < RIM_CLEARANCE:
        return "on or next to the tray"
    for other, other_centre in placed.items():
        if _rim_gap(name, centre, other, other_centre) < RIM_CLEARANCE:
            return f"against {other}"
    return ""


def draw_placements(
    displace: float,
    *,
    objects: Sequence[str],
    seed: int,
    reference: Callable[[str, str], tuple[float, str]] | None = None,
    tries: int = PLACEMENT_TRIES,
) -> Placements:
    """Each object moved ``displace`` m in a seeded direction, with demonstrations toward it.

    Args:
        displace: distance (m), in [0, 0.5]; 0 gives no offsets and no actions.
        objects: the objects to move, in the order their directions are drawn.
        seed: the scenario seed (same seed, same placements and demonstrations).
        reference: (kind, object) -> (duration s, speed class) of the demonstration the
            reproducer would use; the synthesized one gets the same. None: 10 s, "normal".
        tries: directions drawn per object before giving up.

    Raises:
        InputError: a bad ``displace``, or an object with no acceptable direction (module
            docstring), naming the object and the last reason.
    """

    displace = check_displace(displace)
    if displace == 0.0:
        return Placements(0.0, {}, {}, {})
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM]))
    # objects not moved stay at their spots; each moved one is checked against those placed
    placed = {name: item.position.copy() for name, item in SCENE_OBJECTS.items()
              if item.movable and name not in objects}
    offsets: dict[str, tuple[float, float]] = {}
    draws: dict[str, int] = {}
    actions: dict[tuple[str, str], Any] = {}
    for index, name in enumerate(objects):
        synth_seed = int(rng.integers(0, 2**31 - 1))
        why = ""
        for attempt in range(1, tries + 1):
            angle = float(rng.uniform(0.0, 2.0 * np.pi))
            offset = displace * np.array([np.cos(angle), np.sin(angle), 0.0])
            why = _clear(name, offset, placed)
            if why:
                continue
            found = {}
            try:
                for kind in _SYNTH_KINDS:
                    duration, speed = reference(kind, name) if reference else (10.0, "normal")
                    moved = {"pick_offset": offset} if kind == "place" else {"target_offset": offset}
                    found[(kind, name)] = synthesize_action(
                        kind=kind, target=name, duration=float(duration), seed=synth_seed,
                        speed=speed, action_id=1000 + 10 * index + len(found), **moved)
            except InputError as exc:
                why = f"the demonstration toward it fails: {exc}"
                continue
            placed[name] = SCENE_OBJECTS[name].position + offset
            offsets[name] = (float(offset[0]), float(offset[1]))
            draws[name] = attempt
            actions.update(found)
            break
        else:
            raise InputError(f"scenario: field 'displace' value {displace!r}: no direction of "
                             f"{tries} drawn (seed {seed}) puts {name} where the JACO can work on "
                             f"it (last: {why})")
    return Placements(displace, offsets, draws, actions)
