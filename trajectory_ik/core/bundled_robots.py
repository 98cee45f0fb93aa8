"""The arms bundled with the package: where their URDFs are and their ready poses."""
from __future__ import annotations

import os
import sys
from typing import Optional

import numpy as np

PACKAGE = 'trajectory_ik'
DEFAULT_ARM = 'arm7'

# Non-singular ready poses [rad], command order, keyed by the URDF's robot name.
READY_POSES = {
    'arm7': (0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0),
    'planar2': (-0.6, 1.2),
    'planar3': (-0.5, 0.9, 0.7),
}


def share_directory() -> str:
    """The package's share directory: the ament index if it knows us, else this source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(PACKAGE)
    except Exception:  # not installed the ROS way (e.g. an editable venv install)
        pass
    installed = os.path.join(sys.prefix, 'share', PACKAGE)
    if os.path.isdir(os.path.join(installed, 'urdf')):
        return installed
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def urdf_path(arm: str = DEFAULT_ARM) -> str:
    """Path of a bundled arm's URDF (``arm7``, ``planar2`` or ``planar3``)."""
    return os.path.join(share_directory(), 'urdf', arm + '.urdf')


def config_path(arm: str = DEFAULT_ARM) -> str:
    """Path of a bundled arm's parameter file."""
    return os.path.join(share_directory(), 'config', arm + '.yaml')


def ready_pose(robot_name: str, dof: int) -> Optional[np.ndarray]:
    """The ready pose of a bundled arm, or None for other robots (or another joint count)."""
    pose = READY_POSES.get(robot_name)
    if pose is None or len(pose) != dof:
        return None
    return np.array(pose, dtype=float)
