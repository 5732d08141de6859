"""robot subpackage: the Kinova JACO model, its scene, kinematics, grasps and tracking control."""

from imfo_runtime.robot.control import *  # noqa: F403
from imfo_runtime.robot.control import __all__ as _control_all
from imfo_runtime.robot.grasps import *  # noqa: F403
from imfo_runtime.robot.grasps import __all__ as _grasps_all
from imfo_runtime.robot.jaco import *  # noqa: F403
from imfo_runtime.robot.jaco import __all__ as _jaco_all
from imfo_runtime.robot.kinematics import *  # noqa: F403
from imfo_runtime.robot.kinematics import __all__ as _kinematics_all
from imfo_runtime.robot.scene import *  # noqa: F403
from imfo_runtime.robot.scene import __all__ as _scene_all

__all__: list[str] = list(
    dict.fromkeys([*_control_all, *_grasps_all, *_jaco_all, *_kinematics_all, *_scene_all])
)

# The demonstrator's arm model (owned by the demos area).
from .human import (  # noqa: E402
    DEFAULT_HEIGHT,
    FOREARM_RATIO,
    HAND_TO_GRIP_OFFSET,
    UPPER_ARM_RATIO,
    HumanArm,
    anthropometric_arm,
    arm_joint_centres,
    elbow_positions,
    grip_to_hand,
    hand_to_grip,
    minimum_jerk,
    minimum_jerk_phase,
    shoulder_path,
    swivel_angles,
)

__all__ += [
    "DEFAULT_HEIGHT",
    "FOREARM_RATIO",
    "HAND_TO_GRIP_OFFSET",
    "UPPER_ARM_RATIO",
    "HumanArm",
    "anthropometric_arm",
    "arm_joint_centres",
    "elbow_positions",
    "grip_to_hand",
    "hand_to_grip",
    "minimum_jerk",
    "minimum_jerk_phase",
    "shoulder_path",
    "swivel_angles",
]
