"""Rotations as the package passes them around, computed by Pinocchio.

Quaternions are unit, in ROS order ``(x, y, z, w)`` (Pinocchio's ``coeffs()`` order too);
rotation vectors are in radians (``pin.log3``, ``pin.exp3``, used as they are); matrices rotate
from the moving frame into the base frame. The compiled trajectory sampler
(:mod:`.kernels.trajectory_sample`) has its own inlined quaternion product; every conversion
of a quaternion comes from here.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import pinocchio as pin


def pose_matrix(position=(0.0, 0.0, 0.0), rotation: Optional[np.ndarray] = None) -> np.ndarray:
    """The 4×4 homogeneous matrix of a position [m] and a rotation matrix (None: identity)."""
    return pin.SE3(np.eye(3) if rotation is None else np.asarray(rotation, dtype=float),
                   np.asarray(position, dtype=float)).homogeneous


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix."""
    return np.asarray(pin.Quaternion(rotation).normalized().coeffs(), dtype=float)


def rotation_from_quaternion(quaternion) -> np.ndarray:
    """The rotation matrix of a quaternion (x, y, z, w), normalised first."""
    return pin.Quaternion(np.asarray(quaternion, dtype=float)).normalized().matrix()


def angle_between(a, b) -> float:
    """The angle [rad] of the rotation from quaternion ``a`` to quaternion ``b`` (≤ π)."""
    return float(np.linalg.norm(pin.log3(rotation_from_quaternion(a).T
                                         @ rotation_from_quaternion(b))))
