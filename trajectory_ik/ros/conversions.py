"""Conversions between ROS messages and the numpy arrays of the method modules."""
from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np


def time_to_seconds(stamp: Time) -> float:
    """A builtin_interfaces Time or Duration as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> tuple:
    """Float seconds (≥ 0) as a Time's (sec, nanosec), to the nearest nanosecond."""
    return divmod(int(round(seconds * 1e9)), 1_000_000_000)


def seconds_to_time(seconds: float) -> Time:
    """Float seconds (≥ 0) as a builtin_interfaces Time."""
    sec, nanosec = seconds_to_stamp(seconds)
    return Time(sec=sec, nanosec=nanosec)


def fill_pose(pose: Pose, position, quaternion_xyzw) -> Pose:
    """Write a position (3,) and an xyzw quaternion (4,) into ``pose`` (reused, no allocation)."""
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    (pose.orientation.x, pose.orientation.y, pose.orientation.z,
     pose.orientation.w) = (float(v) for v in quaternion_xyzw)
    return pose


def pose_stamped(frame_id: str, stamp: Time, position, quaternion_xyzw) -> PoseStamped:
    """A PoseStamped in ``frame_id`` of a position (3,) [m] and an xyzw quaternion (4,)."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    fill_pose(msg.pose, position, quaternion_xyzw)
    return msg


def path_message(frame_id: str, stamps, positions, orientations) -> Path:
    """A nav_msgs/Path of poses in ``frame_id``, stamped ``stamps`` [s, < 0 as 0].

    ``positions`` (N, 3) [m], ``orientations`` (N, 4) xyzw; the path's header is its newest
    pose's (N ≥ 1).
    """
    path = Path(poses=[pose_stamped(frame_id, seconds_to_time(max(float(stamp), 0.0)),
                                    position, orientation)
                       for stamp, position, orientation in zip(stamps, positions, orientations)])
    path.header = path.poses[-1].header
    return path


def pose_arrays(pose: Pose) -> tuple:
    """(position (3,), quaternion xyzw (4,)) of a Pose or Transform-like message."""
    position = getattr(pose, 'position', None) or getattr(pose, 'translation')
    orientation = getattr(pose, 'orientation', None) or getattr(pose, 'rotation')
    return (np.array([position.x, position.y, position.z], dtype=float),
            np.array([orientation.x, orientation.y, orientation.z, orientation.w], dtype=float))


def vector_array(vector) -> np.ndarray:
    """A geometry_msgs Vector3/Point as (3,)."""
    return np.array([vector.x, vector.y, vector.z], dtype=float)
