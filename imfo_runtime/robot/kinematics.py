"""Forward and inverse kinematics of the JACO.

FK runs ``mj_kinematics`` on a cached arm-only model (the scene does not move the arm, and the
world frame is the JACO base frame in both), one ``MjData`` per thread, so calls are cheap
(~10 us) and safe from several threads. IK is damped least squares on MuJoCo site Jacobians
(Levenberg-Marquardt damping, step cap, joint limits as an active set, a null-space pull toward
the warm start for the redundant position-only case); see ``solve_ik``. The paper's grasp poses
live in ``grasps.py`` and are re-exported here.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache
from typing import Any, NamedTuple

import mujoco
import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError
from imfo_runtime.robot.grasps import (  # re-exported: the agreed kinematics interface
    GRASP_PITCH,
    GRASP_POSES,
    GraspPose,
    approach_yaw_to,
    grasp_fingers,
    grasp_orientation,
)
from imfo_runtime.robot.jaco import (
    ARM_LOWER,
    ARM_UPPER,
    GRIP_SITE,
    HOME_Q,
    KINOVA_EE_SITE,
    PINCH_SITE,
    WRIST_SITE,
    build_jaco_model,
)

__all__ = [
    "GRASP_PITCH",
    "GRASP_POSES",
    "approach_yaw_to",
    "GraspPose",
    "IKResult",
    "IKPathResult",
    "LinkPoses",
    "forward_kinematics",
    "grasp_fingers",
    "grasp_orientation",
    "grip_path",
    "link_poses",
    "orientation_error",
    "site_jacobian",
    "site_poses",
    "solve_ik",
    "solve_ik_path",
]

_SITES = {
    "gripsite": GRIP_SITE,
    GRIP_SITE: GRIP_SITE,
    "pinchsite": PINCH_SITE,
    PINCH_SITE: PINCH_SITE,
    "wristsite": WRIST_SITE,
    "kinova_ee": KINOVA_EE_SITE,
    KINOVA_EE_SITE: KINOVA_EE_SITE,
}


class IKResult(NamedTuple):
    """An IK solution: joint angles inside the limits and how far the site ends from the target."""

    q: Float[np.ndarray, "6"]
    position_error: float
    """Distance (m) from the site to the target position."""
    converged: bool
    """Both errors below tolerance (an unreachable target gives False and the closest pose found)."""
    rotation_error: float
    """Angle (rad) between the site and the target orientation (0.0 when none was asked)."""
    iterations: int


class IKPathResult(NamedTuple):
    """IK along a path, each frame warm-started from the one before."""

    q: Float[np.ndarray, "T 6"]
    position_error: Float[np.ndarray, " T"]
    rotation_error: Float[np.ndarray, " T"]
    converged: np.ndarray
    """(T,) bool per frame."""


@lru_cache(maxsize=1)
def _build_arm_model() -> mujoco.MjModel:
    return build_jaco_model(scene=False)


_MODEL_LOCK = threading.Lock()


def _arm_model() -> mujoco.MjModel:
    # lru_cache alone lets two threads' first calls both build (and hand out different models)
    with _MODEL_LOCK:
        return _build_arm_model()


_local = threading.local()


def _arm_data() -> mujoco.MjData:
    data = getattr(_local, "data", None)
    if data is None:
        model = _arm_model()
        data = mujoco.MjData(model)
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        mujoco.mj_resetDataKeyframe(model, data, key)
        _local.data = data
    return data


def _site_id(site: str) -> int:
    if site not in _SITES:
        raise InputError(f"site: {site!r} is not one of gripsite, pinchsite, wristsite, kinova_ee")
    return int(_arm_model().site(_SITES[site]).id)


def _arm_q(q: Float[np.ndarray, "6"], field: str = "q6") -> np.ndarray:
    values = np.asarray(q, dtype=np.float64)
    if values.shape != (6,):
        raise InputError(f"{field}: shape {values.shape} is not (6,) arm joint angles")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{field}: value {values.tolist()} has NaN or inf")
    return values


def forward_kinematics(
    q6: Float[np.ndarray, "6"], *, site: str = "gripsite"
) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3 3"]]:
    """Position and orientation of a hand site for arm joint angles ``q6``.

    Args:
        q6: joint_1..joint_6 (rad).
        site: "gripsite" (palm centre, the default: the frame the project reports), "pinchsite"
            (fingertips), "wristsite", or "kinova_ee" (Kinova's end-effector frame, the pose
            Kinova's API reports; see docs/jaco-model.md).

    Returns:
        ``(pos (3,), rot (3, 3))`` in the world (= JACO base) frame.
    """
    site_id = _site_id(site)
    data = _arm_data()
    data.qpos[:6] = _arm_q(q6)
    mujoco.mj_kinematics(_arm_model(), data)
    return data.site_xpos[site_id].copy(), data.site_xmat[site_id].reshape(3, 3).copy()


class LinkPoses(NamedTuple):
    """Every body of the arm and hand in the world (= JACO base) frame at one configuration."""

    names: tuple[str, ...]
    """MuJoCo body names (``b_base``, ``b_1`` ... ``b_6``, ``hand/hand``, the finger bodies)."""
    positions: Float[np.ndarray, "B 3"]
    quaternions: Float[np.ndarray, "B 4"]
    """Unit quaternions (w, x, y, z), MuJoCo's order."""


@lru_cache(maxsize=1)
def _link_names() -> tuple[str, ...]:
    model = _arm_model()
    return tuple(model.body(index).name for index in range(1, model.nbody))


def link_poses(q6: Float[np.ndarray, "6"], fingers: Float[np.ndarray, "3"] | None = None) -> LinkPoses:
    """Poses of every arm and hand body for joint angles ``q6`` (and finger angles).

    Args:
        q6: joint_1..joint_6 (rad).
        fingers: the three finger joints (rad); None keeps the home pose's fingers.

    Returns:
        The bodies (world body excluded) in the world (= JACO base) frame.
    """
    data = _arm_data()
    data.qpos[:6] = _arm_q(q6)
    if fingers is not None:
        values = np.asarray(fingers, dtype=np.float64)
        if values.shape != (3,) or not np.all(np.isfinite(values)):
            raise InputError(f"fingers: value {values.tolist()} is not 3 finite finger angles")
        data.qpos[6:9] = values
    mujoco.mj_kinematics(_arm_model(), data)
    return LinkPoses(names=_link_names(), positions=data.xpos[1:].copy(),
                     quaternions=data.xquat[1:].copy())


def site_poses(
    q_traj: Float[np.ndarray, "T 6"], *, site: str = "gripsite"
) -> tuple[Float[np.ndarray, "T 3"], Float[np.ndarray, "T 3 3"]]:
    """Site positions and orientations along a joint trajectory."""
    q_traj = np.asarray(q_traj, dtype=np.float64)
    if q_traj.ndim != 2 or q_traj.shape[1] != 6:
        raise InputError(f"q_traj: shape {q_traj.shape} is not (T, 6) arm joint angles")
    if not np.all(np.isfinite(q_traj)):
        raise InputError("q_traj: has NaN or inf")
    site_id = _site_id(site)
    model, data = _arm_model(), _arm_data()
    positions = np.empty((len(q_traj), 3))
    rotations = np.empty((len(q_traj), 3, 3))
    for t, q in enumerate(q_traj):
        data.qpos[:6] = q
        mujoco.mj_kinematics(model, data)
        positions[t] = data.site_xpos[site_id]
        rotations[t] = data.site_xmat[site_id].reshape(3, 3)
    return positions, rotations


def grip_path(
    q_traj: Float[np.ndarray, "T 6"], *, site: str = "gripsite"
) -> Float[np.ndarray, "T 3"]:
    """Grip-site positions along a joint trajectory (the robot's end-effector path)."""
    return site_poses(q_traj, site=site)[0]


_EYES = {size: np.eye(size) for size in (3, 6)}
_EYES[3].flags.writeable = _EYES[6].flags.writeable = False
_ROTATION_TOLERANCE = 1e-6 + 1e-5 * _EYES[3]
"""``np.allclose``'s ``atol + rtol * |I|`` with atol 1e-6 and its default rtol 1e-5."""


def orientation_error(
    target_rot: Float[np.ndarray, "3 3"], rot: Float[np.ndarray, "3 3"]
) -> Float[np.ndarray, "3"]:
    """Rotation vector (world frame, rad) that turns ``rot`` into ``target_rot``."""
    relative = np.asarray(target_rot) @ np.asarray(rot).T
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, relative.reshape(9))
    if quat[0] < 0.0:
        quat = -quat
    vector = quat[1:]
    sin_half = math.sqrt(float(vector @ vector))
    if sin_half < 1e-12:
        return 2.0 * quat[1:]
    angle = 2.0 * np.arctan2(sin_half, quat[0])
    return quat[1:] * (angle / sin_half)


def site_jacobian(
    q6: Float[np.ndarray, "6"], *, site: str = "gripsite"
) -> tuple[Float[np.ndarray, "3 6"], Float[np.ndarray, "3 6"]]:
    """Translational and rotational Jacobians of a site with respect to the 6 arm joints."""
    site_id = _site_id(site)
    model, data = _arm_model(), _arm_data()
    data.qpos[:6] = _arm_q(q6)
    return _jacobians(model, data, site_id)


def _jacobians(model: mujoco.MjModel, data: mujoco.MjData,
               site_id: int) -> tuple[np.ndarray, np.ndarray]:
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, site_id)
    return jacp[:, :6], jacr[:, :6]


def _jacobians_into(model: mujoco.MjModel, data: mujoco.MjData, site_id: int,
                    jacp: np.ndarray, jacr: np.ndarray) -> None:
    """:func:`_jacobians` into caller-owned (3, nv) buffers (the IK loop reuses them)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_jacSite(model, data, jacp, jacr, site_id)


def _solve_from(
    q_start: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray | None,
    *,
    site_id: int,
    q_rest: np.ndarray,
    tol: float,
    rot_tol: float,
    rot_weight: float,
    max_iters: int,
    max_step: float,
    rest_gain: float,
) -> IKResult:
    model, data = _arm_model(), _arm_data()
    # the loop runs ~10^5 times in an evaluation: buffers and views made once per solve
    # (same arithmetic as before, so the same solutions bit for bit)
    jac_full_p = np.zeros((3, model.nv))
    jac_full_r = np.zeros((3, model.nv))
    jacp, jacr = jac_full_p[:, :6], jac_full_r[:, :6]
    site_pos = data.site_xpos[site_id]
    site_mat = data.site_xmat[site_id].reshape(3, 3)
    rows = 3 if target_rot is None else 6
    identity = _EYES[rows]
    q = np.clip(q_start, ARM_LOWER, ARM_UPPER)
    best: tuple[float, np.ndarray, float, float, int] | None = None
    stall = 0
    for iteration in range(max_iters + 1):
        data.qpos[:6] = q
        _jacobians_into(model, data, site_id, jac_full_p, jac_full_r)
        pos_err = target_pos - site_pos
        p_norm = math.sqrt(float(pos_err @ pos_err))
        if target_rot is not None:
            rot_err = orientation_error(target_rot, site_mat)
            r_norm = math.sqrt(float(rot_err @ rot_err))
            error = np.concatenate([pos_err, rot_weight * rot_err])
            jac = np.vstack([jacp, rot_weight * jacr])
        else:
            r_norm = 0.0
            error = pos_err
            jac = jacp.copy()
        cost = p_norm + rot_weight * r_norm
        if best is None or cost < best[0] - 1e-9:
            stall = 0 if best is None or cost < 0.999 * best[0] else stall + 1
            best = (cost, q.copy(), p_norm, r_norm, iteration)
        else:
            stall += 1
        if p_norm < tol and r_norm < rot_tol:
            return IKResult(q.copy(), p_norm, True, r_norm, iteration)
        if iteration == max_iters or stall >= 12:
            break
        # Levenberg-Marquardt damping: large far from the target, small near it.
        damping = 1e-6 + 1e-2 * float(error @ error)
        free = np.ones(6, dtype=bool)
        for _ in range(3):
            jac_free = jac * free
            gram = jac_free @ jac_free.T + damping * identity
            weights = np.linalg.solve(gram, error)
            step = jac_free.T @ weights
            if target_rot is None and rest_gain > 0.0:
                # Null-space pull toward the warm start: keeps a redundant solution near it.
                pinv = jac_free.T @ np.linalg.solve(gram, identity)
                null = (_EYES[6] - pinv @ jac_free) * free
                step = step + null @ (rest_gain * (q_rest - q))
            pushing = ((q <= ARM_LOWER + 1e-9) & (step < 0)) | (
                (q >= ARM_UPPER - 1e-9) & (step > 0)
            )
            if not np.any(pushing & free):
                break
            free &= ~pushing
        largest = float(np.max(np.abs(step)))
        if largest > max_step:
            step *= max_step / largest
        q = np.clip(q + step, ARM_LOWER, ARM_UPPER)
    assert best is not None  # range(max_iters + 1) ran at least once (max_iters >= 0)
    _, q_best, p_norm, r_norm, iteration = best
    return IKResult(q_best, p_norm, p_norm < tol and r_norm < rot_tol, r_norm, iteration)


def solve_ik(
    target_pos: Float[np.ndarray, "3"],
    *,
    target_rot: Float[np.ndarray, "3 3"] | None = None,
    q_init: Float[np.ndarray, "6"] | None = None,
    site: str = "gripsite",
    tol: float = 1e-4,
    rot_tol: float = 1e-3,
    rot_weight: float = 0.2,
    max_iters: int = 100,
    max_step: float = 0.4,
    rest_gain: float = 0.1,
    restarts: int = 4,
    seed: int = 0,
) -> IKResult:
    """Joint angles that put ``site`` at ``target_pos`` (and ``target_rot``), inside the limits.

    Damped least squares on MuJoCo's site Jacobian. Each iteration clips to
    ``[ARM_LOWER, ARM_UPPER]`` and freezes joints that sit at a limit and would be pushed past it.
    Without ``target_rot`` the arm is redundant: a null-space term pulls toward ``q_init`` so that
    warm-started solves along a path stay continuous. When the first try fails, up to ``restarts``
    more start from ``HOME_Q`` and from seeded random poses; the best result is returned.

    Args:
        target_pos: (3,) world position (m).
        target_rot: optional (3, 3) world orientation of the site.
        q_init: warm start (defaults to ``HOME_Q``); clipped into the limits.
        site: "gripsite", "pinchsite", "wristsite" or "kinova_ee".
        tol, rot_tol: convergence tolerances (m, rad).
        rot_weight: metres per radian when position and orientation errors are mixed.
        max_iters: iterations per try.
        max_step: largest joint change per iteration (rad).
        rest_gain: strength of the null-space pull toward ``q_init`` (position-only case).
        restarts: extra tries when the first does not converge.
        seed: seeds the restart poses (same seed, same result).

    Returns:
        ``IKResult(q, position_error, converged, rotation_error, iterations)``; ``q`` is always
        inside the limits, and ``converged`` is False for an unreachable target.
    """
    target = np.asarray(target_pos, dtype=np.float64)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InputError(
            f"target_pos: {np.asarray(target_pos).tolist()} is not a finite (3,) position"
        )
    rot = None
    if target_rot is not None:
        rot = np.asarray(target_rot, dtype=np.float64)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise InputError(f"target_rot: shape {rot.shape} is not a finite (3, 3) rotation")
        # np.allclose(R^T R, I, atol=1e-6) without its overhead (it ran per frame of every path)
        if not bool(np.all(np.abs(rot.T @ rot - _EYES[3]) <= _ROTATION_TOLERANCE)):
            raise InputError("target_rot: matrix is not a rotation (R^T R != I)")
    start = HOME_Q if q_init is None else _arm_q(q_init, "q_init")
    site_id = _site_id(site)
    config: dict[str, Any] = dict(
        site_id=site_id,
        tol=tol,
        rot_tol=rot_tol,
        rot_weight=rot_weight,
        max_iters=max_iters,
        max_step=max_step,
        rest_gain=rest_gain,
    )
    best = _solve_from(start, target, rot, q_rest=np.clip(start, ARM_LOWER, ARM_UPPER), **config)
    if best.converged or restarts <= 0:
        return best
    rng = np.random.default_rng(seed)
    starts = [HOME_Q] if q_init is not None else []
    while len(starts) < restarts:
        # Restarts near home (+/- pi on the continuous joints) keep the answer in a familiar branch.
        low = np.maximum(ARM_LOWER, HOME_Q - np.pi)
        high = np.minimum(ARM_UPPER, HOME_Q + np.pi)
        starts.append(rng.uniform(low, high))
    for q_start in starts:
        result = _solve_from(q_start, target, rot, q_rest=q_start, **config)
        if result.converged:
            return result
        if (result.position_error + rot_weight * result.rotation_error) < (
            best.position_error + rot_weight * best.rotation_error
        ):
            best = result
    return best


def solve_ik_path(
    target_path: Float[np.ndarray, "T 3"],
    *,
    target_rot: Float[np.ndarray, "T 3 3"] | Float[np.ndarray, "3 3"] | None = None,
    q_init: Float[np.ndarray, "6"] | None = None,
    site: str = "gripsite",
    tol: float = 1e-4,
    rot_tol: float = 1e-3,
    restarts: int = 0,
    **options: Any,
) -> IKPathResult:
    """IK for every frame of a path, each warm-started from the previous solution.

    Args:
        target_path: (T, 3) site positions.
        target_rot: one (3, 3) orientation for all frames, (T, 3, 3) per frame, or None.
        q_init: start of the first solve (defaults to ``HOME_Q``).
        site, tol, rot_tol, restarts, options: as in ``solve_ik`` (restarts default 0 here: a
            restart could jump to another branch and break the path's continuity).

    Returns:
        ``IKPathResult(q (T, 6), position_error (T,), rotation_error (T,), converged (T,))``.
    """
    path = np.asarray(target_path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3:
        raise InputError(f"target_path: shape {path.shape} is not (T, 3) positions")
    rots = None
    if target_rot is not None:
        rots = np.asarray(target_rot, dtype=np.float64)
        if rots.shape == (3, 3):
            rots = np.broadcast_to(rots, (len(path), 3, 3))
        if rots.shape != (len(path), 3, 3):
            raise InputError(f"target_rot: shape {rots.shape} is not (3, 3) or ({len(path)}, 3, 3)")
    q = HOME_Q.copy() if q_init is None else _arm_q(q_init, "q_init")
    out_q = np.empty((len(path), 6))
    pos_err = np.empty(len(path))
    rot_err = np.empty(len(path))
    converged = np.empty(len(path), dtype=bool)
    for t in range(len(path)):
        result = solve_ik(
            path[t],
            target_rot=None if rots is None else rots[t],
            q_init=q,
            site=site,
            tol=tol,
            rot_tol=rot_tol,
            restarts=restarts,
            **options,
        )
        q = result.q
        out_q[t], pos_err[t], rot_err[t], converged[t] = (
            result.q,
            result.position_error,
            result.rotation_error,
            result.converged,
        )
    return IKPathResult(out_q, pos_err, rot_err, converged)
