"""The simulated observer of a grasp: do the fingers hold the object, and does it rise with the hand?

The paper's human observer (Section 3.3 step e) is replaced by the simulation. A grasp holds when
at least two of the three fingers touch the object (MuJoCo contacts between a finger's links and the
object's geoms) and, once the hand has lifted, the grasped part of the object has risen with it
and stayed in the hand. The grasped part is the point of the object under the grip site when the
fingers closed, followed in the object's frame: an object held by its handle may tilt (its base
rises less than the hand), but the handle rises with the hand; one that slipped out stays put.
Anything else is a failed grasp, reported with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from jaxtyping import Float

__all__ = [
    "GraspCheck",
    "GraspCriteria",
    "GraspObserver",
    "finger_contacts",
    "finger_geom_sets",
]


@dataclass(frozen=True)
class GraspCriteria:
    """Thresholds of the grasp check (metres)."""

    min_fingers: int = 2
    min_lift: float = 0.02
    max_slip: float = 0.04


@dataclass(frozen=True)
class GraspCheck:
    """One verdict: fingers touching, lift of the grasped point, its slip away from the hand."""

    success: bool
    fingers_in_contact: int
    lifted_by: float
    slip: float
    hand_distance: float
    reason: str

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {
            "success": self.success, "fingers_in_contact": self.fingers_in_contact,
            "lifted_by": self.lifted_by, "slip": self.slip,
            "hand_distance": self.hand_distance, "reason": self.reason,
        }


def finger_geom_sets(model: mujoco.MjModel) -> tuple[frozenset[int], ...]:
    """Geom ids of each of the three fingers (proximal and distal links of finger i)."""
    sets = []
    for i in (1, 2, 3):
        bodies = {
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"hand/b_finger_{i}"),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"hand/b_finger_tip_{i}"),
        }
        bodies.discard(-1)
        sets.append(frozenset(int(g) for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies))
    return tuple(sets)


def _object_geoms(model: mujoco.MjModel, body_id: int) -> frozenset[int]:
    return frozenset(int(g) for g in range(model.ngeom) if int(model.geom_bodyid[g]) == body_id)


def finger_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    body_id: int,
    fingers: tuple[frozenset[int], ...] | None = None,
) -> tuple[bool, ...]:
    """For each finger: does it touch the object ``body_id`` now (penetrating or touching)?"""
    fingers = fingers if fingers is not None else finger_geom_sets(model)
    object_geoms = _object_geoms(model, body_id)
    touching = [False] * len(fingers)
    for k in range(data.ncon):
        contact = data.contact[k]
        if contact.dist > 1e-3:
            continue
        g1, g2 = int(contact.geom1), int(contact.geom2)
        other = g2 if g1 in object_geoms else g1 if g2 in object_geoms else None
        if other is None:
            continue
        for i, geoms in enumerate(fingers):
            if other in geoms:
                touching[i] = True
    return tuple(touching)


class GraspObserver:
    """Watches one grasp: remembers where the hand held the object when the fingers closed.

    Use: :meth:`watch` at each physics step of the last moments of the closing (a finger that
    touched the object then counts: contacts flicker while a pushed object settles between the
    fingers), :meth:`closed` when the fingers have closed (before lifting), then :meth:`check` at
    any later moment (after the hand has lifted, and before release) for the verdict.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        body_id: int,
        grip_site: int,
        criteria: GraspCriteria = GraspCriteria(),
    ) -> None:
        self.model = model
        self.body_id = body_id
        self.grip_site = grip_site
        self.criteria = criteria
        self._fingers = finger_geom_sets(model)
        self._rest_z: float | None = None
        self._held_point: Float[np.ndarray, "3"] | None = None
        self._touched = [False, False, False]

    def watch(self, data: mujoco.MjData) -> None:
        """Remember which fingers touch the object now (call during the closing)."""
        touching = finger_contacts(self.model, data, body_id=self.body_id, fingers=self._fingers)
        self._touched = [a or b for a, b in zip(self._touched, touching, strict=True)]

    def _held_point_now(self, data: mujoco.MjData) -> np.ndarray:
        """World position of the grasped point (fixed in the object's frame)."""
        rotation = data.xmat[self.body_id].reshape(3, 3)
        return data.xpos[self.body_id] + rotation @ self._held_point

    def closed(self, data: mujoco.MjData) -> GraspCheck:
        """Record the grasp as the fingers close; return the contact part of the verdict.

        A finger counts when it touches the object now or touched it since :meth:`watch` began.
        """
        rotation = data.xmat[self.body_id].reshape(3, 3)
        grip = data.site_xpos[self.grip_site]
        self._held_point = rotation.T @ (grip - data.xpos[self.body_id])
        self._rest_z = float(grip[2])
        self.watch(data)
        count = int(sum(self._touched))
        ok = count >= self.criteria.min_fingers
        return GraspCheck(
            success=ok, fingers_in_contact=count, lifted_by=0.0, slip=0.0,
            hand_distance=self._hand_distance(data),
            reason="fingers closed on the object" if ok else
            f"only {count} finger(s) touch the object (need {self.criteria.min_fingers})",
        )

    def _hand_distance(self, data: mujoco.MjData) -> float:
        return float(np.linalg.norm(data.xpos[self.body_id] - data.site_xpos[self.grip_site]))

    def check(self, data: mujoco.MjData) -> GraspCheck:
        """The verdict now: >= 2 fingers touching, the grasped point lifted >= min_lift and
        still within max_slip of the grip site."""
        if self._rest_z is None or self._held_point is None:
            raise RuntimeError("GraspObserver.check before closed()")
        touching = finger_contacts(self.model, data, body_id=self.body_id, fingers=self._fingers)
        count = int(sum(touching))
        held = self._held_point_now(data)
        lifted = float(held[2]) - self._rest_z
        slip = float(np.linalg.norm(held - data.site_xpos[self.grip_site]))
        c = self.criteria
        if count < c.min_fingers:
            reason = f"only {count} finger(s) touch the object (need {c.min_fingers})"
        elif lifted < c.min_lift:
            reason = f"object lifted {lifted * 100:.1f} cm (need {c.min_lift * 100:.1f} cm)"
        elif slip > c.max_slip:
            reason = f"object slipped {slip * 100:.1f} cm in the hand (allowed {c.max_slip * 100:.1f} cm)"
        else:
            reason = "held and lifted with the hand"
        return GraspCheck(
            success=reason == "held and lifted with the hand", fingers_in_contact=count,
            lifted_by=lifted, slip=slip, hand_distance=self._hand_distance(data), reason=reason,
        )
