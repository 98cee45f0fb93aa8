"""``~/target_pose`` and ``~/target_twist`` messages, checked and turned into arrays."""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.conversions import vector_array


class TargetError(TrajectoryIKError):
    """A streamed target that cannot be used."""


def _check_frame(frame: str, model, what: str, *, tip: bool) -> None:
    if frame in ('', model.base_frame) or (tip and frame == model.tip_frame):
        return
    wanted = f"base_frame '{model.base_frame}'"
    if tip:
        wanted += f" or tip_frame '{model.tip_frame}'"
    raise TargetError(f"{what} rejected: frame_id '{frame}' is not {wanted}")


def target_pose(msg, model) -> tuple:
    """(position [m], unit quaternion xyzw) of a geometry_msgs/PoseStamped.

    Raises:
        TargetError: another frame than base_frame, non-finite values, a zero quaternion.
    """
    _check_frame(msg.header.frame_id, model, 'target pose', tip=False)
    position, orientation = pose_arrays(msg.pose)
    norm = float(np.linalg.norm(orientation))
    if not (np.all(np.isfinite(position)) and math.isfinite(norm)) or norm < 1e-6:
        raise TargetError('target pose rejected: non-finite position or zero quaternion')
    return position, orientation / norm


def target_twist(msg, model) -> tuple:
    """(linear [m/s], angular [rad/s], whether in the tip's axes) of a TwistStamped.

    Raises:
        TargetError: a frame other than base_frame or tip_frame, non-finite values.
    """
    _check_frame(msg.header.frame_id, model, 'target twist', tip=True)
    linear, angular = vector_array(msg.twist.linear), vector_array(msg.twist.angular)
    if not (np.all(np.isfinite(linear)) and np.all(np.isfinite(angular))):
        raise TargetError('target twist rejected: non-finite values')
    return linear, angular, msg.header.frame_id == model.tip_frame
