"""What ``visualization_msgs/MarkerArray`` messages say, as plain shapes and points.

Obstacles (DESIGN.md §3, ``ik_controller/obstacles``): CUBE, SPHERE and CYLINDER markers,
kept by (namespace, id) through ADD (and MODIFY, the same value), DELETE and DELETEALL, as
RViz keeps them (DELETEALL with a namespace deletes only that namespace's). Waypoints
(``ik_controller/waypoint_markers``): the points of SPHERE_LIST and POINTS markers. Poses are
taken in the frame each marker names, turned into the robot's root frame by a ``frame_pose``
look-up the caller gives.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from visualization_msgs.msg import Marker

#: Marker types drawn as solids, and the shape each is.
SOLIDS = {Marker.CUBE: 'box', Marker.SPHERE: 'sphere', Marker.CYLINDER: 'cylinder'}
POINT_TYPES = (Marker.SPHERE_LIST, Marker.POINTS)
#: frame -> 4×4 pose of that frame in the robot's root frame, or None if unknown.
FramePose = Callable[[str], Optional[np.ndarray]]


@dataclass(frozen=True)
class Shape:
    """A solid obstacle in the robot's root frame.

    Attributes:
        kind: ``'box'``, ``'sphere'`` or ``'cylinder'`` (its axis along its local z).
        position: centre [m], (3,).
        wxyz: orientation quaternion, scalar first, (4,).
        size: extent along the local x, y, z [m] (diameters for spheres and cylinders), (3,).
        rgba: colour and opacity in [0, 1], (4,).
    """

    kind: str
    position: np.ndarray
    wxyz: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


def _matrix(pose) -> np.ndarray:
    """A geometry_msgs Pose as a 4×4 matrix."""
    x, y, z, w = (pose.orientation.x, pose.orientation.y, pose.orientation.z,
                  pose.orientation.w)
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = (x / norm, y / norm, z / norm, w / norm) if norm > 0 else (0, 0, 0, 1)
    matrix = np.eye(4)
    matrix[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    matrix[:3, 3] = (pose.position.x, pose.position.y, pose.position.z)
    return matrix


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    """A rotation matrix as a unit quaternion (w, x, y, z)."""
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def _root_pose(marker, frame_pose: FramePose) -> Optional[np.ndarray]:
    frame = frame_pose(marker.header.frame_id)
    return None if frame is None else frame @ _matrix(marker.pose)


class ObstacleMarkers:
    """The obstacles a stream of MarkerArray messages describes.

    Args:
        frame_pose: the root-frame pose of a named frame ('' is the root), or None.

    Attributes:
        shapes: the current obstacles by (namespace, id).
    """

    def __init__(self, frame_pose: FramePose):
        self._frame_pose = frame_pose
        self.shapes: Dict[Tuple[str, int], Shape] = {}

    def apply(self, msg) -> List[str]:
        """Take one MarkerArray; return a sentence per marker that was ignored, and why."""
        ignored = []
        for marker in msg.markers:
            key = (marker.ns, marker.id)
            if marker.action == Marker.DELETEALL:
                for old in [k for k in self.shapes if not marker.ns or k[0] == marker.ns]:
                    del self.shapes[old]
            elif marker.action == Marker.DELETE:
                self.shapes.pop(key, None)
            elif marker.type not in SOLIDS:
                ignored.append(f'marker {key}: type {marker.type} is no CUBE, SPHERE or '
                               'CYLINDER')
            else:
                shape = self._shape(marker)
                if isinstance(shape, str):
                    ignored.append(f'marker {key}: {shape}')
                else:
                    self.shapes[key] = shape
        return ignored

    def _shape(self, marker):
        size = np.array([marker.scale.x, marker.scale.y, marker.scale.z], dtype=float)
        if not np.all(np.isfinite(size)) or np.any(size <= 0.0):
            return f'its scale must be finite and > 0, not {size.tolist()}'
        pose = _root_pose(marker, self._frame_pose)
        if pose is None:
            return f"frame '{marker.header.frame_id}' is not a link of the robot"
        if not np.all(np.isfinite(pose)):
            return 'its pose is not finite'
        rgba = np.clip([marker.color.r, marker.color.g, marker.color.b, marker.color.a], 0, 1)
        if rgba[3] == 0.0:   # RViz draws an unset (all-zero) colour as nothing; we show it
            rgba = np.array([0.8, 0.2, 0.2, 0.6])
        return Shape(SOLIDS[marker.type], pose[:3, 3].copy(), _wxyz(pose[:3, :3]), size, rgba)


def marker_points(msg, frame_pose: FramePose) -> np.ndarray:
    """The points (N, 3) [m, root frame] of a MarkerArray's point-like markers (waypoints)."""
    points = []
    for marker in msg.markers:
        if marker.action != Marker.ADD or marker.type not in POINT_TYPES:
            continue
        pose = _root_pose(marker, frame_pose)
        if pose is None:
            continue
        local = np.array([[p.x, p.y, p.z] for p in marker.points], dtype=float).reshape(-1, 3)
        points.append(local @ pose[:3, :3].T + pose[:3, 3])
    if not points:
        return np.zeros((0, 3))
    stacked = np.vstack(points)
    return stacked[np.all(np.isfinite(stacked), axis=1)]
