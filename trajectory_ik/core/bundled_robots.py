"""The arms bundled with the package: where their URDFs are and their ready poses."""
from __future__ import annotations

import os
from typing import Optional

import numpy as np

from trajectory_ik.core.resources import own_share_directory

DEFAULT_ARM = 'arm7'

# Non-singular ready poses [rad], command order, keyed by the URDF's robot name.
READY_POSES = {
    'arm7': (0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0),
    'planar2': (-0.6, 1.2),
    'planar3': (-0.5, 0.9, 0.7),
}


def urdf_path(arm: str = DEFAULT_ARM) -> str:
    """Path of a bundled arm's URDF (``arm7``, ``planar2`` or ``planar3``)."""
    return os.path.join(own_share_directory(), 'urdf', arm + '.urdf')


def ready_pose(robot_name: str, dof: int) -> Optional[np.ndarray]:
    """The ready pose of a bundled arm, or None for other robots (or another joint count)."""
    pose = READY_POSES.get(robot_name)
    if pose is None or len(pose) != dof:
        return None
    return np.array(pose, dtype=float)
