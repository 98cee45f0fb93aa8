"""Where each moving URDF joint puts its child link, relative to its parent, as the view draws it.

The view poses the robot one joint frame at a time (each link hangs under its parent joint's
frame), so a new configuration needs only the local transform of the joints that moved: a
revolute joint turns its frame about its axis (a new orientation, the same position), a
prismatic one slides it (a new position, the same orientation). Computing those few from
each joint's origin and axis (Pinocchio's exp6, a joint at a time) is what the view does 30
times a second; a whole-scene forward kinematics pass (yourdfpy's ``update_cfg``) and a pose
message for every frame, moved or not, were most of the view's CPU while the arm moved. Mimic
joints follow their leader as yourdfpy has them follow it (``multiplier · q + offset``). No
rclpy and no viser here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
import pinocchio as pin

from trajectory_ik.core.description import MOVABLE_TYPES


@dataclass(frozen=True)
class MovingJoint:
    """One joint whose child frame a configuration moves.

    Attributes:
        frame: the joint's position in the URDF's joint list (the view's frame order).
        name: the joint's name.
        source: the index, in the actuated joints, of the value that drives it.
        multiplier, offset: q = multiplier · value + offset (1 and 0 unless it mimics).
        prismatic: whether it slides (else it turns).
        origin: its child frame in its parent at zero (the URDF origin) [m].
        axis: the joint axis in the joint frame (unit for a turning joint) (3,).
    """

    frame: int
    name: str
    source: int
    multiplier: float
    offset: float
    prismatic: bool
    origin: pin.SE3
    axis: np.ndarray

    def pose(self, value: float) -> Tuple[tuple, tuple]:
        """Its child frame in its parent when its driving value is ``value`` [rad or m].

        Returns:
            (wxyz (as viser takes it), position [m]).
        """
        q, still = self.multiplier * value + self.offset, np.zeros(3)
        # A slide moves the frame along the axis, a turn turns it about the axis.
        motion = (pin.Motion(q * self.axis, still) if self.prismatic
                  else pin.Motion(still, q * self.axis))
        x, y, z, qx, qy, qz, qw = pin.SE3ToXYZQUAT(self.origin * pin.exp6(motion)).tolist()
        return (qw, qx, qy, qz), (x, y, z)


def _moving_joint(frame: int, joint, actuated: dict) -> Optional[MovingJoint]:
    if joint.type not in MOVABLE_TYPES:
        return None
    multiplier, offset, source = 1.0, 0.0, actuated.get(joint.name)
    if joint.mimic is not None:
        source = actuated.get(joint.mimic.joint)
        multiplier = 1.0 if joint.mimic.multiplier is None else float(joint.mimic.multiplier)
        offset = 0.0 if joint.mimic.offset is None else float(joint.mimic.offset)
    if source is None:   # mimics a joint nobody drives: it stays where it is
        return None
    origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
    prismatic = joint.type == 'prismatic'
    if not prismatic:
        axis = axis / np.linalg.norm(axis)
    return MovingJoint(frame, joint.name, source, multiplier, offset, prismatic,
                       pin.SE3(origin), axis)


class JointFrames:
    """The local poses of a URDF's moving joint frames for given actuated joint values.

    Args:
        urdf: a ``yourdfpy.URDF``; its ``actuated_joint_names`` order the configuration, its
            ``joint_map`` order the frames.

    Attributes:
        joints: the :class:`MovingJoint` s, in frame order.
    """

    def __init__(self, urdf):
        actuated = {name: k for k, name in enumerate(urdf.actuated_joint_names)}
        self.joints: List[MovingJoint] = [
            moving for moving in (_moving_joint(frame, joint, actuated)
                                  for frame, joint in enumerate(urdf.joint_map.values()))
            if moving is not None]
        self._sources = np.array([j.source for j in self.joints], dtype=int)

    def moved(self, configuration, before) -> List[Tuple[MovingJoint, tuple, tuple]]:
        """The joints whose value differs between ``before`` and ``configuration``, posed.

        Returns:
            (joint, wxyz, position [m]) for each joint ``configuration`` moved, in frame order.
        """
        configuration = np.asarray(configuration, dtype=float)
        which = np.flatnonzero(configuration[self._sources]
                               != np.asarray(before, dtype=float)[self._sources])
        return [(joint, *joint.pose(configuration[joint.source]))
                for joint in (self.joints[k] for k in which)]
