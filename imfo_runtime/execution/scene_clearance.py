"""How close a fitted joint path brings the hand, and what it carries, to the scene's other objects.

The measuring half of the reproduction's clearance (issue 25, point 3; the path change is
:mod:`imfo_runtime.learning.reproduction.clearance`). A scratch ``MjData`` of the work cell's
model is posed frame by frame: the arm at the path's joints, the fingers as they are now, every
object where it stands now, and the object the hand holds (a place's target) kept at its pose in
the hand as measured now. MuJoCo's ``mj_geomDistance`` then gives the signed distance from every
geom of the hand and the two wrist links before it to every geom of every movable object other
than the action's target; pairs whose bounding spheres are farther apart than the range asked
for are skipped (most of them, most frames).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from jaxtyping import Float

__all__ = ["SceneClearance"]


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    bodies = {root}
    for body in range(model.nbody):
        parent = body
        while parent > 0:
            if parent == root:
                bodies.add(body)
                break
            parent = int(model.body_parentid[parent])
    return bodies


class SceneClearance:
    """Signed distances along joint paths of one arm to the objects it is not acting on.

    Args:
        sim: the work cell (a :class:`~imfo_runtime.execution.sim.TraySim` or a fleet arm):
            its ``data`` (the model is ``data.model``) and ``indices``.
        target: the action's object (never an obstacle).
        carried: the target is in the hand (a place): it moves with the hand and is checked
            against the others too.
        reach: distances beyond this (m) are reported as this (the margin's neighbourhood).
    """

    def __init__(self, sim: Any, *, target: str, carried: bool, reach: float = 0.08) -> None:
        data = sim.data
        model = data.model
        self.model = model
        self.indices = sim.indices
        self.reach = float(reach)
        self.scratch = mujoco.MjData(model)
        self.scratch.qpos[:] = data.qpos
        self.scratch.qvel[:] = 0.0
        self.fingers = data.qpos[self.indices.finger_qpos].copy()
        hand = int(model.site_bodyid[self.indices.grip_site])
        wrist = int(model.body_parentid[hand])
        arm_bodies = _subtree(model, hand) | {wrist, int(model.body_parentid[wrist])}
        # movable objects only: the table and the tray are bodies of the scene too
        bodies = {n: b for n, b in self.indices.object_bodies.items()
                  if n in self.indices.object_qpos}
        target_body = int(sim.object_body(target))
        self.carried = None
        if carried:
            grip_pos = data.site_xpos[self.indices.grip_site].copy()
            grip_rot = data.site_xmat[self.indices.grip_site].reshape(3, 3).copy()
            name = next(n for n, b in bodies.items() if int(b) == target_body)
            # the held object's pose in the grip frame, kept while the hand moves
            self.carried = (int(self.indices.object_qpos[name]),
                            grip_rot.T @ (data.xpos[target_body] - grip_pos),
                            grip_rot.T @ data.xmat[target_body].reshape(3, 3))
            arm_bodies.add(target_body)
        obstacle_bodies = {int(b) for b in bodies.values()} - {target_body}
        geom_body = model.geom_bodyid
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        self.moving = np.array([g for g in range(model.ngeom)
                                if int(geom_body[g]) in arm_bodies and collides[g]], dtype=int)
        self.obstacles = np.array([g for g in range(model.ngeom)
                                   if int(geom_body[g]) in obstacle_bodies and collides[g]],
                                  dtype=int)
        self._quat = np.zeros(4)

    @property
    def held_offset(self) -> Float[np.ndarray, "3"] | None:
        """Where the held object's origin is in the grip frame (None: nothing carried)."""
        return None if self.carried is None else self.carried[1].copy()

    def _pose(self, q: Float[np.ndarray, "6"]) -> None:
        d = self.scratch
        d.qpos[self.indices.arm_qpos] = q
        d.qpos[self.indices.finger_qpos] = self.fingers
        mujoco.mj_kinematics(self.model, d)
        if self.carried is not None:
            adr, offset, rotation = self.carried
            grip_pos = d.site_xpos[self.indices.grip_site]
            grip_rot = d.site_xmat[self.indices.grip_site].reshape(3, 3)
            d.qpos[adr:adr + 3] = grip_pos + grip_rot @ offset
            mujoco.mju_mat2Quat(self._quat, (grip_rot @ rotation).reshape(-1))
            d.qpos[adr + 3:adr + 7] = self._quat
            mujoco.mj_kinematics(self.model, d)

    def distances(self, joints: Float[np.ndarray, "T 6"], *,
                  fingers: Float[np.ndarray, "3"] | None = None) -> Float[np.ndarray, " T"]:
        """Per frame, the smallest signed distance (m, < 0: through) to any other object,
        capped at ``reach``.

        Args:
            joints: the arm's joint angles per frame.
            fingers: finger angles to measure with (None: as they were when this was made;
                the fingers of a hand about to release spread as they open).
        """
        joints = np.asarray(joints, dtype=float)
        if fingers is not None:
            held, self.fingers = self.fingers, np.asarray(fingers, dtype=float)
            try:
                return self.distances(joints)
            finally:
                self.fingers = held
        out = np.full(len(joints), self.reach)
        if len(self.obstacles) == 0 or len(self.moving) == 0:
            return out
        d, m = self.scratch, self.model
        rbound = m.geom_rbound
        fromto = np.zeros(6)
        for t, q in enumerate(joints):
            self._pose(q)
            xpos = d.geom_xpos
            centre = xpos[self.moving][:, None, :] - xpos[self.obstacles][None, :, :]
            gap = (np.linalg.norm(centre, axis=2) - rbound[self.moving][:, None]
                   - rbound[self.obstacles][None, :])
            best = self.reach
            for i, j in zip(*np.nonzero(gap < self.reach), strict=True):
                dist = mujoco.mj_geomDistance(m, d, int(self.moving[i]), int(self.obstacles[j]),
                                              self.reach, fromto)
                best = min(best, float(dist))
            out[t] = best
        return out
