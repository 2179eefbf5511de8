"""The one place that names the joints: all 16, the four the PV-RNN observes, and the
normalisation of the observed joints' working ranges to [-1, 1]."""

import numpy as np

TORSO_JOINTS = ("torso/joint_2", "torso/joint_3")
HEAD_JOINTS = ("head/joint_1", "head/joint_2")
LEFT_ARM_JOINTS = tuple(f"left_arm/joint_{i}" for i in (1, 2, 3, 4, 6, 7))
RIGHT_ARM_JOINTS = tuple(f"right_arm/joint_{i}" for i in (1, 2, 3, 4, 6, 7))
ALL_JOINTS = TORSO_JOINTS + HEAD_JOINTS + LEFT_ARM_JOINTS + RIGHT_ARM_JOINTS

# The PV-RNN's observations X_t, in this order: shoulder flexion and elbow flexion per arm.
OBSERVED_JOINTS = ("left_arm/joint_1", "left_arm/joint_4", "right_arm/joint_1", "right_arm/joint_4")

# Working range (rad) of each observed joint, mapped to [-1, 1]; inside the joint limits
# (shoulder flexion [-70, 240] deg, elbow [-5, 135] deg).
WORKING_RANGE = np.array([
    [-0.30, 1.50],  # left shoulder flexion: hanging slightly back .. forward above horizontal
    [0.10, 1.70],   # left elbow flexion
    [-0.30, 1.50],  # right shoulder flexion
    [0.10, 1.70],   # right elbow flexion
])
_CENTRE = WORKING_RANGE.mean(axis=1)
_HALF = 0.5 * (WORKING_RANGE[:, 1] - WORKING_RANGE[:, 0])


def normalise(q: np.ndarray) -> np.ndarray:
    """Joint angles (rad, ..., 4) to normalised units: x = (q - centre) / half_range."""
    return (np.asarray(q) - _CENTRE) / _HALF


def denormalise(x: np.ndarray) -> np.ndarray:
    """Normalised units (..., 4) to joint angles (rad): q = centre + half_range * x."""
    return _CENTRE + _HALF * np.asarray(x)
