"""Kind recognition by latent distance and path geometry (issue 23: displaced grasps read as
reaches by the latent distance alone)."""

from __future__ import annotations

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.reproduction import (
    demonstration_bank,
    geometry_distance,
    path_geometry,
    recognised_kind,
)


def _has(grip: np.ndarray) -> np.ndarray:
    """The human hand path whose retargeted grip path is ``grip`` (a constant offset)."""
    from imfo_runtime.robot.human import HAND_TO_GRIP_OFFSET

    return grip + HAND_TO_GRIP_OFFSET


def _bent(length: float, bend: float, frames: int = 40) -> np.ndarray:
    s = np.linspace(0.0, 1.0, frames)
    return np.stack([length * s, np.zeros(frames), bend * np.sin(np.pi * s)], axis=1) \
        + np.array([0.3, -0.2, 0.1])


def test_geometry_does_not_move_with_the_target_and_sees_shape_length_and_direction() -> None:
    path = _bent(0.11, 0.02)
    here = path_geometry(_has(path))
    assert here is not None
    moved = path_geometry(_has(path + np.array([0.2, 0.1, -0.05])))
    assert moved is not None and geometry_distance(here, moved) == pytest.approx(0.0, abs=1e-12)
    longer = path_geometry(_has(path[0] + 2.0 * (path - path[0])))
    assert longer is not None
    assert geometry_distance(here, longer) == pytest.approx(np.log(2.0))  # same shape, 2x chord
    flatter = path_geometry(_has(_bent(0.11, 0.0)))
    assert flatter is not None and geometry_distance(here, flatter) > 0.05
    turned = path_geometry(_has(path[:, [1, 0, 2]]))
    assert turned is not None and geometry_distance(here, turned) > 1.0
    with pytest.raises(InputError, match="frame counts 40 and 20 differ"):
        geometry_distance(here, path_geometry(_has(_bent(0.11, 0.02, frames=20))))


def test_a_path_with_no_chord_has_no_geometry() -> None:
    assert path_geometry(_has(np.tile([0.3, -0.2, 0.1], (10, 1)))) is None


def test_the_geometry_outvotes_a_slightly_nearer_latent_of_another_kind(small_imfo_model,
                                                                        learning_demos) -> None:
    """A query shaped exactly as a training grasp whose latent lies a little nearer a reach is a
    grasp; with no chord to compare (or latents far apart), the latent distance decides."""
    model = small_imfo_model
    grasp = next(a for a in learning_demos.actions if a.kind == "grasp")
    bank = demonstration_bank(model, frames=grasp.frames)
    assert bank.kinds is not None
    rows = np.arange(len(bank.kinds))
    grasp_row = int(np.flatnonzero(bank.action_ids == grasp.action_id)[0])
    reach_row = int(np.flatnonzero(bank.kinds == "reach")[0])
    latent = np.full(rows.size, 2.0)
    latent[reach_row], latent[grasp_row] = 1.0, 1.05
    moved = np.asarray(grasp.has).copy()
    moved[:, 6:9] += np.array([0.2, 0.0, 0.0])  # a displaced grasp: both ends move
    assert recognised_kind(model, moved, [(rows, latent)]) == "grasp"
    # every grasp's latent 25 medians off: the geometry no longer outweighs it
    far = latent.copy()
    far[bank.kinds == "grasp"] = 50.0
    assert recognised_kind(model, moved, [(rows, far)]) == "reach"
    still = moved.copy()
    still[:, 6:9] = moved[0, 6:9]
    latent[grasp_row] = 1.05
    assert recognised_kind(model, still, [(rows, latent)]) == "reach"
